"""The study grid: its cells, how one cell is run, and how the cells are run together, resumably.

Cells (``--seeds K`` seeds each):

1. ``tank``: drag model in {box, linear, sdm} x tank reward in {conservative, balanced, aggressive};
   flown on the tank pattern;
2. ``field``: the survey reward per drag model; flown on the field pattern;
3. ``payload``: per drag model the tank reward set that reached most waypoints on the plant in 1.
   (ties: the lower median tracking error), retrained with the doubled buoyancy randomisation and
   flown on the tank pattern with +0.907 kg at the stern;
4. for every cell, held-out pose episodes on its own training model beside the same on the plant
   (with the payload for the payload cells): "does the simulator predict transfer".

``quick`` keeps only the balanced tank cell of each drag model, one seed.

A cell's folder ``cells/<name>/`` holds ``train/`` (:mod:`corl_warp.study.plateau`), ``eval_own.json``
and ``eval_plant.json`` (:func:`corl_warp.train.evaluate.evaluate`, buoyancy drawn in the training range;
``eval_own_nominal.json`` with the nominal buoyancy; payload cells also ``eval_own_payload.json``), ``mission/`` (:mod:`corl_warp.study.mission`) and, when all of these are
done, ``result.json``. Every step is skipped when its file exists, so a re-run does only what is
left; a cell that raised writes ``error.txt``, is reported as failed, and the other cells go on.
With ``jobs > 1`` cells run in separate processes (spawned: each its own CUDA context); on a node
with several GPUs (``--device cuda`` or none given) cell k of a batch runs on ``cuda:(k mod n_gpus)``
(:func:`cell_devices`); a device pinned as ``cuda:<k>`` keeps every cell there.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import traceback
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from ..errors import InputError
from ..io.atomic import atomic_write_text
from .recipe import CPU_RECIPE, DR_NOMINAL, GPU_RECIPE, PAYLOAD_MASS, STUDY_MODELS, Recipe, check_recipe

__all__ = ["Cell", "StudySettings", "study_cells", "payload_cells", "run_cell", "run_study", "check_inputs",
           "cell_devices", "TANK_REWARDS", "DRAGS"]

DRAGS = ("box", "linear", "sdm")
TANK_REWARDS = ("conservative", "balanced", "aggressive")


@dataclass(frozen=True)
class Cell:
    group: str  # tank | field | payload
    drag: str  # a name of StudySettings.models
    reward: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.group}-{self.drag}-{self.reward}-s{self.seed}"

    @property
    def pattern(self) -> str:
        return "field" if self.group == "field" else "tank"

    @property
    def payload(self) -> bool:
        return self.group == "payload"


@dataclass(frozen=True)
class StudySettings:
    out: str
    quick: bool = False
    seeds: int | None = None  # None: 1 quick, 3 full
    device: str | None = None
    jobs: int | None = None  # concurrent cells; None: 1 on the CPU, CELLS_PER_GPU per GPU on CUDA
    plant: str = STUDY_MODELS["plant"]
    models: dict = field(default_factory=lambda: {k: STUDY_MODELS[k] for k in DRAGS})
    recipe: Recipe | None = None  # None: the device's (CPU_RECIPE or GPU_RECIPE)
    runs: int = 5  # mission runs per cell
    timeout: float | None = None  # [s] per mission segment (None: the pattern's)
    torch_threads: int = 1  # per cell process on the CPU
    mps: bool | None = None  # cells on one GPU through NVIDIA's MPS (corl_warp.train.mps); None: with jobs > 1 on CUDA

    def num_seeds(self) -> int:
        return self.seeds if self.seeds is not None else (1 if self.quick else 3)


def study_cells(settings: StudySettings) -> list[Cell]:
    """The cells of groups 1 and 2 (payload cells depend on group 1's results: :func:`payload_cells`)."""
    seeds = range(settings.num_seeds())
    drags = list(settings.models)
    if settings.quick:
        return [Cell("tank", d, "balanced", s) for d in drags for s in seeds]
    cells = [Cell("tank", d, r, s) for d in drags for r in TANK_REWARDS for s in seeds]
    return cells + [Cell("field", d, "survey", s) for d in drags for s in seeds]


def _read(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def best_tank_reward(results: list[dict], drag: str) -> str | None:
    """The tank reward set of ``drag`` with most waypoints reached on the plant (summed over seeds); ties:
    the lower median cross-track error."""
    score = {}
    for r in results:
        c = r["cell"]
        if c["group"] != "tank" or c["drag"] != drag or r.get("status") != "done":
            continue
        s = r["mission"]["summary"]
        reached, err = score.get(c["reward"], (0, []))
        score[c["reward"]] = (reached + s["waypoints_reached"],
                              err + ([s["median_mean_cross_track_m"]] if s["median_mean_cross_track_m"] is not None else []))
    if not score:
        return None
    import numpy as np

    return min(score, key=lambda k: (-score[k][0], float(np.median(score[k][1])) if score[k][1] else float("inf")))


def payload_cells(settings: StudySettings, results: list[dict]) -> list[Cell]:
    if settings.quick:
        return []
    out = []
    for d in settings.models:
        best = best_tank_reward(results, d)
        if best is not None:
            out += [Cell("payload", d, best, s) for s in range(settings.num_seeds())]
    return out


def _recipe(settings: StudySettings, device: str) -> Recipe:
    if settings.recipe is not None:
        return settings.recipe
    return GPU_RECIPE if device.startswith("cuda") else CPU_RECIPE


def check_inputs(settings: StudySettings) -> None:
    """Everything a study reads, checked before any training: the plant and every drag model load (errors
    name the file and line), the recipe and counts are sane."""
    from ..model import load_model
    from ..assets import resolve_asset
    from .recipe import resolve_study_model

    for label, path in [("--plant", settings.plant)] + [(f"drag model '{k}'", v) for k, v in settings.models.items()]:
        try:
            load_model(resolve_asset(resolve_study_model(path)))
        except InputError as e:
            raise InputError(f"{label}: {e}") from None
    if settings.runs < 1:
        raise InputError(f"--runs must be >= 1, got {settings.runs}")
    if settings.seeds is not None and settings.seeds < 1:
        raise InputError(f"--seeds must be >= 1, got {settings.seeds}")
    if settings.timeout is not None and not settings.timeout > 0:
        raise InputError(f"--timeout must be > 0, got {settings.timeout}")
    if settings.recipe is not None:
        check_recipe(settings.recipe)


# -- one cell ------------------------------------------------------------------------------------
def _log(path: Path):
    f = open(path, "a", buffering=1)

    def print_fn(*args, **kw):
        print(*args, file=f, flush=True)

    return print_fn, f


def run_cell(cell: Cell, settings: StudySettings) -> dict:
    """Run (or finish) one cell; never raises: a failure is returned as ``status: failed`` with its error."""
    cdir = Path(settings.out) / "cells" / cell.name
    done = cdir / "result.json"
    prior = _read(done)
    if prior is not None:
        return dict(prior, skipped=True)
    cdir.mkdir(parents=True, exist_ok=True)
    print_fn, logf = _log(cdir / "cell.log")
    t0 = time.time()
    try:
        result = _run_cell(cell, settings, cdir, print_fn)
        result["seconds_this_run"] = round(time.time() - t0, 1)
        atomic_write_text(done, json.dumps(result, indent=1) + "\n")
        (cdir / "error.txt").unlink(missing_ok=True)
        return result
    except KeyboardInterrupt:
        raise
    except Exception as e:  # reported, and the other cells go on
        tb = traceback.format_exc()
        atomic_write_text(cdir / "error.txt", tb)
        print_fn(tb)
        return {"cell": asdict(cell), "name": cell.name, "status": "failed", "error": f"{type(e).__name__}: {e}"}
    finally:
        logf.close()


def _eval(path: Path, cfg_kwargs: dict, model, policy_path: Path, device: str) -> dict:
    from ..train.evaluate import EvalConfig, evaluate

    prior = _read(path)
    if prior is not None:
        return prior
    rep = evaluate(EvalConfig(policy=str(policy_path), device=device, out=str(path), **cfg_kwargs), model=model)
    return rep


def _brief(rep: dict) -> dict:
    return {k: rep[k] for k in ("success_rate", "successes", "episodes")} | {
        "return_mean": rep["episode_return"]["mean"], "final_pos_err_median_m": rep["final_pos_err_m"]["median"]}


def _run_cell(cell: Cell, settings: StudySettings, cdir: Path, print_fn) -> dict:
    import torch
    import warp as wp

    from ..missions import make_pattern  # noqa: F401  (the pattern names are checked up front)
    from ..train.runner import resolve_device
    from .mission import MissionSpec, run_mission
    from .plateau import train_to_plateau
    from .recipe import success_tolerances, train_config, training_model

    wp.config.log_level = wp.LOG_WARNING
    device = resolve_device(settings.device)
    if not device.startswith("cuda"):
        torch.set_num_threads(max(1, settings.torch_threads))
    else:  # concurrent cells share the host's cores (their PPO is host-bound)
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // _jobs(settings, device)))
    recipe = _recipe(settings, device)
    model_path = settings.models[cell.drag]
    model = training_model(model_path)
    plant = training_model(settings.plant)
    tol = success_tolerances(cell.reward)
    print_fn(f"cell {cell.name}: model {model_path} ({', '.join(model.effect_names)}), plant {settings.plant}, "
             f"{device}, {recipe.envs} worlds, at most {recipe.iterations} iterations")
    cfg = train_config(model_path, cell.reward, cell.seed, recipe, str(cdir / "train"), device,
                       payload_range=cell.payload)
    # held-out episodes are drawn like the training episodes: buoyancy randomised in the nominal range
    dr = dict(dr_volume_frac=DR_NOMINAL[0], dr_cob_radius=DR_NOMINAL[1])
    val_kwargs = dict(episodes=recipe.plateau.episodes, seed=10_000 + cell.seed, reward=cell.reward, **tol, **dr)
    t0 = time.time()
    plateau = train_to_plateau(cfg, recipe, model, val_kwargs, print_fn)
    t1 = time.time()
    policy = cdir / "train" / "policy.pt"
    ev = dict(episodes=recipe.eval_episodes, seed=cell.seed, reward=cell.reward, **tol, **dr)
    own = _eval(cdir / "eval_own.json", ev, model, policy, device)
    nominal = _eval(cdir / "eval_own_nominal.json", dict(ev, dr_volume_frac=0.0, dr_cob_radius=0.0), model, policy,
                    device)
    payload = PAYLOAD_MASS if cell.payload else 0.0
    own_payload = _eval(cdir / "eval_own_payload.json", dict(ev, payload_mass=payload), model, policy,
                        device) if cell.payload else None
    on_plant = _eval(cdir / "eval_plant.json", dict(ev, payload_mass=payload), plant, policy, device)
    t2 = time.time()
    mdir = cdir / "mission"
    mission = _read(mdir / "mission.json")
    if mission is None:
        spec = MissionSpec(policy=str(policy), model=str(settings.plant), pattern=cell.pattern, runs=settings.runs,
                           seed=cell.seed, timeout=settings.timeout, payload_mass=payload, device=device)
        mission = run_mission(spec, mdir, model=plant, title=f"{cell.name} on the plant ({cell.pattern})")
    print_fn(f"cell {cell.name} done: own-model success {own['success_rate']:.0%}, plant {on_plant['success_rate']:.0%}, "
             f"waypoints {mission['summary']['waypoints_reached']}/{mission['summary']['reported_segments']}")
    return {"cell": asdict(cell), "name": cell.name, "status": "done", "device": device, "recipe": asdict(recipe),
            "plateau": {k: v for k, v in plateau.items() if k != "validations"},
            "validations": plateau["validations"], "eval_own": _brief(own), "eval_own_nominal": _brief(nominal),
            "eval_own_payload": _brief(own_payload) if own_payload else None, "eval_plant": _brief(on_plant),
            "mission": {"summary": mission["summary"], "folder": "mission"},
            "train_seconds_this_run": round(t1 - t0, 1), "eval_seconds_this_run": round(t2 - t1, 1),
            "mission_seconds_this_run": round(time.time() - t2, 1)}


def _run_cell_job(cell_dict: dict, settings_dict: dict) -> dict:
    """Process-pool entry (spawned workers get plain dicts)."""
    settings = StudySettings(**{**settings_dict, "recipe": None if settings_dict["recipe"] is None else
                                Recipe(**{**settings_dict["recipe"], "plateau": _plateau(settings_dict)})})
    return run_cell(Cell(**cell_dict), settings)


def _plateau(settings_dict):
    from .recipe import Plateau

    return Plateau(**settings_dict["recipe"]["plateau"])


# -- all cells -----------------------------------------------------------------------------------
#: cells trained at once per GPU by default: the full study on one H100 took 642 s with 8 under MPS
CELLS_PER_GPU = 8


def _jobs(settings: StudySettings, device: str) -> int:
    if settings.jobs is not None:
        if settings.jobs < 1:
            raise InputError(f"--jobs must be >= 1, got {settings.jobs}")
        return settings.jobs
    return CELLS_PER_GPU * _spread_gpus(settings, device) if device.startswith("cuda") else 1


def _spread_gpus(settings: StudySettings, device: str) -> int:
    """The GPUs the cells are spread over: all visible ones unless a GPU is pinned (``cuda:<k>``)."""
    return max(1, _gpu_count(device)) if device.startswith("cuda") and settings.device in (None, "cuda") else 1


def cell_devices(requested: str | None, resolved: str, n_cells: int, n_gpus: int, jobs: int) -> list[str | None]:
    """The device setting of each of ``n_cells`` cells: with ``jobs > 1`` on CUDA and no GPU pinned
    (``requested`` None or "cuda"), cell k on ``cuda:(k mod n_gpus)``; otherwise every cell as
    ``requested`` (the CPU's behaviour, and a pinned ``cuda:<k>``'s)."""
    if jobs > 1 and resolved.startswith("cuda") and requested in (None, "cuda") and n_gpus > 1:
        return [f"cuda:{k % n_gpus}" for k in range(n_cells)]
    return [requested] * n_cells


def _gpu_count(device: str) -> int:
    if not device.startswith("cuda"):
        return 0
    import torch

    return torch.cuda.device_count()


def run_cells(cells: list[Cell], settings: StudySettings, jobs: int, say=print) -> list[dict]:
    """Run ``cells`` (``jobs`` at a time in spawned processes when > 1, spread over the node's GPUs by
    :func:`cell_devices`); results in the cells' order."""
    from ..train.runner import resolve_device

    results: dict[str, dict] = {}

    def note(r):
        results[r["name"]] = r
        state = "skipped (done before)" if r.get("skipped") else r["status"]
        extra = f": {r['error']}" if r["status"] == "failed" else (
            f": own-model success {r['eval_own']['success_rate']:.0%}, waypoints "
            f"{r['mission']['summary']['waypoints_reached']}/{r['mission']['summary']['reported_segments']}")
        say(f"[{len(results)}/{len(cells)}] {r['name']} {state}{extra}")

    if jobs <= 1:
        for c in cells:
            note(run_cell(c, settings))
    else:
        import concurrent.futures as cf
        import multiprocessing as mp

        resolved = resolve_device(settings.device)
        devices = dict(zip(cells, cell_devices(settings.device, resolved, len(cells), _gpu_count(resolved), jobs)))
        pending = list(cells)
        while pending:
            with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
                # each cell with its device, and the node's job count (its share of the host's cores)
                mine = {c: asdict(replace(settings, device=devices[c], jobs=jobs)) for c in pending}
                futs = {pool.submit(_run_cell_job, asdict(c), mine[c]): c for c in pending}
                broken = []
                for f in cf.as_completed(futs):
                    c = futs[f]
                    try:
                        note(f.result())
                    except cf.process.BrokenProcessPool as e:
                        broken.append(c)
                        err = f"worker process died ({e})"
                    except Exception as e:  # pragma: no cover - run_cell returns failures itself
                        note({"cell": asdict(c), "name": c.name, "status": "failed", "error": f"{type(e).__name__}: {e}"})
            # a worker that died (killed, out of memory) takes the pool down: its cells are retried once alone
            retry = [c for c in broken if c.name not in results]
            if retry and len(retry) < len(pending):
                pending = retry
                continue
            for c in retry:
                note({"cell": asdict(c), "name": c.name, "status": "failed", "error": err})
            pending = []
    return [results[c.name] for c in cells]


def run_study(settings: StudySettings, say=print) -> dict:
    """The whole study (see the module docstring) and its report; returns the report's data."""
    from ..train.runner import resolve_device
    from .report import write_report

    check_inputs(settings)
    device = resolve_device(settings.device)
    jobs = _jobs(settings, device)
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    recipe = _recipe(settings, device)
    gpus = _spread_gpus(settings, device) if jobs > 1 else 1
    atomic_write_text(out / "study.json", json.dumps({"settings": asdict(replace(settings, recipe=recipe)),
                                                      "device": device, "jobs": jobs, "gpus": gpus},
                                                     indent=1, default=str) + "\n")
    t0 = time.time()
    cells = study_cells(settings)
    where = f"{gpus} GPUs (cell k on cuda:k mod {gpus})" if gpus > 1 else device
    say(f"study: {len(cells)} cells{' (quick)' if settings.quick else ''} on {where}, {jobs} at a time "
        f"-> {out}")
    with _sharing(settings, device, jobs, out, say) as mps:
        results = run_cells(cells, settings, jobs, say)
        extra = payload_cells(settings, results)
        if extra:
            say(f"payload study: {len(extra)} cells ({', '.join(sorted({c.drag + ': ' + c.reward for c in extra}))})")
            results += run_cells(extra, settings, jobs, say)
    wall = time.time() - t0
    say(f"cells done in {wall:.0f} s; writing the report")
    meta = {"device": device, "jobs": jobs, "gpus": gpus, "mps": mps, "wall_s_this_run": round(wall, 1), "quick": settings.quick,
            "seeds": settings.num_seeds(), "plant": str(settings.plant), "models": dict(settings.models),
            "load_average": _load()}
    return write_report(out, results, meta)


def _sharing(settings: StudySettings, device: str, jobs: int, out: Path, say):
    """The MPS service for the cells' processes with jobs > 1 on CUDA unless turned off, else nothing;
    yields whether it is on."""
    from ..train.mps import mps_service

    if settings.mps is False or jobs <= 1 or not device.startswith("cuda"):
        return contextlib.nullcontext(False)
    return mps_service(out / ".mps", say)


def _load():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover
        return None
