"""Deadlines that a timer callback checks, safe against a process that ran late.

A process stopped or starved of CPU past a deadline wakes with the answer it was waiting for
delivered, or about to be: its middleware threads were stopped too and need moments to take
it in. And rclpy's executor runs a round's ready timers before its subscriptions and service
clients, so the checking timer runs first. It would give up on an answer that is there.

Two rules keep it waiting:
- time it did not run does not count: a RunClock, ticked by the checking timer, leaves out
  every gap between ticks longer than `stall` (a stopped or starved process), but one period;
- a Deadline is passed only at a check after one that already found the time up, so the
  executor has taken in what had come by then (the rest of that round) first.

    clock = RunClock(period=0.05)
    pending = Deadline(clock.now() + timeout)
    ...                                  # in the timer callback, every `period`:
    now = clock.tick()
    if pending.passed(now):
        give_up()

The cost: a timeout is declared one timer period late, and a stall lengthens it by its gap.
"""

import time
from collections.abc import Callable

__all__ = ["Deadline", "RunClock"]


class RunClock:
    def __init__(self, period: float, *, stall: float | None = None,
                 clock: Callable[[], float] = time.monotonic):  # fmt: skip
        self.period, self.clock = period, clock
        self.stall = 5 * period if stall is None else stall
        self.last = None  # the clock's time at the last tick
        self.skipped = 0.0  # seconds of stalls left out so far

    def tick(self) -> float:
        """The run time now, from the checking timer: a gap since the last tick longer than
        `stall` counts as one period."""
        now = self.clock()
        if self.last is not None and now - self.last > self.stall:
            self.skipped += now - self.last - self.period
        self.last = now
        return now - self.skipped

    def now(self) -> float:
        """The run time now, for a new deadline (between ticks: as of the last one's stalls)."""
        return self.clock() - self.skipped


class Deadline:
    def __init__(self, at: float):
        self.at = at  # in a RunClock's time
        self.overdue = False  # a check found the time up

    def passed(self, now: float) -> bool:
        if now < self.at:
            return False
        if self.overdue:
            return True
        self.overdue = True
        return False
