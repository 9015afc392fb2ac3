"""Env steps per second against world count, per drag model; physics only and with a policy forward.

    python benchmarks/bench_step.py --device cuda:0 --worlds 1000 10000 100000
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import environment, save, setup_threads, timed  # noqa: E402

from corl_warp.assets import REFERENCE_SDM  # noqa: E402
DRAG_NAMES = ("box", "linear", "sdm_mlp", "sdm_baked")


def drag_effects(name: str, weights: str):
    return {
        "box": ["buoyancy", "inertia_box"],
        "linear": ["buoyancy", ("linear_drag", {"d": [12.0, 18.0, 20.0, 1.5, 2.5, 2.0]})],
        "sdm_mlp": ["buoyancy", ("sdm", {"weights": weights, "mode": "mlp"})],
        "sdm_baked": ["buoyancy", ("sdm", {"weights": weights, "mode": "baked"})],
    }[name]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--worlds", type=int, nargs="+", default=[256, 1024, 4096])
    ap.add_argument("--drag", nargs="+", default=list(DRAG_NAMES), choices=DRAG_NAMES)
    ap.add_argument("--weights", default=str(REFERENCE_SDM), help="SDM weights file")
    ap.add_argument("--steps", type=int, default=20, help="control steps per timed call")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--substeps", type=int, default=2)
    ap.add_argument("--policy", action="store_true", help="also time a 64-64 ELU policy forward per step (torch)")
    args = ap.parse_args()

    import torch
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    setup_threads(args.device)
    from corl_warp import Simulator, model_from_effects
    from corl_warp.simulator import identity_states

    rows = []
    env = environment(args.device)
    path = None  # rewritten after every row, so that a run stopped by a time limit keeps what it measured
    for drag in args.drag:
        for n in args.worlds:
            if drag == "sdm_mlp" and not wp.get_device(args.device).is_cuda and n > 4096:
                continue  # Warp's scalar CPU GEMM: only small sizes on the CPU
            try:
                sim = Simulator(model_from_effects(drag_effects(drag, args.weights)), num_worlds=n, device=args.device,
                                substeps=args.substeps, check_every=0)
            except Exception as e:  # out of memory and the like: report and go on
                print(f"{drag:10s} {n:>9d}  failed: {e}")
                continue
            rng = np.random.default_rng(0)
            s = identity_states(n, nu=rng.uniform(-0.5, 0.5, (n, 6)))
            sim.set_states(s)
            sim.set_commands(rng.uniform(-1, 1, (n, 6)))
            t_phys = timed(lambda: sim.step(args.steps), args.device, args.repeat) / args.steps
            row = {"drag": drag, "worlds": n, "ms_per_step": 1e3 * t_phys, "env_steps_per_s": n / t_phys}
            if args.policy:
                tdev = wp.device_to_torch(wp.get_device(args.device))
                pol = torch.nn.Sequential(torch.nn.Linear(17, 64), torch.nn.ELU(), torch.nn.Linear(64, 64),
                                          torch.nn.ELU(), torch.nn.Linear(64, 6)).to(tdev)
                states = wp.to_torch(sim.state_buffer)
                cmds = wp.to_torch(sim.control.commands)

                def with_policy():
                    for _ in range(args.steps):
                        sim.read_states()
                        with torch.inference_mode():
                            obs = torch.cat([states[:, 3:7], states[:, 3:7], states[:, 7:13], states[:, :3]], 1)
                            cmds.copy_(pol(obs).clamp(-1, 1))
                        sim.step()

                t_pol = timed(with_policy, args.device, args.repeat) / args.steps
                row.update({"ms_per_step_policy": 1e3 * t_pol, "env_steps_per_s_policy": n / t_pol})
            rows.append(row)
            extra = f"  with policy {row['env_steps_per_s_policy']:12.3e}/s" if args.policy else ""
            print(f"{drag:10s} {n:>9d}  {row['ms_per_step']:9.3f} ms/step  {row['env_steps_per_s']:12.3e} steps/s{extra}",
                  flush=True)
            del sim
            path = save("bench_step", {"env": env, "settings": vars(args), "results": rows}, path)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
