"""corl_warp.rotations against scipy's Rotation; corl_warp.thrust against the curve of
docs/spec/vehicle.md (tests/reference.py) and through its inverse."""

import numpy as np
from scipy.spatial.transform import Rotation

import reference as ref
from corl_warp.rotations import quat_conj, quat_mul, quat_rotate, quat_rotate_inv, quat_to_matrix, yaw_quat
from corl_warp.thrust import thrust_curve, thrust_to_command

ROT_TOL = 1e-12
THRUST_TOL = 1e-9  # [N] and [-], float64 throughout


def same_rotation(q_a, q_b):
    """Quaternions equal up to the sign (q and -q are one rotation)."""
    d = np.minimum(np.abs(q_a - q_b).max(axis=-1), np.abs(q_a + q_b).max(axis=-1))
    return np.all(d < 1e-12)


def test_quaternion_product_and_conjugate_match_scipy():
    a, b = Rotation.random(50, random_state=1), Rotation.random(50, random_state=2)
    assert same_rotation(quat_mul(a.as_quat(), b.as_quat()), (a * b).as_quat())
    assert same_rotation(quat_conj(a.as_quat()), a.inv().as_quat())
    # leading shapes broadcast: one quaternion times many
    assert same_rotation(quat_mul(a.as_quat()[0], b.as_quat()), (a[0] * b).as_quat())


def test_rotation_matrix_and_vector_rotation_match_scipy(rng):
    r = Rotation.random(50, random_state=3)
    v = rng.normal(size=(50, 3))
    q = r.as_quat()
    np.testing.assert_allclose(quat_to_matrix(q), r.as_matrix(), atol=ROT_TOL)
    np.testing.assert_allclose(quat_to_matrix(3.0 * q), r.as_matrix(), atol=ROT_TOL)  # normalised first
    np.testing.assert_allclose(quat_to_matrix(q[0]), r[0].as_matrix(), atol=ROT_TOL)
    np.testing.assert_allclose(quat_rotate(q, v), r.apply(v), atol=ROT_TOL)
    np.testing.assert_allclose(quat_rotate_inv(q, v), r.inv().apply(v), atol=ROT_TOL)


def test_yaw_quaternion_matches_scipy():
    for yaw in (0.0, 0.3, -2.0, np.pi):
        assert same_rotation(yaw_quat(yaw), Rotation.from_euler("z", yaw).as_quat())
    yaws = np.linspace(-3, 3, 7)
    assert same_rotation(yaw_quat(yaws), Rotation.from_euler("z", yaws[:, None]).as_quat())


def test_thrust_curve_matches_the_spec_formula(vehicle, rng):
    T = vehicle.num_thrusters
    edges = np.repeat(np.array([0.0, 1.0, -1.0, 0.5])[:, None], T, axis=1)
    edges = np.concatenate([edges, vehicle.thruster_dead_band[None, :], -vehicle.thruster_dead_band[None, :]])
    cmd = np.concatenate([rng.uniform(-1.2, 1.2, (200, T)), edges])  # beyond +-1: clipped
    for k_rev in (1.0, 0.7):
        want = ref.thrust_curve(cmd, vehicle.thruster_dead_band, vehicle.thruster_max_fwd,
                                k_rev * vehicle.thruster_max_rev, vehicle.thruster_exponent)
        np.testing.assert_allclose(thrust_curve(vehicle, cmd, k_rev), want, atol=THRUST_TOL)


def test_thrust_inverse_round_trips(vehicle, rng):
    T = vehicle.num_thrusters
    db = vehicle.thruster_dead_band
    # commands outside the dead band come back exactly
    mag = rng.uniform(db + 1e-3, 1.0, (100, T))
    cmd = mag * rng.choice([-1.0, 1.0], (100, T))
    np.testing.assert_allclose(thrust_to_command(vehicle, thrust_curve(vehicle, cmd)), cmd, atol=THRUST_TOL)
    # thrusts within the limits come back exactly; zero thrust is command 0
    f = rng.uniform(-1.0, 1.0, (100, T)) * np.where(rng.random((100, T)) < 0.5, vehicle.thruster_max_rev,
                                                   vehicle.thruster_max_fwd)
    f = np.clip(f, -vehicle.thruster_max_rev, vehicle.thruster_max_fwd)
    f[0] = 0.0
    np.testing.assert_allclose(thrust_curve(vehicle, thrust_to_command(vehicle, f)), f, atol=1e-6)
    assert np.all(thrust_to_command(vehicle, f[0]) == 0.0)
    # beyond the maximum: saturated at |command| = 1
    big = np.where(np.arange(T) % 2 == 0, 2.0, -2.0) * (vehicle.thruster_max_fwd + vehicle.thruster_max_rev)
    np.testing.assert_allclose(np.abs(thrust_to_command(vehicle, big)), 1.0, atol=THRUST_TOL)
