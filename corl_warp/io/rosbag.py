"""Trajectory logs from ROS bags: odometry and thruster commands, in the log's frames, at a fixed rate.

:func:`import_rosbag` reads a rosbag2 folder (sqlite3 or MCAP storage) or a ROS 1 ``.bag`` file
with the ``rosbags`` library (no ROS installation) and returns a trajectory log
(docs/spec/data-formats.md); ``corl-warp import rosbag`` writes it. docs/rosbag.md describes the
command, the frame conventions and how each command message becomes thruster commands.

Frames. The log's world frame is z up (east, north, up when the source is ENU) and its body frame
x forward, y left, z up (FLU), the origin at the COM. ``nav_msgs/msg/Odometry`` carries the pose
of ``child_frame_id`` in ``header.frame_id`` and, by its definition, the twist in
``child_frame_id`` (the body). ENU (REP-103) or NED worlds and FLU (REP-103) or FRD bodies are
converted with the fixed rotations :data:`WORLD_FRAMES` and :data:`BODY_FRAMES`:
``R_log = W R B^T``, ``p_log = W p``, ``v_log = B v``, ``w_log = B w``. The odometry's frame is
taken as the COM unless a COM offset is given (then ``p_com = p + R_log r`` and
``v_com = v + w x r``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from .logs import POSITION_COLUMNS, QUAT_NORM_TOL, QUATERNION_COLUMNS, VELOCITY_COLUMNS
from .resample import Gap, find_gaps, grid_pieces, hold, interpolate_states
from .ros_msgs import COMMAND_TYPES, MAVROS_RC, ODOMETRY_TYPES, PX4_MOTORS, require_rosbags, typestore

__all__ = ["WORLD_FRAMES", "BODY_FRAMES", "DEFAULT_RATE", "DEFAULT_MAX_GAP", "PWM_NEUTRAL", "PWM_RANGE",
           "RosbagImport", "import_rosbag", "convert_odometry", "read_mixer", "parse_channel_map"]

#: log world (z up: ENU) from the named world frame
WORLD_FRAMES = {"enu": np.eye(3), "ned": np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])}
#: log body (x forward, y left, z up: FLU) from the named body frame
BODY_FRAMES = {"flu": np.eye(3), "frd": np.diag([1.0, -1.0, -1.0])}

DEFAULT_RATE = 50.0  # [Hz] output rate
DEFAULT_MAX_GAP = 0.25  # [s] longest odometry step interpolated across; a longer one splits the trial
PWM_NEUTRAL = 1500.0  # [us] RC PWM of a zero command
PWM_RANGE = 400.0  # [us] PWM deviation of a full command (1100 .. 1900 us)
_CMD_TOL = 1e-6  # commands may overshoot their range by this much (then they are clipped)


@dataclass
class RosbagImport:
    """A log imported from a bag, and what the import found (:meth:`summary` says it in words)."""

    log: pd.DataFrame  #: the trajectory log (trial, t, states, cmd0..cmd{T-1}, stamp)
    bag: Path
    odometry: str  #: "topic (type): n messages, frames ..."
    commands: str
    thrusters: int
    thrusters_from: str  #: where the thruster count came from
    rate: float
    gaps: list[Gap] = field(default_factory=list)  #: the holes that split trials (times relative to t = 0)
    dropped: list[tuple[float, float]] = field(default_factory=list)  #: pieces too short for a trial
    warnings: list[str] = field(default_factory=list)

    def summary(self) -> str:
        trials = [(tr, g["t"].iloc[0], g["t"].iloc[-1], len(g)) for tr, g in self.log.groupby("trial", sort=False)]
        lines = [f"bag {self.bag}",
                 f"odometry {self.odometry}",
                 f"commands {self.commands}",
                 f"{self.thrusters} thrusters ({self.thrusters_from}); resampled at {self.rate:g} Hz: "
                 f"{len(trials)} trial{'s' if len(trials) != 1 else ''}, {len(self.log)} rows"]
        lines += [f"  trial {tr}: t = {a:.3f} .. {b:.3f} s, {n} rows" for tr, a, b, n in trials]
        lines += [f"gap: {g.source} has no message for {g.length:.3f} s after t = {g.start:.3f} s: trial split there"
                  for g in self.gaps]
        lines += [f"dropped: t = {a:.3f} .. {b:.3f} s between gaps (fewer than 2 samples)" for a, b in self.dropped]
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


# ----------------------------------------------------------------------------------------- frames

def convert_odometry(pos, quat, lin, ang, *, world_frame: str = "enu", body_frame: str = "flu",
                     twist_frame: str = "child", com_offset=None):
    """Odometry (positions (n, 3), quaternions (n, 4) xyzw, linear and angular twist (n, 3)) in the
    log's conventions: COM positions in the z-up world, world-from-FLU-body quaternions, and the
    body velocities (n, 6) of the COM.

    ``twist_frame`` ``"child"`` (nav_msgs/Odometry's definition: the body frame) or ``"world"``
    (the pose's frame, as some drivers publish it). ``com_offset`` is the COM's position relative to
    the odometry frame's origin, in the log's body axes (x forward, y left, z up) [m].
    """
    from scipy.spatial.transform import Rotation

    W, B = _frame(WORLD_FRAMES, world_frame, "world frame"), _frame(BODY_FRAMES, body_frame, "body frame")
    R = W @ Rotation.from_quat(np.asarray(quat, dtype=np.float64)).as_matrix() @ B.T
    p = np.asarray(pos, dtype=np.float64) @ W.T
    lin, ang = np.asarray(lin, dtype=np.float64), np.asarray(ang, dtype=np.float64)
    if twist_frame == "child":
        v, w = lin @ B.T, ang @ B.T
    elif twist_frame == "world":
        v, w = np.einsum("nji,nj->ni", R, lin @ W.T), np.einsum("nji,nj->ni", R, ang @ W.T)
    else:
        raise InputError(f"twist frame must be 'child' or 'world', got {twist_frame!r}")
    if com_offset is not None:
        r = np.asarray(com_offset, dtype=np.float64)
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise InputError(f"COM offset must be three finite numbers [m], got {com_offset!r}")
        p = p + R @ r
        v = v + np.cross(w, r)
    return p, Rotation.from_matrix(R).as_quat(), np.concatenate([v, w], axis=1)


def _frame(table: dict, name: str, what: str) -> np.ndarray:
    if name not in table:
        raise InputError(f"{what} must be one of {', '.join(table)}, got {name!r}")
    return table[name]


# ------------------------------------------------------------------------------ mixer and mapping

def read_mixer(path: str | os.PathLike) -> np.ndarray:
    """A mixer matrix (thrusters x channels) from a CSV file of numbers: one row per thruster, one
    column per channel, no header; blank lines and ``#`` comments are skipped."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"mixer file '{path}' does not exist")
    rows, lines = [], []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        row = []
        for j, cell in enumerate(text.split(","), start=1):
            try:
                value = float(cell)
            except ValueError:
                raise InputError(f"{path}: line {n}, column {j}: not a number: {cell.strip()!r}") from None
            if not np.isfinite(value):
                raise InputError(f"{path}: line {n}, column {j}: value is not finite ({cell.strip()})")
            row.append(value)
        if rows and len(row) != len(rows[0]):
            raise InputError(f"{path}: line {n} has {len(row)} columns, line {lines[0]} has {len(rows[0])}; "
                             "a mixer has one row per thruster and one column per channel")
        rows.append(row)
        lines.append(n)
    if not rows:
        raise InputError(f"{path}: the mixer has no rows (one row per thruster, one column per channel)")
    return np.array(rows)


def parse_channel_map(spec) -> list[tuple[int, float]]:
    """Thruster k takes source value ``index`` times ``sign``: from ``"2,0,-1"`` (or a list of such
    items; a leading ``-`` reverses the thruster, ``-0`` included)."""
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out = []
    for k, item in enumerate(items):
        text = str(item).strip()
        sign = -1.0 if text.startswith("-") else 1.0
        digits = text.lstrip("+-")
        if not digits.isdigit():
            raise InputError(f"channel map: item {k} ({text!r}) is not a source index (e.g. 3, or -3 for reversed)")
        out.append((int(digits), sign))
    if not out:
        raise InputError("channel map is empty")
    return out


# ----------------------------------------------------------------------------------------- the bag

def _open(bag: Path):
    require_rosbags()
    from rosbags.highlevel import AnyReader

    if not bag.exists():
        raise InputError(f"bag '{bag}' does not exist (a rosbag2 folder with metadata.yaml, or a ROS 1 .bag file)")
    if bag.is_file() and bag.suffix in (".db3", ".mcap") and (bag.parent / "metadata.yaml").is_file():
        bag = bag.parent
    if bag.is_dir() and not (bag / "metadata.yaml").is_file():
        raise InputError(f"{bag}: not a rosbag2 folder (no metadata.yaml in it)")
    if bag.is_file() and bag.suffix != ".bag":
        raise InputError(f"{bag}: not a bag (a rosbag2 folder with metadata.yaml, or a ROS 1 .bag file)")
    reader = AnyReader([bag], default_typestore=typestore())
    try:
        reader.open()
    except Exception as e:  # rosbags' reader errors: a broken file, unknown storage, bad metadata
        raise InputError(f"{bag}: cannot be read as a ROS bag: {e}") from e
    return reader, bag


def _connections(reader, bag: Path, topic: str, accepted: tuple[str, ...], option: str) -> tuple[str, list]:
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        have = sorted({(c.topic, c.msgtype) for c in reader.connections})
        listing = ", ".join(f"{t} ({m})" for t, m in have) or "no topics"
        raise InputError(f"{bag}: no topic '{topic}' ({option}); the bag has {listing}")
    types = sorted({c.msgtype for c in conns})
    if len(types) != 1 or types[0] not in accepted:
        raise InputError(f"{bag}: topic '{topic}' ({option}) is {' and '.join(types)}, "
                         f"expected {' or '.join(accepted)}")
    msgtype = types[0]
    if msgtype not in reader.typestore.fielddefs:  # a bag that defines some of its types but not this one
        ours = typestore()
        reader.typestore.register({k: v for k, v in ours.fielddefs.items() if k not in reader.typestore.fielddefs})
    return msgtype, conns


def _messages(reader, bag: Path, topic: str, conns: list) -> tuple[np.ndarray, list]:
    stamps, msgs = [], []
    for i, (conn, t_ns, raw) in enumerate(reader.messages(connections=conns)):
        try:
            msgs.append(reader.deserialize(raw, conn.msgtype))
        except Exception as e:
            raise InputError(f"{_where(bag, topic, i)}: cannot be decoded as {conn.msgtype}: {e}") from e
        stamps.append(t_ns)
    if not msgs:
        raise InputError(f"{bag}: topic '{topic}' has no messages")
    return np.array(stamps, dtype=np.int64), msgs


def _where(bag: Path, topic: str, i: int) -> str:
    return f"{bag}: topic '{topic}', message {i + 1}"


# -------------------------------------------------------------------------------------- odometry

def _odometry(bag, topic, t_bag, msgs, stamps: str, warnings: list[str]):
    pos = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in msgs])
    o = [m.pose.pose.orientation for m in msgs]
    quat = np.array([[q.x, q.y, q.z, q.w] for q in o])
    lin = np.array([[m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z] for m in msgs])
    ang = np.array([[m.twist.twist.angular.x, m.twist.twist.angular.y, m.twist.twist.angular.z] for m in msgs])
    for name, a in (("pose.pose.position", pos), ("pose.pose.orientation", quat), ("twist.twist.linear", lin),
                    ("twist.twist.angular", ang)):
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(f"{_where(bag, topic, i)}: {name} is not finite ({list(a[i])})"
                             + (f" (and {bad.sum() - 1} more messages)" if bad.sum() > 1 else ""))
    norm = np.linalg.norm(quat, axis=1)
    bad = np.abs(norm - 1.0) > QUAT_NORM_TOL
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{_where(bag, topic, i)}: pose.pose.orientation has norm {norm[i]:.6g}, "
                         f"not within {QUAT_NORM_TOL:g} of 1")
    quat = quat / norm[:, None]
    if stamps == "header":
        t = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs], dtype=np.int64)
        if (t == 0).any():
            i = int(np.flatnonzero(t == 0)[0])
            raise InputError(f"{_where(bag, topic, i)}: header.stamp is zero (not set); use the bag's times "
                             "(--stamps bag)")
        offset = float(np.median(t_bag - t)) * 1e-9
        if abs(offset) > 1.0:
            warnings.append(f"odometry header stamps are {offset:.3g} s behind the bag's times: different clocks? "
                            "Commands always use the bag's times (--stamps bag aligns both)")
    elif stamps == "bag":
        t = t_bag
    else:
        raise InputError(f"stamps must be 'bag' or 'header', got {stamps!r}")
    order = np.argsort(t, kind="stable")
    if (np.diff(order) != 1).any():
        warnings.append(f"odometry: {int((np.diff(t) < 0).sum())} messages out of time order (sorted)")
    t, pos, quat, lin, ang = t[order], pos[order], quat[order], lin[order], ang[order]
    keep = np.r_[t[1:] != t[:-1], True]  # of messages with one time stamp, the last counts
    if not keep.all():
        warnings.append(f"odometry: {int((~keep).sum())} messages repeat the previous time stamp (the last kept)")
    frames = sorted({(m.header.frame_id, m.child_frame_id) for m in msgs})
    return t[keep], pos[keep], quat[keep], lin[keep], ang[keep], frames


def _frame_hints(frames, world_frame: str, body_frame: str, warnings: list[str]) -> None:
    """Warn where the frame names suggest conventions other than the ones chosen."""
    for parent, child in frames:
        for name, chosen, other in ((parent, world_frame, "ned" if world_frame == "enu" else "enu"),
                                    (child, body_frame, "frd" if body_frame == "flu" else "flu")):
            if other in name.lower() and chosen not in name.lower():
                warnings.append(f"odometry frame '{name}' looks {other.upper()}, but it is read as {chosen.upper()} "
                                f"(--{'world' if name == parent else 'body'}-frame)")


# -------------------------------------------------------------------------------------- commands

def _source_values(bag, topic, msgtype, msgs, pwm_neutral, pwm_range, warnings) -> tuple[np.ndarray, int, str, str]:
    """Each message's values in [-1, 1] (n, C); how many are meaningful, and where that count comes
    from; what the values are (motors, channels, values)."""
    if msgtype == PX4_MOTORS:
        c = np.array([np.asarray(m.control, dtype=np.float64) for m in msgs])
        flags = np.array([int(m.reversible_flags) for m in msgs], dtype=np.int64)
        reversible = ((flags[:, None] >> np.arange(c.shape[1])) & 1).astype(bool)
        nan = np.isnan(c)
        bad = np.isinf(c) | (~nan & (c > 1.0 + _CMD_TOL)) | (~nan & reversible & (c < -1.0 - _CMD_TOL))
        if bad.any():
            i, j = map(int, np.argwhere(bad)[0])
            raise InputError(f"{_where(bag, topic, i)}: control[{j}] = {c[i, j]:.6g} is outside "
                             f"{'[-1, 1]' if reversible[i, j] else '[0, 1] (motor not reversible)'}")
        # NaN: disarmed, motor stopped; < 0 on a motor that is not reversible: PX4 stops it too
        values = np.where(nan | (~reversible & (c < 0)), 0.0, np.clip(c, -1.0, 1.0))
        active = np.flatnonzero(~nan.all(axis=0))
        n = int(active[-1]) + 1 if len(active) else 0
        return values, n, "the motors PX4 drives, the others NaN", "motors"
    if msgtype == MAVROS_RC:
        pwm = np.array([np.asarray(m.channels, dtype=np.float64) for m in msgs])
        values = (pwm - pwm_neutral) / pwm_range
        values[pwm == 0] = 0.0  # CHAN_RELEASE: back to the pilot's input, taken as neutral
        values[pwm == 65535] = np.nan  # CHAN_NOCHANGE: the previous value holds
        values = pd.DataFrame(values).ffill().fillna(0.0).to_numpy()
        over = np.abs(values) > 1.0 + _CMD_TOL
        if over.any():
            warnings.append(f"commands: {int(over.sum())} channel values beyond PWM {pwm_neutral:g} +- {pwm_range:g} "
                            "us, clipped to full scale")
        return np.clip(values, -1.0, 1.0), values.shape[1], "the message size", "channels"
    sizes = np.array([len(m.data) for m in msgs])
    if (sizes != sizes[0]).any():
        i = int(np.flatnonzero(sizes != sizes[0])[0])
        raise InputError(f"{_where(bag, topic, i)}: data has {sizes[i]} values, message 1 has {sizes[0]}")
    values = np.array([np.asarray(m.data, dtype=np.float64) for m in msgs]).reshape(len(msgs), sizes[0])
    bad = ~np.isfinite(values) | (np.abs(values) > 1.0 + _CMD_TOL)
    if bad.any():
        i, j = map(int, np.argwhere(bad)[0])
        raise InputError(f"{_where(bag, topic, i)}: data[{j}] = {values[i, j]:.6g} is not a command in [-1, 1]")
    return np.clip(values, -1.0, 1.0), int(sizes[0]), "the message size", "values"


def _thruster_commands(bag, topic, msgtype, values, n_src, inferred, unit, *, thrusters, thrusters_given, mixer,
                       mixer_name, channel_map, warnings) -> tuple[np.ndarray, int, str]:
    width = values.shape[1]
    if mixer is not None:
        M = np.asarray(mixer, dtype=np.float64)
        if M.ndim != 2 or M.size == 0:
            raise InputError(f"mixer {mixer_name}: expected a matrix (thrusters x channels), got shape {M.shape}")
        if thrusters is not None and M.shape[0] != thrusters:
            raise InputError(f"mixer {mixer_name} has {M.shape[0]} rows but {thrusters_given} has {thrusters} "
                             "thrusters (one row per thruster)")
        if M.shape[1] > width:
            raise InputError(f"mixer {mixer_name} has {M.shape[1]} columns but the messages of '{topic}' "
                             f"({msgtype}) have {width} {unit} (one column per channel)")
        a = values[:, :M.shape[1]] @ M.T
        over = np.abs(a) > 1.0 + _CMD_TOL
        if over.any():
            warnings.append(f"commands: the mixer gives {int(over.sum())} thruster commands beyond [-1, 1], clipped")
        return np.clip(a, -1.0, 1.0), M.shape[0], thrusters_given if thrusters is not None else "the mixer's rows"
    if msgtype == MAVROS_RC:
        raise InputError(f"topic '{topic}' carries RC channels ({MAVROS_RC}): give the mixer from channels to "
                         "thrusters (--mixer FILE.csv, thrusters x channels)")
    if channel_map is not None:
        cmap = parse_channel_map(channel_map)
        if thrusters is not None and len(cmap) != thrusters:
            raise InputError(f"channel map has {len(cmap)} items but {thrusters_given} has {thrusters} thrusters "
                             "(one source index per thruster)")
        bad = [i for i, _ in cmap if i >= width]
        if bad:
            raise InputError(f"channel map names source {bad[0]}, but the messages of '{topic}' ({msgtype}) have "
                             f"{width} values (0 .. {width - 1})")
        a = np.stack([s * values[:, i] for i, s in cmap], axis=1)
        return a, len(cmap), thrusters_given if thrusters is not None else "the channel map"
    n = thrusters if thrusters is not None else n_src
    if n < 1:
        raise InputError(f"topic '{topic}' never commands a motor (all values NaN): cannot tell the thruster count")
    if n > width:
        raise InputError(f"{thrusters_given} has {n} thrusters but the messages of '{topic}' ({msgtype}) have "
                         f"{width} {unit}: give --map or --mixer")
    if n < n_src and np.any(values[:, n:] != 0.0):
        raise InputError(f"the messages of '{topic}' ({msgtype}) command {n_src} {unit} but "
                         f"{thrusters_given} has {n} thrusters: give --map or --mixer to say which is which")
    return values[:, :n], n, thrusters_given if thrusters is not None else inferred


# --------------------------------------------------------------------------------------- import

def import_rosbag(bag: str | os.PathLike, *, odometry: str, commands: str, rate: float = DEFAULT_RATE,
                  world_frame: str = "enu", body_frame: str = "flu", twist_frame: str = "child",
                  com_offset=None, stamps: str = "bag", max_gap: float = DEFAULT_MAX_GAP,
                  max_command_gap: float | None = None, thrusters: int | None = None,
                  thrusters_from: str = "the vehicle", mixer=None, channel_map=None,
                  pwm_neutral: float = PWM_NEUTRAL, pwm_range: float = PWM_RANGE) -> RosbagImport:
    """Read odometry and thruster commands from a bag into a trajectory log at ``rate`` [Hz].

    ``odometry``: a ``nav_msgs/msg/Odometry`` topic; ``commands``: a ``px4_msgs/msg/ActuatorMotors``,
    ``mavros_msgs/msg/OverrideRCIn`` or ``std_msgs/msg/Float64MultiArray`` (or Float32) topic.
    Frames: see the module's docstring (``world_frame`` enu|ned, ``body_frame`` flu|frd,
    ``twist_frame`` child|world, ``com_offset`` [m]). ``stamps``: ``"bag"`` (record times, the
    default: the commands carry no ROS stamp, so both topics share one clock) or ``"header"`` (the
    odometry's ``header.stamp``).

    The grid runs from the first time both topics have data to the last odometry message, at
    ``t = k / rate`` from there. Odometry is interpolated (positions and velocities linearly,
    orientations by slerp), commands are held (zero-order). An odometry step longer than
    ``max_gap`` [s], or a command step longer than ``max_command_gap`` (when given), is a gap:
    not interpolated across, it ends one trial and starts the next.

    Thruster commands: ``mixer`` (a (thrusters x channels) matrix, or a CSV file for
    :func:`read_mixer`) maps the message's values to thrusters (required for RC channels, which
    are first normalised as ``(pwm - pwm_neutral) / pwm_range``); else ``channel_map``
    (:func:`parse_channel_map`) picks and signs them; else value k drives thruster k.
    ``thrusters`` (the vehicle's count, named ``thrusters_from`` in messages) is checked against
    them; without it the count is the mixer's rows, the map's length or the message's size.
    """
    if not (np.isfinite(rate) and rate > 0):
        raise InputError(f"rate must be a positive number of Hz, got {rate}")
    for name, value in (("max_gap", max_gap), ("max_command_gap", max_command_gap)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise InputError(f"{name} must be a positive number of seconds, got {value}")
    if not (np.isfinite(pwm_range) and pwm_range > 0):
        raise InputError(f"PWM range must be a positive number of microseconds, got {pwm_range}")
    if thrusters is not None and int(thrusters) < 1:
        raise InputError(f"the thruster count must be at least 1, got {thrusters}")
    if mixer is not None and channel_map is not None:
        raise InputError("give a mixer or a channel map, not both")
    mixer_name = "(matrix)"
    if isinstance(mixer, (str, os.PathLike)):
        mixer_name = str(mixer)
        mixer = read_mixer(mixer)
    _frame(WORLD_FRAMES, world_frame, "world frame")
    _frame(BODY_FRAMES, body_frame, "body frame")

    warnings: list[str] = []
    reader, bag = _open(Path(bag))
    try:
        odo_type, odo_conns = _connections(reader, bag, odometry, ODOMETRY_TYPES, "--odometry")
        cmd_type, cmd_conns = _connections(reader, bag, commands, COMMAND_TYPES, "--commands")
        t_bag, odo_msgs = _messages(reader, bag, odometry, odo_conns)
        t_cmd, cmd_msgs = _messages(reader, bag, commands, cmd_conns)
    finally:
        reader.close()

    t_odo, pos, quat, lin, ang, frames = _odometry(bag, odometry, t_bag, odo_msgs, stamps, warnings)
    if len(t_odo) < 2:
        raise InputError(f"{bag}: topic '{odometry}' has {len(t_odo)} distinct time stamp; at least two are needed")
    _frame_hints(frames, world_frame, body_frame, warnings)
    pos, quat, vel = convert_odometry(pos, quat, lin, ang, world_frame=world_frame, body_frame=body_frame,
                                      twist_frame=twist_frame, com_offset=com_offset)
    values, n_src, inferred, unit = _source_values(bag, commands, cmd_type, cmd_msgs, pwm_neutral, pwm_range,
                                                   warnings)
    cmds, n_thr, n_from = _thruster_commands(bag, commands, cmd_type, values, n_src, inferred, unit,
                                             thrusters=None if thrusters is None else int(thrusters),
                                             thrusters_given=thrusters_from, mixer=mixer, mixer_name=mixer_name,
                                             channel_map=channel_map, warnings=warnings)
    keep = np.r_[t_cmd[1:] != t_cmd[:-1], True]  # of commands with one time stamp, the last one holds
    t_cmd, cmds = t_cmd[keep], cmds[keep]

    # one clock in seconds from the first time both topics have data
    t_ref = max(int(t_odo[0]), int(t_cmd[0]))
    to, tc = (t_odo - t_ref) * 1e-9, (t_cmd - t_ref) * 1e-9
    end = to[-1]
    if end <= 0:
        raise InputError(f"{bag}: the commands on '{commands}' start {(t_cmd[0] - t_odo[-1]) * 1e-9:.3f} s after "
                         f"the last odometry message on '{odometry}': no time with both"
                         + "".join(f"; {w}" for w in warnings if "clocks" in w))
    step = float(np.median(np.diff(to)))
    if step > max_gap:
        raise InputError(f"max_gap {max_gap:g} s is shorter than the odometry's median step {step:.3g} s "
                         f"('{odometry}'): every step would be a gap")
    if -to[0] > 1.0 / rate:
        warnings.append(f"odometry: the first {-to[0]:.3g} s precede the first command and are left out")
    gaps = [g for g in find_gaps(to, max_gap, "odometry") if g.end > 0]
    tc_end = np.r_[tc, max(end, tc[-1])]  # the last command holds to the end: a gap too if long
    if max_command_gap is not None:
        gaps += [g for g in find_gaps(tc_end, max_command_gap, "commands") if g.end > 0 and g.start < end]
    else:
        long = find_gaps(tc_end, max_gap, "commands")
        if long:
            warnings.append(f"commands: {len(long)} step{'s' if len(long) > 1 else ''} longer than {max_gap:g} s "
                            f"(the longest {max(g.length for g in long):.3g} s), held across "
                            "(--max-command-gap splits there)")
    gaps.sort(key=lambda g: g.start)
    pieces, dropped = grid_pieces(0.0, end, rate, gaps)
    if not pieces:
        raise InputError(f"{bag}: no stretch of at least two samples at {rate:g} Hz between the gaps of "
                         f"'{odometry}' and '{commands}'")

    rows = []
    for k, tg in enumerate(pieces):
        p, q, v = interpolate_states(to, pos, quat, vel, tg)
        frame = pd.DataFrame({"trial": str(k), "t": tg})
        frame[list(POSITION_COLUMNS)] = p
        frame[list(QUATERNION_COLUMNS)] = q
        frame[list(VELOCITY_COLUMNS)] = v
        frame[[f"cmd{j}" for j in range(n_thr)]] = hold(tc, cmds, tg)
        frame["stamp"] = t_ref * 1e-9 + tg  # [s] the bag's clock (extra column)
        rows.append(frame)
    odo_desc = (f"'{odometry}' ({odo_type}): {len(odo_msgs)} messages, "
                f"{', '.join(f'{a} -> {b}' for a, b in frames)}, read as world {world_frame.upper()}, "
                f"body {body_frame.upper()}, twist in the {'body' if twist_frame == 'child' else 'world'} frame, "
                f"{'header' if stamps == 'header' else 'bag'} times")
    cmd_desc = f"'{commands}' ({cmd_type}): {len(cmd_msgs)} messages, {values.shape[1]} {unit} each"
    return RosbagImport(log=pd.concat(rows, ignore_index=True), bag=bag, odometry=odo_desc, commands=cmd_desc,
                        thrusters=n_thr, thrusters_from=n_from, rate=rate, gaps=gaps,
                        dropped=[(float(d[0]), float(d[-1])) for d in dropped], warnings=warnings)
