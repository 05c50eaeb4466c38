"""QoS profiles of the contract, each named for what it is."""

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

__all__ = [
    "COMMAND_QOS",
    "EVENT_LOG_QOS",
    "LATCHED_EVENTS_QOS",
    "LATCHED_QOS",
    "LOCKSTEP_QOS",
    "SENSOR_QOS",
]

# Commands and labels: reliable; the depth only absorbs bursts (lockstep never queues more
# than one).
COMMAND_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
# Camera, camera info and the sim's state: reliable, depth 10 (the contract's table).
SENSOR_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# The lockstep sim's observations (image, camera info, joint states, objects): reliable,
# keep-last LOCKSTEP_DEPTH (100). A writer keeps only its last `depth` samples for a reader's
# NACK, so a sample lost in transport to a starved reader (Fast DDS shared memory recycles
# buffers the reader has not read) is gone once the sim has run `depth` steps ahead: at 10 it
# was (a reader stopped for 15 steps lost 4 of 61 images), at 100 a reader may lag 100 steps.
# Not keep-all: a keep-all writer waits for every matched reader's acknowledgement, and a
# SIGKILLed recorder's readers stay matched until their lease ends (Fast DDS: 20 s), so after
# max_samples_per_instance (400) steps the sim's publish failed ("cannot publish data") and the
# sim died (benchmarks/close_grace.py, 16 recorder kills). History is not a matched policy:
# any reader fits.
LOCKSTEP_DEPTH = 100
LOCKSTEP_QOS = QoSProfile(depth=LOCKSTEP_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
# Latched: the last message stays available to a subscriber that starts late (Sigma, the
# episode status, the recorder status, the trainer's checkpoint).
LATCHED_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
# A reader of a latched topic that must see every message, not only the last (the session's
# monitor prints each key result): transient-local like the writer, so a late start still gets
# the last one, but keep-last 20, so two results published moments apart (a discard's answer,
# then a pause) both wait for the reader's next spin instead of the second replacing the first.
# That holds while the reader's process runs; what a stopped one lost in transport comes again
# only from the writer's history, of depth 1 (see EVENT_LOG_QOS).
LATCHED_EVENTS_QOS = QoSProfile(
    depth=20, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
# Events a reader must not miss, one message each (hsr/episode_end, dart/teleop/key_results),
# on both sides: transient-local keep-last EVENT_LOG_DEPTH (100). The writer's depth is what
# counts. A reader stopped (starved of CPU) while the latched writer of depth 1 sent 4
# episodes' statuses got only the last, whatever its own depth (1 or 20): what is lost in
# transport to a stopped reader comes again only from the writer's history. A reader that
# starts late gets the last 100 events.
EVENT_LOG_DEPTH = 100
EVENT_LOG_QOS = QoSProfile(
    depth=EVENT_LOG_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
