"""Candidate effects as groups of weak-form columns (one group per vocabulary effect).

A group holds what the effect would add to the weak-form residual y (:mod:`.weak`) per unit of
each of its parameters, measured from ``base``: the effect's neutral value when the model
lacks it (``status="missing"``), the model's own value when it has it (``status="present"``:
are its parameters wrong?). Its contribution to y is ``offset + X @ delta`` with ``delta`` the
parameter change from ``base``.

Linear in their parameters (exact columns, ``offset = 0``): ``linear_drag`` d,
``quadratic_drag`` c, ``coupled_drag`` C, ``added_mass`` m_a (through -int phi' nu and the
C_A term), ``net_buoyancy`` delta_B, ``cob_offset`` delta_r (moment delta_r x R^T (0, 0, rho g V)),
``thruster_asymmetry`` k_rev (the reverse thrust, zero-order hold, through the model's lag).

Nonlinear (``current`` v_c, ``thruster_lag`` tau_lag): the exact contribution ``f(theta)`` is
evaluated (the current through the Simulator on the relative velocity, drag and C_A; the lag in
closed form) and fitted by variable projection against the other columns
(:func:`fit_nonlinear`); the group then carries its linearisation at the estimate,
``offset = f(theta_hat) - J (theta_hat - base)`` and ``X = J``, so that cross-validation refits
it like a linear group.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..sysid.fit import FORCING_MIN, _added_mass_regressors, _label, _wrench_regressors
from ..rotations import quat_to_matrix
from ..sysid.replay import AXES, coriolis_terms
from .weak import WeakForm, _wrench_roles, param_array, param_value

__all__ = ["VOCABULARY", "NUISANCE", "LINEAR", "NONLINEAR", "Group", "build_groups", "fit_nonlinear",
           "relative_velocity"]

#: the candidate effects the diagnosis tries (shared/spec/effects.md), in report order
VOCABULARY = ("quadratic_drag", "linear_drag", "added_mass", "current", "net_buoyancy", "cob_offset",
              "thruster_lag", "thruster_asymmetry", "coupled_drag")
#: present effects whose parameters are refitted every time, as unpenalised nuisance columns
#: (diagnosis.md, method step 2); their own verdict is their unique share at the end
NUISANCE = ("linear_drag", "quadratic_drag", "added_mass")
LINEAR = ("linear_drag", "quadratic_drag", "coupled_drag", "added_mass", "net_buoyancy", "cob_offset",
          "thruster_asymmetry")
NONLINEAR = ("current", "thruster_lag")
PARAM = {"linear_drag": "d", "quadratic_drag": "c", "coupled_drag": "C", "added_mass": "m_a", "net_buoyancy": "delta_B",
         "cob_offset": "delta_r", "thruster_asymmetry": "k_rev", "current": "v_c", "thruster_lag": "tau_lag"}
NEUTRAL = {"linear_drag": np.zeros(6), "quadratic_drag": np.zeros(6), "coupled_drag": np.zeros(126),
           "added_mass": np.zeros(6), "net_buoyancy": np.zeros(1), "cob_offset": np.zeros(3),
           "thruster_asymmetry": np.ones(1), "current": np.zeros(3), "thruster_lag": np.zeros(1)}
LAG_GRID = (0.02, 0.05, 0.1, 0.2, 0.4)  # [s] starting values tried for thruster_lag
LAG_MAX = 2.0  # [s]
CURRENT_MAX = 3.0  # [m/s] per component
TILT_MIN = 5.0  # roll/pitch RMS below this many attitude-noise levels: no tilt signal


@dataclass
class Group:
    """One candidate effect's columns (see the module docstring)."""

    effect: str
    status: str  # "missing" or "present"
    param: str
    labels: list[str]
    base: np.ndarray  # (P,) parameter values the deltas are taken from
    X: np.ndarray  # (Nw, 6, P) contribution to y per unit delta
    offset: np.ndarray | None = None  # (Nw, 6) fixed part (nonlinear groups), else None
    nonlinear: bool = False
    f: Callable | None = None  # theta (P,) -> (Nw, 6) exact contribution (nonlinear groups)
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None
    theta: np.ndarray | None = None  # the nonlinear estimate the linearisation is taken at
    notes: list[str] = field(default_factory=list)

    @property
    def size(self) -> int:
        return self.X.shape[2]

    def delta_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (P,) of the coefficients: the parameter's allowed range (e.g. drag and added mass >= 0,
        a lag >= 0) minus ``base``. Fits keep to them, so that a physically impossible value (a negative
        added mass that scales the noise away) cannot explain anything."""
        from ..effects import EFFECTS

        name = "d_pos" if self.param in ("d", "d_pos+d_neg") else self.param
        p = EFFECTS[self.effect].param(name)
        return np.full(self.size, p.lo) - self.base, np.full(self.size, p.hi) - self.base

    def values(self, delta: np.ndarray) -> np.ndarray:
        """Parameter values (P,) for coefficients ``delta``."""
        return self.base + np.asarray(delta).reshape(-1)

    def linearise(self, theta: np.ndarray, step: np.ndarray | None = None) -> None:
        """Set ``X``/``offset`` to the linearisation of ``f`` at ``theta``."""
        theta = np.asarray(theta, dtype=np.float64)
        step = np.maximum(1e-3, 1e-2 * np.abs(theta)) if step is None else step
        f0 = self.f(theta)
        J = np.empty(f0.shape + (len(theta),))
        for k in range(len(theta)):
            th = theta.copy()
            h = step[k] if th[k] + step[k] <= self.hi[k] else -step[k]
            th[k] += h
            J[..., k] = (self.f(th) - f0) / h
        self.X = J
        self.offset = f0 - J @ (theta - self.base)
        self.theta = theta


def relative_velocity(model, states: np.ndarray, R: np.ndarray, v_c=None) -> np.ndarray:
    """(n, 6) nu_r = (v - R^T v_c, w) for the model's current (or ``v_c``)."""
    nu_r = states[:, 7:13].copy()
    if v_c is None and model.has("current"):
        v_c = param_array(model, "current", "v_c", np.zeros(3))
    if v_c is not None:
        nu_r[:, :3] -= np.einsum("nji,j->ni", R, np.asarray(v_c, dtype=np.float64))
    return nu_r


def _labels(effect: str, param: str, shape: tuple) -> list[str]:
    return [_label(effect, param, idx, shape) for idx in (np.ndindex(*shape) if shape else [()])]


def build_groups(wf: WeakForm, model, states: np.ndarray | None = None, effects=VOCABULARY, device=None,
                 sigma_att: float = 0.0) -> dict[str, Group]:
    """Groups of every effect in ``effects`` for ``model`` on ``states`` (default: the measured ones).
    ``sigma_att`` [rad]: the attitude noise, below :data:`TILT_MIN` times which the roll/pitch is no signal."""
    states = wf.states if states is None else states
    R = wf.R if states is wf.states else quat_to_matrix(states[:, 3:7])
    nu = states[:, 7:13]
    nu_r = relative_velocity(model, states, R)
    vehicle = model.vehicle
    tau_lag = param_value(model, "thruster_lag", "tau_lag", 0.0)
    k_rev = param_value(model, "thruster_asymmetry", "k_rev", 1.0)
    out: dict[str, Group] = {}
    for eff in effects:
        present = model.has(eff)
        status = "present" if present else "missing"
        par = PARAM[eff]
        if eff == "linear_drag" and present:
            e = model.effect(eff)
            if not np.array_equal(e.values["d_pos"], e.values["d_neg"]):
                par = "d_pos+d_neg"
        if present:
            if par == "d_pos+d_neg":
                base = np.concatenate([param_array(model, eff, "d_pos", np.zeros(6)),
                                       param_array(model, eff, "d_neg", np.zeros(6))])
            elif eff == "linear_drag":
                base = param_array(model, eff, "d_pos", np.zeros(6))
            else:
                base = param_array(model, eff, par, NEUTRAL[eff]).reshape(-1)
        else:
            base = NEUTRAL[eff].copy()
        if eff in ("linear_drag", "quadratic_drag", "coupled_drag", "net_buoyancy"):
            if par == "d_pos+d_neg":
                reg = np.concatenate([_wrench_regressors(eff, "d_pos", nu_r, R),
                                      _wrench_regressors(eff, "d_neg", nu_r, R)], axis=1)
                labels = _labels(eff, "d_pos", (6,)) + _labels(eff, "d_neg", (6,))
            else:
                reg = _wrench_regressors(eff, par, nu_r, R)  # (n, P, 6)
                shape = {"coupled_drag": (6, 21), "net_buoyancy": ()}.get(eff, (6,))
                labels = _labels(eff, par, shape)
            X = wf.integrate(np.ascontiguousarray(reg.transpose(0, 2, 1)))
            out[eff] = Group(eff, status, par, labels, base, X)
        elif eff == "added_mass":
            am = _added_mass_regressors(nu, nu_r)  # (n, 6 m, 6 axes): C_A(e_m) nu_r
            X = -wf.integrate(np.ascontiguousarray(am.transpose(0, 2, 1)))
            X += wf.integrate_d(np.einsum("nm,mk->nkm", nu, np.eye(6)))
            g = Group(eff, status, par, _labels(eff, par, (6,)), base, X)
            ratio = forcing_ratio(wf, model, states, device)
            weak = [m for m in range(6) if ratio[m] < FORCING_MIN]
            if weak:  # no known force on the axis: only drag / mass is observable there
                g.X[:, :, weak] = 0.0
                g.notes.append("no known force excites " + ", ".join(f"{AXES[m]} (forcing/inertia {ratio[m]:.2g})"
                                                                     for m in weak)
                               + ": added mass there is confounded with the drag (only drag / mass is observable, "
                                 "e.g. coast-down data) and is not fitted")
                if len(weak) == 6:
                    g.notes[-1] = "not identifiable: " + g.notes[-1]
            out[eff] = g
        elif eff == "cob_offset":
            up = R[:, 2, :]  # R^T e_z
            lift = vehicle.water_density * vehicle.gravity * vehicle.volume
            reg = np.zeros((len(states), 6, 3))
            for k in range(3):
                ek = np.zeros(3)
                ek[k] = 1.0
                reg[:, 3:, k] = lift * np.cross(ek, up)
            g = Group(eff, status, par, _labels(eff, par, (3,)), base, wf.integrate(reg))
            tilt = float(np.sqrt(np.mean(np.sum(up[:, :2] ** 2, axis=1))))
            if tilt < TILT_MIN * sigma_att * np.sqrt(2.0):
                g.X[:, :, 2] = 0.0  # delta_r_z x up vanishes when level: its column would be attitude noise
                g.notes.append(f"no roll or pitch beyond the attitude noise (tilt RMS {tilt:.2g} rad): the vertical "
                               f"COB offset is not observable and is not fitted")
            out[eff] = g
        elif eff == "thruster_asymmetry":
            col = wf.integrate_thrust(vehicle, wf.thrust_nodes(vehicle, tau_lag, 1.0, part="rev"))
            g = Group(eff, status, par, _labels(eff, par, ()), base, col[:, :, None])
            if not np.any(wf.cmd < -vehicle.thruster_dead_band.min()):
                g.notes.append("no reverse commands: the reverse-thrust factor is not observable")
            out[eff] = g
        elif eff == "thruster_lag":
            nodes0 = wf.integrate_thrust(vehicle, wf.thrust_nodes(vehicle, tau_lag, k_rev))

            def f_lag(theta, _n0=nodes0):
                return wf.integrate_thrust(vehicle, wf.thrust_nodes(vehicle, float(theta[0]), k_rev)) - _n0

            g = Group(eff, status, par, _labels(eff, par, ()), base, np.zeros((wf.num_windows, 6, 1)),
                      nonlinear=True, f=f_lag, lo=np.zeros(1), hi=np.full(1, LAG_MAX))
            out[eff] = g
        elif eff == "current":
            out[eff] = _current_group(wf, model, states, R, status, base, device)
    return out


def forcing_ratio(wf: WeakForm, model, states: np.ndarray, device=None) -> np.ndarray:
    """(6,) per axis: norm of the known forcing (thrust, hydrostatics and weight) over the norm of the
    inertia term int phi' M nu. Near 0, the data are unforced on that axis (coast-down): the mass scale is
    confounded with the drag, and refitting the added mass would only scale the noise away."""
    from ..sysid.replay import mass_matrix

    vehicle = model.vehicle
    sim = wf.simulator(model, device)
    R = wf.R if states is wf.states else quat_to_matrix(states[:, 3:7])
    static = _wrench_roles(sim, states, ("hydrostatic",))
    static[:, :3] += -vehicle.mass * vehicle.gravity * R[:, 2, :]
    tau_lag = param_value(model, "thruster_lag", "tau_lag", 0.0)
    k_rev = param_value(model, "thruster_asymmetry", "k_rev", 1.0)
    known = wf.integrate(static) + wf.integrate_thrust(vehicle, wf.thrust_nodes(vehicle, tau_lag, k_rev))
    m_a = param_array(model, "added_mass", "m_a", np.zeros(6)) if model.has("added_mass") else None
    inertia = wf.integrate_d(states[:, 7:13] @ mass_matrix(vehicle, m_a).T)
    return np.linalg.norm(known, axis=0) / np.maximum(np.linalg.norm(inertia, axis=0), 1e-300)


def _current_group(wf: WeakForm, model, states, R, status, base, device) -> Group:
    """The current: drag and C_A on nu_r = (v - R^T v_c, w); exact through the Simulator."""
    sim = wf.simulator(model, device)
    vehicle = model.vehicle
    m_a = param_array(model, "added_mass", "m_a", np.zeros(6)) if model.has("added_mass") else None
    nu = states[:, 7:13]
    has_drag = any(e.role == "hydrodynamic" for e in model.effects)

    def contribution(v_c):
        sim.hydro_params.set_current(v_c)
        try:
            hydro = _wrench_roles(sim, states, ("hydrodynamic",)) if has_drag else 0.0
        finally:
            sim.hydro_params.set_current(param_array(model, "current", "v_c", np.zeros(3)))
        return hydro - coriolis_terms(vehicle, nu, R, m_a, v_c)

    ref = contribution(base)

    def f_current(theta):
        return wf.integrate(contribution(theta) - ref)

    g = Group("current", status, "v_c", _labels("current", "v_c", (3,)), base, np.zeros((wf.num_windows, 6, 3)),
              nonlinear=True, f=f_current, lo=np.full(3, -CURRENT_MAX), hi=np.full(3, CURRENT_MAX))
    if not has_drag and m_a is None:
        g.notes.append("the model has no drag or added mass for a current to act on")
    return g


# --------------------------------------------------------------------------- nonlinear fits

def _project_out(A: np.ndarray):
    """A function z -> z minus its least-squares projection on the columns of A."""
    if A.shape[1] == 0:
        return lambda z: z
    Q, Rr = np.linalg.qr(A)
    keep = np.abs(np.diag(Rr)) > 1e-10 * max(np.abs(np.diag(Rr)).max(), 1e-300)
    Q = Q[:, keep]
    return lambda z: z - Q @ (Q.T @ z)


def fit_nonlinear(group: Group, target: np.ndarray, others: np.ndarray, weights: np.ndarray, max_nfev: int = 40
                  ) -> tuple[np.ndarray, float]:
    """Fit a nonlinear group's parameters to ``target`` (Nw, 6) by variable projection: the other
    columns ``others`` (Nw, 6, Q) are solved for at every step. ``weights`` (6,) per axis.
    Linearises the group at the estimate; returns (theta, weighted residual energy)."""
    from scipy.optimize import least_squares

    w = np.asarray(weights)[None, :]
    A = (others * w[..., None]).reshape(-1, others.shape[2]) if others.size else np.zeros((target.size, 0))
    proj = _project_out(A)
    zt = (target * w).reshape(-1)

    def res(theta):
        return proj(zt - (group.f(theta) * w).reshape(-1))

    if group.effect == "thruster_lag":
        starts = [np.array([s]) for s in LAG_GRID]
        energies = [float(np.sum(res(s) ** 2)) for s in starts]
        start = starts[int(np.argmin(energies))]
        scale = np.array([0.05])
    else:
        start = group.base.copy()
        scale = np.full(len(start), 0.05)
    start = np.clip(start, group.lo + 1e-6, group.hi - 1e-6)
    sol = least_squares(res, start, bounds=(group.lo, group.hi), x_scale=scale, diff_step=1e-3, max_nfev=max_nfev,
                        xtol=1e-6, ftol=1e-8)
    group.linearise(sol.x, step=np.maximum(1e-3, 1e-2 * np.abs(sol.x)))
    return sol.x, float(np.sum(sol.fun ** 2))
