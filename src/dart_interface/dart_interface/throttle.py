"""Log lines throttled by what they say, not by where they are said.

rclpy's `throttle_duration_sec` throttles per call site: one line like `f"{topic}: {err}"`
that reports every topic's errors showed the first and hid a second, different error for the
whole period. A Throttle lets each kind of text through once per `period`, the kind being
the text with its numbers masked (a stamp or a value that changes makes no new kind), and
says how many of that kind it held back since:

    self.errors = Throttle(5.0)
    if line := self.errors.line(f"{topic}: {err}"):
        self.get_logger().error(line)
"""

import re
import time
from collections.abc import Callable

__all__ = ["Throttle"]

NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", re.IGNORECASE)


class Throttle:
    def __init__(self, period: float, *, clock: Callable[[], float] = time.monotonic,
                 kinds: int = 256):  # fmt: skip
        if period < 0:
            raise ValueError(f"period must be >= 0 s; got {period}")
        self.period, self.clock, self.kinds = period, clock, kinds
        self.last = {}  # kind -> time it was let through
        self.held = {}  # kind -> lines held back since

    def line(self, text: str) -> str | None:
        """`text` to log now (with the count held back since its kind last passed), or None."""
        kind, now = NUMBER.sub("#", text), self.clock()
        last = self.last.get(kind)
        if last is not None and now - last < self.period:
            self.held[kind] = self.held.get(kind, 0) + 1
            return None
        if last is None and len(self.last) >= self.kinds:  # forget the longest quiet kind
            oldest = min(self.last, key=self.last.get)
            del self.last[oldest]
            self.held.pop(oldest, None)
        self.last[kind] = now
        held = self.held.pop(kind, 0)
        return text if not held else f"{text} ({held} more like it in the last {now - last:.1f} s)"
