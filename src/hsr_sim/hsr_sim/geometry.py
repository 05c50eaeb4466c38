"""Planar geometry on the shelf: object footprints, the gripper-goal corridor, overlap tests.

A footprint is the projection of an object's bounding box onto the horizontal plane (so a
toppled bottle gets the footprint it really covers): the 8 projected corners plus the edge
normals that can separate it from another convex polygon. Overlap is tested with the
separating axis theorem.
"""

from dataclasses import dataclass

import numpy as np

_CORNER_SIGNS = np.array(
    [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64
)


def quat_to_matrix(quat) -> np.ndarray:
    """Rotation matrix of a unit quaternion w x y z."""
    w, x, y, z = quat
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion w x y z of a rotation by `yaw` about z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _normal(direction: np.ndarray) -> np.ndarray:
    return np.array([-direction[1], direction[0]])


@dataclass(frozen=True, eq=False)  # compared by identity: the arrays have no single truth
class Polygon:
    """A convex planar region: points whose hull it is, and its candidate separating axes."""

    points: np.ndarray  # (K, 2)
    axes: np.ndarray  # (M, 2) unit vectors

    def extent(self, direction) -> float:
        """Support value: the largest projection of the polygon onto `direction`."""
        return float(np.max(self.points @ np.asarray(direction, dtype=np.float64)))


def footprint(pose, half_extents) -> Polygon:
    """Footprint of a box with `half_extents` at `pose` (x y z qw qx qy qz)."""
    pose = np.asarray(pose, dtype=np.float64)
    rotation = quat_to_matrix(pose[3:7])
    corners = pose[:2] + (_CORNER_SIGNS * half_extents) @ rotation[:2].T
    axes = [_normal(rotation[:2, i]) for i in range(3)]
    axes = [a / np.linalg.norm(a) for a in axes if np.linalg.norm(a) > 1e-9]
    return Polygon(points=corners, axes=np.array(axes))


def rectangle(start, end, width: float) -> Polygon:
    """The corridor of `width` swept from point `start` to point `end`."""
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    length = np.linalg.norm(end - start)
    along = (end - start) / length if length > 1e-9 else np.array([1.0, 0.0])
    side = _normal(along) * width / 2
    points = np.array([start + side, end + side, end - side, start - side])
    return Polygon(points=points, axes=np.array([along, _normal(along)]))


def overlaps(a: Polygon, b: Polygon) -> bool:
    """True when the two convex regions share area (touching counts as overlapping)."""
    for axis in np.concatenate([a.axes, b.axes]):
        pa, pb = a.points @ axis, b.points @ axis
        if pa.max() < pb.min() or pb.max() < pa.min():
            return False
    return True
