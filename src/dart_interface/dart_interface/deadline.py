"""A deadline that a timer callback checks, safe against a process that ran late.

rclpy's executor runs a round's ready timers before its subscriptions and service clients. A
process starved of CPU (or behind a slow callback) past a deadline wakes with the answer it
was waiting for already delivered, and its checking timer runs first: it would give up on an
answer that is there. A Deadline is passed only at a check after one that already found the
time up, so the executor has taken in what had come by then (the rest of that round) first:

    pending = Deadline(time.monotonic() + timeout)
    ...                                  # in the timer callback:
    if pending.passed(time.monotonic()):
        give_up()

The cost: a timeout is declared one timer period late.
"""

__all__ = ["Deadline"]


class Deadline:
    def __init__(self, at: float):
        self.at = at  # the clock's time (time.monotonic() where the callers use it)
        self.overdue = False  # a check found the time up

    def passed(self, now: float) -> bool:
        if now < self.at:
            return False
        if self.overdue:
            return True
        self.overdue = True
        return False
