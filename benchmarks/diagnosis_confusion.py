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

The loop suite (``--suite loop``) runs the whole loop (diagnose, --add best, ... until the verdict is
no longer "missing"; :func:`corl_warp.diagnose.diagnose_loop`) on both vehicles (the reference AUV and
the BlueROV2 Heavy) and every class of truth:

    python benchmarks/diagnosis_confusion.py --suite loop --per-class 2     # a reduced run, ~30 min
    python benchmarks/diagnosis_confusion.py --suite loop --per-class 0     # every case of every class

- ``single``, ``pair``, ``triple``: one, two or three vocabulary effects hidden (simulator logs);
  right when the loop adds exactly those effects (each once) and ends clean ("explains the data to
  within the noise");
- ``gain``: one failed thruster, on each thruster in turn; right as above and the diagnosis names
  that thruster;
- ``oov``: a tether pulling towards a point, a drag growing with the cube of the speed (the
  independent RK4 plant, corl_warp.diagnose.plant); right when the first diagnosis raises
  ``unexplained`` and claims no vocabulary effect;
- ``clean``: the right model on simulator logs and on RK4-plant logs; right when the diagnosis finds
  no effect and no ``unexplained``.

It prints the table (right effects in order %, unexplained raised %, clean clean %) and writes
benchmarks/results/diagnosis_loop.json. ``--per-class N`` takes the first N cases of each class per
vehicle (0: all; the gain class then covers every thruster). Each finished case is saved at once (atomically)
in ``diagnosis_loop.partial.json`` beside the output; a rerun with the same arguments skips the cases
done there (the full run takes hours on one core).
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
    from corl_warp.io.atomic import atomic_write_text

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
    ap.add_argument("--suite", choices=("single", "loop"), default="single",
                    help="single: one hidden effect, one diagnosis (the table above); loop: every class of truth on "
                         "both vehicles through the whole loop")
    ap.add_argument("--per-class", type=int, default=2, help="--suite loop: cases per class and vehicle (0: all)")
    ap.add_argument("--vehicles", nargs="*", default=["reference", "bluerov2_heavy"])
    args = ap.parse_args(argv)
    if args.suite == "loop":
        return loop_suite(args)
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
    atomic_write_text(out, json.dumps(body, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


def tabulate(runs, cases, seeds, scale, add, seconds):
    """(lines of the confusion table, summary per case) from the runs."""
    import numpy as np

    from corl_warp.diagnose.candidates import VOCABULARY
    from corl_warp.diagnose.synthetic import CASES

    hidden = [c for c in CASES if c != "none"]
    # a column for every hidden effect, and for any other effect that came first somewhere (so that each row
    # adds up to its runs)
    labels = hidden + [c for c in VOCABULARY if c not in hidden and any(r["top"] == c for r in runs)] + ["-"]
    lines = ["", "confusion (rows: hidden effect; columns: top significant effect, '-' = nothing significant)"]
    short = {"quadratic_drag": "quad", "added_mass": "added_m", "current": "current", "net_buoyancy": "net_buoy",
             "cob_offset": "cob", "thruster_lag": "lag", "thruster_asymmetry": "asym", "coupled_drag": "coupled",
             "thruster_gain": "gain", "polynomial_drag": "poly", "linear_drag": "lin_drag", "-": "-"}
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


# --------------------------------------------------------------------------- the loop suite

PAIRS = (("current", "quadratic_drag"), ("thruster_lag", "quadratic_drag"), ("net_buoyancy", "thruster_asymmetry"),
         ("cob_offset", "thruster_lag"), ("current", "added_mass"))
TRIPLES = (("current", "quadratic_drag", "thruster_lag"), ("net_buoyancy", "cob_offset", "thruster_asymmetry"),
           ("current", "thruster_lag", "net_buoyancy"))
SINGLES = ("current", "quadratic_drag", "thruster_lag", "net_buoyancy", "cob_offset", "thruster_asymmetry",
           "added_mass", "coupled_drag")
LOOP_TARGETS = {"vocabulary": 0.8, "unexplained": 0.8, "clean": 0.9}


def loop_cases(vehicle: str, per_class: int) -> list[dict]:
    """The cases of the loop suite on ``vehicle`` (see the module docstring)."""
    from corl_warp.assets import BLUEROV2_HEAVY, REFERENCE_VEHICLE
    from corl_warp.vehicle import load_vehicle

    T = load_vehicle(REFERENCE_VEHICLE if vehicle == "reference" else BLUEROV2_HEAVY).num_thrusters

    def first(items):
        items = list(items)
        return items if per_class <= 0 else items[:per_class]

    out = [{"cls": "single", "hidden": (e,)} for e in first(SINGLES)]
    out += [{"cls": "pair", "hidden": p} for p in first(PAIRS)]
    out += [{"cls": "triple", "hidden": t} for t in first(TRIPLES)]
    thrusters = list(range(T)) if per_class <= 0 else [(k * (T // 2) + 1) % T for k in range(per_class)]
    out += [{"cls": "gain", "hidden": ("thruster_gain",), "thruster": j} for j in thrusters]
    out += [{"cls": "oov", "hidden": (), "oov": o} for o in first(("tether", "cubic_drag"))]
    out += [{"cls": "clean", "hidden": (), "plant": p} for p in first(("simulator", "rk4"))]
    return out


def loop_suite(args) -> int:
    import warp as wp

    from corl_warp.diagnose import diagnose_logs, diagnose_loop
    from corl_warp.diagnose.synthetic import hidden_effect_case, plant_case

    from corl_warp.io.atomic import atomic_write_text

    out = Path(args.out).with_name("diagnosis_loop.json") if args.out.endswith("diagnosis_confusion.json") \
        else Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.stem + ".partial.json")  # the cases done so far: a rerun skips them
    done = {}
    if partial.exists():
        done = {(r["vehicle"], r["cls"], r["case"], r["seed"]): r for r in json.loads(partial.read_text())["runs"]}
        print(f"resuming: {len(done)} cases done in {partial}")
    runs = []
    k = 0
    for vehicle in args.vehicles:
        for case in loop_cases(vehicle, args.per_class):
            seed = args.first_seed + k
            k += 1
            kind = KINDS[k % len(KINDS)]
            key = (vehicle, case["cls"], _case_name(case), seed)
            if key in done:
                runs.append(done[key])
                continue
            t0 = time.time()
            run = {"vehicle": vehicle, "cls": case["cls"], "case": key[2], "hidden": list(case["hidden"]), "seed": seed,
                   "kind": kind}
            if case["cls"] in ("oov", "clean"):
                if case.get("plant") == "simulator":
                    nominal, _, trials = hidden_effect_case("none", seed, kind=kind, vehicle=vehicle, device=args.device)
                else:
                    nominal, trials = plant_case(case.get("oov", "clean"), seed, kind=kind, vehicle=vehicle)
                run["truth"] = case.get("oov") or f"clean ({case.get('plant')})"
                d = diagnose_logs(nominal, trials=trials, seed=seed, replicates=args.replicates, device=args.device,
                                  velocity_errors=False)
                sig = [r["effect"] for r in d.ranking if r["significant"]]
                run.update(significant=sig, verdict=d.verdict, unexplained=bool(d.unexplained),
                           terms=[f"{t['axis']}:{t['term']}" for t in d.unexplained.get("terms", [])])
                run["right"] = (bool(d.unexplained) and not sig) if case["cls"] == "oov" else \
                    (not sig and not d.unexplained and d.verdict == "clean")
            else:
                nominal, _, trials = hidden_effect_case(case["hidden"], seed, kind=kind, vehicle=vehicle,
                                                        thruster=case.get("thruster", 0), device=args.device)
                run["truth"] = " + ".join(case["hidden"]) + (f" (thruster {case['thruster']})" if "thruster" in case
                                                            else "")
                loop = diagnose_loop(nominal, trials, seed=seed, replicates=args.replicates, device=args.device)
                added = loop.added
                run.update(added=added, verdict=loop.verdict, rounds=len(loop.rounds),
                           first_round=loop.rounds[0].diagnosis.significant)
                right = sorted(added) == sorted(case["hidden"]) and loop.verdict == "clean"
                if "thruster" in case and right:
                    row = next(r for r in loop.rounds[0].diagnosis.ranking if r["effect"] == "thruster_gain")
                    named = [n for n in row["notes"] if n.startswith("thruster ")]
                    run["named"] = named
                    right = bool(named) and named[0].startswith(f"thruster {case['thruster']}:") \
                        and named[0].count("thruster ") == 1
                run["right"] = bool(right)
            run["seconds"] = time.time() - t0
            runs.append(run)
            atomic_write_text(partial, json.dumps({"settings": vars(args), "runs": runs}, indent=1) + "\n")
            print(f"{vehicle:<15} {case['cls']:<7} {run['truth']:<52} -> "
                  f"{run.get('added', run.get('significant'))} {run['verdict']}"
                  f"{' unexplained' if run.get('unexplained') else ''}  {'ok' if run['right'] else 'WRONG'} "
                  f"({run['seconds']:.0f} s)", flush=True)
    lines, summary = loop_table(runs, sum(r["seconds"] for r in runs))
    print("\n".join(lines))
    body = {"benchmark": "diagnosis_loop", "platform": platform.platform(), "python": platform.python_version(),
            "warp": wp.__version__, "settings": vars(args), "summary": summary, "runs": runs, "table": "\n".join(lines)}
    atomic_write_text(out, json.dumps(body, indent=2) + "\n")
    partial.unlink(missing_ok=True)
    print(f"wrote {out}")
    return 0


def _case_name(case: dict) -> str:
    return "+".join(case["hidden"]) + (f"@{case['thruster']}" if "thruster" in case else "") + \
        (f":{case['oov']}" if "oov" in case else "") + (f":{case['plant']}" if "plant" in case else "")


def loop_table(runs, seconds):
    """(lines, summary): per vehicle and class the share right, and the three headline rates."""
    import numpy as np

    lines = ["", f"{'vehicle':<15} {'class':<7} {'runs':>5} {'right':>7}   (single/pair/triple/gain: the loop adds "
                 "exactly the hidden effects and ends clean; oov: unexplained, nothing claimed; clean: nothing)"]
    summary = {}
    for v in dict.fromkeys(r["vehicle"] for r in runs):
        for c in ("single", "pair", "triple", "gain", "oov", "clean"):
            rs = [r for r in runs if r["vehicle"] == v and r["cls"] == c]
            if rs:
                rate = float(np.mean([r["right"] for r in rs]))
                summary[f"{v}/{c}"] = {"runs": len(rs), "right": rate}
                lines.append(f"{v:<15} {c:<7} {len(rs):>5} {rate:>7.0%}")
    heads = {"vocabulary": ("single", "pair", "triple", "gain"), "unexplained": ("oov",), "clean": ("clean",)}
    names = {"vocabulary": "right effects in order", "unexplained": "unexplained raised, nothing claimed",
             "clean": "clean data clean"}
    for key, classes in heads.items():
        rs = [r for r in runs if r["cls"] in classes]
        if rs:
            rate = float(np.mean([r["right"] for r in rs]))
            summary[key] = {"runs": len(rs), "right": rate, "target": LOOP_TARGETS[key],
                            "target_met": rate >= LOOP_TARGETS[key]}
            lines.append(f"{names[key]:<36} {rate:>5.0%} of {len(rs):>3}  (target >= {LOOP_TARGETS[key]:.0%})"
                         + ("" if rate >= LOOP_TARGETS[key] else "  < target"))
    lines.append(f"({seconds:.0f} s)")
    return lines, summary


if __name__ == "__main__":
    sys.exit(main())
