"""The Simulator: N parallel worlds of one vehicle, stepped by Newton with hydrodynamic effects.

Each substep: clear ``body_f`` -> every effect adds its wrench (world frame, about the COM)
-> thrusters -> weight and the added-mass fold -> Newton's rigid-body update. On CUDA the
whole control step (all substeps) is captured once in a CUDA graph and replayed.
After each step a health kernel marks worlds whose state became non-finite or left the
physical range; :meth:`Simulator.check` turns that into :class:`SimulationDiverged`
naming the worlds and the step.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import InputError, SimulationDiverged
from .kernels.dynamics import eval_added_mass_wrench, eval_dynamics
from .kernels.health import BAD_NONFINITE, BAD_POSITION, BAD_SPEED, advance_counter_kernel, health_kernel
from .kernels.state import STATE_WIDTH, read_state_kernel, write_state_kernel
from .kernels.thrusters import eval_thrusters
from .model import HydroModel
from .scenes.worlds import build_worlds

__all__ = ["Simulator", "identity_states"]

_BAD_NAMES = {BAD_NONFINITE: "non-finite state", BAD_SPEED: "speed out of range", BAD_POSITION: "position out of range"}


def identity_states(num: int, nu: np.ndarray | None = None, x: np.ndarray | None = None) -> np.ndarray:
    """(num, 13) vehicle states at the origin (or ``x``), level, with body velocities ``nu``."""
    s = np.zeros((num, STATE_WIDTH), dtype=np.float32)
    s[:, 6] = 1.0
    if x is not None:
        s[:, 0:3] = x
    if nu is not None:
        s[:, 7:13] = nu
    return s


class Simulator:
    """Step ``num_worlds`` copies of ``model.vehicle`` under ``model``'s effects.

    Args:
        model: the hydrodynamic model (vehicle + effects).
        num_worlds: parallel worlds (one vehicle each).
        device: Warp device ("cpu", "cuda:0"); default Warp's preferred device.
        dt: control step [s]; commands are held over it.
        substeps: physics substeps per control step.
        use_graph: capture the step in a CUDA graph (default: on CUDA).
        check_every: call :meth:`check` every this many steps (0: never automatically).
        max_speed, max_rate, max_distance: health limits [m/s, rad/s, m].
    """

    def __init__(self, model: HydroModel, num_worlds: int = 1, device=None, dt: float = 0.02, substeps: int = 2,
                 use_graph: bool | None = None, check_every: int = 1, max_speed: float = 50.0,
                 max_rate: float = 100.0, max_distance: float = 1.0e4, scene_builder=None):
        import newton

        wp.init()
        if dt <= 0 or substeps < 1:
            raise InputError(f"dt must be > 0 and substeps >= 1 (got dt={dt}, substeps={substeps})")
        self.hydro = model
        self.vehicle = model.vehicle
        self.num_worlds = int(num_worlds)
        self.device = wp.get_device(device)
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.gravity = float(self.vehicle.gravity)
        self.check_every = int(check_every)
        self.limits = (float(max_speed), float(max_rate), float(max_distance))
        self.use_graph = self.device.is_cuda if use_graph is None else bool(use_graph and self.device.is_cuda)

        with wp.ScopedDevice(self.device):
            self.model = build_worlds(self.vehicle, self.num_worlds, self.device, scene_builder)
            self.state_0 = self.model.state()
            self.state_1 = self.model.state()
            self.solver = newton.solvers.SolverSemiImplicit(self.model, angular_damping=0.0)
            n, t = self.num_worlds, self.vehicle.num_thrusters
            self.commands = wp.zeros((n, t), dtype=float)  # [-1, 1], held over a control step
            self.thrust = wp.zeros((n, t), dtype=float)  # [N], the thrust state (lag)
            self.current = wp.zeros(1, dtype=wp.vec3)  # [m/s] world frame
            self.added_mass = wp.zeros((1, 6), dtype=float)  # [kg, kg m^2]
            self.k_rev = wp.ones(1, dtype=float)
            self.tau_lag = wp.zeros(1, dtype=float)  # [s]
            v = self.vehicle
            self.thruster_arrays = {
                "pos": wp.array(v.thruster_pos.astype(np.float32), dtype=wp.vec3),
                "dir": wp.array(v.thruster_dir.astype(np.float32), dtype=wp.vec3),
                "dead_band": wp.array(v.thruster_dead_band.astype(np.float32), dtype=float),
                "max_fwd": wp.array(v.thruster_max_fwd.astype(np.float32), dtype=float),
                "max_rev": wp.array(v.thruster_max_rev.astype(np.float32), dtype=float),
                "exponent": wp.array(v.thruster_exponent.astype(np.float32), dtype=float),
            }
            self.step_counter = wp.zeros(1, dtype=int)
            self.bad_step = wp.full(n, -1, dtype=int)
            self.bad_code = wp.zeros(n, dtype=int)
            self.state_buffer = wp.zeros((n, STATE_WIDTH), dtype=float)
            self._mask = wp.zeros(n, dtype=wp.int32)
        self.steps = 0
        self._graph = None
        self.effects = list(model.effects)
        for e in self.effects:
            e.bind(self)

    # -- configuration ---------------------------------------------------------------------
    def set_world_param(self, name: str, values: np.ndarray) -> None:
        """Replace a simulator-wide per-world array (current, added_mass, k_rev, tau_lag)."""
        values = np.asarray(values, dtype=np.float32)
        rows = values.shape[0]
        if rows not in (1, self.num_worlds):
            raise InputError(f"'{name}' needs 1 or {self.num_worlds} rows, got {rows}")
        dtype = {"current": wp.vec3}.get(name, float)
        arr = wp.array(values.reshape(rows, -1) if name == "added_mass" else
                       values.reshape(rows, 3) if name == "current" else values.reshape(rows),
                       dtype=dtype, device=self.device)
        setattr(self, name, arr)
        self._graph = None

    @property
    def fold_added_mass(self) -> bool:
        return self.hydro.has("added_mass")

    def set_mass_properties(self, mass=None, com=None, inertia=None) -> None:
        """Per-world mass [kg] (N,), COM [m, body frame] (N, 3), inertia [kg m^2] (N, 3, 3), e.g. a payload."""
        m = self.model
        if mass is not None:
            mass = np.broadcast_to(np.asarray(mass, dtype=np.float32), (self.num_worlds,))
            m.body_mass.assign(mass)
            m.body_inv_mass.assign(1.0 / mass)
        if com is not None:
            m.body_com.assign(np.broadcast_to(np.asarray(com, dtype=np.float32), (self.num_worlds, 3)))
        if inertia is not None:
            inertia = np.broadcast_to(np.asarray(inertia, dtype=np.float32), (self.num_worlds, 3, 3))
            m.body_inertia.assign(inertia)
            m.body_inv_inertia.assign(np.linalg.inv(inertia).astype(np.float32))

    # -- state -----------------------------------------------------------------------------
    def set_states(self, states: np.ndarray, worlds=None) -> None:
        """Write vehicle states (rows of 13, see :mod:`corl_warp.kernels.state`) into ``worlds``
        (all when None); zeroes their thrust state and health flags."""
        states = np.asarray(states, dtype=np.float32)
        full = np.zeros((self.num_worlds, STATE_WIDTH), dtype=np.float32)
        mask = np.zeros(self.num_worlds, dtype=np.int32)
        idx = np.arange(self.num_worlds) if worlds is None else np.asarray(worlds)
        full[idx] = np.broadcast_to(states, (len(idx), STATE_WIDTH))
        mask[idx] = 1
        self.state_buffer.assign(full)
        self._mask.assign(mask)
        self.write_states(self.state_buffer, self._mask)

    def write_states(self, src: wp.array, mask: wp.array) -> None:
        """Device-side reset: rows of ``src`` (N, 13) where ``mask`` (N,) is 1."""
        wp.launch(write_state_kernel, dim=self.num_worlds, inputs=[self.model.body_com, src, mask],
                  outputs=[self.state_0.body_q, self.state_0.body_qd, self.thrust, self.bad_step, self.bad_code],
                  device=self.device)

    def read_states(self, out: wp.array | None = None) -> wp.array:
        """Vehicle states (N, 13) on the device (into ``out`` or the simulator's buffer)."""
        out = self.state_buffer if out is None else out
        wp.launch(read_state_kernel, dim=self.num_worlds,
                  inputs=[self.model.body_com, self.state_0.body_q, self.state_0.body_qd], outputs=[out],
                  device=self.device)
        return out

    def states(self) -> np.ndarray:
        """Vehicle states (N, 13) as numpy: x y z, qx qy qz qw, u v w p q r."""
        return self.read_states().numpy().copy()

    def set_commands(self, commands) -> None:
        """Thruster commands (N, T) or (T,) in [-1, 1] (clipped in the kernel)."""
        c = np.broadcast_to(np.asarray(commands, dtype=np.float32), (self.num_worlds, self.vehicle.num_thrusters))
        self.commands.assign(np.ascontiguousarray(c))

    # -- stepping --------------------------------------------------------------------------
    def _substep(self, state_in, state_out, dt: float) -> None:
        state_in.body_f.zero_()
        for e in self.effects:
            e.apply(self, state_in)
        eval_thrusters(self, state_in, dt)
        eval_dynamics(self, state_in)
        # Free bodies, no joints or contacts: Newton's semi-implicit rigid-body update alone
        # (SolverSemiImplicit.step would add only zero joint forces, on a copy of body_f).
        self.solver.integrate_bodies(self.model, state_in, state_out, dt, 0.0)

    def _step_body(self) -> None:
        dt = self.dt / self.substeps
        for _ in range(self.substeps):
            self._substep(self.state_0, self.state_1, dt)
            self.state_0, self.state_1 = self.state_1, self.state_0
        if self.substeps % 2 == 1:
            # keep state_0 the same buffer across steps, so a captured graph stays valid
            self.state_1.assign(self.state_0)
            self.state_0, self.state_1 = self.state_1, self.state_0
        wp.launch(health_kernel, dim=self.num_worlds,
                  inputs=[self.state_0.body_q, self.state_0.body_qd, self.step_counter, *self.limits],
                  outputs=[self.bad_step, self.bad_code], device=self.device)
        wp.launch(advance_counter_kernel, dim=1, inputs=[self.step_counter], device=self.device)

    def step(self, num_steps: int = 1) -> None:
        """Advance every world by ``num_steps`` control steps of ``dt``."""
        for _ in range(num_steps):
            if self.use_graph:
                if self._graph is None:
                    with wp.ScopedCapture(device=self.device) as cap:
                        self._step_body()
                    self._graph = cap.graph
                    # the capture pass does not execute on CUDA; the replay below does
                wp.capture_launch(self._graph)
            else:
                self._step_body()
            self.steps += 1
            if self.check_every and self.steps % self.check_every == 0:
                self.check()

    def unhealthy(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(worlds, first bad step, reason code) of every world flagged so far."""
        bad = self.bad_step.numpy()
        idx = np.nonzero(bad >= 0)[0]
        return idx, bad[idx], self.bad_code.numpy()[idx]

    def check(self) -> None:
        """Raise :class:`SimulationDiverged` if any world went non-finite or out of range."""
        idx, steps, codes = self.unhealthy()
        if len(idx):
            first = int(np.argmin(steps))
            w, s, c = int(idx[first]), int(steps[first]), int(codes[first])
            more = f" ({len(idx)} worlds in all: {idx[:10].tolist()}{'...' if len(idx) > 10 else ''})" \
                if len(idx) > 1 else ""
            raise SimulationDiverged(
                f"world {w} diverged at step {s} (t = {(s + 1) * self.dt:.3f} s): {_BAD_NAMES[c]}{more}; "
                f"limits: speed {self.limits[0]} m/s, rate {self.limits[1]} rad/s, distance {self.limits[2]} m",
                worlds=idx.tolist(), step=s, quantity=_BAD_NAMES[c])

    # -- wrench evaluation -----------------------------------------------------------------
    def hydro_wrench(self, nu: np.ndarray, roles=("hydrodynamic",)) -> np.ndarray:
        """The model's hydrodynamic wrench (body frame, about the COM) at body velocities ``nu`` (N, 6).

        Evaluated level, at the origin, with ``num_worlds == len(nu)``: every effect of the given
        roles, plus the steady added-mass load -C_A(nu_r) nu_r. Buoyancy, weight and thrust are
        excluded. Returns (N, 6): Fx Fy Fz [N], Mx My Mz [N m].
        """
        nu = np.asarray(nu, dtype=np.float32)
        if nu.shape != (self.num_worlds, 6):
            raise InputError(f"hydro_wrench needs ({self.num_worlds}, 6) velocities, got {nu.shape}")
        self.set_states(identity_states(self.num_worlds, nu))
        return self.wrench(roles=roles, added_mass=True).astype(np.float64)

    def wrench(self, roles=("hydrostatic", "hydrodynamic"), thrusters: bool = False, added_mass: bool = False
               ) -> np.ndarray:
        """Sum of the wrenches of the effects with the given roles at the current state:
        (N, 6) world frame, force [N] and torque about the COM [N m]. ``thrusters`` adds the
        thrust for the current commands (advancing a lag by one substep); ``added_mass`` adds
        the steady load -C_A(nu_r) nu_r. Weight and the added-mass fold are not applied."""
        state = self.state_0
        state.body_f.zero_()
        for e in self.effects:
            if e.role in roles:
                e.apply(self, state)
        if thrusters:
            eval_thrusters(self, state, self.dt / self.substeps)
        if added_mass and self.fold_added_mass:
            eval_added_mass_wrench(self, state)
        return state.body_f.numpy().copy()
