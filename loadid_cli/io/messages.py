"""The ROS message types that loadid reads, and the roles that they play for one arm.

Each sensor (arm) has the roles ``wrench`` (``geometry_msgs/msg/WrenchStamped``), ``pose``
(``PoseStamped``, ``TransformStamped`` or ``tf2_msgs/msg/TFMessage``), ``twist``
(``TwistStamped``), ``accel`` (``AccelStamped``, optional) and ``imu`` (``sensor_msgs/msg/Imu``,
optional). Every reader of ROS data (MCAP, PlotJuggler, ``ros2 topic echo``) uses these names.
"""

from __future__ import annotations

__all__ = ["ROLES", "REQUIRED_ROLES", "ROLE_TYPES", "SUPPORTED_TYPES", "normalise_type",
           "printable"]

ROLES = ("wrench", "pose", "twist", "accel", "imu")
#: Roles without which an arm cannot be estimated (a missing twist is differentiated).
REQUIRED_ROLES = ("wrench", "pose")

#: Message types each role accepts (normalised names, without ``/msg/``).
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "wrench": ("geometry_msgs/WrenchStamped",),
    "pose": ("geometry_msgs/PoseStamped", "geometry_msgs/TransformStamped", "tf2_msgs/TFMessage"),
    "twist": ("geometry_msgs/TwistStamped",),
    "accel": ("geometry_msgs/AccelStamped",),
    "imu": ("sensor_msgs/Imu",),
}
SUPPORTED_TYPES = (
    "geometry_msgs/WrenchStamped", "geometry_msgs/PoseStamped", "geometry_msgs/TwistStamped",
    "geometry_msgs/AccelStamped", "geometry_msgs/TransformStamped", "tf2_msgs/TFMessage",
    "sensor_msgs/Imu", "std_msgs/Float64", "sensor_msgs/JointState",
)


def normalise_type(name: str) -> str:
    """``geometry_msgs/msg/WrenchStamped`` (or ``geometry_msgs.msg.WrenchStamped``) to
    ``geometry_msgs/WrenchStamped``."""
    parts = [p for p in name.replace(".", "/").replace("::", "/").split("/") if p]
    if len(parts) == 3 and parts[1] == "msg":
        parts = [parts[0], parts[2]]
    return "/".join(parts)


def printable(name: str) -> str:
    """``name`` with control characters escaped (``\\n``), so that a message stays one line.

    Names read from a file (topics, types, frames, columns) may be damaged.
    """
    if name.isprintable():
        return name
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in name)
