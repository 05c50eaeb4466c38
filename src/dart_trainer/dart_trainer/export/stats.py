"""Feature statistics as LeRobot stores them (meta/stats.json, stats/* of meta/episodes).

For each feature: min, max, mean, std, count and the quantiles q01, q10, q50, q90, q99, over
frames (axis 0). Images are per channel over frames and pixels, scaled to [0, 1], shaped
(3, 1, 1), as LeRobot's compute_stats gives them. Here the quantiles are exact
(`numpy.quantile`); LeRobot approximates them with histograms.
"""

import numpy as np

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}


def vector_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Stats of (n,) or (n, d) values; (n,) features get shape (1,) stats, like LeRobot's."""
    array = np.asarray(values, dtype=np.float64)
    array = array.reshape(len(array), -1)
    stats = {
        "min": array.min(axis=0),
        "max": array.max(axis=0),
        "mean": array.mean(axis=0),
        "std": array.std(axis=0),
        "count": np.array([len(array)]),
    }
    for key, q in QUANTILES.items():
        stats[key] = np.quantile(array, q, axis=0)
    return stats


def image_stats(images: np.ndarray, max_frames: int = 100) -> dict[str, np.ndarray]:
    """Per-channel stats of (n, H, W, 3) uint8 images in [0, 1], at most max_frames sampled."""
    n = len(images)
    pick = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))
    pixels = images[pick].reshape(-1, images.shape[-1]).astype(np.float64) / 255.0
    stats = vector_stats(pixels)
    stats["count"] = np.array([len(pick)])
    return {k: v if k == "count" else v.reshape(-1, 1, 1) for k, v in stats.items()}


def to_json(stats: dict[str, dict[str, np.ndarray]]) -> dict:
    return {f: {k: np.asarray(v).tolist() for k, v in s.items()} for f, s in stats.items()}
