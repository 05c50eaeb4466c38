"""Building the pretrained trunk: renders of the simulator with privileged targets, and its CLI.

dart_trainer.pretrain holds the trunk (its config, net, training from render arrays, cache);
the trainer never imports the simulator, so the renders it is trained on are made here, in
the package that may import both. For a TrunkConfig, `render` samples layouts with hsr_sim's
ClutterTask (the sampler of the episodes) seeded [STREAM, seed, split] (split 0: training,
1: held out), draws poses_per_layout base poses per layout uniformly from config.base_ranges
([STREAM, seed, split, 1]) and renders the head camera from each, with its targets
(`targets`: the goal's bay, the hand-to-goal offset, the occupied shelf cells). Layouts are
fresh: objects at rest where the sampler put them, no pushing is simulated. A change to the
rendering or the targets here must bump dart_trainer.pretrain.VERSION, so that old cache
entries go unused.

`build_trunk` renders and trains (the `build` that dart_trainer.pretrain.cached_trunk calls on
a miss); `ensure_trunk` turns a profile's `trunk` field into a cache key once at the start of
an experiment or a screen, building the default trunk if it is missing (~3 minutes on one
core), so that every fit after it, the trainer node's included, only loads it.

    ros2 run dart_bringup pretrain [--images N --val-images N --epochs E --seed S
                                    --cache DIR --threads T]
"""

import argparse
import time
from functools import partial

import numpy as np
import torch

from dart_trainer.pretrain import (
    DEFAULT_CACHE,
    ENV_VAR,
    STREAM,
    Renders,
    Trunk,
    TrunkConfig,
    cached_trunk,
    is_cached,
    load_trunk,
    train_trunk,
)
from hsr_sim import geometry
from hsr_sim import model as world
from hsr_sim.env import HsrClutterEnv
from hsr_sim.task import object_footprint, on_shelf

__all__ = ["build_trunk", "ensure_trunk", "hand_to_goal", "main", "occupancy", "render", "targets"]


# ---- targets ----


def hand_to_goal(base_pose, goal_xy) -> np.ndarray:
    """Goal centre minus fingertips (x, y) in the base frame, m; the fingertips at the
    expert's GRIPPER_OFFSET from the base."""
    x, y, theta = (float(v) for v in base_pose)
    rotation = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    return rotation.T @ (np.asarray(goal_xy, dtype=np.float64) - (x, y)) - world.GRIPPER_OFFSET


def occupancy(object_poses, grid=(2, 6)) -> np.ndarray:
    """(rows * cols,) 0/1, row-major: cell (row, col) covers x in SHELF_X0 + DEPTH * [row,
    row + 1] / rows and y in -WIDTH / 2 + WIDTH * [col, col + 1] / cols (col 0 at the right
    wall); 1 when the footprint of an object on the shelf overlaps it."""
    regions = [
        object_footprint(name, pose)
        for name, pose in zip(world.OBJECT_NAMES, np.asarray(object_poses), strict=True)
        if on_shelf(pose)
    ]
    rows, cols = grid
    depth, width = world.SHELF_DEPTH / rows, world.SHELF_WIDTH / cols
    cells = np.zeros(rows * cols, dtype=np.float32)
    for r in range(rows):
        x0 = world.SHELF_X0 + r * depth
        for c in range(cols):
            y_mid = -world.SHELF_WIDTH / 2 + (c + 0.5) * width
            cell = geometry.rectangle((x0, y_mid), (x0 + depth, y_mid), width)
            cells[r * cols + c] = any(geometry.overlaps(cell, region) for region in regions)
    return cells


def targets(base_pose, object_poses, grid=(2, 6)) -> tuple[int, np.ndarray, np.ndarray]:
    """(bay, offset (2,), occupancy (rows * cols,)) for base pose [x, y, theta] and object
    poses (N, 7), goal first in the order of hsr_sim.model.OBJECT_NAMES. bay 1: the goal
    stands left of the divider (y >= 0), 0: right."""
    poses = np.asarray(object_poses, dtype=np.float64)
    return int(poses[0, 1] >= 0), hand_to_goal(base_pose, poses[0, :2]), occupancy(poses, grid)


# ---- rendering and building ----


def render(config: TrunkConfig, count: int, split: int, *, progress: bool = False) -> Renders:
    """`count` renders with their targets. Layouts come from ClutterTask's sampler seeded
    [STREAM, seed, split]; base poses, uniform in config.base_ranges, from
    [STREAM, seed, split, 1]; poses_per_layout renders per layout."""
    start = time.perf_counter()
    height, width = config.image_size
    out = Renders(
        images=np.empty((count, height, width, 3), dtype=np.uint8),
        bay=np.empty(count, dtype=np.float32),
        offset=np.empty((count, 2), dtype=np.float32),
        occupancy=np.empty((count, config.cells), dtype=np.float32),
        base=np.empty((count, 3)),
    )
    low, high = np.array(config.base_ranges).T
    with HsrClutterEnv(image_width=width, image_height=height) as env:
        physics, task = env.physics, env.task
        task.seed([STREAM, config.seed, split])
        pose_rng = np.random.default_rng([STREAM, config.seed, split, 1])
        for i in range(count):
            if i % config.poses_per_layout == 0:
                task.initialize_episode(physics)
                objects = physics.object_poses()
                bay, _, cells = targets(physics.base_pose(), objects, config.grid)
            out.base[i] = pose_rng.uniform(low, high)
            physics.set_base_pose(out.base[i])
            physics.forward()
            out.images[i] = env.camera.rgb()
            out.bay[i], out.occupancy[i] = bay, cells
            out.offset[i] = hand_to_goal(out.base[i], objects[0, :2])
            if progress and (i + 1) % 4000 == 0:
                print(f"  rendered {i + 1}/{count}", flush=True)
    out.seconds = time.perf_counter() - start
    return out


def build_trunk(config: TrunkConfig, *, progress: bool = False) -> Trunk:
    """Render config.images training and config.val_images held-out renders, train and
    evaluate the trunk on them (no cache: cached_trunk(config, build=build_trunk) caches)."""
    if progress:
        print(f"rendering {config.images} + {config.val_images} images", flush=True)
    train = render(config, config.images, 0, progress=progress)
    held_out = render(config, config.val_images, 1)
    return train_trunk(config, train, held_out, progress=progress)


def ensure_trunk(trunk: str, *, cache=None, progress: bool = True) -> str:
    """The cache key a profile's `trunk` value stands for: "" (from scratch) stays "";
    "default" is TrunkConfig()'s key, its trunk built and cached first if missing; a key is
    itself, once it is checked to be in the cache (ValueError naming the field otherwise)."""
    if not isinstance(trunk, str):
        raise ValueError(f"trunk must be '', 'default' or a trunk's cache key; got {trunk!r}")
    if not trunk:
        return ""
    if trunk == "default":
        config = TrunkConfig()
        if progress and not is_cached(config.key, cache):
            print(f"trunk 'default' ({config.key}) is not built yet: building it once (about "
                  f"3 minutes on one core)", flush=True)  # fmt: skip
        return cached_trunk(config, build=partial(build_trunk, progress=progress), cache=cache).key
    return load_trunk(trunk, cache).key


# ---- the CLI ----


def main(args=None) -> int:
    defaults = TrunkConfig()
    parser = argparse.ArgumentParser(
        prog="pretrain",
        description="Build the pretrained trunk of the image policy (dart_trainer.pretrain) "
        "from renders of the simulator, once, into the trunk cache; print its held-out "
        "accuracies. A second run with the same settings reads the cache.",
    )
    parser.add_argument("--images", type=int, default=defaults.images, help="training renders")
    parser.add_argument("--val-images", type=int, default=defaults.val_images)
    parser.add_argument("--epochs", type=int, default=defaults.epochs)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--cache", default=None, help=f"cache directory (default ${ENV_VAR} "
                        f"or {DEFAULT_CACHE})")  # fmt: skip
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    ns = parser.parse_args(args)
    try:
        config = TrunkConfig(images=ns.images, val_images=ns.val_images, epochs=ns.epochs,
                             seed=ns.seed)  # fmt: skip
    except ValueError as err:
        parser.error(str(err))
    if ns.threads is not None:
        if ns.threads <= 0:
            parser.error(f"--threads must be a positive integer; got {ns.threads}")
        torch.set_num_threads(ns.threads)
    start = time.perf_counter()
    hit = is_cached(config.key, ns.cache)
    trunk = cached_trunk(config, build=partial(build_trunk, progress=True), cache=ns.cache)
    m = trunk.metrics
    print(f"trunk {trunk.key} at {trunk.path} ({'cached' if hit else 'built'} in "
          f"{time.perf_counter() - start:.1f} s)")  # fmt: skip
    print(f"  renders: {m['renders_per_s']:.0f}/s ({m['render_s']:.1f} s); training "
          f"{m['train_s']:.1f} s on {m['threads']} thread(s)")  # fmt: skip
    print(f"  held-out ({m['renders']} renders of other layouts): goal-bay accuracy "
          f"{m['bay_accuracy']:.3f}, offset error {m['offset_error_m']:.3f} m (median "
          f"{m['offset_error_median_m']:.3f}), occupancy accuracy {m['occupancy_accuracy']:.3f} "
          f"(majority {m['occupancy_base_rate']:.3f})")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
