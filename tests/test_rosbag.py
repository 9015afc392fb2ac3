"""ROS bags to trajectory logs: bags written here with rosbags, of known motion and known commands.

References are independent of the importer: the analytic trajectory (with the linear-interpolation
error bound h^2/8 max|f''|), hand-computed frame conversions, hand-computed mixer products.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from corl_warp.cli import main  # noqa: E402
from corl_warp.errors import InputError  # noqa: E402
from corl_warp.io.logs import read_log  # noqa: E402
from corl_warp.io.ros_msgs import typestore  # noqa: E402
from corl_warp.io.rosbag import import_rosbag  # noqa: E402
from corl_warp.rotations import quat_rotate  # noqa: E402

T0 = 1_700_000_000_000_000_000  # [ns] bag clock at the start of every synthetic recording
STORE = typestore()
RATE = 50.0


# --------------------------------------------------------------------------------- bag writing

def _odom(store, stamp_ns, pos, quat, lin, ang, frame="odom", child="base_link"):
    T = store.types
    hdr_fields = T["std_msgs/msg/Header"].__dataclass_fields__
    stamp = T["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 10**9), nanosec=int(stamp_ns % 10**9))
    header = T["std_msgs/msg/Header"](**({"seq": 0} if "seq" in hdr_fields else {}), stamp=stamp, frame_id=frame)
    V3, P = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Point"]
    pose = T["geometry_msgs/msg/Pose"](position=P(*map(float, pos)),
                                       orientation=T["geometry_msgs/msg/Quaternion"](*map(float, quat)))
    twist = T["geometry_msgs/msg/Twist"](linear=V3(*map(float, lin)), angular=V3(*map(float, ang)))
    return T["nav_msgs/msg/Odometry"](
        header=header, child_frame_id=child,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))


def _array(store, values):
    T = store.types
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    return T["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.asarray(values, dtype=np.float64))


def _motors(values, flags):
    return STORE.types["px4_msgs/msg/ActuatorMotors"](timestamp=0, timestamp_sample=0, reversible_flags=flags,
                                                      control=np.asarray(values, dtype=np.float32))


def _rc(channels):
    return STORE.types["mavros_msgs/msg/OverrideRCIn"](channels=np.asarray(channels, dtype=np.uint16))


def write_bag(path, topics: dict, storage: str = "sqlite3"):
    """``topics``: {name: (msgtype, [(bag time ns, message), ...])}. A rosbag2 folder, or a ROS 1
    ``.bag`` for ``storage="ros1"`` (messages built with the ROS 1 store)."""
    if storage == "ros1":
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS1_NOETIC)
        with Writer1(path) as w:
            for name, (msgtype, msgs) in topics.items():
                c = w.add_connection(name, msgtype, typestore=store)
                for t, m in msgs:
                    w.write(c, t, store.serialize_ros1(m, msgtype))
        return path
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as w:
        for name, (msgtype, msgs) in topics.items():
            c = w.add_connection(name, msgtype, typestore=STORE)
            for t, m in msgs:
                w.write(c, t, STORE.serialize_cdr(m, msgtype))
    return path


# ------------------------------------------------------------------------------ known motion

W_BODY = np.array([0.1, -0.2, 0.3])  # [rad/s] constant body rate: slerp between samples is exact
Q0 = Rotation.from_euler("z", 0.4)


def truth(t):
    """COM position, quaternion (xyzw), body velocity (n, 6) of the synthetic motion (ENU / FLU)."""
    t = np.asarray(t, dtype=np.float64)
    p = np.stack([2.0 * np.sin(0.5 * t), 1.5 * np.cos(0.3 * t), -0.1 * t], axis=1)
    pdot = np.stack([1.0 * np.cos(0.5 * t), -0.45 * np.sin(0.3 * t), -0.1 + 0 * t], axis=1)
    R = Q0 * Rotation.from_rotvec(np.outer(t, W_BODY))
    v = R.inv().apply(pdot)
    return p, R.as_quat(), np.concatenate([v, np.tile(W_BODY, (len(t), 1))], axis=1)


def interp_bound(f, t_lo, t_hi, h):
    """h^2 / 8 max |f''| of each column of f on [t_lo, t_hi] (finite differences on a fine grid)."""
    tt = np.linspace(t_lo, t_hi, 20001)
    d = tt[1] - tt[0]
    y = f(tt)
    f2 = np.abs(y[2:] - 2 * y[1:-1] + y[:-2]) / d**2
    return h**2 / 8 * f2.max(axis=0) * 1.05 + 1e-9


def odom_series(times_s, store=STORE, com_offset=None):
    """Odometry messages of the truth at ``times_s`` [s after T0] (of the frame ``com_offset`` behind the COM)."""
    p, q, nu = truth(times_s)
    msgs = []
    for k, ts in enumerate(times_s):
        pos, lin = p[k], nu[k, :3]
        if com_offset is not None:  # the odometry frame is at COM - r: p_o = p - R r, v_o = v - w x r
            pos = pos - Rotation.from_quat(q[k]).apply(com_offset)
            lin = lin - np.cross(nu[k, 3:], com_offset)
        stamp = T0 + int(round(ts * 1e9))
        msgs.append((stamp, _odom(store, stamp, pos, q[k], lin, nu[k, 3:])))
    return msgs


def step_commands(times_s, n=6, seed=0, store=STORE):
    rng = np.random.default_rng(seed)
    values = rng.uniform(-1, 1, (len(times_s), n))
    return values, [(T0 + int(round(t * 1e9)), _array(store, v)) for t, v in zip(times_s, values)]


def expected_hold(msg_times, values, t):
    """The last value sent at or before each t (written as a loop, independently of the importer)."""
    out = []
    for ti in t:
        k = max(i for i, tm in enumerate(msg_times) if tm <= ti + 1e-9)
        out.append(values[k])
    return np.array(out)


def jittered(t_end, hz, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, t_end + 1e-9, 1.0 / hz)
    t[1:-1] += rng.uniform(-0.3, 0.3, len(t) - 2) / hz
    return t


def states(df):
    return (df[["x", "y", "z"]].to_numpy(), df[["qx", "qy", "qz", "qw"]].to_numpy(),
            df[["u", "v", "w", "p", "q", "r"]].to_numpy())


# ------------------------------------------------------------------------------------- tests

@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
def test_known_motion_is_recovered_within_interpolation_tolerance(tmp_path, storage):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC) if storage == "ros1" else STORE
    t_odo = jittered(8.0, 20.0)
    t_cmd = np.arange(0.0, 8.0, 0.1) + 0.013
    t_cmd[0] = 0.0
    values, cmd_msgs = step_commands(t_cmd, store=store)
    bag = write_bag(tmp_path / ("rec.bag" if storage == "ros1" else "rec"),
                    {"/odom": ("nav_msgs/msg/Odometry", odom_series(t_odo, store)),
                     "/thrusters": ("std_msgs/msg/Float64MultiArray", cmd_msgs)}, storage)
    res = import_rosbag(bag, odometry="/odom", commands="/thrusters", rate=RATE)
    log = res.log
    assert list(log["trial"].unique()) == ["0"] and res.gaps == [] and res.thrusters == 6
    t = log["t"].to_numpy()
    np.testing.assert_allclose(t, np.arange(len(t)) / RATE, atol=1e-9)
    assert t[0] == 0.0 and abs(t[-1] - 8.0) < 1e-9
    p, q, nu = states(log)
    p_ref, q_ref, nu_ref = truth(t)
    h = np.diff(t_odo).max()
    tol_p = interp_bound(lambda s: truth(s)[0], 0, 8, h)
    tol_v = interp_bound(lambda s: truth(s)[2], 0, 8, h)
    assert np.all(np.abs(p - p_ref) <= tol_p), (np.abs(p - p_ref).max(axis=0), tol_p)
    assert np.all(np.abs(nu - nu_ref) <= tol_v), (np.abs(nu - nu_ref).max(axis=0), tol_v)
    assert tol_p.max() < 1e-3 and tol_v.max() < 1e-3  # the bound itself is tight
    dot = np.abs(np.einsum("ij,ij->i", q, q_ref))  # q and -q are one rotation
    assert np.all(dot > 1 - 1e-12)
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)  # one sign along the series
    cmds = log[[f"cmd{k}" for k in range(6)]].to_numpy()
    np.testing.assert_array_equal(cmds, expected_hold(t_cmd, values, t))
    np.testing.assert_allclose(log["stamp"].to_numpy() - T0 * 1e-9, t, atol=1e-6)


def test_ned_frd_odometry_heading_north_east_pitched_up(tmp_path):
    """A vehicle heading north-east (yaw 45 deg from north), nose up 30 deg, at (north 10, east 20,
    depth 5) m, moving forward 1, right 0.2, down 0.1 m/s, rates p, q, r = 0.1, 0.2, 0.3 rad/s (FRD)."""
    c, s, r2 = np.cos(np.pi / 6), 0.5, np.sqrt(0.5)
    f_ned = np.array([c * r2, c * r2, -s])  # forward, in north-east-down
    right_ned = np.array([-r2, r2, 0.0])  # south-east
    R_ned = np.column_stack([f_ned, right_ned, np.cross(f_ned, right_ned)])
    q_ned = Rotation.from_matrix(R_ned).as_quat()
    v_frd, w_frd = np.array([1.0, 0.2, 0.1]), np.array([0.1, 0.2, 0.3])
    msgs = [(T0 + k * 10**8, _odom(STORE, T0 + k * 10**8, [10.0, 20.0, 5.0], q_ned, v_frd, w_frd,
                                   frame="odom_ned", child="base_link_frd")) for k in range(11)]
    _, cmd_msgs = step_commands([0.0], n=6)
    bag = write_bag(tmp_path / "ned", {"/odom": ("nav_msgs/msg/Odometry", msgs),
                                       "/cmd": ("std_msgs/msg/Float64MultiArray", cmd_msgs)}, "mcap")
    res = import_rosbag(bag, odometry="/odom", commands="/cmd", world_frame="ned", body_frame="frd")
    assert not any("frame" in w for w in res.warnings)  # the frame names agree with NED / FRD
    p, q, nu = states(res.log)
    # hand-computed, east-north-up world and forward-left-up body
    np.testing.assert_allclose(p, np.tile([20.0, 10.0, -5.0], (len(p), 1)), atol=1e-12)
    fwd, left, up = (quat_rotate(q[0], e) for e in np.eye(3))
    np.testing.assert_allclose(fwd, [0.612372, 0.612372, 0.5], atol=1e-6)  # north-east, 30 deg up
    np.testing.assert_allclose(left, [-0.707107, 0.707107, 0.0], atol=1e-6)  # north-west
    np.testing.assert_allclose(up, [-0.353553, -0.353553, 0.866025], atol=1e-6)  # tilted back
    np.testing.assert_allclose(nu[0], [1.0, -0.2, -0.1, 0.1, -0.2, -0.3], atol=1e-12)
    # the world velocity is the same physical vector in both conventions
    v_world_ned = R_ned @ v_frd
    np.testing.assert_allclose(quat_rotate(q[0], nu[0, :3]), [v_world_ned[1], v_world_ned[0], -v_world_ned[2]],
                               atol=1e-12)

    # a driver that publishes the twist in the world frame (NED): the same body velocity
    msgs_w = [(t, _odom(STORE, t, [10.0, 20.0, 5.0], q_ned, R_ned @ v_frd, R_ned @ w_frd)) for t, _ in msgs]
    bag_w = write_bag(tmp_path / "ned_world", {"/odom": ("nav_msgs/msg/Odometry", msgs_w),
                                               "/cmd": ("std_msgs/msg/Float64MultiArray", cmd_msgs)})
    res_w = import_rosbag(bag_w, odometry="/odom", commands="/cmd", world_frame="ned", body_frame="frd",
                          twist_frame="world")
    np.testing.assert_allclose(states(res_w.log)[2][0], [1.0, -0.2, -0.1, 0.1, -0.2, -0.3], atol=1e-12)

    # read with the REP-103 defaults instead, the frame names are pointed out
    res_enu = import_rosbag(bag, odometry="/odom", commands="/cmd")
    assert any("odom_ned" in w and "NED" in w for w in res_enu.warnings)
    assert any("base_link_frd" in w and "FRD" in w for w in res_enu.warnings)


def test_com_offset_moves_position_and_velocity_to_the_com(tmp_path):
    r = np.array([0.05, -0.02, 0.1])  # COM relative to the odometry frame, body axes [m]
    t_odo = np.arange(0.0, 2.0 + 1e-9, 0.01)
    _, cmd_msgs = step_commands([0.0])
    bag = write_bag(tmp_path / "com", {"/odom": ("nav_msgs/msg/Odometry", odom_series(t_odo, com_offset=r)),
                                       "/cmd": ("std_msgs/msg/Float64MultiArray", cmd_msgs)})
    res = import_rosbag(bag, odometry="/odom", commands="/cmd", com_offset=r)
    assert any("held across" in w for w in res.warnings)  # one command at t = 0, held for 2 s
    p, _, nu = states(res.log)
    p_ref, _, nu_ref = truth(res.log["t"].to_numpy())
    np.testing.assert_allclose(p, p_ref, atol=1e-4)
    np.testing.assert_allclose(nu, nu_ref, atol=1e-4)
    no = import_rosbag(bag, odometry="/odom", commands="/cmd")  # without: off by the offset
    assert np.abs(states(no.log)[0] - p_ref).max() > 0.05


def test_rc_overrides_through_a_mixer(tmp_path):
    mixer = tmp_path / "mixer.csv"
    mixer.write_text("# thrusters x channels\n1, 0, 0, 0, 0, 0\n0, 1, 0, 0, 0, 0\n"
                     "0.5, 0, 0, 0.5, 0, 0\n0, 0, 0, 0, -1, 1\n")
    ch1 = [1700, 1300, 1500, 1900, 1100, 1500] + [0] * 12
    ch2 = [1600, 65535, 1500, 1500, 1500, 1000] + [65535] * 12  # channel 1 unchanged, channel 5 past 1100
    t_cmd = [0.0, 0.5]
    bag = write_bag(tmp_path / "rc", {
        "/odom": ("nav_msgs/msg/Odometry", odom_series(np.arange(0.0, 1.0 + 1e-9, 0.05))),
        "/mavros/rc/override": ("mavros_msgs/msg/OverrideRCIn",
                                [(T0 + int(t * 1e9), _rc(c)) for t, c in zip(t_cmd, (ch1, ch2))])})
    res = import_rosbag(bag, odometry="/odom", commands="/mavros/rc/override", mixer=mixer)
    assert res.thrusters == 4 and "mixer" in res.thrusters_from
    # by hand: channels (pwm - 1500) / 400 = [0.5, -0.5, 0, 1, -1, 0], then [0.25, -0.5, 0, 0, 0, -1]
    first, second = [0.5, -0.5, 0.75, 1.0], [0.25, -0.5, 0.125, -1.0]
    t = res.log["t"].to_numpy()
    cmds = res.log[["cmd0", "cmd1", "cmd2", "cmd3"]].to_numpy()
    np.testing.assert_allclose(cmds[t < 0.5 - 1e-9], np.tile(first, ((t < 0.5 - 1e-9).sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(cmds[t >= 0.5 - 1e-9], np.tile(second, ((t >= 0.5 - 1e-9).sum(), 1)), atol=1e-12)
    assert any("clipped" in w for w in res.warnings)

    # other PWM conventions: 1000 .. 2000 us
    wide = import_rosbag(bag, odometry="/odom", commands="/mavros/rc/override", mixer=mixer, pwm_range=500)
    np.testing.assert_allclose(wide.log[["cmd0", "cmd1", "cmd2", "cmd3"]].to_numpy()[0], [0.4, -0.4, 0.6, 0.8])


def test_px4_actuator_motors_reversible_and_not(tmp_path):
    nan = np.nan
    c1 = [0.5, -0.25, nan, 0.8] + [nan] * 8
    c2 = [0.1, 0.2, -1.0, -0.3] + [nan] * 8  # motor 3 is not reversible: negative means stopped
    flags = 0b0111
    bag = write_bag(tmp_path / "px4", {
        "/odom": ("nav_msgs/msg/Odometry", odom_series(np.arange(0.0, 1.0 + 1e-9, 0.05))),
        "/fmu/out/actuator_motors": ("px4_msgs/msg/ActuatorMotors",
                                     [(T0, _motors(c1, flags)), (T0 + 5 * 10**8, _motors(c2, flags))])})
    res = import_rosbag(bag, odometry="/odom", commands="/fmu/out/actuator_motors")
    assert res.thrusters == 4  # motors 4 .. 11 are NaN throughout
    cmds = res.log[[f"cmd{k}" for k in range(4)]].to_numpy()
    t = res.log["t"].to_numpy()
    np.testing.assert_allclose(cmds[0], [0.5, -0.25, 0.0, 0.8], atol=1e-7)
    np.testing.assert_allclose(cmds[t >= 0.5 - 1e-9][0], [0.1, 0.2, -1.0, 0.0], atol=1e-7)
    # the vehicle's order differs from PX4's: thruster 0 is motor 3, thruster 2 is motor 1 reversed
    assert res.log["t"].iloc[-1] == pytest.approx(1.0)  # held after the last command to the odometry's end
    mapped = import_rosbag(bag, odometry="/odom", commands="/fmu/out/actuator_motors", channel_map="3,0,-1,2",
                           thrusters=4)
    np.testing.assert_allclose(mapped.log[[f"cmd{k}" for k in range(4)]].to_numpy()[0], [0.8, 0.5, 0.25, 0.0],
                               atol=1e-7)
    # more thrusters than PX4 drives: the missing ones are NaN (stopped), so 0
    six = import_rosbag(bag, odometry="/odom", commands="/fmu/out/actuator_motors", thrusters=6)
    np.testing.assert_allclose(six.log[["cmd4", "cmd5"]].to_numpy(), 0.0)


def test_a_gap_is_reported_and_splits_the_trial(tmp_path):
    t_odo = np.r_[np.arange(0.0, 4.0 + 1e-9, 0.05), np.arange(6.0, 10.0 + 1e-9, 0.05)]
    t_cmd = np.r_[np.arange(0.0, 2.0, 0.1), np.arange(3.5, 10.0, 0.1)]  # commands pause for 1.6 s
    values, cmd_msgs = step_commands(t_cmd)
    bag = write_bag(tmp_path / "gap", {"/odom": ("nav_msgs/msg/Odometry", odom_series(t_odo)),
                                       "/cmd": ("std_msgs/msg/Float64MultiArray", cmd_msgs)})
    res = import_rosbag(bag, odometry="/odom", commands="/cmd")
    log = res.log
    assert [(g.source, round(g.start, 9), round(g.length, 9)) for g in res.gaps] == [("odometry", 4.0, 2.0)]
    trials = {k: g["t"].to_numpy() for k, g in log.groupby("trial")}
    assert sorted(trials) == ["0", "1"]
    np.testing.assert_allclose([trials["0"][0], trials["0"][-1], trials["1"][0], trials["1"][-1]],
                               [0.0, 4.0, 6.0, 10.0], atol=1e-9)
    assert not ((log["t"] > 4.0 + 1e-9) & (log["t"] < 6.0 - 1e-9)).any()  # nothing interpolated across
    p, _, _ = states(log)
    np.testing.assert_allclose(p, truth(log["t"].to_numpy())[0], atol=1e-3)
    assert "gap: odometry" in res.summary() and "trial 1" in res.summary()
    assert any("held across" in w for w in res.warnings)  # the command pause is only reported

    split = import_rosbag(bag, odometry="/odom", commands="/cmd", max_command_gap=1.0)
    assert [g.source for g in split.gaps] == ["commands", "odometry"]
    assert split.log["trial"].nunique() == 3
    t = split.log["t"].to_numpy()
    assert not ((t > t_cmd[19] + 1e-9) & (t < 3.5 - 1e-9)).any()
    cmds = split.log[[f"cmd{k}" for k in range(6)]].to_numpy()
    np.testing.assert_array_equal(cmds, expected_hold(t_cmd, values, t))


def test_cli_writes_the_log(tmp_path, capsys):
    _, cmd_msgs = step_commands(np.arange(0.0, 2.0, 0.1))
    bag = write_bag(tmp_path / "cli", {"/odom": ("nav_msgs/msg/Odometry", odom_series(np.arange(0, 2.01, 0.05))),
                                       "/cmd": ("std_msgs/msg/Float64MultiArray", cmd_msgs)})
    out = tmp_path / "log.csv"
    rc = main(["import", "rosbag", str(bag), "--odometry", "/odom", "--commands", "/cmd", "--rate", "25",
               "--vehicle", "assets/usd/reference_auv.usda", "--out", str(out)])
    assert rc == 0
    log = read_log(out)
    assert len(log) == 51 and [c for c in log.columns if c.startswith("cmd")] == [f"cmd{k}" for k in range(6)]
    np.testing.assert_allclose(log[["x", "y", "z"]].to_numpy(), truth(log["t"].to_numpy())[0], atol=1e-3)
    printed = capsys.readouterr().out
    assert "6 thrusters (vehicle assets/usd/reference_auv.usda)" in printed and f"wrote {out}" in printed


# ----------------------------------------------------------------------------------- bad input

@pytest.fixture
def rc_bag(tmp_path):
    ch = [1500] * 18
    return write_bag(tmp_path / "bad", {
        "/odom": ("nav_msgs/msg/Odometry", odom_series(np.arange(0.0, 1.0 + 1e-9, 0.05))),
        "/rc": ("mavros_msgs/msg/OverrideRCIn", [(T0, _rc(ch))]),
        "/cmd": ("std_msgs/msg/Float64MultiArray", step_commands([0.0])[1])})


def test_missing_topic_is_named_with_the_topics_there(rc_bag):
    with pytest.raises(InputError) as e:
        import_rosbag(rc_bag, odometry="/odometry/filtered", commands="/cmd")
    msg = str(e.value)
    assert str(rc_bag) in msg and "'/odometry/filtered'" in msg and "--odometry" in msg
    assert "/odom (nav_msgs/msg/Odometry)" in msg and "/rc (mavros_msgs/msg/OverrideRCIn)" in msg
    with pytest.raises(InputError, match=r"no topic '/motors' \(--commands\)"):
        import_rosbag(rc_bag, odometry="/odom", commands="/motors")


def test_topic_of_the_wrong_type_is_named(rc_bag):
    with pytest.raises(InputError) as e:
        import_rosbag(rc_bag, odometry="/cmd", commands="/cmd")
    msg = str(e.value)
    assert "'/cmd' (--odometry) is std_msgs/msg/Float64MultiArray" in msg and "nav_msgs/msg/Odometry" in msg
    with pytest.raises(InputError, match=r"'/odom' \(--commands\) is nav_msgs/msg/Odometry, expected "
                                         r"px4_msgs/msg/ActuatorMotors or mavros_msgs/msg/OverrideRCIn"):
        import_rosbag(rc_bag, odometry="/odom", commands="/odom")


def test_mixer_of_the_wrong_size_is_named(rc_bag, tmp_path, capsys):
    mixer = tmp_path / "mixer8.csv"
    mixer.write_text("\n".join(",".join(["0.1"] * 6) for _ in range(8)) + "\n")
    rc = main(["import", "rosbag", str(rc_bag), "--odometry", "/odom", "--commands", "/rc", "--mixer", str(mixer),
               "--vehicle", "assets/usd/reference_auv.usda", "--out", str(tmp_path / "x.csv")])
    err = capsys.readouterr().err
    assert rc == 1 and not (tmp_path / "x.csv").exists()
    assert f"mixer {mixer} has 8 rows but vehicle assets/usd/reference_auv.usda has 6 thrusters" in err
    wide = tmp_path / "wide.csv"
    wide.write_text("\n".join(",".join(["0.1"] * 20) for _ in range(6)) + "\n")
    with pytest.raises(InputError, match=r"mixer .*wide.csv has 20 columns but the messages of '/rc' "
                                         r"\(mavros_msgs/msg/OverrideRCIn\) have 18 channels"):
        import_rosbag(rc_bag, odometry="/odom", commands="/rc", mixer=wide)
    ragged = tmp_path / "ragged.csv"
    ragged.write_text("1, 0, 0\n0, 1\n")
    with pytest.raises(InputError, match=r"ragged.csv: line 2 has 2 columns, line 1 has 3"):
        import_rosbag(rc_bag, odometry="/odom", commands="/rc", mixer=ragged)
    text = tmp_path / "text.csv"
    text.write_text("1, 0, x\n")
    with pytest.raises(InputError, match=r"text.csv: line 1, column 3: not a number: 'x'"):
        import_rosbag(rc_bag, odometry="/odom", commands="/rc", mixer=text)


def test_other_bad_input(rc_bag, tmp_path):
    with pytest.raises(InputError, match="RC channels .* give the mixer"):
        import_rosbag(rc_bag, odometry="/odom", commands="/rc")
    with pytest.raises(InputError, match="channel map has 2 items but the vehicle has 6 thrusters"):
        import_rosbag(rc_bag, odometry="/odom", commands="/cmd", channel_map="0,1", thrusters=6)
    with pytest.raises(InputError, match="channel map names source 7"):
        import_rosbag(rc_bag, odometry="/odom", commands="/cmd", channel_map="0,1,2,3,4,7")
    with pytest.raises(InputError, match="does not exist"):
        import_rosbag(tmp_path / "nothing", odometry="/odom", commands="/cmd")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no metadata.yaml"):
        import_rosbag(tmp_path / "empty", odometry="/odom", commands="/cmd")
    with pytest.raises(InputError, match="shorter than the odometry's median step"):
        import_rosbag(rc_bag, odometry="/odom", commands="/cmd", max_gap=0.01)
    with pytest.raises(InputError, match="a mixer or a channel map, not both"):
        import_rosbag(rc_bag, odometry="/odom", commands="/cmd", mixer=np.eye(6), channel_map="0,1,2,3,4,5")
    with pytest.raises(InputError, match="world frame must be one of enu, ned"):
        import_rosbag(rc_bag, odometry="/odom", commands="/cmd", world_frame="nwu")


def test_bad_messages_are_named(tmp_path):
    odo = odom_series(np.arange(0.0, 1.0 + 1e-9, 0.05))
    zero_q = _odom(STORE, odo[3][0], [0, 0, 0], [0, 0, 0, 0], [0, 0, 0], [0, 0, 0])
    bag = write_bag(tmp_path / "q", {"/odom": ("nav_msgs/msg/Odometry", odo[:3] + [(odo[3][0], zero_q)] + odo[4:]),
                                     "/cmd": ("std_msgs/msg/Float64MultiArray", step_commands([0.0])[1])})
    with pytest.raises(InputError, match=r"topic '/odom', message 4: pose.pose.orientation has norm 0"):
        import_rosbag(bag, odometry="/odom", commands="/cmd")
    bag2 = write_bag(tmp_path / "m", {
        "/odom": ("nav_msgs/msg/Odometry", odo),
        "/m": ("px4_msgs/msg/ActuatorMotors", [(T0, _motors([0.2, 1.5] + [np.nan] * 10, 0b11))]),
        "/m2": ("px4_msgs/msg/ActuatorMotors", [(T0, _motors([0.2, 0.3] + [np.nan] * 10, 0b11))]),
        "/a": ("std_msgs/msg/Float64MultiArray",
               [(T0, _array(STORE, [0.1, 0.2])), (T0 + 10**8, _array(STORE, [0.1]))])})
    with pytest.raises(InputError, match=r"topic '/m', message 1: control\[1\] = 1.5 is outside \[-1, 1\]"):
        import_rosbag(bag2, odometry="/odom", commands="/m")
    with pytest.raises(InputError, match=r"topic '/a', message 2: data has 1 values, message 1 has 2"):
        import_rosbag(bag2, odometry="/odom", commands="/a")
    with pytest.raises(InputError, match=r"command 2 motors but the vehicle has 1 thrusters"):
        import_rosbag(bag2, odometry="/odom", commands="/m2", thrusters=1)


@pytest.mark.parametrize("drop", ["all", "px4"])
def test_bags_without_embedded_definitions_use_the_shipped_ones(tmp_path, drop):
    """ROS 2 Humble's sqlite3 bags carry no message definitions; some bags define only some types."""
    import sqlite3

    bag = write_bag(tmp_path / "humble", {
        "/odom": ("nav_msgs/msg/Odometry", odom_series(np.arange(0.0, 1.0 + 1e-9, 0.05))),
        "/m": ("px4_msgs/msg/ActuatorMotors", [(T0, _motors([0.2, -0.3] + [np.nan] * 10, 0b11))])})
    with sqlite3.connect(next(bag.glob("*.db3"))) as db:
        db.execute("DELETE FROM message_definitions" + (" WHERE topic_type LIKE 'px4_msgs/%'" if drop == "px4" else ""))
    res = import_rosbag(bag, odometry="/odom", commands="/m")
    np.testing.assert_allclose(res.log[["cmd0", "cmd1"]].to_numpy()[0], [0.2, -0.3], atol=1e-7)
    np.testing.assert_allclose(states(res.log)[0], truth(res.log["t"].to_numpy())[0], atol=1e-3)


def test_header_stamps_remove_the_recording_latency(tmp_path):
    """Bag times lag the odometry's header stamps by 5-25 ms (transport); header stamps are the truth."""
    rng = np.random.default_rng(3)
    t_true = np.arange(0.0, 4.0 + 1e-9, 0.05)
    msgs = odom_series(t_true)
    lag = rng.uniform(0.005, 0.025, len(msgs))
    recorded = [(int(T0 + round((t + d) * 1e9)), m) for (_, m), t, d in zip(msgs, t_true, lag)]
    recorded.insert(10, recorded[9])  # one message recorded twice
    _, cmd_msgs = step_commands([0.0])
    bag = write_bag(tmp_path / "lag", {"/odom": ("nav_msgs/msg/Odometry", recorded),
                                       "/cmd": ("std_msgs/msg/Float64MultiArray", cmd_msgs)})
    header = import_rosbag(bag, odometry="/odom", commands="/cmd", stamps="header")
    p_ref = truth(header.log["t"].to_numpy())[0]
    assert np.abs(states(header.log)[0] - p_ref).max() < 2e-4
    assert any("repeat the previous time stamp" in w for w in header.warnings)
    by_bag = import_rosbag(bag, odometry="/odom", commands="/cmd")
    assert np.abs(states(by_bag.log)[0] - truth(by_bag.log["t"].to_numpy())[0]).max() > 5e-3

    # header stamps of another clock (a simulator's, from 0 s) cannot be aligned with the commands
    sim = [(t, _odom(STORE, int(ts * 1e9) + 1, [0, 0, 0], [0, 0, 0, 1], [0, 0, 0], [0, 0, 0]))
           for (t, _), ts in zip(msgs, t_true)]
    bag2 = write_bag(tmp_path / "sim", {"/odom": ("nav_msgs/msg/Odometry", sim),
                                        "/cmd": ("std_msgs/msg/Float64MultiArray", cmd_msgs)})
    with pytest.raises(InputError, match="no time with both; odometry header stamps are .* different clocks"):
        import_rosbag(bag2, odometry="/odom", commands="/cmd", stamps="header")


def test_non_finite_odometry_and_out_of_range_arrays_are_named(tmp_path):
    odo = odom_series(np.arange(0.0, 1.0 + 1e-9, 0.05))
    nan_pos = _odom(STORE, odo[5][0], [0, np.nan, 0], [0, 0, 0, 1], [0, 0, 0], [0, 0, 0])
    unset = _odom(STORE, 0, [0, 0, 0], [0, 0, 0, 1], [0, 0, 0], [0, 0, 0])
    bag = write_bag(tmp_path / "nan", {
        "/odom": ("nav_msgs/msg/Odometry", odo[:5] + [(odo[5][0], nan_pos)] + odo[6:]),
        "/odom_unset": ("nav_msgs/msg/Odometry", [(odo[0][0], unset)] + odo[1:]),
        "/cmd": ("std_msgs/msg/Float64MultiArray", [(T0, _array(STORE, [0.1, -1.2]))])})
    with pytest.raises(InputError, match=r"'/odom', message 6: pose.pose.position is not finite"):
        import_rosbag(bag, odometry="/odom", commands="/cmd")
    with pytest.raises(InputError, match=r"'/odom_unset', message 1: header.stamp is zero"):
        import_rosbag(bag, odometry="/odom_unset", commands="/cmd", stamps="header")
    with pytest.raises(InputError, match=r"'/cmd', message 1: data\[1\] = -1.2 is not a command in \[-1, 1\]"):
        import_rosbag(bag, odometry="/odom_unset", commands="/cmd")


def test_odometry_before_the_first_command_is_left_out(tmp_path):
    t_odo = np.arange(0.0, 3.0 + 1e-9, 0.05)
    cmd_msgs = [(T0 + 10**9, _array(STORE, [0.3])), (T0 + 2 * 10**9, _array(STORE, [-0.4]))]
    bag = write_bag(tmp_path / "late", {"/odom": ("nav_msgs/msg/Odometry", odom_series(t_odo)),
                                        "/cmd": ("std_msgs/msg/Float64MultiArray", cmd_msgs)})
    res = import_rosbag(bag, odometry="/odom", commands="/cmd")
    t = res.log["t"].to_numpy()
    np.testing.assert_allclose([t[0], t[-1]], [0.0, 2.0], atol=1e-9)  # t = 0 at the first command
    np.testing.assert_allclose(states(res.log)[0], truth(t + 1.0)[0], atol=1e-3)
    np.testing.assert_array_equal(res.log["cmd0"].to_numpy(), np.where(t < 1.0 - 1e-9, 0.3, -0.4))
    assert any("first 1 s precede the first command" in w for w in res.warnings)
