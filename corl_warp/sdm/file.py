"""SDM weights files: save with metadata, load and check.

A file is ``torch.save`` of ``{"metadata": dict, "state_dict": dict}`` (readable with
``torch.load(weights_only=True)``). ``state_dict`` holds only the ``nn.Linear`` weights and
biases of ``lin_net`` and ``ang_net``; the normalisation lives in the metadata (it is not
folded into the layers). Metadata (format version 1)::

    format            "corl_warp.sdm"
    format_version    1
    vehicle           identity of the vehicle the data describe (see vehicle_identity)
    outputs           ["Fx", "Fy", "Fz", "Mx", "My", "Mz"]
    units             {"u": "m/s", ..., "p": "rad/s", ..., "Fx": "N", ..., "Mx": "N m", ...}
    frame             body frame (x forward, y left, z up), moments about the COM
    activation        "relu" (between hidden layers; none after the last)
    hyperparameters   the training configuration (dict)
    nets.lin, nets.ang, each:
        inputs          ["u", "v", "w"] or ["p", "q", "r"]
        hidden          hidden widths, e.g. [1024, 1024]
        in_mean, in_std       (3,) input normalisation [input units]
        out_mean, out_std     (6,) output normalisation [N, N m]
        training_range  {"min": (3,), "max": (3,)} of the training split [input units]
        dataset         {"sha256": hex, "source": str, "rows": int, ...}
        curve           {"train_loss": [...], "val_loss": [...]} per epoch (MSE of
                        normalised outputs, dimensionless)
        best_epoch      epoch (0-based) whose parameters were kept (lowest val_loss)
        test_rmse       {"Fx": N, ..., "Mz": N m}: the summed model on this net's test rows
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

import torch

from ..errors import InputError
from ..io.atomic import atomic_path
from ..io.torchfile import load_tensors
from ..io.validate import RATE_LIMIT, SPEED_LIMIT, WRENCH_LIMIT
from .model import ACTIVATIONS, INPUTS, NETS, OUTPUTS, SurrogateDragModel

__all__ = ["FORMAT", "FORMAT_VERSION", "UNITS", "FRAME", "save_sdm", "load_sdm", "vehicle_identity",
           "check_metadata"]

FORMAT = "corl_warp.sdm"
FORMAT_VERSION = 1
UNITS = {**{c: "m/s" for c in INPUTS["lin"]}, **{c: "rad/s" for c in INPUTS["ang"]},
         **{c: "N" for c in OUTPUTS[:3]}, **{c: "N m" for c in OUTPUTS[3:]}}
FRAME = "body frame (x forward, y left, z up); moments about the COM"
_SHA = re.compile(r"^[0-9a-f]{64}$")


def vehicle_identity(vehicle: Any) -> str:
    """Identity string of a :class:`corl_warp.vehicle.Vehicle`: USD file name, mass, volume.

    E.g. ``"reference_auv.usda mass=25.9 kg volume=0.025977 m^3"``. A string is returned as is.
    """
    if isinstance(vehicle, str):
        return vehicle
    return f"{Path(vehicle.path).name} mass={float(vehicle.mass):.7g} kg volume={float(vehicle.volume):.7g} m^3"


def save_sdm(path: str | os.PathLike, model: SurrogateDragModel, *, vehicle: Any,
             training_range: dict[str, dict[str, list[float]]], datasets: dict[str, dict],
             hyperparameters: dict, curves: dict[str, dict[str, list[float]]], best_epoch: dict[str, int],
             test_rmse: dict[str, dict[str, float]], extra: dict | None = None) -> Path:
    """Write ``model`` and its metadata to ``path`` atomically; returns the path.

    Every per-net argument is a dict keyed by ``"lin"`` and ``"ang"`` (layout in the module
    docstring). ``vehicle`` is an identity string or a Vehicle. The metadata is checked as
    :func:`load_sdm` checks it, so a file that would not load is never written.
    """
    nets = {}
    for net in NETS:
        norm = model.normalisation(net)
        nets[net] = {
            "inputs": list(INPUTS[net]),
            "hidden": list(model.hidden[net]),
            **{k: [float(x) for x in v.detach().cpu().tolist()] for k, v in norm.items()},
            "training_range": {k: [float(x) for x in training_range[net][k]] for k in ("min", "max")},
            "dataset": dict(datasets[net]),
            "curve": {k: [float(x) for x in curves[net][k]] for k in ("train_loss", "val_loss")},
            "best_epoch": int(best_epoch[net]),
            "test_rmse": {k: float(test_rmse[net][k]) for k in OUTPUTS},
        }
    metadata = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "vehicle": vehicle_identity(vehicle),
        "outputs": list(OUTPUTS),
        "units": dict(UNITS),
        "frame": FRAME,
        "activation": model.activation,
        "hyperparameters": dict(hyperparameters),
        "nets": nets,
        **(extra or {}),
    }
    check_metadata(metadata, str(path))
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items() if k.split(".")[0].endswith("_net")}
    with atomic_path(path) as tmp:
        torch.save({"metadata": metadata, "state_dict": state}, tmp)
    return Path(path)


def _get(md: dict, dotted: str, where: str):
    cur: Any = md
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            raise InputError(f"{where}: metadata field '{dotted}' is missing")
        cur = cur[part]
    return cur


STD_MIN = 1e-9  # smallest normalisation std (training floors them at 1e-8): 1/std must stay small in float32


def _floats(md: dict, dotted: str, n: int, where: str, positive: bool = False,
            limit: float = WRENCH_LIMIT) -> list[float]:
    v = _get(md, dotted, where)
    ok = isinstance(v, (list, tuple)) and len(v) == n and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
    if not ok:
        raise InputError(f"{where}: metadata field '{dotted}' must be a list of {n} finite numbers, got {v!r}")
    if positive and not all(x >= STD_MIN for x in v):
        raise InputError(f"{where}: metadata field '{dotted}' must be positive (at least {STD_MIN:g}), got {v!r}")
    if not all(abs(x) <= limit for x in v):
        raise InputError(f"{where}: metadata field '{dotted}' must lie within +/-{limit:g}, got {v!r}")
    return [float(x) for x in v]


def _expect(md: dict, dotted: str, expected, where: str):
    v = _get(md, dotted, where)
    if v != expected:
        raise InputError(f"{where}: metadata field '{dotted}' is {v!r}, expected {expected!r}")
    return v


def check_metadata(md: Any, where: str = "<SDM>") -> dict:
    """Check SDM metadata (layout in the module docstring); InputError names the bad field."""
    if not isinstance(md, dict):
        raise InputError(f"{where}: metadata must be a dict, got {type(md).__name__}")
    _expect(md, "format", FORMAT, where)
    version = _get(md, "format_version", where)
    if version != FORMAT_VERSION:
        raise InputError(f"{where}: metadata field 'format_version' is {version!r}; this library reads version "
                         f"{FORMAT_VERSION}")
    vehicle = _get(md, "vehicle", where)
    if not isinstance(vehicle, str) or not vehicle:
        raise InputError(f"{where}: metadata field 'vehicle' must be a non-empty string, got {vehicle!r}")
    _expect(md, "outputs", list(OUTPUTS), where)
    for k, u in UNITS.items():
        _expect(md, f"units.{k}", u, where)
    _get(md, "frame", where)
    act = _get(md, "activation", where)
    if act not in ACTIVATIONS:
        raise InputError(f"{where}: metadata field 'activation' is {act!r}, expected one of {list(ACTIVATIONS)}")
    if not isinstance(_get(md, "hyperparameters", where), dict):
        raise InputError(f"{where}: metadata field 'hyperparameters' must be a dict")
    for net in NETS:
        p = f"nets.{net}"
        _expect(md, f"{p}.inputs", list(INPUTS[net]), where)
        hidden = _get(md, f"{p}.hidden", where)
        if not (isinstance(hidden, list) and hidden and all(isinstance(h, int) and h > 0 for h in hidden)):
            raise InputError(f"{where}: metadata field '{p}.hidden' must be a list of positive integers, got {hidden!r}")
        vlim = SPEED_LIMIT if net == "lin" else RATE_LIMIT
        _floats(md, f"{p}.in_mean", 3, where, limit=vlim)
        _floats(md, f"{p}.in_std", 3, where, positive=True, limit=vlim)
        _floats(md, f"{p}.out_mean", 6, where)
        _floats(md, f"{p}.out_std", 6, where, positive=True)
        lo = _floats(md, f"{p}.training_range.min", 3, where, limit=vlim)
        hi = _floats(md, f"{p}.training_range.max", 3, where, limit=vlim)
        if any(a > b for a, b in zip(lo, hi)):
            raise InputError(f"{where}: metadata field '{p}.training_range' has min > max ({lo} vs {hi})")
        sha = _get(md, f"{p}.dataset.sha256", where)
        if not (isinstance(sha, str) and _SHA.match(sha)):
            raise InputError(f"{where}: metadata field '{p}.dataset.sha256' must be 64 hex digits, got {sha!r}")
        _get(md, f"{p}.dataset.rows", where)
        tl, vl = _get(md, f"{p}.curve.train_loss", where), _get(md, f"{p}.curve.val_loss", where)
        if not (isinstance(tl, list) and isinstance(vl, list) and len(tl) == len(vl) and tl):
            raise InputError(f"{where}: metadata field '{p}.curve' must hold equal-length, non-empty "
                             f"'train_loss' and 'val_loss' lists")
        be = _get(md, f"{p}.best_epoch", where)
        if not (isinstance(be, int) and 0 <= be < len(vl)):
            raise InputError(f"{where}: metadata field '{p}.best_epoch' must be an epoch in 0..{len(vl) - 1}, got {be!r}")
        for k in OUTPUTS:
            v = _get(md, f"{p}.test_rmse.{k}", where)
            if not isinstance(v, (int, float)) or not v >= 0:
                raise InputError(f"{where}: metadata field '{p}.test_rmse.{k}' must be a number >= 0, got {v!r}")
    return md


def load_sdm(path: str | os.PathLike, expect_vehicle: Any = None,
             device: str | torch.device = "cpu") -> tuple[SurrogateDragModel, dict]:
    """Load an SDM file; returns ``(model, metadata)`` with the model in eval mode on ``device``.

    ``expect_vehicle`` (identity string or Vehicle), if given, must equal the file's
    ``vehicle`` field. Raises InputError naming the file and the field that is missing,
    malformed or does not match.
    """
    path = Path(path)
    blob = load_tensors(path, "SDM file")
    if not isinstance(blob, dict) or "metadata" not in blob or "state_dict" not in blob:
        raise InputError(f"{path}: not an SDM file (expected a dict with 'metadata' and 'state_dict')")
    md = check_metadata(blob["metadata"], str(path))
    if expect_vehicle is not None:
        want = vehicle_identity(expect_vehicle)
        if md["vehicle"] != want:
            raise InputError(f"{path}: metadata field 'vehicle' is '{md['vehicle']}', but this simulation's vehicle "
                             f"is '{want}': the SDM was trained for another vehicle")
    nets = md["nets"]
    model = SurrogateDragModel(nets["lin"]["hidden"], md["activation"], hidden_ang=nets["ang"]["hidden"])
    for net in NETS:
        n = nets[net]
        model.set_normalisation(net, n["in_mean"], n["in_std"], n["out_mean"], n["out_std"])
    sd = blob["state_dict"]
    expected = {k for k in model.state_dict() if k.split(".")[0].endswith("_net")}
    if not isinstance(sd, dict) or set(sd) != expected:
        got = set(sd) if isinstance(sd, dict) else set()
        raise InputError(f"{path}: field 'state_dict' does not match the metadata's architecture "
                         f"(missing {sorted(expected - got)}, unexpected {sorted(got - expected)})")
    for k, v in model.state_dict().items():
        if k in sd and (not isinstance(sd[k], torch.Tensor) or sd[k].shape != v.shape):
            raise InputError(f"{path}: field 'state_dict.{k}' has shape "
                             f"{tuple(getattr(sd[k], 'shape', ()))}, expected {tuple(v.shape)} from the metadata")
        if k in sd and not (sd[k].is_floating_point() and bool(torch.isfinite(sd[k].to(v.dtype)).all())):
            raise InputError(f"{path}: field 'state_dict.{k}' holds non-finite weights (in float32) or is not a "
                             f"floating-point tensor")
    model.load_state_dict(sd, strict=False)
    _check_finite_outputs(model, md, path)
    return model.to(device).eval(), md


@torch.no_grad()
def _check_finite_outputs(model: SurrogateDragModel, md: dict, path: Path) -> None:
    """Each net at the corners and centre of its training range gives a finite float32 wrench: the
    weights and normalisation do not overflow where the SDM is meant to be used."""
    for net in NETS:
        lo = torch.tensor(md["nets"][net]["training_range"]["min"], dtype=torch.float32)
        hi = torch.tensor(md["nets"][net]["training_range"]["max"], dtype=torch.float32)
        corners = torch.tensor([[(i >> a) & 1 for a in range(3)] for i in range(8)], dtype=torch.float32)
        x = torch.cat([lo + corners * (hi - lo), (0.5 * (lo + hi))[None]])
        if not bool(torch.isfinite(model.forward_net(net, x)).all()):
            raise InputError(f"{path}: the {net} net gives a non-finite wrench inside its training range "
                             f"(weights or normalisation overflow float32)")
