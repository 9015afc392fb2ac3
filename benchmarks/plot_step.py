"""Plot env steps per second against world count from bench_step.py JSON files (one line per drag model).

    python benchmarks/plot_step.py benchmarks/results/bench_step-cuda0-*.json --out docs/steps_per_s.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

LABELS = {"box": "inertia box", "linear": "linear", "sdm_mlp": "SDM, fused MLP", "sdm_baked": "SDM, baked 64^3"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", nargs="+", type=Path, help="bench_step JSON files")
    ap.add_argument("--out", type=Path, default=Path("docs/steps_per_s.png"))
    args = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from corl_warp.io.atomic import atomic_path

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for path in args.results:
        data = json.loads(path.read_text())
        env = data["env"]
        where = env.get("device_name", env["device"])
        for drag in dict.fromkeys(r["drag"] for r in data["results"]):
            rows = sorted((r for r in data["results"] if r["drag"] == drag), key=lambda r: r["worlds"])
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
