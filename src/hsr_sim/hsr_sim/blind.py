"""Blind open-loop policies: fixed base-velocity sequences that see neither image nor state.

Each is `act(t) -> [vx, vy, wz]` of the step index alone: drive in, sweep, zigzag, search one
bay beside the divider or both in turn. Their success on the expert's start seeds says how
much of the task needs perception at all (benchmarks/blind_baselines.py); a learned policy is
only evidence of imitation where it beats the best of them. ROS-free.
"""

import numpy as np

from dart_interface.actions import MAX_LINEAR

__all__ = ["BLIND", "bay", "both_bays", "drive_then_sweep", "replay", "zigzag"]

FORWARD, LATERAL = MAX_LINEAR, MAX_LINEAR  # m/s: full speed in and sideways


def zigzag(period: int, forward: float):
    """Creep in at `forward` while sweeping full speed left and right, `period` steps a side."""
    return lambda t: np.array([forward, LATERAL * (1 if (t // period) % 2 == 0 else -1), 0.0])


def drive_then_sweep(side: int, steps_in: int = 40):
    """Drive straight in for `steps_in` steps, then sweep sideways toward `side` (+1: y > 0)."""
    return lambda t: np.array([FORWARD, 0.0, 0.0] if t < steps_in else [0.0, side * LATERAL, 0.0])


def bay(side: int, shift: int = 12, period: int = 10, forward: float = 0.05):
    """Sidestep `shift` steps toward one bay (+1: y > 0), then creep in zigzagging there."""

    def act(t):
        if t < shift:
            return np.array([0.0, side * LATERAL, 0.0])
        t -= shift
        side_now = 1 if ((t + period // 2) // period) % 2 == 0 else -1
        return np.array([forward, LATERAL * side_now, 0.0])

    return act


def both_bays(first: int = 50, forward: float = 0.08):
    """Search the left bay for `first` steps, back out, sidestep, search the right bay."""
    left, right = bay(+1, forward=forward), bay(-1, shift=30, forward=forward)
    back = 15  # steps backing out at full speed

    def act(t):
        if t < first:
            return left(t)
        if t < first + back:
            return np.array([-FORWARD, 0.0, 0.0])
        return right(t - first - back)

    return act


def replay(commands: np.ndarray):
    """Play `commands` (T, 3) open loop, then stand still."""
    return lambda t: commands[t] if t < len(commands) else np.zeros(3)


BLIND = {
    "stand still": lambda t: np.zeros(3),
    "drive in": lambda t: np.array([FORWARD, 0.0, 0.0]),
    "drive in, sweep left": drive_then_sweep(+1),
    "drive in, sweep right": drive_then_sweep(-1),
    **{f"zigzag {p} steps, in at 0.1": zigzag(p, 0.1) for p in (8, 15, 25)},
    "zigzag 15 steps, in at 0.05": zigzag(15, 0.05),
    "left bay, zigzag": bay(+1),
    "right bay, zigzag": bay(-1),
    "both bays in turn": both_bays(),
}
