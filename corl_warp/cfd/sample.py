"""Sample body velocities over the operating range and tabulate a model's hydrodynamic wrench.

Kinds (docs/spec/data-formats.md): ``linear`` samples (u, v, w) with p = q = r = 0,
``angular`` samples (p, q, r) with u = v = w = 0, ``coupled`` samples all six. Velocities are
uniform in [-max_lin, max_lin]^3 [m/s] and [-max_ang, max_ang]^3 [rad/s] (defaults 1 m/s and
1.5 rad/s), drawn from ``numpy.random.default_rng(seed)`` so the table is a function of
(kind, n, seed, ranges, model). Rows are evaluated in chunks; after each chunk the rows done
so far are saved atomically to ``<out>.partial.npz``, so an interrupted run resumes where it
stopped; the table is written atomically at the end and the partial file removed.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..io.atomic import atomic_path
from ..io.tables import VELOCITY_COLUMNS, WRENCH_COLUMNS, write_wrench_table
from ..model import HydroModel

__all__ = ["KINDS", "sample_velocities", "sample_wrench_table"]

KINDS = ("linear", "angular", "coupled")


def sample_velocities(kind: str, n: int, seed: int = 0, max_lin: float = 1.0, max_ang: float = 1.5) -> np.ndarray:
    """(n, 6) body velocities of the given kind, uniform over the operating range."""
    if kind not in KINDS:
        raise InputError(f"kind must be one of {', '.join(KINDS)}, got '{kind}'")
    if n < 1:
        raise InputError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    nu = np.zeros((n, 6))
    lin = rng.uniform(-max_lin, max_lin, size=(n, 3))
    ang = rng.uniform(-max_ang, max_ang, size=(n, 3))
    if kind in ("linear", "coupled"):
        nu[:, :3] = lin
    if kind in ("angular", "coupled"):
        nu[:, 3:] = ang
    return nu


def _fingerprint(model: HydroModel, kind, n, seed, max_lin, max_ang) -> str:
    desc = {"kind": kind, "n": n, "seed": seed, "max_lin": max_lin, "max_ang": max_ang,
            "model": model.to_toml(), "vehicle": str(model.vehicle.path)}
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()


def sample_wrench_table(model: HydroModel, kind: str, n: int, out: str | Path, seed: int = 0, max_lin: float = 1.0,
                        max_ang: float = 1.5, chunk: int = 8192, device=None, progress: bool = True,
                        max_chunks: int | None = None) -> pd.DataFrame | None:
    """Write the wrench table of ``model`` at ``n`` sampled velocities to ``out`` (CSV or Parquet).

    Resumable (see module docstring). ``max_chunks`` stops after that many chunks in this call
    (for tests of resumption); the function then returns None and leaves the partial file.
    """
    from tqdm import tqdm

    from ..simulator import Simulator

    out = Path(out)
    nu = sample_velocities(kind, n, seed, max_lin, max_ang)
    key = _fingerprint(model, kind, n, seed, max_lin, max_ang)
    partial = out.with_name(out.name + ".partial.npz")
    done = np.zeros((0, 6))
    if partial.is_file():
        import zipfile

        try:  # a partial file from another run, truncated or corrupt is ignored (and replaced)
            with np.load(partial, allow_pickle=False) as z:
                w = np.asarray(z["wrench"], dtype=np.float64)
                if str(z["key"]) == key and w.ndim == 2 and w.shape[1] == 6 and len(w) <= n and np.isfinite(w).all():
                    done = w
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass
    size = min(chunk, n)
    sim = Simulator(model, num_worlds=size, device=device, check_every=0)
    bar = tqdm(total=n, initial=len(done), desc=f"{kind} wrench table", unit="row", disable=not progress)
    chunks = 0
    while len(done) < n:
        a = len(done)
        b = min(n, a + size)
        batch = np.zeros((size, 6), dtype=np.float32)
        batch[: b - a] = nu[a:b]
        w = sim.hydro_wrench(batch)[: b - a]
        done = np.vstack([done, w])
        with atomic_path(partial) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, wrench=done, key=np.array(key))
        bar.update(b - a)
        chunks += 1
        if max_chunks is not None and chunks >= max_chunks and len(done) < n:
            bar.close()
            return None
    bar.close()
    df = pd.DataFrame(nu, columns=list(VELOCITY_COLUMNS))
    for k, c in enumerate(WRENCH_COLUMNS):
        df[c] = done[:, k]
    df["kind"] = kind
    df["case"] = [f"{kind}-{seed}-{i}" for i in range(n)]
    write_wrench_table(df, out)
    partial.unlink(missing_ok=True)
    return df
