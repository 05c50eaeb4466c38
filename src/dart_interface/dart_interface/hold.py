"""A writer's first messages held until it has matched its readers (a start-up hold).

DDS matches a writer and a reader separately, so a node that already hears its input may not
be heard yet: what it publishes before the match never reaches, say, the recorder. With
`wanted` > 0 a StartupHold keeps the messages given to `publish` (the newest per stamp, at most
HELD_LIMIT, the oldest dropped first) until the writer counts `wanted` matched subscriptions,
or MATCH_TIMEOUT has passed since the first one was held (then it warns, naming the count it
did match), and sends them in order; after that it publishes straight through. The injector
(hsr/cmd_vel) and the policy (its output) use it; the graph builders set `wanted`.
"""

import time

from rclpy.clock import Clock, ClockType

from dart_interface.messages import stamp_key

__all__ = ["HELD_LIMIT", "HOLD_PERIOD", "MATCH_TIMEOUT", "StartupHold"]

MATCH_TIMEOUT = 10.0  # s of wall time the first messages wait for their subscriptions
HOLD_PERIOD = 0.02  # s between checks of the match count while holding
HELD_LIMIT = 200  # messages held at most (the oldest go first)


class StartupHold:
    """`publish(msg)` on `publisher` (a stamped message), held while the start-up waits.

    `count()` gives the writer-side match count (default: the publisher's); `topic` and `verb`
    word the log lines ("hsr/cmd_vel ... executing anyway")."""

    def __init__(self, node, publisher, wanted: int, *, topic: str, verb: str = "publishing",
                 count=None):  # fmt: skip
        self.node, self.publisher, self.wanted = node, publisher, wanted
        self.topic, self.verb = topic, verb
        self.count = count or publisher.get_subscription_count
        self.held = {}  # stamp -> message, until `wanted` are matched
        self.since = None  # wall time of the first held message
        self.timer = None
        if wanted > 0:
            self.timer = node.create_timer(
                HOLD_PERIOD, self.release, clock=Clock(clock_type=ClockType.STEADY_TIME)
            )

    @property
    def holding(self) -> bool:
        return self.timer is not None

    def publish(self, msg) -> None:
        if self.timer is None:
            self.publisher.publish(msg)
            return
        self.held[stamp_key(msg.header)] = msg  # a resent one: the newest
        self.since = self.since or time.monotonic()
        while len(self.held) > HELD_LIMIT:
            self.held.pop(next(iter(self.held)))
        self.release()

    def release(self) -> None:
        """End the hold once `wanted` are matched (or MATCH_TIMEOUT has passed since the first
        held message); publish what it held, in order."""
        if self.timer is None:
            return
        matched = self.count()
        waited = time.monotonic() - self.since if self.since else 0.0
        if matched < self.wanted and waited <= MATCH_TIMEOUT:
            return
        log = self.node.get_logger()
        if matched < self.wanted:
            log.warning(f"only {matched} of wait_for_subscribers={self.wanted} subscriptions on "
                        f"{self.topic} matched after {MATCH_TIMEOUT:g} s; {self.verb} anyway "
                        f"({len(self.held)} held commands go out now)")  # fmt: skip
        else:
            log.info(f"{self.topic}: wait_for_subscribers={self.wanted} matched; "
                     f"{len(self.held)} held commands go out")  # fmt: skip
        self.node.destroy_timer(self.timer)
        self.timer = None
        held, self.held = list(self.held.values()), {}
        for msg in held:
            self.publisher.publish(msg)
