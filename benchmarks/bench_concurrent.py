"""Several trainings on one device at once, against one at a time: trainings per hour.

    python benchmarks/bench_concurrent.py --device cuda:0 --jobs 1 2 4 8 --envs 10000 --iterations 100

Each training is a separate process running ``corl-warp train`` (the box drag model, fixed
iterations, no export, its own seed), as the study runs its cells. For each K in ``--jobs``, K
trainings start together and the wall time until the last ends is measured; trainings per hour =
K * 3600 / wall. The speed-up of K is its trainings per hour over that of K = 1, measured in the
same run. A GPU runs one PPO training at a small fraction of its capacity (the loop is bound by the
host's kernel launches), so several processes overlap; on a 2-core CPU they only share the cores.

Separate processes on one GPU take turns (time slices): their kernels never run at once. With
``--mps`` every K, the baseline included, runs under NVIDIA's Multi-Process Service
(:func:`corl_warp.train.mps.mps_service`, as ``corl-warp study`` runs its cells on a GPU), so the
processes' kernels share the GPU's multiprocessors.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import environment, save  # noqa: E402

from corl_warp.train.mps import mps_service  # noqa: E402


def launch(k: int, args, out: Path) -> list[subprocess.Popen]:
    procs = []
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    for j in range(k):
        cmd = [sys.executable, "-m", "corl_warp.cli", "--device", args.device, "train", "--drag", args.drag,
               "--envs", str(args.envs), "--iterations", str(args.iterations), "--seed", str(j),
               "--no-export", "--save-interval", str(10 * args.iterations), "--out", str(out / f"k{k}-{j}")]
        log = open(out / f"k{k}-{j}.log", "w")
        procs.append(subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env))
    return procs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--iterations", type=int, default=50)
    ap.add_argument("--drag", default="box", choices=("box", "linear", "sdm"))
    ap.add_argument("--mps", action="store_true", help="run every K under NVIDIA's Multi-Process Service")
    ap.add_argument("--out", default=None, help="folder for the trainings' outputs and logs (default: temporary)")
    args = ap.parse_args()
    if 1 not in args.jobs:
        args.jobs = [1, *args.jobs]  # the baseline, measured in the same run
    out = Path(args.out or tempfile.mkdtemp(prefix="bench_concurrent_"))
    out.mkdir(parents=True, exist_ok=True)
    with mps_service(out / "mps") if args.mps else contextlib.nullcontext(False) as on:
        if args.mps and not on:
            raise SystemExit("--mps: no MPS service (above)")
        path = _run(args, out)
    print(f"wrote {path}")


def _run(args, out: Path):
    rows, path, base = [], None, None
    print(f"{'jobs':>5s} {'wall s':>9s} {'trainings/h':>12s} {'speed-up':>9s}", flush=True)
    for k in sorted(set(args.jobs)):
        t = time.perf_counter()
        procs = launch(k, args, out)
        codes = [p.wait() for p in procs]
        wall = time.perf_counter() - t
        failed = [j for j, c in enumerate(codes) if c != 0]
        per_hour = k * 3600.0 / wall
        base = per_hour if k == 1 else base
        row = {"jobs": k, "wall_s": wall, "trainings_per_hour": per_hour, "speedup_vs_one": per_hour / base,
               "failed": failed}
        rows.append(row)
        note = f"  failed: {failed} (logs in {out})" if failed else ""
        print(f"{k:5d} {wall:9.1f} {per_hour:12.1f} {row['speedup_vs_one']:9.2f}{note}", flush=True)
        path = save("bench_concurrent", {"env": environment(args.device), "settings": vars(args), "results": rows},
                    path)
    return path


if __name__ == "__main__":
    main()
