"""The weak-form and regressor core (corl_warp.sysid.weakform, .regressors, .lag) against independent references.

- the quadrature: Gauss-Legendre and the test-function weights against exact polynomial integrals
  (numpy.polynomial);
- the weak-form integrals of analytic trajectories (a damped oscillation, a coast-down, a lagged thrust
  step) against their closed forms integrated by scipy.integrate.quad;
- every regressor times known coefficients against the effect's Warp kernel through the Simulator, at
  random states;
- the fitting metadata: one table, neutral defaults that add nothing.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial import Polynomial
from scipy.integrate import quad

import reference as ref
from corl_warp import Simulator, model_from_effects
from corl_warp.simulator import identity_states
from corl_warp.effects.fitting import Motion
from corl_warp.sysid.lag import lag_states, lag_within
from corl_warp.sysid.regressors import (FIT_SPECS, LINEAR_EFFECTS, NONLINEAR_EFFECTS, effect_regressors, motion_at,
                                        param_array)
from corl_warp.rotations import quat_to_matrix
from corl_warp.sysid.replay import Trial
from corl_warp.sysid.weakform import (GL_NODES, GL_POINTS, GL_WEIGHTS, WeakForm, node_weights, product_weights,
                                      weak_windows, window_function)

EXACT_TOL = 1e-12  # relative: rules that are exact for the integrand, in float64
INTERP_TOL = 1e-5  # relative to the largest integral: linear interpolation of smooth rows 1 ms apart
FLOAT32_TOL = 2e-4  # relative to the largest |component|: float32 kernels vs float64 numpy
QUAD = dict(epsabs=1e-13, epsrel=1e-12, limit=200)
N = 64


def _phi_poly(ta: float, tb: float) -> Polynomial:
    s = Polynomial([-(ta + tb) / (tb - ta), 2.0 / (tb - ta)])
    return (1 - s ** 2) ** 2


def _still_trial(t: np.ndarray, cmd: np.ndarray, nu: np.ndarray | None = None) -> Trial:
    states = np.zeros((len(t), 13))
    states[:, 6] = 1.0
    if nu is not None:
        states[:, 7:13] = nu
    return Trial("analytic", "0", t, states, cmd, np.arange(len(t)) + 1)


# --------------------------------------------------------------------------- quadrature

def test_gauss_legendre_is_exact_up_to_degree_2n_minus_1():
    assert len(GL_NODES) == len(GL_WEIGHTS) == GL_POINTS
    for k in range(2 * GL_POINTS):
        exact = (1 - (-1) ** (k + 1)) / (k + 1)  # int_-1^1 x^k dx
        assert abs(np.sum(GL_WEIGHTS * GL_NODES ** k) - exact) <= EXACT_TOL, k
    k = 2 * GL_POINTS  # the first degree it misses
    assert abs(np.sum(GL_WEIGHTS * GL_NODES ** k) - 2 / (k + 1)) > 1e-6


def test_window_function_vanishes_with_its_derivative_at_the_ends():
    ta, tb = 0.4, 1.9
    t = np.array([ta - 0.1, ta, 0.5 * (ta + tb), tb, tb + 0.1])
    phi, dphi = window_function(t, ta, tb)
    np.testing.assert_allclose(phi, [0, 0, 1, 0, 0], atol=EXACT_TOL)
    np.testing.assert_allclose(dphi, [0, 0, 0, 0, 0], atol=EXACT_TOL)
    tt = np.linspace(ta, tb, 37)
    p = _phi_poly(ta, tb)
    np.testing.assert_allclose(window_function(tt, ta, tb)[0], p(tt), atol=EXACT_TOL)
    np.testing.assert_allclose(window_function(tt, ta, tb)[1], p.deriv()(tt), atol=1e-11)


def test_node_weights_integrate_phi_times_a_quintic_exactly(rng):
    """phi (degree 4) times a polynomial of degree 5 is degree 9: exact on irregular intervals."""
    t = np.sort(np.r_[0.3, rng.uniform(0.3, 1.4, 9), 1.4])
    p = Polynomial(rng.normal(size=6))
    g, gd, offsets = node_weights(t)
    f = p(t[:-1, None] + offsets)
    phi = _phi_poly(t[0], t[-1])
    want = (phi * p).integ()
    want_d = (phi.deriv() * p).integ()
    np.testing.assert_allclose(np.sum(g * f), want(t[-1]) - want(t[0]), rtol=EXACT_TOL, atol=EXACT_TOL)
    np.testing.assert_allclose(np.sum(gd * f), want_d(t[-1]) - want_d(t[0]), rtol=EXACT_TOL, atol=EXACT_TOL)


def test_product_weights_are_exact_for_piecewise_linear_rows(rng):
    t = np.sort(np.r_[0.0, rng.uniform(0.0, 1.0, 12), 1.0])
    f = rng.normal(size=len(t))
    phi = _phi_poly(t[0], t[-1])
    want = want_d = 0.0
    for k in range(len(t) - 1):  # the linear interpolant on each interval, times phi, exactly
        slope = (f[k + 1] - f[k]) / (t[k + 1] - t[k])
        seg = Polynomial([f[k] - slope * t[k], slope])
        a, b = (phi * seg).integ(), (phi.deriv() * seg).integ()
        want += a(t[k + 1]) - a(t[k])
        want_d += b(t[k + 1]) - b(t[k])
    pw, dpw = product_weights(t)
    np.testing.assert_allclose(pw @ f, want, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(dpw @ f, want_d, rtol=1e-10, atol=1e-12)
    # a constant: int phi dt = 16/15 of the half-width; int phi' dt = 0
    np.testing.assert_allclose(pw.sum(), 16 / 15 * 0.5 * (t[-1] - t[0]), rtol=EXACT_TOL)
    assert abs(dpw.sum()) <= EXACT_TOL


def test_windows_cover_the_trial_with_half_overlap():
    t = 0.02 * np.arange(301)  # 6 s
    w = weak_windows(t, 1.0)
    assert len(w) == 11
    starts = np.array([t[a] for a, _ in w])
    np.testing.assert_allclose(np.diff(starts), 0.5, atol=1e-9)
    assert all(abs(t[b] - t[a] - 1.0) < 1e-9 for a, b in w)


# --------------------------------------------------------------------------- analytic trajectories

def test_weak_integrals_of_a_damped_oscillation():
    """u = exp(-a t) sin(w t): int phi u dt and int phi' u dt = -int phi u' dt (u' analytic) per window."""
    a, w = 0.8, 2 * np.pi * 0.7
    t = 0.001 * np.arange(3001)
    u = np.exp(-a * t) * np.sin(w * t)
    nu = np.zeros((len(t), 6))
    nu[:, 0] = u
    wf = WeakForm([_still_trial(t, np.zeros((len(t), 6)), nu)], 1.0)

    def du(x):
        return np.exp(-a * x) * (w * np.cos(w * x) - a * np.sin(w * x))

    want, want_d = [], []
    for ta, tb in zip(wf.win.t0, wf.win.t1):
        phi = _phi_poly(ta, tb)
        want.append(quad(lambda x: phi(x) * np.exp(-a * x) * np.sin(w * x), ta, tb, **QUAD)[0])
        want_d.append(-quad(lambda x: phi(x) * du(x), ta, tb, **QUAD)[0])
    want, want_d = np.array(want), np.array(want_d)
    got, got_d = wf.integrate(nu)[:, 0], wf.integrate_d(nu)[:, 0]
    np.testing.assert_allclose(got, want, rtol=0, atol=INTERP_TOL * np.abs(want).max())
    np.testing.assert_allclose(got_d, want_d, rtol=0, atol=INTERP_TOL * np.abs(want_d).max())
    np.testing.assert_allclose(wf.phi_int, 16 / 15 * 0.5, rtol=1e-9)  # int phi dt of a 1 s window


def test_coast_down_residual_and_columns_match_the_closed_form(vehicle):
    """Level surge coast-down (m + m_a) u' = -d u, u = u0 exp(-lam t): the true model leaves no residual, a
    model without the drag leaves -d int phi u, and the drag and added-mass columns are the closed forms."""
    d, m_a, u0 = 20.0, 8.0, 0.8
    lam = d / (vehicle.mass + m_a)
    t = 0.01 * np.arange(601)
    nu = np.zeros((len(t), 6))
    nu[:, 0] = u0 * np.exp(-lam * t)
    wf = WeakForm([_still_trial(t, np.zeros((len(t), vehicle.num_thrusters)), nu)], 1.0)
    base = ["buoyancy", ("added_mass", {"m_a": [m_a, 0, 0, 0, 0, 0]})]
    truth = model_from_effects([*base, ("linear_drag", {"d": [d] * 6})])
    int_u = np.array([quad(lambda x: _phi_poly(ta, tb)(x) * u0 * np.exp(-lam * x), ta, tb, **QUAD)[0]
                      for ta, tb in zip(wf.win.t0, wf.win.t1)])
    scale = d * np.abs(int_u).max()

    y = wf.residual(truth)
    assert np.abs(y[:, 0]).max() <= 1e-4 * scale
    no_drag = model_from_effects(base)
    np.testing.assert_allclose(wf.residual(no_drag)[:, 0], -d * int_u, rtol=0, atol=1e-4 * scale)
    drag_col = wf.linear_columns(truth, "linear_drag", "d")  # (Nw, 6, 6)
    np.testing.assert_allclose(drag_col[:, 0, 0], -int_u, rtol=0, atol=INTERP_TOL * np.abs(int_u).max())
    assert np.abs(drag_col[:, 1:, 0]).max() == 0.0 and np.abs(drag_col[:, 0, 1:]).max() == 0.0
    # added mass: int phi' u dt = -int phi u' dt = lam int phi u dt (C_A vanishes without rotation)
    am_col = wf.linear_columns(truth, "added_mass", "m_a")
    np.testing.assert_allclose(am_col[:, 0, 0], lam * int_u, rtol=0, atol=INTERP_TOL * lam * np.abs(int_u).max())
    # the residual is linear in the coefficients with exactly these columns
    lighter = model_from_effects(["buoyancy", ("added_mass", {"m_a": [m_a - 3.0, 0, 0, 0, 0, 0]}),
                                  ("linear_drag", {"d": [d - 5.0] * 6})])
    np.testing.assert_allclose(wf.residual(lighter) - drag_col[:, :, 0] * 5.0 - am_col[:, :, 0] * 3.0,
                               y, rtol=0, atol=1e-4 * scale)


def test_lagged_thrust_step_matches_the_closed_form(vehicle):
    """Commands step at t_s (held between rows 0.05 s apart); with a lag tau the thrust is
    T1 (1 - exp(-t / tau)) before and T2 + (T(t_s) - T2) exp(-(t - t_s) / tau) after. The weak-form thrust
    integral and the reverse-factor column against quad of the closed form."""
    tau, k_rev, t_s = 0.15, 0.7, 1.2
    t = 0.05 * np.arange(61)
    T = vehicle.num_thrusters
    c1 = np.linspace(0.3, 0.9, T) * np.where(np.arange(T) % 2, 1, -1)
    c2 = -0.8 * c1
    cmd = np.where((t < t_s - 1e-9)[:, None], c1, c2)
    wf = WeakForm([_still_trial(t, cmd)], 1.0)
    A = vehicle.allocation_matrix()

    def curve(c, kr):
        return ref.thrust_curve(c, vehicle.thruster_dead_band, vehicle.thruster_max_fwd, kr * vehicle.thruster_max_rev,
                                vehicle.thruster_exponent)

    def closed(x, kr):
        T1, T2 = curve(c1, kr), curve(c2, kr)
        if x < t_s:
            return T1 * (1 - np.exp(-x / tau))
        Ts = T1 * (1 - np.exp(-t_s / tau))
        return T2 + (Ts - T2) * np.exp(-(x - t_s) / tau)

    def weak(kr):
        out = np.zeros((wf.num_windows, 6))
        for k, (ta, tb) in enumerate(zip(wf.win.t0, wf.win.t1)):
            phi = _phi_poly(ta, tb)
            for j in range(6):
                pts = [t_s] if ta < t_s < tb else None
                out[k, j] = quad(lambda x: phi(x) * (A[j] @ closed(x, kr)), ta, tb, points=pts, **QUAD)[0]
        return out

    want = weak(k_rev)
    got = wf.integrate_thrust(vehicle, wf.thrust_nodes(vehicle, tau, k_rev))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-8 * np.abs(want).max())
    model = model_from_effects([("thruster_lag", {"tau_lag": tau}), ("thruster_asymmetry", {"k_rev": k_rev})])
    np.testing.assert_allclose(wf.model_thrust(model), want, rtol=0, atol=1e-8 * np.abs(want).max())
    col = wf.linear_columns(model, "thruster_asymmetry", "k_rev")[:, :, 0]  # d thrust integral / d k_rev
    np.testing.assert_allclose(col, weak(1.0) - weak(0.0), rtol=0, atol=1e-8 * np.abs(want).max())


def test_lag_states_is_the_exact_filter(rng):
    t = np.cumsum(rng.uniform(0.01, 0.08, 30))
    target = rng.normal(size=(30, 3))
    tau = 0.1
    got = lag_states(t, target, tau)
    want = np.zeros_like(target)
    for k in range(1, len(t)):  # dT/dt = (target - T) / tau over each interval, from the closed form
        want[k] = target[k - 1] + (want[k - 1] - target[k - 1]) * np.exp(-(t[k] - t[k - 1]) / tau)
    np.testing.assert_allclose(got, want, atol=1e-12)
    np.testing.assert_allclose(lag_states(t, target, 0.0)[1:], target[:-1])
    off = np.diff(t)[:, None] * np.array([[0.0, 0.5, 1.0]])
    inside = lag_within(target[:-1], got[:-1], off, tau)
    np.testing.assert_allclose(inside[:, 0], got[:-1], atol=1e-12)  # starts at the state ...
    np.testing.assert_allclose(inside[:, 2], got[1:], atol=1e-12)  # ... and ends at the next row's


# --------------------------------------------------------------------------- regressors vs kernels

def _random_states(rng, n=N):
    s = identity_states(n).astype(np.float64)
    s[:, 0:3] = rng.uniform(-3, 3, size=(n, 3))
    s[:, 3:7] = ref.random_quats(rng, n)
    s[:, 7:10] = rng.uniform(-1.5, 1.5, size=(n, 3))
    s[:, 10:13] = rng.uniform(-2.0, 2.0, size=(n, 3))
    return s


def _body_wrench(model, states, commands=None, roles=("hydrostatic", "hydrodynamic")):
    sim = Simulator(model, num_worlds=len(states), device="cpu", check_every=0)
    sim.set_states(states.astype(np.float32))
    if commands is not None:
        sim.set_commands(commands)
    w = sim.wrench(roles=roles, thrusters=commands is not None).astype(np.float64)
    R = quat_to_matrix(states[:, 3:7])
    return np.concatenate([np.einsum("nji,nj->ni", R, w[:, :3]), np.einsum("nji,nj->ni", R, w[:, 3:])], axis=1)


def _close(got, want):
    np.testing.assert_allclose(got, want, rtol=0, atol=FLOAT32_TOL * max(1.0, np.abs(want).max()))


@pytest.mark.parametrize("effect,values", [
    ("linear_drag", {"d_pos": [20.0, 35.0, 65.0, 1.5, 3.0, 2.5], "d_neg": [25.0, 30.0, 60.0, 2.0, 2.5, 3.0]}),
    ("quadratic_drag", {"c": [40.0, 70.0, 140.0, 1.0, 2.5, 3.0]}),
    ("coupled_drag", {"C": "random"}),
    ("net_buoyancy", {"delta_B": 3.0}),
    ("cob_offset", {"delta_r": [0.004, -0.002, 0.003]}),
])
def test_wrench_regressors_times_coefficients_are_the_kernel_wrench(effect, values, rng):
    if values.get("C") == "random":
        values = {"C": rng.normal(scale=5.0, size=(6, 21)).tolist()}
    states = _random_states(rng)
    model = model_from_effects([(effect, values), ("current", {"v_c": [0.3, -0.2, 0.1]})])  # drag sees nu_r
    motion = motion_at(model, states)
    want = _body_wrench(model, states)
    got = sum(np.einsum("npk,p->nk", effect_regressors(effect, par, motion), np.ravel(v))
              for par, v in values.items())
    _close(got, want)


def test_added_mass_regressors_are_the_steady_munk_load(rng):
    m_a = np.array([8.0, 15.0, 25.0, 0.2, 0.5, 0.5])
    nu = _random_states(rng)[:, 7:13]
    model = model_from_effects([("added_mass", {"m_a": m_a.tolist()})])
    sim = Simulator(model, num_worlds=len(nu), device="cpu", check_every=0)
    want = sim.hydro_wrench(nu)  # -C_A(nu) nu, level, still water
    motion = Motion(model.vehicle, nu, nu, np.broadcast_to(np.eye(3), (len(nu), 3, 3)))
    got = -np.einsum("npk,p->nk", effect_regressors("added_mass", "m_a", motion), m_a)
    _close(got, want)


def test_reverse_thrust_regressor_scales_the_kernel_thrust(vehicle, rng):
    k_rev = 0.6
    states = _random_states(rng)
    cmd = rng.uniform(-1, 1, size=(N, vehicle.num_thrusters))
    model = model_from_effects([("thruster_asymmetry", {"k_rev": k_rev})])
    want = _body_wrench(model, states, cmd, roles=())
    forward = ref.thrust_curve(cmd, vehicle.thruster_dead_band, vehicle.thruster_max_fwd, 0.0,
                               vehicle.thruster_exponent)
    reg = effect_regressors("thruster_asymmetry", "k_rev", motion_at(model, states, cmd))  # (n, 1, T)
    got = (forward + k_rev * reg[:, 0]) @ vehicle.allocation_matrix().T
    _close(got, want)


# --------------------------------------------------------------------------- the table

def test_fit_specs_one_table_and_neutral_defaults(rng):
    from corl_warp.diagnose.candidates import VOCABULARY
    from corl_warp.effects import EFFECTS

    assert set(LINEAR_EFFECTS) | set(NONLINEAR_EFFECTS) == set(FIT_SPECS) == set(VOCABULARY)
    assert set(NONLINEAR_EFFECTS) == {"current", "thruster_lag"}
    for name, spec in FIT_SPECS.items():
        assert (spec.regressor is not None) == spec.linear, name
        assert spec.enters in ("wrench", "inertia", "thrust") and spec.scale > 0
        for par in spec.params:
            EFFECTS[name].param(par)  # declared on the effect
    # a model lacking an effect reads its neutral value; a present one its own (d is stored as d_pos)
    empty = model_from_effects(["buoyancy"])
    assert param_array(empty, "coupled_drag").shape == (6, 21) and not param_array(empty, "coupled_drag").any()
    assert float(param_array(empty, "thruster_asymmetry", "k_rev")) == 1.0
    drag = model_from_effects([("linear_drag", {"d": [1.0, 2, 3, 4, 5, 6]})])
    np.testing.assert_array_equal(param_array(drag, "linear_drag"), [1, 2, 3, 4, 5, 6])
    # at its neutral value a wrench effect adds nothing
    states = _random_states(rng)
    base = _body_wrench(model_from_effects(["buoyancy"]), states)
    for name in ("linear_drag", "quadratic_drag", "coupled_drag", "net_buoyancy", "cob_offset"):
        par = FIT_SPECS[name].params[0]
        shape = EFFECTS[name].param(par).shape
        neutral = np.full(shape, FIT_SPECS[name].default).tolist()
        _close(_body_wrench(model_from_effects(["buoyancy", (name, {par: neutral})]), states), base)
