"""The Simulator: N parallel worlds of one vehicle, stepped by Newton with hydrodynamic effects.

Each substep: clear ``body_f`` -> every effect adds its wrench (world frame, about the COM)
-> thrusters -> weight and the added-mass fold -> Newton's rigid-body update. The state the
launchers read is explicit: Newton's model and states, the per-world hydrodynamic parameters
(:class:`~corl_warp.effects.params.HydroParams`), the thrusters
(:class:`~corl_warp.effects.params.ThrusterParams`) and the control (:class:`.Control`).
On CUDA the whole control step (all substeps) is captured once in a CUDA graph and replayed;
:meth:`Simulator.invalidate_graph` makes the next step capture it again. Stepped while a caller
captures a graph on the device (a whole training rollout), the step is recorded into that graph.
After each step a health kernel marks worlds whose state became non-finite or left the
physical range; :meth:`Simulator.check` turns that into :class:`SimulationDiverged`
naming the worlds and the step.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..effects.added_mass import eval_added_mass_load
from ..effects.params import HydroParams, ThrusterParams
from ..errors import InputError
from ..model import HydroModel
from ..scenes.worlds import build_worlds
from .control import Control
from .dynamics import eval_dynamics
from .health import eval_health, raise_if_diverged
from .state_io import STATE_WIDTH, eval_read_states, eval_write_states
from .thrusters import eval_thrusters

__all__ = ["Simulator", "identity_states"]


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

    Attributes (besides the arguments):
        hydro_model: the hydrodynamic model (vehicle + effects) it was built from.
        newton_model: Newton's model of the N worlds (body mass, inertia, COM, shapes).
        state_0: Newton's state now (``state_1`` is the substep scratch).
        hydro_params, thruster_params, control: the explicit parameters and inputs the kernels read.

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
        if not (np.isfinite(dt) and dt > 0) or substeps < 1 or int(substeps) != substeps or num_worlds < 1:
            raise InputError(f"dt must be > 0, substeps a whole number >= 1 and num_worlds >= 1 (got dt={dt}, "
                             f"substeps={substeps}, num_worlds={num_worlds})")
        self.hydro_model = model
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
            self.newton_model = build_worlds(self.vehicle, self.num_worlds, self.device, scene_builder)
            self.state_0 = self.newton_model.state()
            self.state_1 = self.newton_model.state()
            self.solver = newton.solvers.SolverSemiImplicit(self.newton_model, angular_damping=0.0)
            n = self.num_worlds
            self.hydro_params = HydroParams(n, self.device)
            self.thruster_params = ThrusterParams(self.vehicle, n, self.device)
            self.control = Control(n, self.vehicle.num_thrusters, self.device)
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
    @property
    def has_graph(self) -> bool:
        """Whether a captured CUDA graph of the step is in place (replayed by the next :meth:`step`)."""
        return self._graph is not None

    def invalidate_graph(self) -> None:
        """Capture the step again at the next :meth:`step`: call after replacing any device array
        the step reads (an effect's :meth:`~corl_warp.effects.Effect.set` calls it)."""
        self._graph = None

    def set_mass_properties(self, mass=None, com=None, inertia=None) -> None:
        """Per-world mass [kg] (N,), COM [m, body frame] (N, 3), inertia [kg m^2] (N, 3, 3), e.g. a payload."""
        m = self.newton_model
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
        """Write vehicle states (rows of 13, see :mod:`corl_warp.simulator.state_io`) into ``worlds``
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
        eval_write_states(self.newton_model, src, mask, self.state_0, self.control, self.bad_step, self.bad_code)

    def read_states(self, out: wp.array | None = None) -> wp.array:
        """Vehicle states (N, 13) on the device (into ``out`` or the simulator's buffer)."""
        out = self.state_buffer if out is None else out
        eval_read_states(self.newton_model, self.state_0, out)
        return out

    def states(self) -> np.ndarray:
        """Vehicle states (N, 13) as numpy: x y z, qx qy qz qw, u v w p q r."""
        return self.read_states().numpy().copy()

    def set_commands(self, commands) -> None:
        """Thruster commands (N, T) or (T,) in [-1, 1] (clipped in the kernel)."""
        c = np.broadcast_to(np.asarray(commands, dtype=np.float32), (self.num_worlds, self.vehicle.num_thrusters))
        self.control.commands.assign(np.ascontiguousarray(c))

    # -- stepping --------------------------------------------------------------------------
    def _substep(self, state_in, state_out, dt: float) -> None:
        model, params, body_f = self.newton_model, self.hydro_params, state_in.body_f
        body_f.zero_()
        for e in self.effects:
            e.apply(model, state_in, params)
        eval_thrusters(model, state_in, self.thruster_params, self.control, dt, body_f)
        eval_dynamics(model, state_in, params, self.gravity, body_f)
        # Free bodies, no joints or contacts: Newton's semi-implicit rigid-body update alone
        # (SolverSemiImplicit.step would add only zero joint forces, on a copy of body_f).
        self.solver.integrate_bodies(model, state_in, state_out, dt, 0.0)

    def _step_body(self) -> None:
        dt = self.dt / self.substeps
        for _ in range(self.substeps):
            self._substep(self.state_0, self.state_1, dt)
            self.state_0, self.state_1 = self.state_1, self.state_0
        if self.substeps % 2 == 1:
            # keep state_0 the same buffer across steps, so a captured graph stays valid
            self.state_1.assign(self.state_0)
            self.state_0, self.state_1 = self.state_1, self.state_0
        eval_health(self.state_0, self.step_counter, self.limits, self.bad_step, self.bad_code)

    def step(self, num_steps: int = 1) -> None:
        """Advance every world by ``num_steps`` control steps of ``dt``."""
        for _ in range(num_steps):
            if self.use_graph and self.device.is_capturing:
                self._step_body()  # inside a caller's capture (a training iteration's graph): recorded there
            elif self.use_graph:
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
        raise_if_diverged(*self.unhealthy(), self.dt, self.limits)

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
        model, state, params = self.newton_model, self.state_0, self.hydro_params
        state.body_f.zero_()
        for e in self.effects:
            if e.role in roles:
                e.apply(model, state, params)
        if thrusters:
            eval_thrusters(model, state, self.thruster_params, self.control, self.dt / self.substeps, state.body_f)
        if added_mass and params.fold_added_mass:
            eval_added_mass_load(state, params, state.body_f)
        return state.body_f.numpy().copy()
