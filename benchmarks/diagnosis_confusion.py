"""Confusion table of the model diagnosis over seeds and excitation sequences.

    python benchmarks/diagnosis_confusion.py --seeds 10            # about 10 min on one CPU core
    python benchmarks/diagnosis_confusion.py --seeds 3 --cases current none --add
    python benchmarks/diagnosis_confusion.py --seeds 10 --scale 0.25        # smaller hidden effects

For every hidden-effect case of corl_warp.diagnose.synthetic (and the correct model, "none") and
every seed, excitation trials of the true model (4 x 30 s, realistic sensor noise; the kind of
excitation cycles through random steps, multisines and both) are diagnosed against the nominal.
Prints the confusion table (hidden effect x the top significant effect, "-" when nothing is
significant), the share of seeds where the hidden effect is ranked first and significant (the
none case: nothing significant), and with --add the share where adding the top effect at least
halves the held-out error. Writes the JSON to benchmarks/results/diagnosis_confusion.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

KINDS = ("steps", "multisine", "mixed")
TARGET = 0.8


def main(argv=None) -> int:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from corl_warp.diagnose import add_effect, diagnose_logs
    from corl_warp.diagnose.synthetic import CASES, hidden_effect_case

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds per case (default 10)")
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    ap.add_argument("--replicates", type=int, default=4, help="null replicates (default 4)")
    ap.add_argument("--scale", type=float, default=1.0,
                    help="size of the hidden effects relative to corl_warp.diagnose.synthetic.HIDDEN (default 1)")
    ap.add_argument("--add", action="store_true", help="also add the top effect and check the held-out error halves")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "diagnosis_confusion.json"))
    ap.add_argument("--reprint", metavar="JSON", default=None, help="print the table of an earlier run's JSON")
    args = ap.parse_args(argv)
    if args.reprint:
        old = json.loads(Path(args.reprint).read_text())
        st = old["settings"]
        lines, _ = tabulate(old["runs"], st["cases"], st["seeds"], st.get("scale", 1.0), st["add"],
                            sum(r["seconds"] for r in old["runs"]))
        print("\n".join(lines))
        return 0

    runs = []
    t_start = time.time()
    for case in args.cases:
        for s in range(args.seeds):
            seed = args.first_seed + s
            kind = KINDS[s % len(KINDS)]
            t0 = time.time()
            nominal, _, trials = hidden_effect_case(case, seed, kind=kind, scale=args.scale, device=args.device)
            d = diagnose_logs(nominal, trials=trials, seed=seed, replicates=args.replicates, device=args.device,
                              velocity_errors=False)
            sig = [r["effect"] for r in d.ranking if r["significant"]]
            top = d.ranking[0] if d.ranking else None
            run = {"case": case, "seed": seed, "kind": kind, "top": sig[0] if sig else "-", "significant": sig,
                   "first_and_significant": bool(top and top["effect"] == case and top["significant"]),
                   "clean": not sig, "verdict": d.verdict,
                   "top_fraction": top["explained_fraction"] if top else None,
                   "top_threshold": top["null_threshold"] if top else None}
            if case != "none":
                hit = next(r for r in d.ranking if r["effect"] == case)
                run["hidden_fraction"], run["hidden_threshold"] = hit["explained_fraction"], hit["null_threshold"]
            if args.add and sig:
                a = add_effect(nominal, trials, sig[0], d, device=args.device)
                run["ratio_residual"] = a.improvement("residual_error_norm")
                run["ratio_velocity"] = a.improvement("velocity_error_norm")
            run["seconds"] = time.time() - t0
            runs.append(run)
            print(f"{case:<19} seed {seed} {kind:<9} -> {run['top']:<19} significant {sig} "
                  f"({run['seconds']:.1f} s)", flush=True)

    lines, summary = tabulate(runs, args.cases, args.seeds, args.scale, args.add, time.time() - t_start)
    print("\n".join(lines))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    body = {"benchmark": "diagnosis_confusion", "platform": platform.platform(), "python": platform.python_version(),
            "warp": wp.__version__, "settings": vars(args), "summary": summary, "runs": runs,
            "table": "\n".join(lines)}
    out.write_text(json.dumps(body, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


def tabulate(runs, cases, seeds, scale, add, seconds):
    """(lines of the confusion table, summary per case) from the runs."""
    import numpy as np

    from corl_warp.diagnose.synthetic import CASES

    labels = [c for c in CASES if c != "none"] + ["-"]
    lines = ["", "confusion (rows: hidden effect; columns: top significant effect, '-' = nothing significant)"]
    short = {"quadratic_drag": "quad", "added_mass": "added_m", "current": "current", "net_buoyancy": "net_buoy",
             "cob_offset": "cob", "thruster_lag": "lag", "thruster_asymmetry": "asym", "coupled_drag": "coupled",
             "-": "-"}
    lines.append(f"{'hidden':<19}" + "".join(f"{short[c]:>9}" for c in labels) + f"{'first&sig':>11}")
    summary = {}
    for case in cases:
        rs = [r for r in runs if r["case"] == case]
        counts = {c: sum(r["top"] == c for r in rs) for c in labels}
        rate = np.mean([r["clean"] if case == "none" else r["first_and_significant"] for r in rs])
        summary[case] = {"runs": len(rs), "counts": counts, "rate": float(rate),
                         "target_met": bool(rate >= TARGET)}
        if add and case != "none":
            ok = [r for r in rs if "ratio_residual" in r and r["top"] == case]
            summary[case]["halved"] = float(np.mean([r["ratio_residual"] <= 0.5 and r["ratio_velocity"] <= 0.5
                                                     for r in ok])) if ok else None
        lines.append(f"{case:<19}" + "".join(f"{counts[c]:>9d}" for c in labels) + f"{rate:>11.0%}"
                     + ("" if rate >= TARGET else "  < target"))
    lines.append(f"(first&sig: hidden effect ranked first and significant; for 'none': nothing significant; target "
                 f">= {TARGET:.0%}; {seeds} seeds per case, excitation cycling {', '.join(KINDS)}; effect scale "
                 f"{scale:g}; {seconds:.0f} s)")
    if add:
        lines.append("held-out error at least halved after adding the top effect (runs where it was found): " + ", ".join(
            f"{c} {v['halved']:.0%}" for c, v in summary.items() if v.get("halved") is not None))
    return lines, summary


if __name__ == "__main__":
    sys.exit(main())
