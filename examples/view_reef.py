"""Fly the field U-shape (three 4 m legs) over the reef and watch it in a browser.

    python examples/view_reef.py [--policy P.pt] [--model M.toml] [--port 8080] [--duration 30]

Open the printed URL (http://127.0.0.1:8080/). Without ``--policy`` the vehicle is flown by
the PD stand-in (corl_warp.missions.PDController: PD through the allocation pseudo-inverse),
not a trained policy. ``--duration`` stops after that many seconds (scripted runs, CI).
The same views from the command line: ``corl-warp view --help``.
"""

from __future__ import annotations

import argparse


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Fly the field U-shape over the reef in the browser viewer.")
    ap.add_argument("--policy", help="TorchScript policy (17 observations -> one command per thruster); default: PD stand-in")
    ap.add_argument("--model", help="model file (TOML); default: reference vehicle, buoyancy + inertia_box")
    ap.add_argument("--port", type=int, default=8080)
    ap.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    args = ap.parse_args(argv)

    import warp as wp

    from corl_warp.missions import PDController, make_pattern
    from corl_warp.model import load_model, model_from_effects
    from corl_warp.scenes.reef import read_scene
    from corl_warp.viewer import VehicleViewer, policy_controller
    from corl_warp.viewer.live import LiveApp
    from corl_warp.simulator import Simulator

    wp.config.log_level = wp.LOG_WARNING
    model = load_model(args.model) if args.model else model_from_effects(["buoyancy", "inertia_box"])
    sim = Simulator(model, 1, device="cpu")
    reef = read_scene("reef")
    pattern = make_pattern("field", origin=reef.pattern_origin, heading=reef.pattern_heading)
    controller = policy_controller(args.policy) if args.policy else PDController(model.vehicle)
    with VehicleViewer(port=args.port, title="corl-warp reef") as viewer:
        stats = LiveApp(viewer, sim, reef, pattern, controller).run(duration=args.duration)
    print(f"flew {stats['sim_time']:.1f} s; last mission: {stats['mission']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
