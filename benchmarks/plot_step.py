"""Plot env steps per second against world count from bench_step.py results (one line per drag model).

Inputs are bench_step JSON files, or logs of its printed table (``*.log``: lines such as
``box  10000  0.047 ms/step  2.108e+08 steps/s  with policy  6.071e+07/s``; the first row of a
(drag, worlds) pair in a file is used, the device named with ``--label``).

    python benchmarks/plot_step.py benchmarks/results/bench_step-cuda0-*.json --out docs/steps_per_s.png
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

LABELS = {"box": "inertia box", "linear": "linear", "sdm_mlp": "SDM, fused MLP", "sdm_baked": "SDM, baked 64^3"}


ROW = re.compile(r"^(\w+)\s+(\d+)\s+([\d.]+) ms/step\s+([\d.e+-]+) steps/s(?:\s+with policy\s+([\d.e+-]+)/s)?")


def read_results(path: Path, label: str | None) -> tuple[str, list[dict]]:
    """(device label, rows) of a bench_step JSON file or printed log."""
    if path.suffix == ".json":
        data = json.loads(path.read_text())
        env = data["env"]
        return f"{env.get('device_name', env['device'])}, {env['device']}", data["results"]
    rows, seen = [], set()
    for line in path.read_text().splitlines():
        m = ROW.match(line.strip())
        if m and (m[1], int(m[2])) not in seen:
            seen.add((m[1], int(m[2])))
            row = {"drag": m[1], "worlds": int(m[2]), "ms_per_step": float(m[3]), "env_steps_per_s": float(m[4])}
            if m[5]:
                row["env_steps_per_s_policy"] = float(m[5])
            rows.append(row)
    if not rows:
        raise SystemExit(f"error: {path}: no bench_step rows found")
    return label or path.stem, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", nargs="+", type=Path, help="bench_step JSON files")
    ap.add_argument("--out", type=Path, default=Path("docs/steps_per_s.png"))
    ap.add_argument("--label", default=None, help="device label for printed logs (JSON files carry theirs)")
    args = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from corl_warp.io.atomic import atomic_path

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for path in args.results:
        where, results = read_results(path, args.label)
        for drag in dict.fromkeys(r["drag"] for r in results):
            rows = sorted((r for r in results if r["drag"] == drag), key=lambda r: r["worlds"])
            x = [r["worlds"] for r in rows]
            line, = ax.plot(x, [r["env_steps_per_s"] for r in rows], "o-", label=f"{LABELS.get(drag, drag)} ({where})")
            if all("env_steps_per_s_policy" in r for r in rows):
                ax.plot(x, [r["env_steps_per_s_policy"] for r in rows], "s--", color=line.get_color(), alpha=0.6,
                        label=f"{LABELS.get(drag, drag)} + policy")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("parallel worlds")
    ax.set_ylabel("env steps per second (control steps x worlds)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
