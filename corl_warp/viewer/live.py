"""Live modes: fly a Simulator by hand (thruster sliders) or with a policy over a waypoint mission."""

from __future__ import annotations

import time

import numpy as np

from ..missions import Mission, Pattern, observation
from .core import VEHICLE_COLORS, VehicleViewer

__all__ = ["LiveApp", "run_manual", "run_policy", "policy_controller", "drag_model_name"]

DRAG_EFFECTS = ("sdm", "inertia_box", "linear_drag", "quadratic_drag", "coupled_drag")


def drag_model_name(model) -> str:
    """The drag effects of a HydroModel, e.g. "inertia_box" or "linear_drag + added_mass"."""
    names = [n for n in model.effect_names if n in DRAG_EFFECTS or n == "added_mass"]
    return " + ".join(names) if names else "none"


def policy_controller(policy, num_actions: int | None = None):
    """A TorchScript policy (a file, loaded by :func:`corl_warp.train.policy.load_policy`, or the
    module) as a callable (N, 17) float32 observations -> (N, ``num_actions``) commands in [-1, 1]
    (``num_actions``: the vehicle's thruster count, checked on every call; None: not checked)."""
    import torch

    from ..errors import InputError
    from ..train.policy import load_policy

    net, where = (policy, "policy") if isinstance(policy, torch.nn.Module) else (load_policy(policy), policy)

    def controller(obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            out = net(torch.as_tensor(np.atleast_2d(obs), dtype=torch.float32))
        if isinstance(out, (tuple, list)):
            out = out[0]
        out = out.detach().cpu().numpy().reshape(len(np.atleast_2d(obs)), -1)
        if num_actions is not None and out.shape[1] != num_actions:
            raise InputError(f"{where}: policy returned {out.shape[1]} actions, expected {num_actions} thruster "
                             "commands")
        return np.clip(out, -1.0, 1.0)

    return controller


class LiveApp:
    """One vehicle in a live Simulator, drawn with its thrust, trail and (optional) mission.

    ``controller``: None (manual: GUI sliders per thruster) or a callable obs (N, 17) -> (N, T),
    T the vehicle's thruster count.
    """

    def __init__(self, viewer: VehicleViewer, sim, scene=None, pattern: Pattern | None = None, controller=None,
                 start_state: np.ndarray | None = None, loop: bool = True, initial_commands=None):
        self.v, self.sim, self.pattern, self.controller, self.loop = viewer, sim, pattern, controller, loop
        self.vehicle = sim.vehicle
        viewer.set_vehicles(self.vehicle, 1, model=sim.newton_model)
        if scene is not None:
            viewer.show_scene(scene)
        if pattern is not None:
            viewer.show_pattern(pattern)
        self.start = start_state if start_state is not None else (
            pattern.start_state() if pattern is not None else np.r_[0, 0, 0, 0, 0, 0, 1, np.zeros(6)])
        self.sliders = []
        gui = viewer.server.gui
        if controller is None:
            with gui.add_folder("Thrusters", order=0.5):
                init = np.zeros(self.vehicle.num_thrusters) if initial_commands is None else initial_commands
                for name, c in zip(self.vehicle.thruster_names, init):
                    self.sliders.append(gui.add_slider(name, min=-1.0, max=1.0, step=0.01,
                                                       initial_value=float(np.clip(c, -1, 1))))
                zero = gui.add_button("Zero all")
                reset = gui.add_button("Reset vehicle")

            @zero.on_click
            def _(_e):
                for s in self.sliders:
                    s.value = 0.0

            @reset.on_click
            def _(_e):
                self._reset_requested = True
        self._reset_requested = False
        viewer.add_text("drag model", drag_model_name(sim.hydro_model))
        viewer.add_number("time [s]")
        viewer.add_number("speed [m/s]")
        viewer.add_number("distance to goal [m]")
        viewer.add_number("control effort [s]")
        self.status = viewer.add_text("mission", "-" if pattern is None else f"{pattern.name}: goal 1/"
                                      f"{pattern.num_segments}")
        self.reset()

    def reset(self):
        self.sim.set_states(np.asarray(self.start, dtype=np.float32)[None])
        self.sim.set_commands(np.zeros(self.vehicle.num_thrusters))
        self.t, self.effort = 0.0, 0.0
        self.mission = Mission(self.pattern) if self.pattern is not None else None
        self.v.set_active_goal(0)
        self._done_at = None

    def commands(self, state: np.ndarray) -> np.ndarray:
        if self.controller is None:
            return np.array([s.value for s in self.sliders], dtype=np.float32)
        goal = self.mission.goal if self.mission is not None else None
        if goal is None:
            return np.zeros(self.vehicle.num_thrusters, dtype=np.float32)
        return np.asarray(self.controller(observation(goal, state)[None]), dtype=np.float32).reshape(-1)

    def step(self):
        """One control step: controller -> commands -> Simulator.step -> mission update."""
        if self._reset_requested:
            self._reset_requested = False
            self.reset()
        state = self.sim.states()[0]
        cmd = np.clip(self.commands(state), -1.0, 1.0)
        if self.mission is not None and not self.mission.done:
            seg = self.mission.update(self.t, state, cmd)
            if seg is not None:
                self.v.set_active_goal(self.mission.index)
                msg = "done: " + ", ".join(f"{k} {v:.2f}" for k, v in self.mission.result.summary().items()) \
                    if self.mission.done else f"goal {self.mission.index + 1}/{self.pattern.num_segments}"
                self.status.value = f"{self.pattern.name}: {msg}"
                if self.mission.done:
                    self._done_at = self.t
        self.sim.set_commands(cmd)
        self.sim.step()
        self.effort += float(np.sum(cmd ** 2)) * self.sim.dt
        self.t += self.sim.dt
        if self._done_at is not None and self.loop and self.t - self._done_at > 3.0:
            self.reset()

    def render(self):
        v = self.v
        s = self.sim.states()[0]
        v.begin(self.t)
        v.log_state(self.sim.state_0)
        v.push_trail("0", s[0:3], VEHICLE_COLORS[0])
        v.log_thrust("0", s, self.sim.control.thrust.numpy()[0])
        v.set_numbers(**{"time [s]": self.t, "speed [m/s]": np.linalg.norm(s[7:10]), "control effort [s]": self.effort,
                         "distance to goal [m]": self.mission.distance(s) if self.mission is not None else 0.0})
        v.follow_camera(s[0:3])
        v.end()

    def run(self, duration: float | None = None, speed: float = 1.0, render_every: int = 2) -> dict:
        """Step in real time (x ``speed``) until closed or ``duration`` s of wall time pass."""
        start = time.perf_counter()
        steps, next_t = 0, start
        self.render()
        self.v.follow_camera(self.sim.states()[0, 0:3], force=True)
        try:
            while self.v.is_running():
                now = time.perf_counter()
                if duration is not None and now - start >= duration:
                    break
                if self.v.viewer.should_step():  # False while "Pause" (Simulation folder) is ticked
                    self.step()
                    steps += 1
                    if steps % render_every == 0:
                        self.render()
                    next_t = max(next_t + self.sim.dt / speed, now - 0.25)  # real time, no catch-up spiral
                    time.sleep(max(0.0, next_t - time.perf_counter()))
                else:
                    self.render()
                    time.sleep(0.05)
                    next_t = time.perf_counter()
        except KeyboardInterrupt:  # Ctrl-C: stop cleanly (SIGTERM: core.request_stop)
            pass
        return {"steps": steps, "sim_time": self.t, "seconds": time.perf_counter() - start,
                "mission": None if self.mission is None else self.mission.result.summary()}


def _setup(model_path, device):
    from ..model import load_model, model_from_effects
    from ..simulator import Simulator

    if model_path is None:
        print("corl-warp view: no --model given; using the reference vehicle with buoyancy + inertia_box")
        model = model_from_effects(["buoyancy", "inertia_box"])
    else:
        model = load_model(model_path)
    return Simulator(model, 1, device=device or "cpu")


def run_manual(model_path=None, scene=None, pattern: Pattern | None = None, host="127.0.0.1", port=8080,
               duration=None, device=None, commands=None, viewer: VehicleViewer | None = None) -> dict:
    """Drive a live Simulator with one GUI slider per thruster (``commands``: their initial values)."""
    sim = _setup(model_path, device)
    if commands is not None and len(commands) != sim.vehicle.num_thrusters:
        from ..errors import InputError

        raise InputError(f"{len(commands)} initial commands given; the vehicle has {sim.vehicle.num_thrusters} "
                         f"thrusters ({', '.join(sim.vehicle.thruster_names)})")
    own = viewer is None
    viewer = viewer or VehicleViewer(host=host, port=port, title="corl-warp manual")
    try:
        return LiveApp(viewer, sim, scene, pattern, initial_commands=commands).run(duration)
    finally:
        if own:
            viewer.close()


def run_policy(policy, pattern: Pattern, model_path=None, scene=None, host="127.0.0.1", port=8080, duration=None,
               device=None, speed: float = 1.0, loop: bool = True, viewer: VehicleViewer | None = None) -> dict:
    """Fly ``pattern`` with ``policy`` (a TorchScript file or a callable obs -> commands)."""
    sim = _setup(model_path, device)
    controller = policy_controller(policy, sim.vehicle.num_thrusters) if not callable(policy) else policy
    own = viewer is None
    viewer = viewer or VehicleViewer(host=host, port=port, title="corl-warp mission")
    try:
        return LiveApp(viewer, sim, scene, pattern, controller, loop=loop).run(duration, speed)
    finally:
        if own:
            viewer.close()
