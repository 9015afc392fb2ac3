"""Candidate effects as groups of weak-form columns (one group per vocabulary effect).

A group holds what the effect would add to the weak-form residual y (:mod:`corl_warp.sysid.weakform`) per unit of
each of its parameters, measured from ``base``: the effect's neutral value when the model
lacks it (``status="missing"``), the model's own value when it has it (``status="present"``:
are its parameters wrong?). Its contribution to y is ``offset + X @ delta`` with ``delta`` the
parameter change from ``base``.

Linear in their parameters (exact columns, ``offset = 0``; :data:`~corl_warp.sysid.regressors.LINEAR_EFFECTS`,
columns from :meth:`~corl_warp.sysid.weakform.WeakForm.linear_columns`): ``linear_drag`` d,
``quadratic_drag`` c, ``coupled_drag`` C, ``added_mass`` m_a (through -int phi' nu and the
C_A term), ``net_buoyancy`` delta_B, ``cob_offset`` delta_r (moment delta_r x R^T (0, 0, rho g V)),
``thruster_asymmetry`` k_rev (the reverse thrust, zero-order hold, through the model's lag),
``thruster_gain`` gain (one column per thruster: its nominal thrust, the same way).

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

from ..sysid.fit import FORCING_MIN
from ..sysid.regressors import FIT_SPECS, param_array, param_labels, thruster_gains, value_key
from ..sysid.replay import AXES, coriolis_terms, mass_matrix
from ..sysid.weakform import WeakForm

__all__ = ["VOCABULARY", "NUISANCE", "COMMON_MODE", "Group", "build_groups", "common_mode_gain", "forcing_ratio",
           "fit_nonlinear"]

#: the candidate effects the diagnosis tries (docs/spec/effects.md), in report order
VOCABULARY = ("quadratic_drag", "linear_drag", "added_mass", "current", "net_buoyancy", "cob_offset",
              "thruster_lag", "thruster_asymmetry", "thruster_gain", "coupled_drag", "polynomial_drag")
#: present effects whose parameters are refitted every time, as unpenalised nuisance columns
#: (docs/diagnosis.md, "How it decides"); their own verdict is their unique share at the end
NUISANCE = ("linear_drag", "quadratic_drag", "added_mass")
LAG_GRID = (0.02, 0.05, 0.1, 0.2, 0.4)  # [s] starting values tried for thruster_lag
LAG_MAX = 2.0  # [s]
CURRENT_MAX = 3.0  # [m/s] per component
COMMON_MODE = 1.0  # thruster gains whose spread is below this times their mean departure: a common scale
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
    #: coefficients (P,) -> None, or the reason why the estimate is a proxy the selection must not take
    check: Callable | None = None
    #: (Nw, 6, P) all the columns of a group whose columns are chosen one by one (``thruster_gain``: the
    #: thrusters), ``X`` then holds the chosen ones (the others zero); None: every column always
    X_all: np.ndarray | None = None

    @property
    def size(self) -> int:
        return self.X.shape[2]

    @property
    def param_key(self) -> str:
        """The parameter whose range and shape the coefficients have (``d_pos`` for linear drag)."""
        return value_key(self.effect, "d" if self.param == "d_pos+d_neg" else self.param)

    def delta_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (P,) of the coefficients: the parameter's allowed range (e.g. drag and added mass >= 0,
        a lag >= 0) minus ``base``. Fits keep to them, so that a physically impossible value (a negative
        added mass that scales the noise away) cannot explain anything."""
        from ..effects import EFFECTS

        p = EFFECTS[self.effect].param(self.param_key)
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


def build_groups(wf: WeakForm, model, states: np.ndarray | None = None, effects=VOCABULARY, device=None,
                 sigma_att: float = 0.0) -> dict[str, Group]:
    """Groups of every effect in ``effects`` for ``model`` on ``states`` (default: the measured ones).
    ``sigma_att`` [rad]: the attitude noise, below :data:`TILT_MIN` times which the roll/pitch is no signal."""
    states = wf.states if states is None else states
    motion = wf.motion(model, states)
    R = motion.R
    vehicle = model.vehicle
    tau_lag = float(param_array(model, "thruster_lag", "tau_lag"))
    k_rev = float(param_array(model, "thruster_asymmetry", "k_rev"))
    out: dict[str, Group] = {}
    for eff in effects:
        spec = FIT_SPECS[eff]
        present = model.has(eff)
        status = "present" if present else "missing"
        par = spec.params[0]
        if eff == "linear_drag" and present:
            e = model.effect(eff)
            if not np.array_equal(e.values["d_pos"], e.values["d_neg"]):
                par = "d_pos+d_neg"
        pars = ("d_pos", "d_neg") if par == "d_pos+d_neg" else (par,)
        base = np.concatenate([param_array(model, eff, p).reshape(-1) for p in pars])
        if spec.linear:
            X = np.concatenate([wf.linear_columns(model, eff, p, motion) for p in pars], axis=2)
            labels = [lab for p in pars for lab in param_labels(eff, p, vehicle=vehicle)]
            g = out[eff] = Group(eff, status, par, labels, base, X)
        if eff == "added_mass":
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
        elif eff == "polynomial_drag":
            e = model.effect(eff)
            mask = np.asarray(e.values["mask"][0] if e is not None else np.zeros(g.size), dtype=bool).reshape(-1)
            g.X[:, :, ~mask] = 0.0  # only the selected terms are candidates
            if not mask.any():
                g.notes.append("no terms selected: polynomial_drag is proposed, with its terms, by the 'unexplained' "
                               "part of a report and added with --add polynomial_drag")
        elif eff == "cob_offset":
            up = R[:, 2, :]  # R^T e_z
            tilt = float(np.sqrt(np.mean(np.sum(up[:, :2] ** 2, axis=1))))
            if tilt < TILT_MIN * sigma_att * np.sqrt(2.0):
                g.X[:, :, 2] = 0.0  # delta_r_z x up vanishes when level: its column would be attitude noise
                g.notes.append(f"no roll or pitch beyond the attitude noise (tilt RMS {tilt:.2g} rad): the vertical "
                               f"COB offset is not observable and is not fitted")
        elif eff == "thruster_asymmetry":
            if not np.any(wf.cmd < -vehicle.thruster_dead_band.min()):
                g.notes.append("no reverse commands: the reverse-thrust factor is not observable")
        elif eff == "thruster_gain":
            g.check = common_mode_gain
            g.X_all = g.X  # the thrusters are chosen one by one (select.choose_columns)
            idle = [j for j in range(vehicle.num_thrusters) if not np.any(np.abs(wf.cmd[:, j]) >
                                                                           vehicle.thruster_dead_band[j])]
            if idle:
                g.notes.append("thruster(s) " + ", ".join(map(str, idle)) + " never commanded outside the dead band: "
                               "their gain is not observable")
        elif eff == "thruster_lag":
            gain = thruster_gains(model)
            nodes0 = wf.integrate_thrust(vehicle, wf.thrust_nodes(vehicle, tau_lag, k_rev, gain))

            def f_lag(theta, _n0=nodes0):
                return wf.integrate_thrust(vehicle, wf.thrust_nodes(vehicle, float(theta[0]), k_rev, gain)) - _n0

            g = Group(eff, status, par, param_labels(eff, par), base, np.zeros((wf.num_windows, 6, 1)),
                      nonlinear=True, f=f_lag, lo=np.zeros(1), hi=np.full(1, LAG_MAX))
            out[eff] = g
        elif eff == "current":
            out[eff] = _current_group(wf, model, states, R, status, base, device)
    return out


def common_mode_gain(delta: np.ndarray) -> str | None:
    """Why a ``thruster_gain`` estimate (departures ``delta`` (T,) from the base gains) is not taken:
    when every thruster departs alike (the spread of the departures below :data:`COMMON_MODE` times their
    mean), the gains scale all the thrust together, which a missing lag, drag or inertia scale also does
    (a proxy: the diagnosis does not name thrusters it cannot tell apart). None: a thruster-specific pattern."""
    delta = np.asarray(delta, dtype=np.float64).reshape(-1)
    mean = float(np.mean(delta))
    if abs(mean) > 1e-12 and float(np.std(delta)) < COMMON_MODE * abs(mean):
        return (f"every thruster's gain departs alike (mean {1 + mean:.3g}, spread {np.std(delta):.2g}): a common "
                f"thrust scale, which a thruster lag, the drag or the inertia also explain; not claimed")
    return None


def forcing_ratio(wf: WeakForm, model, states: np.ndarray, device=None) -> np.ndarray:
    """(6,) per axis: norm of the known forcing (thrust, hydrostatics and weight) over the norm of the
    inertia term int phi' M nu. Near 0, the data are unforced on that axis (coast-down): the mass scale is
    confounded with the drag, and refitting the added mass would only scale the noise away."""
    static = wf.state_wrench(model, states, device, roles=("hydrostatic",))  # and the weight
    known = wf.integrate(static) + wf.model_thrust(model)
    inertia = wf.integrate_d(states[:, 7:13] @ mass_matrix(model.vehicle, param_array(model, "added_mass")).T)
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
            hydro = wf.state_wrench(model, states, device, ("hydrodynamic",), weight=False) if has_drag else 0.0
        finally:
            sim.hydro_params.set_current(param_array(model, "current", "v_c", np.zeros(3)))
        return hydro - coriolis_terms(vehicle, nu, R, m_a, v_c)

    ref = contribution(base)

    def f_current(theta):
        return wf.integrate(contribution(theta) - ref)

    g = Group("current", status, "v_c", param_labels("current", "v_c"), base, np.zeros((wf.num_windows, 6, 3)),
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
