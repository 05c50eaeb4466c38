"""QoS profiles of the contract, each named for what it is."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["COMMAND_QOS", "LATCHED_EVENTS_QOS", "LATCHED_QOS", "LOCKSTEP_QOS", "SENSOR_QOS"]

# Commands and labels: reliable; the depth only absorbs bursts (lockstep never queues more
# than one).
COMMAND_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
# Camera, camera info and the sim's state: reliable, depth 10 (the contract's table).
SENSOR_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# The lockstep sim's observations (image, camera info, joint states, objects): reliable,
# keep-all. A keep-last writer drops its oldest sample when a new one comes, acknowledged or
# not, so a sample lost in transport to a starved reader (Fast DDS shared memory recycles
# buffers the reader has not read) is gone once the sim has run `depth` steps ahead; a
# keep-all writer keeps each sample until every matched reader has acknowledged it, so the
# reader's NACK always finds it. A reader that stops acknowledging blocks the writer (the
# sim waits: lockstep has no deadline). History is not a matched policy: any reader fits.
LOCKSTEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL, depth=10, reliability=ReliabilityPolicy.RELIABLE
)
# Latched: the last message stays available to a subscriber that starts late (Sigma, the
# episode status, the recorder status, the trainer's checkpoint).
LATCHED_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
# A reader of a latched topic that must see every message, not only the last (the session's
# monitor prints each key result): transient-local like the writer, so a late start still gets
# the last one, but keep-last 20, so two results published moments apart (a discard's answer,
# then a pause) both wait for the reader's next spin instead of the second replacing the first.
LATCHED_EVENTS_QOS = QoSProfile(
    depth=20, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
