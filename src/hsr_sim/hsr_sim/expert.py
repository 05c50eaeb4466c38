"""The algorithmic supervisor: sweep the lane to the goal clear with the arm.

It maps privileged state (base pose and object poses, goal first) plus the known static
geometry (shelf, robot, object sizes) to a base velocity [vx, vy, wz]. It is a function of
the current state alone, so it corrects whatever an injected disturbance did.

The *lane* runs along the shelf depth (+x) from in front of the shelf to the goal, as wide as
the success corridor plus a margin; obstacles overlapping it block. The arm reaches straight
into the shelf, so a sideways sweep with the fingertips just in front of the goal pushes
everything in its way, at every depth up to the fingertips, to the side. The expert:

1. picks a sweep direction: the one under way, if any, else the cheaper of the two, where
   cost is the hand's way to the start plus, heavily, any room missing beyond the lane for
   the pushed obstacles,
2. brings the hand to the entry line beside the lane, opposite the sweep direction, backing
   out first in front of every object it would otherwise drag sideways,
3. goes in to the sweep depth and sweeps across the lane until no obstacle blocks it,
4. brings the fingertips to a stand-off point in the lane's centre in front of the goal,
   where the head camera sees the goal and the path from the gripper is clear.

A sweep is recognised from the state alone: the fingertips are at the sweep depth and no
blocking obstacle lies behind the hand. The heading is kept facing the shelf.
"""

import numpy as np

from hsr_sim import geometry
from hsr_sim import model as world
from hsr_sim.task import CORRIDOR_WIDTH, DIVIDER, bay_interval, object_footprint, on_shelf

LANE_MARGIN = 0.02  # m added each side of the success corridor
STANDOFF = 0.16  # m from the goal's centre to the fingertips at the end
CLEARANCE = 0.015  # m kept between the hand and objects it is not pushing yet
CONTACT_SLACK = 0.01  # m a blocking obstacle may overlap the hand's face as it goes in
DEPTH_TOLERANCE = 0.03  # m: close enough to the sweep depth to sweep
LATERAL_TOLERANCE = 0.012  # m: close enough to a lateral target to go in
SPEED = 0.2  # m/s, the hand's default top speed (Expert's top_speed)
SWEEP_SPEED = 0.15  # m/s while sweeping at the default top speed (scaled with top_speed)
GAIN = 4.0  # 1/s, proportional gain on hand position
HEADING_GAIN = 2.0  # 1/s, proportional gain on the heading (target: facing +x)
ROOM_WEIGHT = 10.0  # cost per metre of missing room beyond the lane
PILE_SLACK = 0.03  # m of room wanted beyond a pile's packed width (pushed objects turn)
_FRONT = world.SHELF_X0 - 0.05  # where the lane starts, in front of the shelf
_HAND = world.HAND_HALF_WIDTH


class Expert:
    """`act(base_pose, object_poses) -> [vx, vy, wz]` in the base frame, within `limits`.

    `top_speed` (m/s) is the hand's top speed; the sweep runs at 3/4 of it. The default is
    the actuator limit itself, so a quarter of the vx labels sit at the limit, where injected
    noise is clipped and a tanh head cannot reach: a protocol that wants the noise it asks for
    runs the expert well inside the limits (docs/results/screen_speed/). `gain` (1/s) is the
    proportional gain on the hand's position: a slower corrector (hsr_sim.human) uses less.
    """

    def __init__(self, *, limits=(0.2, 0.2, 0.2), top_speed: float = SPEED, gain: float = GAIN):
        self.limits = np.asarray(limits, dtype=np.float64)
        for name, value in (("top_speed", top_speed), ("gain", gain)):
            if isinstance(value, bool) or not 0.0 < float(value) <= 10.0:
                unit = "m/s" if name == "top_speed" else "1/s"
                raise ValueError(f"{name} must be in (0, 10] {unit}; got {value!r}")
        self.speed, self.gain = float(top_speed), float(gain)

    def act(self, base_pose, object_poses) -> np.ndarray:
        """The command for base pose [x, y, theta] and (N, 7) object poses, goal first."""
        base_pose = np.asarray(base_pose, dtype=np.float64)
        object_poses = np.asarray(object_poses, dtype=np.float64)
        if base_pose.shape != (3,):
            raise ValueError(f"base_pose must have shape (3,) [x, y, theta], got {base_pose.shape}")
        expected = (len(world.OBJECT_NAMES), 7)
        if object_poses.shape != expected:
            raise ValueError(
                f"object_poses must have shape {expected} (x y z qw qx qy qz, goal first),"
                f" got {object_poses.shape}"
            )
        theta = float(np.arctan2(np.sin(base_pose[2]), np.cos(base_pose[2])))
        rotation = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        lever = rotation @ world.GRIPPER_OFFSET
        velocity = _hand_velocity(base_pose[:2] + lever, object_poses, self.speed, self.gain)
        # The base velocity that moves the fingertips at `velocity` while turning at `wz`.
        wz = float(np.clip(-HEADING_GAIN * theta, -self.limits[2], self.limits[2]))
        linear = rotation.T @ (velocity - wz * np.array([-lever[1], lever[0]]))
        scale = max(1.0, float(np.max(np.abs(linear) / self.limits[:2])))
        return np.array([*(linear / scale), wz])


def _hand_velocity(hand: np.ndarray, poses: np.ndarray, speed: float, gain: float) -> np.ndarray:
    """World-frame fingertip velocity for fingertips at `hand` (x, y), `speed` at most."""
    goal = poses[0]
    regions = [
        object_footprint(name, pose)
        for name, pose in zip(world.OBJECT_NAMES, poses, strict=True)
        if on_shelf(pose)
    ]
    goal_region = object_footprint(world.GOAL.name, goal)
    lane_half = CORRIDOR_WIDTH / 2 + LANE_MARGIN
    lane = geometry.rectangle((_FRONT, goal[1]), goal[:2], 2 * lane_half)
    depth = goal_region.points[:, 0].min() - CLEARANCE  # fingertips just short of the goal
    obstacles = regions[1:] if on_shelf(goal) else regions
    # Obstacles wholly beside or behind the goal are out of the sweep's reach: leave them.
    blocking = [
        region
        for region in obstacles
        if geometry.overlaps(lane, region) and region.points[:, 0].min() < depth - CLEARANCE
    ]
    static = [*regions, DIVIDER]  # what the arm must not be dragged sideways through
    if not blocking:
        return _go_to(hand, np.array([goal[0] - STANDOFF, goal[1]]), static, speed, gain)
    at_depth = abs(hand[0] - depth) <= DEPTH_TOLERANCE
    bay = bay_interval(goal[1])
    sweeps = [_Sweep(hand, side, goal[1], lane_half, blocking, regions, bay) for side in (1, -1)]
    if at_depth:  # carry on with a sweep under way, else start the cheaper one
        sweep = min(sweeps, key=lambda s: (not s.under_way(hand, at_depth=True), s.cost))
    else:
        sweep = min(sweeps, key=lambda s: s.cost)
    if not sweep.under_way(hand, at_depth):
        return _go_to(hand, np.array([depth, sweep.entry]), static, speed, gain)
    if at_depth:
        return np.array([gain * (depth - hand[0]), sweep.side * speed * SWEEP_SPEED / SPEED])
    return np.array([np.clip(gain * (depth - hand[0]), -speed, speed), 0.0])


class _Sweep:
    """A sweep toward `side` (+1: +y) across the lane centred on `lane_y`, in the goal's bay.

    Its cost is the hand's way to the entry line plus, heavily, any room missing beyond the
    lane for the swept obstacles and the bystanders they would shove, up to the bay's wall
    (`bay`: its low and high y), and a penalty when the entry line leaves no room for the hand.
    """

    def __init__(self, hand, side: int, lane_y: float, lane_half: float, blocking, regions, bay):
        self.side = side
        near_wall, far_wall = sorted(side * np.asarray(bay))  # in coordinates growing to `side`

        def span(region):  # lateral extent, in coordinates growing toward `side`
            lateral = side * region.points[:, 1]
            return float(lateral.min()), float(lateral.max())

        spans = [span(region) for region in blocking]
        self.ahead = min(low for low, _ in spans)  # the first face the hand will meet
        self.last = min(high for _, high in spans)  # hand centre past it: one is left behind
        entry = min(side * lane_y - lane_half, self.ahead) - _HAND - CLEARANCE
        self.entry = side * entry
        edge = side * lane_y + lane_half
        pile_end = edge + sum(high - low for low, high in spans)  # as if they all stack up
        for region in regions:
            low, high = span(region)
            if edge < low < pile_end and region not in blocking:
                pile_end += high - low
        missing = max(0.0, pile_end + PILE_SLACK - far_wall)
        entry_fits = side * self.entry >= near_wall + _HAND + 0.005
        self.cost = abs(hand[1] - self.entry) + ROOM_WEIGHT * missing + (0 if entry_fits else 10)

    def under_way(self, hand, at_depth: bool) -> bool:
        """Whether going on (or in) sweeps every blocking obstacle.

        At the sweep depth: no blocking obstacle lies behind the hand's centre (the one being
        pushed may overlap the hand a little, or lie partly deeper than the fingertips).
        Elsewhere: the hand is at or past the entry line with every blocking obstacle ahead
        of its leading face, so going in hits none of them.
        """
        lateral = self.side * hand[1]
        if at_depth:
            return self.last > lateral
        return (
            lateral >= self.side * self.entry - LATERAL_TOLERANCE
            and self.ahead >= lateral + _HAND - CONTACT_SLACK
        )


def _go_to(hand: np.ndarray, target: np.ndarray, regions, speed: float, gain: float) -> np.ndarray:
    """Fingertip velocity toward `target` that never drags the arm sideways through objects."""
    lateral = target[1] - hand[1]
    if abs(lateral) <= LATERAL_TOLERANCE:
        return np.clip(gain * (target - hand), -speed, speed)
    # Moving sideways, the hand's leading face sweeps the band up to the target, at every
    # depth up to the fingertips; first back out in front of whatever is in that band.
    direction = np.sign(lateral)
    edges = sorted([hand[1] + direction * (_HAND - 0.005), target[1] + direction * (_HAND + 0.005)])
    in_band = [
        region.points[:, 0].min()
        for region in regions
        if region.points[:, 1].max() > edges[0] and region.points[:, 1].min() < edges[1]
    ]
    safe_depth = min(in_band, default=np.inf) - CLEARANCE
    if hand[0] > safe_depth:
        return np.array([-speed, 0.0])
    return np.array([0.0, np.clip(gain * lateral, -speed, speed)])


def rollout(env, expert: Expert, seed: int, *, noise_std: float = 0.0):
    """One episode of `expert` on `env` from `seed`, executing clip(label + N(0, s^2 I)).

    The noise has its own generator, seeded from `seed`, so runs are reproducible. Returns
    the last observation and info.
    """
    noise = np.random.default_rng([seed, 1])
    observation = env.reset(seed)
    while True:
        label = expert.act(observation.base_pose, observation.object_poses)
        executed = np.clip(
            label + noise.normal(0.0, noise_std, 3), -env.action_limits, env.action_limits
        )
        observation, info = env.step(executed)
        if info["done"]:
            return observation, info
