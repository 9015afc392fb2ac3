"""The ROS message types the bag importer reads, and a rosbags typestore that knows them.

ROS's own types (``nav_msgs``, ``std_msgs``) come from rosbags' built-in ROS 2 Humble store. The
PX4 and MAVROS types are not in it; their ``.msg`` definitions are below, as published in
``px4_msgs`` (PX4 v1.15 and later) and ``mavros_msgs`` (ROS 2 branch). A bag that embeds its own
definitions (every rosbag2 bag from ROS 2 Iron on, every MCAP bag, every ROS 1 bag) is read with
those; these are used only for types a bag does not define.

``rosbags`` is an optional dependency (``pip install "corl_warp[ros]"``), imported on first use.
"""

from __future__ import annotations

from ..errors import InputError

__all__ = ["ODOMETRY_TYPES", "PX4_MOTORS", "MAVROS_RC", "ARRAY_TYPES", "COMMAND_TYPES", "require_rosbags",
           "typestore"]

ODOMETRY_TYPES = ("nav_msgs/msg/Odometry",)
PX4_MOTORS = "px4_msgs/msg/ActuatorMotors"
MAVROS_RC = "mavros_msgs/msg/OverrideRCIn"
ARRAY_TYPES = ("std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float32MultiArray")
COMMAND_TYPES = (PX4_MOTORS, MAVROS_RC, *ARRAY_TYPES)

_DEFINITIONS = {
    PX4_MOTORS: """\
uint32 MESSAGE_VERSION = 0
uint64 timestamp
uint64 timestamp_sample
uint16 reversible_flags
uint8 ACTUATOR_FUNCTION_MOTOR1 = 101
uint8 NUM_CONTROLS = 12
float32[12] control
""",
    MAVROS_RC: """\
uint16 CHAN_RELEASE=0
uint16 CHAN_NOCHANGE=65535
uint16[18] channels
""",
}


def require_rosbags():
    """Import ``rosbags`` or say how to install it."""
    try:
        import rosbags  # noqa: F401
    except ImportError as e:
        raise InputError('reading ROS bags needs the rosbags library: pip install "corl_warp[ros]" '
                         "(or pip install rosbags)") from e
    return rosbags


def typestore():
    """A rosbags typestore: ROS 2 Humble's types plus ActuatorMotors and OverrideRCIn."""
    require_rosbags()
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name, text in _DEFINITIONS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store
