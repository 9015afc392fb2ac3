"""A world that becomes NaN or explodes is detected and reported (which world, which step)."""

import numpy as np
import pytest

from corl_warp import SimulationDiverged, Simulator, model_from_effects
from corl_warp.simulator import identity_states


def test_nan_state_is_reported_with_world_and_step():
    sim = Simulator(model_from_effects(["buoyancy", "inertia_box"]), num_worlds=4, device="cpu")
    sim.set_states(identity_states(4))
    sim.step(3)
    s = sim.states()
    s[2, 8] = np.nan
    sim.set_states(s[2], worlds=[2])
    with pytest.raises(SimulationDiverged) as e:
        sim.step()
    assert e.value.worlds == [2] and e.value.step == 3
    assert "world 2 diverged at step 3" in str(e.value) and "non-finite" in str(e.value)


def test_explosion_is_reported_before_it_propagates():
    """A drag too stiff for the time step (d dt / m = 3.9 > 2) makes explicit integration blow up in
    world 1 only (per-world parameters); it is caught by the speed limit, not silently overflowed."""
    d = np.array([[20.0] * 6, [5000.0] + [20.0] * 5, [20.0] * 6])
    sim = Simulator(model_from_effects(["buoyancy", ("linear_drag", {"d": d})]), num_worlds=3, device="cpu",
                    dt=0.02, substeps=1, check_every=0)
    s = identity_states(3)
    s[:, 7] = 0.5
    sim.set_states(s)
    sim.step(100)
    worlds, steps, codes = sim.unhealthy()
    assert worlds.tolist() == [1]
    with pytest.raises(SimulationDiverged, match=r"world 1 diverged at step \d+ .*speed out of range"):
        sim.check()
    assert 0 < steps[0] < 100
    assert np.all(np.isfinite(sim.states()[[0, 2]]))  # the healthy worlds keep stepping normally
