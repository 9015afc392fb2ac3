"""Train the SDM from wrench tables (the recipe of the CORL-AUV paper, Roche et al.).

Two MLPs are trained independently: the linear net on the rows of the linear table with
p = q = r = 0 (kind ``linear``, or no rotation), the angular net on the rows of the angular
table with u = v = w = 0. Each: inputs and outputs standardised with the training split's
mean/std, MSE loss, Adam, shuffled mini-batches, 80/10/10 train/val/test split drawn with
``seed``, and the parameters of the epoch with the lowest validation loss are kept.

Resumable: after every epoch a checkpoint ``out + ".ckpt"`` is written atomically; a rerun
with the same tables and hyperparameters continues from it (bit-for-bit the same result on
the same device), and it is deleted once the SDM file is written. Shuffling is seeded per
epoch, so no random state needs saving.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ..errors import InputError
from ..io.atomic import atomic_path, remove_stale_temps
from ..io.torchfile import load_tensors
from ..io.validate import file_sha256
from ..io.tables import (ANGULAR_VELOCITY_COLUMNS, KIND_ZERO_TOL, LINEAR_VELOCITY_COLUMNS, REQUIRED_COLUMNS,
                         WRENCH_COLUMNS, read_wrench_table, validate_wrench_table)
from .file import save_sdm
from .model import INPUTS, NETS, OUTPUTS, SurrogateDragModel

__all__ = ["SDMTrainConfig", "SDMTrainResult", "train_sdm", "select_rows", "checkpoint_path", "output_std", "NetData",
           "BatchStepper"]

OUTPUT_STD_FLOOR = 1e-3  # [-] relative to the largest output scale, see output_std
STD_FLOOR = 1e-8  # a column whose std is below this is not scaled (std set to 1): constant outputs
_CKPT_VERSION = 1
# Fields that do not change the result: a checkpoint made with other values is still valid.
_RUNTIME_FIELDS = ("device", "resume", "max_epochs_this_run", "progress", "vehicle", "eval_batch",
                   "cuda_graph")


@dataclass
class SDMTrainConfig:
    """Hyperparameters; defaults are the CORL-AUV paper's (Roche et al., its SDM section)."""

    hidden: tuple[int, ...] = (1024, 1024)  # hidden layer widths, both nets
    activation: str = "relu"  # relu | tanh | silu
    epochs: int = 200  # epochs per net
    lr_linear: float = 2e-3  # Adam learning rate, linear-velocity net
    lr_angular: float = 2e-4  # Adam learning rate, angular-velocity net
    batch_linear: int = 64  # mini-batch size [rows], linear net
    batch_angular: int = 32  # mini-batch size [rows], angular net
    weight_decay: float = 0.0  # Adam L2 penalty
    val_fraction: float = 0.1  # share of rows for validation (model selection)
    test_fraction: float = 0.1  # share of rows for the reported test RMSE
    seed: int = 0  # split, initial weights and shuffling
    device: str | None = None  # torch device; None: cuda if available, else cpu
    vehicle: str = ""  # vehicle identity (sdm.file.vehicle_identity); "" = the reference vehicle
    resume: bool = True  # continue from out + ".ckpt" if present (False: start over)
    max_epochs_this_run: int | None = None  # stop (keeping the checkpoint) after this many epochs
    progress: bool = True  # tqdm progress bar
    eval_batch: int = 65536  # rows per forward pass when evaluating
    cuda_graph: bool = True  # on CUDA, replay each net's optimiser step as a captured CUDA graph

    def hyperparameters(self) -> dict:
        """The fields that determine the trained weights (JSON-friendly)."""
        d = dataclasses.asdict(self)
        for k in _RUNTIME_FIELDS:
            d.pop(k)
        d["hidden"] = [int(h) for h in d["hidden"]]
        return d


@dataclass
class SDMTrainResult:
    """Outcome of :func:`train_sdm`."""

    finished: bool  # the SDM file was written
    epochs_done: int  # epochs completed so far (both nets)
    path: Path | None  # the SDM file, if finished
    checkpoint: Path  # out + ".ckpt" (deleted once finished)
    metadata: dict | None = None  # the SDM file's metadata, if finished
    model: SurrogateDragModel | None = field(default=None, repr=False)  # best parameters, if finished


def checkpoint_path(out: str | os.PathLike) -> Path:
    """The checkpoint file of an SDM output: ``out + ".ckpt"``."""
    return Path(str(out) + ".ckpt")


def _load_table(table, label: str) -> tuple[pd.DataFrame, dict]:
    """A table path (hash: SHA-256 of the file) or DataFrame (hash: of its u..Mz float64 values)."""
    if isinstance(table, pd.DataFrame):
        df = validate_wrench_table(table, source=f"{label} table")
        sha = hashlib.sha256(np.ascontiguousarray(df[list(REQUIRED_COLUMNS)].to_numpy(np.float64)).tobytes()).hexdigest()
        return df, {"sha256": sha, "source": "<DataFrame>", "hash_of": "u..Mz float64 values"}
    path = Path(table)
    df = read_wrench_table(path)
    return df, {"sha256": file_sha256(path), "source": path.name, "hash_of": "file bytes"}


def select_rows(df: pd.DataFrame, net: str) -> np.ndarray:
    """Boolean mask of the rows a net trains on: ``lin`` p = q = r = 0, ``ang`` u = v = w = 0.

    (A ``linear`` row has p = q = r = 0 by validation, so this is "kind linear, or no rotation".)
    """
    zero = ANGULAR_VELOCITY_COLUMNS if net == "lin" else LINEAR_VELOCITY_COLUMNS
    return (np.abs(df[list(zero)].to_numpy(np.float64)) <= KIND_ZERO_TOL).all(axis=1)


def _split(n: int, cfg: SDMTrainConfig, net: str, where: str) -> dict[str, np.ndarray]:
    n_val, n_test = int(round(cfg.val_fraction * n)), int(round(cfg.test_fraction * n))
    n_train = n - n_val - n_test
    if min(n_val, n_test) < 1 or n_train < 2:
        raise InputError(f"{where}: {n} usable rows is too few for a {1 - cfg.val_fraction - cfg.test_fraction:.0%}/"
                         f"{cfg.val_fraction:.0%}/{cfg.test_fraction:.0%} split")
    perm = np.random.default_rng([cfg.seed, NETS.index(net)]).permutation(n)
    return {"train": perm[:n_train], "val": perm[n_train:n_train + n_val], "test": perm[n_train + n_val:]}


def _std(x: np.ndarray) -> np.ndarray:
    s = x.std(axis=0)
    return np.where(s > STD_FLOOR, s, 1.0)


def output_std(y: np.ndarray) -> np.ndarray:
    """Output scales [N, N m], floored at OUTPUT_STD_FLOOR of the largest: an output that is zero
    by symmetry (e.g. the net force of a pure rotation of a centrally symmetric hull) holds only
    round-off, which must not be blown up to unit variance and dominate the loss."""
    s = _std(y)
    return np.maximum(s, OUTPUT_STD_FLOOR * s.max())


class NetData:
    """One net's rows, split, normalisation and optimiser."""

    def __init__(self, net: str, df: pd.DataFrame, info: dict, cfg: SDMTrainConfig, device: torch.device,
                 where: str):
        mask = select_rows(df, net)
        rows = df.loc[mask]
        self.net = net
        self.x = rows[list(INPUTS[net])].to_numpy(np.float64, copy=True)
        self.y = rows[list(WRENCH_COLUMNS)].to_numpy(np.float64, copy=True)
        if len(self.x) == 0:
            zero = "p = q = r = 0" if net == "lin" else "u = v = w = 0"
            raise InputError(f"{where}: no rows with {zero} (the {net} net trains on those)")
        self.split = _split(len(self.x), cfg, net, where)
        tr = self.split["train"]
        self.norm = {"in_mean": self.x[tr].mean(axis=0), "in_std": _std(self.x[tr]),
                     "out_mean": self.y[tr].mean(axis=0), "out_std": output_std(self.y[tr])}
        self.range = {"min": self.x[tr].min(axis=0).tolist(), "max": self.x[tr].max(axis=0).tolist()}
        self.info = {**info, "rows": int(len(self.x)), "rows_in_table": int(len(df)),
                     **{f"rows_{k}": int(len(v)) for k, v in self.split.items()}}
        self.lr = cfg.lr_linear if net == "lin" else cfg.lr_angular
        self.batch = cfg.batch_linear if net == "lin" else cfg.batch_angular
        xt = torch.as_tensor(self.x, dtype=torch.float32, device=device)
        yt = (torch.as_tensor(self.y, dtype=torch.float32, device=device)
              - torch.as_tensor(self.norm["out_mean"], dtype=torch.float32, device=device)) \
            / torch.as_tensor(self.norm["out_std"], dtype=torch.float32, device=device)
        self.t = {k: (xt[torch.as_tensor(v, device=device)], yt[torch.as_tensor(v, device=device)])
                  for k, v in self.split.items()}


def _mse(model: SurrogateDragModel, net: str, x: torch.Tensor, yn: torch.Tensor, chunk: int) -> float:
    with torch.no_grad():
        tot = 0.0
        for i in range(0, len(x), chunk):
            tot += float(((model.forward_net(net, x[i:i + chunk], normalised_output=True) - yn[i:i + chunk]) ** 2)
                         .sum())
        return tot / (len(x) * yn.shape[1])


class BatchStepper:
    """The optimiser step of one net on a mini-batch of training-row indices.

    Every batch has the configured size: the epoch's permutation is padded with the index of a
    dummy row of weight 0, so a short last batch is the weighted mean over its real rows (the
    same loss as a smaller batch). With fixed shapes the step can be captured as a CUDA graph:
    on CUDA the first ``GRAPH_WARMUP`` steps run eagerly on a side stream (real training steps,
    as graph capture requires), the step is then captured once and replayed for every further
    batch, which removes the step's many small kernel launches and the Python around them (the
    paper's batches of 64 / 32 rows are launch-bound on a GPU). Eager and replayed steps run
    the same kernels. A capture that fails falls back to eager steps, with a warning.
    """

    GRAPH_WARMUP = 3

    def __init__(self, model: SurrogateDragModel, opt: torch.optim.Optimizer, d: NetData, cuda_graph: bool):
        x, y = d.t["train"]
        self.n, self.batch = len(x), d.batch
        self.model, self.opt, self.net = model, opt, d.net
        self.x = torch.cat([x, x[:1]])  # row n: the padding row, weight 0
        self.y = torch.cat([y, y[:1]])
        self.w = torch.ones(self.n + 1, device=x.device)
        self.w[self.n] = 0.0
        self.idx = torch.full((self.batch,), self.n, dtype=torch.long, device=x.device)
        self.tot = torch.zeros((), device=x.device)  # summed loss x rows: no sync per batch
        self.use_graph = bool(cuda_graph) and x.device.type == "cuda"
        self.graph = None
        self.eager_steps = 0

    def _step(self) -> None:
        w = self.w[self.idx]
        pred = self.model.forward_net(self.net, self.x[self.idx], normalised_output=True)
        rows = w.sum()
        loss = (w * ((pred - self.y[self.idx]) ** 2).sum(dim=1)).sum() / (rows.clamp(min=1.0) * pred.shape[1])
        loss.backward()
        self.opt.step()
        self.tot += loss.detach() * rows

    def _eager(self) -> None:
        self.opt.zero_grad(set_to_none=True)
        if not self.use_graph:
            self._step()
            return
        side = torch.cuda.Stream()
        side.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(side):
            self._step()
        torch.cuda.current_stream().wait_stream(side)
        self.eager_steps += 1

    def _capture(self) -> None:
        self.opt.zero_grad(set_to_none=True)  # the graph allocates (and then owns) the gradients
        graph = torch.cuda.CUDAGraph()
        try:
            with torch.cuda.graph(graph):
                self._step()
        except Exception as e:  # noqa: BLE001 - any capture failure: train eagerly instead
            import warnings

            warnings.warn(f"SDM trainer: CUDA-graph capture of the {self.net} net's step failed "
                          f"({type(e).__name__}: {e}); training with eager steps", RuntimeWarning, stacklevel=3)
            self.use_graph = False
            return
        self.graph = graph

    def epoch(self, perm: torch.Tensor) -> float:
        """One pass over the training rows in the order ``perm``; returns the mean loss."""
        self.tot.zero_()
        pad = (-len(perm)) % self.batch
        if pad:
            perm = torch.cat([perm, perm.new_full((pad,), self.n)])
        for i in range(0, len(perm), self.batch):
            self.idx.copy_(perm[i:i + self.batch])
            if self.graph is None and self.use_graph and self.eager_steps >= self.GRAPH_WARMUP:
                self._capture()
            if self.graph is not None:
                self.graph.replay()
            else:
                self._eager()
        return float(self.tot) / self.n


def _epoch(stepper: BatchStepper, epoch: int, seed: int) -> float:
    g = torch.Generator().manual_seed(int(seed) * 1_000_003 + 7919 * epoch + NETS.index(stepper.net))
    return stepper.epoch(torch.randperm(stepper.n, generator=g).to(stepper.x.device))


def _test_rmse(model, d: NetData, chunk: int) -> dict[str, float]:
    """RMSE [N, N m] of the summed model (both nets) on this net's test rows."""
    te = d.split["test"]
    nu = np.zeros((len(te), 6))
    cols = slice(0, 3) if d.net == "lin" else slice(3, 6)
    nu[:, cols] = d.x[te]
    dev = next(model.parameters()).device
    with torch.no_grad():
        pred = torch.cat([model(torch.as_tensor(nu[i:i + chunk], dtype=torch.float32, device=dev))
                          for i in range(0, len(nu), chunk)]).double().cpu().numpy()
    rmse = np.sqrt(((pred - d.y[te]) ** 2).mean(axis=0))
    return {k: float(v) for k, v in zip(OUTPUTS, rmse)}


def _default_vehicle() -> str:
    from ..assets import REFERENCE_VEHICLE
    from ..vehicle import load_vehicle
    from .file import vehicle_identity

    return vehicle_identity(load_vehicle(REFERENCE_VEHICLE))


def _library_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("corl_warp")
    except PackageNotFoundError:
        return "unknown"


def _state_cpu(sd: dict) -> dict:
    return {k: v.detach().cpu().clone() for k, v in sd.items()}


def train_sdm(linear_table, angular_table, out: str | os.PathLike,
              cfg: SDMTrainConfig | None = None) -> SDMTrainResult:
    """Train both nets and write the SDM file ``out`` (see :mod:`corl_warp.sdm.file`).

    Args:
        linear_table, angular_table: wrench tables (path to CSV/Parquet, or DataFrame).
            The same table may be given for both: each net takes its own rows.
        out: the SDM file to write (atomically).
        cfg: hyperparameters (defaults: the paper's recipe).

    Returns an :class:`SDMTrainResult`; ``finished`` is False when ``max_epochs_this_run``
    stopped the run early (rerun to continue). Raises InputError on bad tables, or when
    the checkpoint belongs to other tables or hyperparameters.
    """
    cfg = cfg or SDMTrainConfig()
    out = Path(out)
    ckpt_path = checkpoint_path(out)
    device = torch.device(cfg.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    vehicle = cfg.vehicle or _default_vehicle()
    hp = cfg.hyperparameters()
    if cfg.epochs < 1:
        raise InputError(f"epochs must be >= 1, got {cfg.epochs}")

    data = {}
    for net, table, label in (("lin", linear_table, "linear"), ("ang", angular_table, "angular")):
        df, info = _load_table(table, label)
        where = f"{label} table '{info['source']}'"
        data[net] = NetData(net, df, info, cfg, device, where)
    fingerprint = {net: {"sha256": d.info["sha256"], "rows": d.info["rows"]} for net, d in data.items()}

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        model = SurrogateDragModel(cfg.hidden, cfg.activation)
    for net, d in data.items():
        model.set_normalisation(net, **d.norm)
    model.to(device)
    cuda = device.type == "cuda"
    opts = {net: torch.optim.Adam(model.net(net).parameters(), lr=d.lr, weight_decay=cfg.weight_decay,
                                  fused=cuda, capturable=cuda)  # one kernel per step, graph-capturable
            for net, d in data.items()}
    curves = {net: {"train_loss": [], "val_loss": []} for net in NETS}
    best = {net: {"val": float("inf"), "epoch": -1, "state": None} for net in NETS}
    start = 0

    for stale in (out, ckpt_path):  # temporary files of writes interrupted by SIGKILL
        remove_stale_temps(stale)
    if ckpt_path.exists() and cfg.resume:
        ck = _load_checkpoint(ckpt_path, fingerprint, hp)
        try:
            model.load_state_dict(ck["model"])
            for net in NETS:
                opts[net].load_state_dict(ck["opt"][net])
            curves, best, start = ck["curves"], ck["best"], int(ck["epoch"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
            raise InputError(f"{ckpt_path}: not a checkpoint of this trainer ({type(e).__name__}); delete it "
                             f"(or pass --fresh) to start over") from None
        if start > cfg.epochs:
            raise InputError(f"{ckpt_path}: checkpoint is at epoch {start}, past epochs={cfg.epochs}")

    steppers = {net: BatchStepper(model, opts[net], d, cfg.cuda_graph) for net, d in data.items()}
    stop = cfg.epochs if cfg.max_epochs_this_run is None else min(cfg.epochs, start + int(cfg.max_epochs_this_run))
    bar = _progress(cfg, start)
    try:
        for epoch in range(start, stop):
            for net, d in data.items():
                model.net(net).train()
                tl = _epoch(steppers[net], epoch, cfg.seed)
                vl = _mse(model, net, *d.t["val"], cfg.eval_batch)
                curves[net]["train_loss"].append(tl)
                curves[net]["val_loss"].append(vl)
                if vl < best[net]["val"]:
                    best[net] = {"val": vl, "epoch": epoch, "state": _state_cpu(model.net(net).state_dict())}
            _save_checkpoint(ckpt_path, epoch + 1, fingerprint, hp, model, opts, curves, best)
            if bar is not None:
                bar.update(1)
                bar.set_postfix({f"{n}_val": f"{curves[n]['val_loss'][-1]:.3g}" for n in NETS})
    finally:
        if bar is not None:
            bar.close()
    done = stop if stop > start else start
    if done < cfg.epochs:
        return SDMTrainResult(False, done, None, ckpt_path)

    for net in NETS:
        if best[net]["state"] is None:
            raise InputError(f"training the {net} net diverged (validation loss {curves[net]['val_loss'][-1]}); "
                             f"lower lr_{'linear' if net == 'lin' else 'angular'}")
        model.net(net).load_state_dict(best[net]["state"])
    model.eval()
    test_rmse = {net: _test_rmse(model, d, cfg.eval_batch) for net, d in data.items()}
    save_sdm(out, model, vehicle=vehicle, training_range={n: d.range for n, d in data.items()},
             datasets={n: d.info for n, d in data.items()}, hyperparameters=hp, curves=curves,
             best_epoch={n: best[n]["epoch"] for n in NETS}, test_rmse=test_rmse,
             extra={"best_val_loss": {n: best[n]["val"] for n in NETS}, "trained_on": str(device),
                    "library_version": _library_version()})
    ckpt_path.unlink(missing_ok=True)
    from .file import load_sdm

    final, md = load_sdm(out, device=device)
    return SDMTrainResult(True, cfg.epochs, out, ckpt_path, md, final)


def _progress(cfg: SDMTrainConfig, start: int):
    if not cfg.progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=cfg.epochs, initial=start, desc="SDM epochs", unit="epoch")


def _save_checkpoint(path, epoch, fingerprint, hp, model, opts, curves, best) -> None:
    blob = {"version": _CKPT_VERSION, "epoch": epoch, "datasets": fingerprint, "hyperparameters": hp,
            "model": _state_cpu(model.state_dict()), "opt": {n: opts[n].state_dict() for n in NETS},
            "curves": copy.deepcopy(curves), "best": best}
    with atomic_path(path) as tmp:
        torch.save(blob, tmp)


def _load_checkpoint(path: Path, fingerprint: dict, hp: dict) -> dict:
    hint = f"delete '{path}' (or pass resume=False / --fresh) to start over"
    ck = load_tensors(path, "SDM training checkpoint", hint=hint)
    if not isinstance(ck, dict) or ck.get("version") != _CKPT_VERSION:
        raise InputError(f"{path}: not a checkpoint of this trainer (field 'version'); {hint}")
    if not all(isinstance(ck.get(k), dict) for k in ("datasets", "hyperparameters")) or not all(
            isinstance(ck["datasets"].get(net), dict) for net in NETS):
        raise InputError(f"{path}: not a checkpoint of this trainer (fields 'datasets', 'hyperparameters'); {hint}")
    for net in NETS:
        for k in ("sha256", "rows"):
            have = ck.get("datasets", {}).get(net, {}).get(k)
            if have != fingerprint[net][k]:
                raise InputError(f"{path}: checkpoint was made from another {'linear' if net == 'lin' else 'angular'} "
                                 f"table (field 'datasets.{net}.{k}': {have!r} vs {fingerprint[net][k]!r}); {hint}")
    for k, v in hp.items():
        if k == "epochs":  # more epochs extend the same run
            continue
        have = ck.get("hyperparameters", {}).get(k)
        if have != v:
            raise InputError(f"{path}: checkpoint was made with {k}={have!r}, this run has {k}={v!r}; {hint}")
    return ck
