"""QoS profiles of the contract, each named for what it is."""

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["COMMAND_QOS", "LATCHED_QOS", "SENSOR_QOS"]

# Commands and labels: reliable; the depth only absorbs bursts (lockstep never queues more
# than one).
COMMAND_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
# Camera, camera info and the sim's state: reliable, depth 10 (the contract's table).
SENSOR_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# Latched: the last message stays available to a subscriber that starts late (Sigma, the
# episode status, the recorder status, the trainer's checkpoint).
LATCHED_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
