"""Success rates with their uncertainty: the Wilson score interval."""

import math

__all__ = ["wilson_interval"]


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple:
    """(low, high) of the Wilson score interval for successes/trials (default 95%).

    Unlike the normal approximation it stays inside [0, 1] and is sensible at 0 or n
    successes, which small evaluations (20 starts, as in the paper) hit often.
    """
    if trials <= 0 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials > 0; got {successes}/{trials}")
    p = successes / trials
    denominator = 1 + z**2 / trials
    centre = (p + z**2 / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z**2 / (4 * trials**2)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)
