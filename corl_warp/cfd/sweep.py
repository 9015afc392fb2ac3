"""A CFD sweep: many cases of one vehicle on one mesh, run by local workers or a Ray cluster.

Output folder (everything small and text, so a partial sweep can be committed and resumed)::

    DIR/sweep.json            settings that fix the results (vehicle, mesh, solver, OpenFOAM)
    DIR/plan.csv              the cases: id and velocity, in plan order
    DIR/cases/<id>.json       one finished case (written atomically when it finishes)
    DIR/failed/<id>.json      a case that failed twice, or a bad plan row: the error and the log's tail
    DIR/wrench_table.parquet  the finished cases as a wrench table, plus .csv (rebuilt every 10 cases
                              and at each run's end)
    DIR/provenance.json       OpenFOAM version, mesh, settings, CPU seconds, counts

A finished case is never run again; a failed one is retried only when asked
(``retry_failed``). Each case gets a per-attempt wall-clock timeout and one retry with more
conservative numerics (see :class:`~corl_warp.cfd.case.SolverSettings`). Workers are threads,
each driving one serial solver process, or Ray tasks (``num_cpus=1``) that receive the mesh
through the object store.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import shutil
import signal
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..io.atomic import atomic_write_text
from ..io.tables import VELOCITY_COLUMNS, WRENCH_COLUMNS, write_wrench_table
from .case import CaseFailed, Fluid, SolverSettings, case_kind, run_case
from .foam import OpenFOAM, allow_runs, find_openfoam, kill_running, stopping
from .hull import hull_from_vehicle
from .mesh import Mesh, MeshSpec, build_mesh, load_mesh, unpack_mesh

__all__ = ["PlanCase", "Plan", "plan_from_table", "plan_from_samples", "SweepResult", "run_sweep",
           "execute_case", "collect_table", "TABLE_NAME"]

TABLE_NAME = "wrench_table"
REBUILD_EVERY = 10  # cases: the table and provenance are rebuilt this often during a run, and at its end
_ID_OK = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")


@dataclass(frozen=True)
class PlanCase:
    id: str
    velocity: tuple[float, ...]  # (u, v, w, p, q, r)
    kind: str
    where: str  # e.g. "plan.csv, data row 3 (line 4)"


@dataclass
class Plan:
    cases: list[PlanCase]
    invalid: list[tuple[str, str]] = field(default_factory=list)  # (id, message): rows that cannot run
    source: str = ""


def _velocity_id(prefix: str, nu: np.ndarray) -> str:
    return f"{prefix}-{hashlib.sha1(np.round(nu, 12).tobytes()).hexdigest()[:8]}"


def plan_from_table(path: str | Path) -> Plan:
    """Cases from a CSV or Parquet of body velocities (columns u v w p q r; optional ``case`` ids).

    A row with a missing, non-numeric or non-finite velocity is not run: it is listed in
    ``Plan.invalid`` with a message naming the file and the row, and the other rows go on.
    Without a ``case`` column the id is ``r<row>-<hash of the velocity>``.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"sweep plan '{path}' does not exist")
    if path.suffix.lower() == ".csv":
        df = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
        df.columns = [c.strip() for c in df.columns]
        label = lambda i: f"{path}, data row {i + 1} (line {i + 2})"  # noqa: E731
    elif path.suffix.lower() in (".parquet", ".pq"):
        df = pd.read_parquet(path)
        label = lambda i: f"{path}, row {i + 1}"  # noqa: E731
    else:
        raise InputError(f"{path}: a sweep plan must be .csv or .parquet")
    missing = [c for c in VELOCITY_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing velocity column(s) {', '.join(missing)} (a plan needs u v w p q r; "
                         f"found: {', '.join(map(str, df.columns))})")
    if len(df) == 0:
        raise InputError(f"{path}: the plan has no rows")
    cases, invalid, seen = [], [], {}
    for i in range(len(df)):
        raw = [df[c].iloc[i] for c in VELOCITY_COLUMNS]
        nu = pd.to_numeric(pd.Series(raw, dtype=object), errors="coerce").to_numpy(dtype=np.float64)
        given = str(df["case"].iloc[i]).strip() if "case" in df.columns else ""
        cid = given or _velocity_id(f"r{i + 1:05d}", np.nan_to_num(nu, nan=0.0))
        if given and not set(given) <= _ID_OK:
            raise InputError(f"{label(i)}: case id '{given}' may hold only letters, digits, '-', '_' and '.'")
        if cid in seen:
            raise InputError(f"{label(i)}: case id '{cid}' repeats {seen[cid]}")
        seen[cid] = label(i)
        bad = [f"{c}={raw[k]!r}" for k, c in enumerate(VELOCITY_COLUMNS) if not np.isfinite(nu[k])]
        if bad:
            invalid.append((cid, f"{label(i)}: velocity not finite ({', '.join(bad)}); the row is skipped"))
            continue
        cases.append(PlanCase(cid, tuple(float(x) for x in nu), case_kind(nu), label(i)))
    return Plan(cases, invalid, str(path))


def plan_from_samples(kind: str, n: int, seed: int = 0, max_lin: float = 1.0, max_ang: float = 1.5) -> Plan:
    """``n`` velocities of ``kind`` drawn as ``corl-warp cfd sample`` draws them; ids ``<kind>-<seed>-<i>``."""
    from .sample import sample_velocities

    nu = sample_velocities(kind, n, seed, max_lin, max_ang)
    cases = [PlanCase(f"{kind}-{seed}-{i:05d}", tuple(float(x) for x in nu[i]), kind, f"{kind} sample {i} (seed {seed})")
             for i in range(n)]
    return Plan(cases, [], f"sampled: kind {kind}, n {n}, seed {seed}, |lin| <= {max_lin} m/s, |ang| <= {max_ang} rad/s")


@dataclass
class SweepResult:
    out: Path
    done: int  # finished cases in the folder (this run and earlier ones)
    ran: int  # cases finished by this run
    failed: dict[str, str]  # id -> message (this plan's failures, earlier ones included)
    table: Path | None  # the Parquet table (None if no case is finished)
    interrupted: bool = False


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _fingerprint(vehicle_path: Path, spec: MeshSpec, settings: SolverSettings, foam: OpenFOAM) -> dict:
    solver = settings.as_dict()
    solver.pop("timeout")
    return {"vehicle": vehicle_path.name, "vehicle_sha256": _file_sha256(vehicle_path), "mesh": spec.as_dict(),
            "solver": solver, "openfoam": foam.version}


def _differing(old: dict, new: dict) -> list[str]:
    """Top-level keys whose settings differ. A setting that only one side has (a newer version's
    new option, at its default) is not a difference."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            if any(a[x] != b[x] for x in set(a) & set(b)):
                out.append(k)
        elif a != b:
            out.append(k)
    return out


def execute_case(case: PlanCase, mesh: Mesh, fluid: Fluid, foam: OpenFOAM, settings: SolverSettings,
                 scratch: str | Path, keep: bool = False) -> dict:
    """Run one case with one retry: ``{"status": "ok", "result": {...}}`` or ``{"status": "failed", ...}``.

    The same function runs in a local worker thread and in a Ray task.
    """
    attempts = []
    for attempt in (1, 2):
        case_dir = Path(scratch) / f"{case.id}.a{attempt}.{uuid.uuid4().hex[:6]}"
        try:
            res = run_case(case_dir, mesh, case.velocity, fluid, foam, settings, attempt=attempt, name=case.id,
                           keep=keep)
        except CaseFailed as e:
            attempts.append({"attempt": attempt, "error": str(e), "timed_out": e.timed_out, "log_tail": e.log_tail})
            if stopping():  # the sweep was interrupted: no retry (and the caller records nothing)
                break
            continue
        res.update({"case": case.id, "host": platform.node(), "cells": mesh.cells, "level": mesh.spec.level,
                    "mesh_key": mesh.key, "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                    "earlier_attempts": [{k: a[k] for k in ("attempt", "error")} for a in attempts]})
        return {"status": "ok", "result": res}
    return {"status": "failed", "case": case.id, "velocity": list(case.velocity), "where": case.where,
            "error": attempts[-1]["error"], "attempts": attempts, "host": platform.node()}


def _ray_task(case: PlanCase, mesh_archive: bytes, mesh_key: str, mesh_path: str, fluid: Fluid,
              settings: SolverSettings, keep: bool) -> dict:  # pragma: no cover - runs in a Ray worker
    try:
        foam = find_openfoam()
    except Exception as e:  # noqa: BLE001 - reported as the case's failure
        return {"status": "failed", "case": case.id, "velocity": list(case.velocity), "where": case.where,
                "error": f"case {case.id}: {e} (on Ray node {platform.node()})", "attempts": [], "host": platform.node()}
    local = load_mesh(Path(mesh_path))
    if local is None or local.key != mesh_key:
        local = unpack_mesh(mesh_archive, mesh_key, Path(tempfile.gettempdir()) / "corl_warp-cfd-meshes")
    scratch = Path(tempfile.mkdtemp(prefix="corl_warp-cfd-"))
    try:
        return execute_case(case, local, fluid, foam, settings, scratch, keep)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


@contextlib.contextmanager
def _signals_held():
    """Ctrl-C and SIGTERM wait until the block is done (a result file is written whole)."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    main = threading.current_thread() is threading.main_thread() and hasattr(signal, "pthread_sigmask")
    if main:
        signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        if main:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, sigs)


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.bool_):
        return bool(x)
    raise TypeError(type(x))


def _write_json(path: Path, obj: dict) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, default=_json_default) + "\n")


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def collect_table(out: str | Path, plan_ids: list[str] | None = None) -> pd.DataFrame | None:
    """The wrench table of the finished cases in ``out`` (plan order if ``plan_ids`` is given), or None.

    Columns: u..r, Fx..Mz, kind, case, Fx_std..Mz_std, iterations, converged, residuals_met,
    cpu_s, wall_s, attempt, cells, level.
    """
    out = Path(out)
    files = sorted(f for f in (out / "cases").glob("*.json") if not f.name.startswith("."))  # not temp files
    recs = {r["case"]: r for r in (_read_json(f) for f in files) if r is not None and "case" in r}
    if plan_ids is not None:
        order = [i for i in plan_ids if i in recs] + sorted(set(recs) - set(plan_ids))
    else:
        order = sorted(recs)
    if not order:
        return None
    rows = []
    for cid in order:
        r = recs[cid]
        row = dict(zip(VELOCITY_COLUMNS, r["velocity"]))
        row.update(zip(WRENCH_COLUMNS, r["wrench"]))
        row["kind"] = r["kind"]
        row["case"] = cid
        row.update({f"{c}_std": s for c, s in zip(WRENCH_COLUMNS, r["wrench_std"])})
        for k in ("iterations", "converged", "residuals_met", "cpu_s", "wall_s", "attempt", "cells", "level"):
            row[k] = r.get(k)
        rows.append(row)
    df = pd.DataFrame(rows)
    df["converged"] = df["converged"].astype(bool)
    df["residuals_met"] = df["residuals_met"].astype(bool)
    return df


def _write_outputs(out: Path, plan: Plan, meta: dict) -> Path | None:
    df = collect_table(out, [c.id for c in plan.cases])
    table = None
    if df is not None:
        table = write_wrench_table(df, out / f"{TABLE_NAME}.parquet")
        write_wrench_table(df, out / f"{TABLE_NAME}.csv")
    cpu = df["cpu_s"].to_numpy(dtype=float) if df is not None else np.zeros(0)
    cpu = cpu[np.isfinite(cpu) & (cpu > 0)]
    failed = sorted(p.stem for p in (out / "failed").glob("*.json") if not p.name.startswith("."))
    prov = {**meta, "cases_finished": 0 if df is None else len(df),
            "cases_converged": 0 if df is None else int(df["converged"].sum()),
            "cases_failed": len(failed),
            "kinds": {} if df is None else {k: int(v) for k, v in df["kind"].value_counts().items()},
            "cpu_s_per_case": {} if not len(cpu) else {"median": float(np.median(cpu)), "mean": float(cpu.mean()),
                                                       "min": float(cpu.min()), "max": float(cpu.max()),
                                                       "total": float(cpu.sum())},
            "iterations_median": None if df is None else float(df["iterations"].median()),
            "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    _write_json(out / "provenance.json", prov)
    return table


def run_sweep(plan: Plan, out: str | Path, vehicle_path: str | Path, spec: MeshSpec | None = None,
              settings: SolverSettings | None = None, workers: int = 1, ray_address: str | None = None,
              mesh_cache: str | Path | None = None, scratch: str | Path | None = None, retry_failed: bool = False,
              keep_cases: bool = False, progress: bool = True, max_cases: int | None = None,
              foam: OpenFOAM | None = None) -> SweepResult:
    """Run the cases of ``plan`` not finished in ``out`` yet; see the module docstring.

    ``workers`` threads each drive one solver (default 1), or with ``ray_address`` (``"auto"``,
    ``"local"`` for a runtime on this machine with ``workers`` CPUs, or a cluster address) one Ray
    task per case. ``max_cases`` stops after that many cases finish in this call (for tests).
    Ctrl-C (or SIGTERM turned into KeyboardInterrupt by the caller) kills the running solvers,
    keeps every finished case and rebuilds the table; ``interrupted`` is then True.
    """
    from ..vehicle import load_vehicle

    spec = spec or MeshSpec()
    settings = settings or SolverSettings()
    settings.validate()
    spec.validate()
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    foam = foam or find_openfoam()
    vehicle_path = Path(vehicle_path).resolve()
    vehicle = load_vehicle(vehicle_path)
    hull = hull_from_vehicle(vehicle)
    fluid = Fluid.from_vehicle(vehicle)
    out = Path(out)
    for d in ("cases", "failed"):
        (out / d).mkdir(parents=True, exist_ok=True)
        for tmp in (out / d).glob(".*"):  # a write cut short by kill -9: never a result
            tmp.unlink(missing_ok=True)
    fp = _fingerprint(vehicle_path, spec, settings, foam)
    old = _read_json(out / "sweep.json")
    diff = _differing(old, fp) if old is not None else []
    if diff:
        raise InputError(f"{out}: holds results of other settings (differing: {', '.join(diff)}; see "
                         f"{out / 'sweep.json'}); use another output folder or the same settings")
    if old is None:
        _write_json(out / "sweep.json", fp)

    ids = [c.id for c in plan.cases]
    plan_df = pd.DataFrame([c.velocity for c in plan.cases], columns=list(VELOCITY_COLUMNS))
    plan_df.insert(0, "case", ids)
    plan_df["kind"] = [c.kind for c in plan.cases]
    if len(plan_df):
        from ..io.atomic import write_frame

        write_frame(plan_df, out / "plan.csv", "csv")
    for cid, msg in plan.invalid:
        _write_json(out / "failed" / f"{cid}.json", {"status": "failed", "case": cid, "error": msg, "attempts": []})

    todo = []
    for c in plan.cases:
        done = _read_json(out / "cases" / f"{c.id}.json")
        if done is not None:
            if not np.allclose(done["velocity"], c.velocity, rtol=0, atol=1e-9):
                raise InputError(f"{c.where}: case id '{c.id}' is finished in {out / 'cases'} with velocity "
                                 f"{done['velocity']}, but the plan gives {list(c.velocity)}")
            continue
        if (out / "failed" / f"{c.id}.json").exists() and not retry_failed:
            continue
        todo.append(c)
    todo_limit = len(todo) if max_cases is None else max_cases

    mesh = build_mesh(hull, spec, foam, cache=mesh_cache)
    meta = {"vehicle": str(vehicle_path.name), "vehicle_sha256": fp["vehicle_sha256"], "openfoam": foam.version,
            "mesh": mesh.summary(), "solver": settings.as_dict(), "fluid": {"rho": fluid.rho, "nu": fluid.nu},
            "plan": plan.source, "plan_cases": len(plan.cases), "plan_invalid_rows": len(plan.invalid),
            "backend": f"ray ({ray_address})" if ray_address else f"local threads ({workers})"}

    from tqdm import tqdm

    bar = tqdm(total=len(plan.cases), initial=len(plan.cases) - len(todo), desc="CFD cases", unit="case",
               disable=not progress, smoothing=0.1)
    ran, interrupted = 0, False
    new_failures: dict[str, str] = {}

    def record(c: PlanCase, r: dict) -> None:
        with _signals_held():
            _record(c, r)

    def _record(c: PlanCase, r: dict) -> None:
        nonlocal ran
        if r["status"] == "ok":
            _write_json(out / "cases" / f"{c.id}.json", r["result"])
            (out / "failed" / f"{c.id}.json").unlink(missing_ok=True)
            ran += 1
        else:
            _write_json(out / "failed" / f"{c.id}.json", r)
            new_failures[c.id] = r["error"]
            bar.write(f"case {c.id} failed: {r['error']}")
        bar.update(1)
        bar.set_postfix_str(f"failed {len(new_failures)}", refresh=False)
        if (ran + len(new_failures)) % REBUILD_EVERY == 0:  # a long sweep's table stays fresh
            _write_outputs(out, plan, meta)

    scratch_root = Path(tempfile.mkdtemp(prefix="corl_warp-cfd-", dir=scratch))
    allow_runs()
    try:
        if ray_address:
            _run_ray(todo[:todo_limit], mesh, fluid, settings, ray_address, workers, keep_cases, record)
        else:
            _run_local(todo[:todo_limit], mesh, fluid, foam, settings, workers, scratch_root, keep_cases, record)
    except KeyboardInterrupt:
        interrupted = True
        kill_running()
    finally:
        bar.close()
        shutil.rmtree(scratch_root, ignore_errors=True)
        with _signals_held():
            table = _write_outputs(out, plan, meta)
        allow_runs()
    failed = {}
    for c in [*plan.cases, *(PlanCase(i, (), "", "") for i, _ in plan.invalid)]:
        f = _read_json(out / "failed" / f"{c.id}.json")
        if f is not None and not (out / "cases" / f"{c.id}.json").exists():
            failed[c.id] = f.get("error", "")
    done = sum(1 for c in plan.cases if (out / "cases" / f"{c.id}.json").exists())
    return SweepResult(out=out, done=done, ran=ran, failed=failed, table=table, interrupted=interrupted)


def _run_local(todo, mesh, fluid, foam, settings, workers, scratch, keep, record) -> None:
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    if not todo:
        return
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="cfd-case")
    futures = {}
    try:
        futures = {pool.submit(execute_case, c, mesh, fluid, foam, settings, scratch, keep): c for c in todo}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            for f in finished:
                record(futures[f], f.result())
    except BaseException:
        kill_running()  # and no retry starts: the workers return at once
        raise
    finally:
        for f in futures:
            f.cancel()
        pool.shutdown(wait=True, cancel_futures=True)


def _run_ray(todo, mesh, fluid, settings, address, workers, keep, record) -> None:
    try:
        import ray
    except ImportError:
        raise InputError("--ray needs the 'ray' package (pip install ray)") from None
    if not todo:
        return
    started = False
    if not ray.is_initialized():
        if address == "local":  # workers on this machine: they see what this process sees
            env = {"env_vars": {k: os.environ[k] for k in ("PYTHONPATH", "WM_PROJECT_DIR", "PATH") if k in os.environ}}
            ray.init(num_cpus=workers, include_dashboard=False, runtime_env=env, log_to_driver=False)
        else:  # a cluster: its nodes have their own install of corl_warp and OpenFOAM
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=1)(_ray_task)
        archive = ray.put(mesh.archive())
        refs = {task.remote(c, archive, mesh.key, str(mesh.path), fluid, settings, keep): c for c in todo}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=1.0)
            for r in ready:
                c = refs[r]
                try:
                    res = ray.get(r)
                except Exception as e:  # noqa: BLE001 - a lost worker or node: the case's failure
                    res = {"status": "failed", "case": c.id, "velocity": list(c.velocity), "where": c.where,
                           "error": f"case {c.id}: Ray task failed ({type(e).__name__}: {str(e)[:300]})",
                           "attempts": []}
                record(c, res)
    except KeyboardInterrupt:
        for r in refs:
            ray.cancel(r, force=True)
        raise
    finally:
        if started:
            ray.shutdown()

