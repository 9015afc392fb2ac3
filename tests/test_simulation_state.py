"""The explicit simulation state: config effects write HydroParams / ThrusterParams, a parameter
set after stepping takes effect (Simulator.invalidate_graph), and the layering has no import circle."""

import subprocess
import sys

import numpy as np
import pytest

from corl_warp import InputError, Simulator, model_from_effects
from corl_warp.simulator import identity_states

N = 4
FORCE_TOL = 1e-4  # [N], float32 kernels


def test_config_effects_write_the_explicit_params(vehicle):
    v_c, m_a = [0.2, -0.1, 0.05], [5.0, 6.0, 7.0, 0.5, 0.6, 0.7]
    tau = np.array([0.1, 0.2, 0.3, 0.4])  # per world
    model = model_from_effects([("current", {"v_c": v_c}), ("added_mass", {"m_a": m_a}),
                                ("thruster_lag", {"tau_lag": tau}), ("thruster_asymmetry", {"k_rev": 0.6})])
    sim = Simulator(model, num_worlds=N, device="cpu", check_every=0)
    hp, tp = sim.hydro_params, sim.thruster_params
    np.testing.assert_allclose(hp.current.numpy(), np.tile(v_c, (N, 1)), rtol=1e-6)
    np.testing.assert_allclose(hp.added_mass.numpy(), np.tile(m_a, (N, 1)), rtol=1e-6)
    assert hp.fold_added_mass
    np.testing.assert_allclose(tp.tau_lag.numpy(), tau, rtol=1e-6)
    np.testing.assert_allclose(tp.k_rev.numpy(), 0.6, rtol=1e-6)
    np.testing.assert_allclose(tp.max_fwd.numpy(), vehicle.thruster_max_fwd, rtol=1e-6)
    # a model without these effects leaves the neutral values
    plain = Simulator(model_from_effects([]), num_worlds=N, device="cpu", check_every=0)
    assert not plain.hydro_params.fold_added_mass
    np.testing.assert_array_equal(plain.hydro_params.current.numpy(), 0.0)
    np.testing.assert_array_equal(plain.thruster_params.k_rev.numpy(), 1.0)
    np.testing.assert_array_equal(plain.thruster_params.tau_lag.numpy(), 0.0)


def test_params_rows_must_be_one_or_one_per_world():
    sim = Simulator(model_from_effects([]), num_worlds=N, device="cpu", check_every=0)
    sim.hydro_params.set_current(np.arange(3 * N).reshape(N, 3))
    np.testing.assert_allclose(sim.hydro_params.current.numpy(), np.arange(3 * N).reshape(N, 3))
    with pytest.raises(InputError, match="current"):
        sim.hydro_params.set_current(np.zeros((N + 1, 3)))
    with pytest.raises(InputError, match="k_rev"):
        sim.thruster_params.set_k_rev(np.ones(N - 1))


def test_parameter_set_after_stepping_takes_effect():
    """linear_drag d and current v_c changed on a bound model after steps: the next wrench and
    steps use the new values (numpy: tau = -d (v - v_c), level vehicle, body = world)."""
    d1, d2 = np.full(6, 10.0), np.array([30.0, 40.0, 50.0, 3.0, 4.0, 5.0])
    model = model_from_effects([("linear_drag", {"d": d1.tolist()}), ("current", {"v_c": [0.0, 0.0, 0.0]})])
    sim = Simulator(model, num_worlds=N, device="cpu", check_every=0)
    nu = np.tile([0.5, -0.3, 0.2, 0.1, -0.2, 0.3], (N, 1))
    sim.set_states(identity_states(N, nu))
    sim.step(3)
    model.effect("linear_drag").set("d", d2)
    model.effect("current").set("v_c", [0.1, 0.2, -0.1])
    assert not sim.has_graph
    sim.set_states(identity_states(N, nu))
    want = -d2 * (nu - np.r_[0.1, 0.2, -0.1, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(sim.wrench(roles=("hydrodynamic",)), want, atol=FORCE_TOL)
    # the step after the change follows the new drag: one more step from the same state equals a
    # simulator built with the new values from the start
    fresh = Simulator(model_from_effects([("linear_drag", {"d": d2.tolist()}), ("current", {"v_c": [0.1, 0.2, -0.1]})]),
                      num_worlds=N, device="cpu", check_every=0)
    for s in (sim, fresh):
        s.set_states(identity_states(N, nu))
        s.step(5)
    np.testing.assert_allclose(sim.states(), fresh.states(), atol=1e-6)
    sim.invalidate_graph()
    assert not sim.has_graph


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_effects_import_alone_without_the_simulator():
    """Layering vehicle -> effects -> simulator: the effects (and any effect module first) import
    without the simulator; the simulator and its step kernels import on their own."""
    out = _python("import sys; import corl_warp.effects as e; print(len(e.EFFECTS), 'corl_warp.simulator' in sys.modules)")
    assert out.split() == ["15", "False"]
    out = _python("import sys; import corl_warp.effects.sdm; print('corl_warp.simulator' in sys.modules)")
    assert out.split() == ["False"]
    _python("import corl_warp.simulator.thrusters")
    _python("from corl_warp.simulator import Simulator, identity_states, HydroParams, ThrusterParams, Control")


def test_numpy_helpers_do_not_import_warp():
    out = _python("import sys; import corl_warp.rotations, corl_warp.thrust; print('warp' in sys.modules)")
    assert out.split() == ["False"]
