"""inertia_box against MuJoCo itself: the same body in MJCF, same density/viscosity (and wind =
current), compared through qfrc_passive."""

import numpy as np
import pytest

import reference as ref
from corl_warp import Simulator, model_from_effects
from corl_warp.simulator import identity_states

mujoco = pytest.importorskip("mujoco")

MJ_TOL = 2e-4  # relative: float32 kernel vs MuJoCo's float64


def mjcf(vehicle, rho, mu, wind):
    I = np.diag(vehicle.inertia)
    return f"""
<mujoco>
  <option density="{rho}" viscosity="{mu}" wind="{wind[0]} {wind[1]} {wind[2]}" gravity="0 0 0"/>
  <worldbody>
    <body name="auv">
      <freejoint/>
      <inertial pos="0 0 0" mass="{vehicle.mass}" diaginertia="{I[0]} {I[1]} {I[2]}"/>
      <geom type="sphere" size="0.05" contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>"""


@pytest.mark.parametrize("rho, mu, wind", [
    (997.0, 0.0, (0.0, 0.0, 0.0)),
    (0.0, 0.001306, (0.0, 0.0, 0.0)),
    (997.0, 0.001306, (0.0, 0.0, 0.0)),
    (1025.0, 0.00108, (0.3, -0.2, 0.1)),
])
def test_inertia_box_equals_mujoco(vehicle, rng, rho, mu, wind):
    n = 25
    states = identity_states(n)
    states[:, 0:3] = rng.uniform(-2, 2, size=(n, 3))
    states[:, 3:7] = ref.random_quats(rng, n)
    states[:, 7:10] = rng.uniform(-1.5, 1.5, size=(n, 3))
    states[:, 10:13] = rng.uniform(-2, 2, size=(n, 3))
    effects = [("inertia_box", {"rho": rho, "mu": mu})]
    if any(wind):
        effects.append(("current", {"v_c": list(wind)}))
    sim = Simulator(model_from_effects(effects), num_worlds=n, device="cpu", check_every=0)
    sim.set_states(states)
    ours = sim.wrench(roles=("hydrodynamic",))

    m = mujoco.MjModel.from_xml_string(mjcf(vehicle, rho, mu, wind))
    d = mujoco.MjData(m)
    for k in range(n):
        s = states[k].astype(np.float64)
        R = ref.quat_to_matrix(s[3:7])
        d.qpos[:3] = s[:3]
        d.qpos[3:7] = [s[6], s[3], s[4], s[5]]  # MuJoCo quaternions are (w, x, y, z)
        d.qvel[:3] = R @ s[7:10]  # free joint: world-frame linear velocity (origin = COM here)
        d.qvel[3:6] = s[10:13]  # free joint: body-frame angular velocity
        mujoco.mj_forward(m, d)
        f_world = d.qfrc_passive[:3]
        t_world = R @ d.qfrc_passive[3:6]  # MuJoCo's free-joint torque is in the body frame
        want = np.concatenate([f_world, t_world])
        scale = max(1.0, np.abs(want).max())
        np.testing.assert_allclose(ours[k], want, rtol=0, atol=MJ_TOL * scale)
