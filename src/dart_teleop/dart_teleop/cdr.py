"""What the bag layer needs to know of serialized messages and QoS, without deserialising.

- `header_stamp(data)`: the std_msgs/Header stamp (ns) at the start of a CDR message;
- `image_size(data)`: (height, width) of a sensor_msgs/Image or CameraInfo;
- `bag_qos(profile)`: an rclpy QoSProfile as the rosbags Qos a bag records;
- `qos_from_bag(offered)`: the recorded publishers' Qos list as one publisher's QoSProfile.
"""

import struct

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

__all__ = ["bag_qos", "header_stamp", "image_size", "qos_from_bag"]

INT32_MAX, UINT32_MAX = 2**31 - 1, 2**32 - 1


def header_stamp(data: bytes) -> int:
    """Header stamp (ns) of a serialized message that starts with std_msgs/Header.

    CDR: a 4-byte encapsulation header (its second byte 1 for little endian), then
    stamp.sec (int32) and stamp.nanosec (uint32). ValueError for fewer than 12 bytes.
    """
    if len(data) < 12:
        raise ValueError(f"a CDR message with a header has at least 12 bytes; got {len(data)}")
    little = data[1] == 1
    sec, nsec = struct.unpack_from("<iI" if little else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


def image_size(data: bytes) -> tuple[int, int]:
    """(height, width) of a serialized sensor_msgs/Image or CameraInfo: both start with a
    std_msgs/Header (stamp, then frame_id as uint32 length and its bytes with the NUL), then
    uint32 height and width, 4-byte aligned from the end of the encapsulation header.
    ValueError when the bytes end before them."""
    if len(data) < 16:
        raise ValueError(f"an image message has at least 16 bytes; got {len(data)}")
    order = "<" if data[1] == 1 else ">"
    (length,) = struct.unpack_from(order + "I", data, 12)
    offset = 16 + length
    offset += -(offset - 4) % 4  # CDR aligns from after the 4-byte encapsulation header
    if offset + 8 > len(data):
        raise ValueError(f"an image message ends at byte {len(data)}, before its height and "
                         f"width at {offset}")  # fmt: skip
    return struct.unpack_from(order + "II", data, offset)


def _qos_time(duration) -> QosTime:
    """An rclpy Duration as rosbags' QosTime; rmw's "infinite" saturates as rosbag2 writes it."""
    sec, nsec = divmod(duration.nanoseconds, 1_000_000_000)
    return QosTime(min(sec, INT32_MAX), nsec if sec < INT32_MAX else UINT32_MAX)


def bag_qos(profile: QoSProfile) -> Qos:
    """rclpy's QoS profile as rosbags records it (the enums share their values)."""
    return Qos(
        QosHistory(profile.history.value),
        profile.depth,
        QosReliability(profile.reliability.value),
        QosDurability(profile.durability.value),
        _qos_time(profile.deadline),
        _qos_time(profile.lifespan),
        QosLiveliness(profile.liveliness.value),
        _qos_time(profile.liveliness_lease_duration),
        profile.avoid_ros_namespace_conventions,
    )


def qos_from_bag(offered: list[Qos]) -> QoSProfile:
    """One publisher's QoS for the recorded publishers' profiles, as `ros2 bag play` adapts them.

    Best effort if any was (a system default or unknown counts as reliable, DDS's default),
    transient_local if all were, keep_all if all were; the largest depth. Without a recorded
    depth (rosbag2 records 0), 1 for transient_local (latched: the last message), else 10.
    """

    def every(attr: str, value: str) -> bool:
        return bool(offered) and all(getattr(q, attr).name == value for q in offered)

    latched = every("durability", "TRANSIENT_LOCAL")
    best_effort = any(q.reliability.name == "BEST_EFFORT" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if every("history", "KEEP_ALL") else HistoryPolicy.KEEP_LAST,
        depth=max((q.depth for q in offered), default=0) or (1 if latched else 10),
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )
