"""A pretrained convolutional trunk for the image policy: its config, net, training and cache.

The paper's learner started from ImageNet VGG16 features; none can be downloaded here, so the
trunk is pretrained on the project's own MuJoCo world instead. Plenty of head-camera images
(128x128, as the protocol) of random task layouts seen from random base poses, and the conv
layers of PolicyNet (identical shapes, so the weights load into its `features`) are trained,
with auxiliary heads, to read three privileged targets from each image:

  bay        the goal's bay: 1 left (y >= 0, left of the divider seen from the robot), 0 right
  offset     goal minus fingertips (x, y) in the base frame, m (the expert's GRIPPER_OFFSET)
  occupancy  which cells of a rows x cols grid over the shelf board an object's footprint
             overlaps (depth rows from the front edge, columns from the right wall)

The trainer learns from data, never from the simulator (tests/test_imports.py), so this module
holds what needs none: TrunkConfig, TrunkNet, `train_trunk` from given render arrays
(Renders), the cache and loading into PolicyNet. Rendering the layouts (hsr_sim's ClutterTask
sampler, the same as the episodes') and computing their targets is dart_bringup.pretrain's,
the package that may import both; so is the CLI that builds a trunk, and `ensure_trunk`, which
builds the default one for the experiment and the screen when it is missing. Here a trunk is
only ever loaded: `cached_trunk(config)` without a `build` refuses a missing one and names the
command that builds it.

No method's demonstrations or expert actions are used. Base poses are drawn uniformly from
BASE_RANGES, wider than the task's START_RANGES: 12 expert episodes (clean and noisy) span
base x -0.11..0.33 m, y -0.59..0.35 m, theta -0.09..0.08 rad, so the trunk sees that region
with a margin of 5-15 cm and 0.15 rad, the states a drifting policy visits.

Training is seeded and deterministic on the CPU (training._deterministic); the renders come
from their own generator streams ([STREAM, seed, 0] for training, [STREAM, seed, 1] for the
held-out renders, never an episode's integer seed). The result is cached under
`<cache>/<key>/` (trunk.pt: the features' state dict; trunk.json: config, normalisation,
held-out metrics, timings), keyed by a hash of the config and VERSION (bump it when the
rendering or targets in dart_bringup.pretrain, or the training here, change), computed once
and loaded thereafter. The cache directory: the argument, else $DART_TRUNK_CACHE, else
~/.cache/dart_teleop/trunk/.

    ros2 run dart_bringup pretrain --images 24000 --seed 0    # build (and cache) it once

    trunk = cached_trunk(TrunkConfig())            # loads; ValueError when not built
    config = trunk.policy_config(pose_input=True)  # PolicyConfig(trunk=trunk.key, ...)
    model, report = fit(images, labels, episodes, policy_config=config, poses=poses)
"""

import hashlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from dart_trainer.policy_net import PolicyConfig, PolicyNet, channel_stats
from dart_trainer.training import _deterministic, preload

__all__ = [
    "BASE_RANGES",
    "ENV_VAR",
    "STREAM",
    "VERSION",
    "Renders",
    "Trunk",
    "TrunkConfig",
    "TrunkNet",
    "build_command",
    "cache_dir",
    "cached_trunk",
    "is_cached",
    "load_trunk",
    "pretrained_trunk",
    "save_trunk",
    "train_trunk",
]

VERSION = 1  # bump when rendering, targets or training change: old cache entries go unused
STREAM = 0x7472756E6B  # "trunk": the first word of every render generator's seed
BASE_RANGES = ((-0.15, 0.40), (-0.70, 0.45), (-0.25, 0.25))  # base x, y (m), theta (rad)
OFFSET_SCALE = 0.3  # m: the offset regression's loss unit
ENV_VAR = "DART_TRUNK_CACHE"
DEFAULT_CACHE = Path("~/.cache/dart_teleop/trunk")
WEIGHTS, META = "trunk.pt", "trunk.json"


def _positive(name, value):
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"{name} must be a positive integer; got {value!r}")


@dataclass(frozen=True)
class TrunkConfig:
    """What the trunk is built from; everything that changes its weights is in the key."""

    images: int = 24000  # training renders
    val_images: int = 2000  # held-out renders (other layouts) for the printed accuracies
    poses_per_layout: int = 4  # base poses rendered per sampled layout
    seed: int = 0
    epochs: int = 10
    batch_size: int = 128
    learning_rate: float = 2e-3
    weight_decay: float = 1e-4
    grid: tuple[int, int] = (2, 6)  # occupancy cells: depth rows x width columns
    # The PolicyNet shapes it must load into.
    image_size: tuple[int, int] = (128, 128)
    input_size: tuple[int, int] = (64, 64)
    channels: tuple[int, ...] = (16, 32, 64, 64)
    hidden: int = 128  # the auxiliary heads' hidden layer
    base_ranges: tuple = BASE_RANGES

    def __post_init__(self):
        for name in ("images", "val_images", "poses_per_layout", "epochs", "batch_size", "hidden"):
            _positive(name, getattr(self, name))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0; got {self.seed!r}")
        if not self.learning_rate > 0 or not self.weight_decay >= 0:
            raise ValueError(f"learning_rate must be > 0 and weight_decay >= 0; got "
                             f"{self.learning_rate!r}, {self.weight_decay!r}")  # fmt: skip
        grid = tuple(self.grid)
        if len(grid) != 2:
            raise ValueError(f"grid must be 2 positive integers (rows, cols); got {self.grid!r}")
        for value in grid:
            _positive("grid", value)
        ranges = tuple(tuple(float(v) for v in r) for r in self.base_ranges)
        if len(ranges) != 3 or any(len(r) != 2 or not r[0] <= r[1] for r in ranges):
            raise ValueError(
                f"base_ranges must be 3 (low, high) pairs for base x, y, theta; got "
                f"{self.base_ranges!r}"
            )
        object.__setattr__(self, "grid", grid)
        object.__setattr__(self, "base_ranges", ranges)
        # Validates image_size, input_size, channels through the policy's own checks.
        policy = PolicyConfig(image_size=self.image_size, input_size=self.input_size,
                              channels=self.channels)  # fmt: skip
        for name in ("image_size", "input_size", "channels"):
            object.__setattr__(self, name, getattr(policy, name))

    def to_dict(self) -> dict:
        return json.loads(json.dumps(asdict(self)))  # tuples as lists

    @property
    def key(self) -> str:
        """16 hex digits of SHA-256 over VERSION and the config."""
        text = json.dumps({"version": VERSION, **self.to_dict()}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def cells(self) -> int:
        return self.grid[0] * self.grid[1]


# ---- the training data ----


@dataclass
class Renders:
    """Head-camera renders and their privileged targets, as dart_bringup.pretrain.render
    makes them from the simulator; any arrays of these shapes train a trunk."""

    images: np.ndarray  # (n, H, W, 3) uint8
    bay: np.ndarray  # (n,) float32 0/1
    offset: np.ndarray  # (n, 2) float32, m
    occupancy: np.ndarray  # (n, cells) float32 0/1
    base: np.ndarray  # (n, 3) base poses
    seconds: float = 0.0  # how long rendering took


# ---- the net ----


class TrunkNet(nn.Module):
    """PolicyNet's conv layers (`features`, built by PolicyNet itself) and auxiliary heads:
    one hidden layer to [bay logit, offset x, offset y, occupancy logits]."""

    def __init__(self, policy_config: PolicyConfig, hidden: int, cells: int):
        super().__init__()
        policy = PolicyNet(policy_config)
        self.features = policy.features
        flat = policy.head[1].in_features
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(flat, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, 3 + cells),
        )

    def forward(self, x):
        return self.head(self.features(x))


def _losses(out, bay, offset, cells):
    """(total, bay BCE, offset MSE in OFFSET_SCALE units, occupancy BCE)."""
    bay_loss = F.binary_cross_entropy_with_logits(out[:, 0], bay)
    offset_loss = F.mse_loss(out[:, 1:3], offset / OFFSET_SCALE)
    cell_loss = F.binary_cross_entropy_with_logits(out[:, 3:], cells)
    return bay_loss + offset_loss + cell_loss, bay_loss, offset_loss, cell_loss


@torch.inference_mode()
def _metrics(net: TrunkNet, x, renders: Renders) -> dict:
    net.eval()
    out = torch.cat([net(x[i : i + 512]) for i in range(0, len(x), 512)]).numpy()
    bay_ok = (out[:, 0] > 0) == (renders.bay > 0.5)
    error = np.linalg.norm(out[:, 1:3] * OFFSET_SCALE - renders.offset, axis=1)
    cells_ok = (out[:, 3:] > 0) == (renders.occupancy > 0.5)
    return {
        "renders": len(x),
        "bay_accuracy": float(bay_ok.mean()),
        "offset_error_m": float(error.mean()),  # mean Euclidean error
        "offset_error_median_m": float(np.median(error)),
        "occupancy_accuracy": float(cells_ok.mean()),  # over every cell of every render
        "occupancy_base_rate": float(max(renders.occupancy.mean(), 1 - renders.occupancy.mean())),
    }


# ---- the cached result ----


@dataclass(frozen=True, eq=False)
class Trunk:
    key: str
    config: TrunkConfig
    state: dict  # PolicyNet.features' state dict
    mean: tuple[float, float, float]  # the normalisation it was trained with
    std: tuple[float, float, float]
    metrics: dict = field(default_factory=dict)  # held-out accuracies, timings
    path: Path | None = None

    def policy_config(self, **fields_) -> PolicyConfig:
        """A PolicyConfig whose conv layers and input convention are this trunk's;
        `fields_` sets the others (pose_input, hidden, action_limits...)."""
        c = self.config
        return PolicyConfig(image_size=c.image_size, input_size=c.input_size,
                            channels=c.channels, mean=self.mean, std=self.std, trunk=self.key,
                            **fields_)  # fmt: skip

    def load_into(self, model: PolicyNet) -> PolicyNet:
        """Copy the trunk's weights into model.features; ValueError naming the first field
        of model.config that does not match."""
        mine = self.policy_config()
        for name in ("image_size", "input_size", "channels", "mean", "std"):
            if getattr(model.config, name) != getattr(mine, name):
                raise ValueError(
                    f"policy config {name} {getattr(model.config, name)} differs from trunk "
                    f"{self.key}'s {getattr(mine, name)} (use Trunk.policy_config())"
                )
        model.features.load_state_dict(self.state)
        return model


def cache_dir(path=None) -> Path:
    """The argument, else $DART_TRUNK_CACHE, else ~/.cache/dart_teleop/trunk."""
    chosen = path if path is not None else os.environ.get(ENV_VAR) or DEFAULT_CACHE
    return Path(chosen).expanduser()


def _check_renders(renders: Renders, config: TrunkConfig, name: str, n: int) -> None:
    """ValueError naming the array of `renders` that is not what `config` describes."""
    height, width = config.image_size
    shapes = {"images": (n, height, width, 3), "bay": (n,), "offset": (n, 2),
              "occupancy": (n, config.cells)}  # fmt: skip
    for field_, shape in shapes.items():
        value = np.asarray(getattr(renders, field_))
        if value.shape != shape:
            raise ValueError(
                f"{name}.{field_} must have shape {shape} (config image_size "
                f"{config.image_size}, grid {config.grid}); got {value.shape}"
            )
    if renders.images.dtype != np.uint8:
        raise ValueError(f"{name}.images must be uint8; got {renders.images.dtype}")


def train_trunk(
    config: TrunkConfig, train: Renders, held_out: Renders, *, progress: bool = False
) -> Trunk:
    """Train and evaluate the trunk of `config` on given renders (no cache, no simulator):
    config.images training and config.val_images held-out ones (the key says so), the
    normalisation from `train`'s images, config.epochs of AdamW in an order drawn from
    [STREAM, seed, 2], the printed accuracies on `held_out`."""
    _check_renders(train, config, "train", config.images)
    _check_renders(held_out, config, "held_out", config.val_images)
    mean, std = channel_stats(train.images[:: max(1, len(train.images) // 2000)])
    policy = PolicyConfig(image_size=config.image_size, input_size=config.input_size,
                          channels=config.channels, mean=mean, std=std)  # fmt: skip
    start = time.perf_counter()
    x = preload(train.images, policy)
    x_val = preload(held_out.images, policy)
    y = [torch.from_numpy(np.asarray(a, dtype=np.float32))
         for a in (train.bay, train.offset, train.occupancy)]  # fmt: skip
    order_rng = np.random.default_rng([STREAM, config.seed, 2])
    losses = []
    with _deterministic(config.seed):
        net = TrunkNet(policy, config.hidden, config.cells)
        optimizer = torch.optim.AdamW(net.parameters(), lr=config.learning_rate,
                                      weight_decay=config.weight_decay)  # fmt: skip
        for epoch in range(config.epochs):
            net.train()
            order = torch.from_numpy(order_rng.permutation(len(x)))
            total = torch.zeros(())
            for i in range(0, len(order), config.batch_size):
                batch = order[i : i + config.batch_size]
                optimizer.zero_grad(set_to_none=True)
                loss = _losses(net(x[batch]), *(t[batch] for t in y))[0]
                loss.backward()
                optimizer.step()
                total += loss.detach() * len(batch)
            losses.append(float(total) / len(order))
            if progress:
                print(f"  epoch {epoch + 1}/{config.epochs}: loss {losses[-1]:.4f}", flush=True)
    train_s = time.perf_counter() - start
    metrics = _metrics(net, x_val, held_out)
    render_s = train.seconds + held_out.seconds
    metrics.update(
        train_loss=losses,
        render_s=render_s,
        renders_per_s=(config.images + config.val_images) / render_s if render_s > 0 else None,
        train_s=train_s,
        threads=torch.get_num_threads(),
    )
    state = {k: v.detach().clone() for k, v in net.features.state_dict().items()}
    return Trunk(config.key, config, state, mean, std, metrics)


def _save(trunk: Trunk, directory: Path) -> Path:
    """Written into a temporary sibling and renamed into place: never half a cache entry."""
    directory.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=directory.parent))
    try:
        torch.save(trunk.state, staging / WEIGHTS)
        meta = {"version": VERSION, "key": trunk.key, "config": trunk.config.to_dict(),
                "mean": trunk.mean, "std": trunk.std, "metrics": trunk.metrics}  # fmt: skip
        (staging / META).write_text(json.dumps(meta, indent=2) + "\n")
        try:
            os.replace(staging, directory)
        except OSError:  # another process cached it meanwhile: keep theirs
            if not (directory / WEIGHTS).is_file():
                raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return directory


def save_trunk(trunk: Trunk, cache: str | os.PathLike | None = None) -> Trunk:
    """Cache `trunk` under its key (an entry already there is kept) and load it back."""
    return load_trunk(trunk.key, _save(trunk, cache_dir(cache) / trunk.key).parent)


def is_cached(key: str, cache: str | os.PathLike | None = None) -> bool:
    directory = cache_dir(cache) / str(key)
    return (directory / WEIGHTS).is_file() and (directory / META).is_file()


def build_command(config: TrunkConfig) -> str:
    """The CLI command that builds `config`'s trunk (the flags that differ from the default)."""
    mine, default = config.to_dict(), TrunkConfig().to_dict()
    differ = [name for name in mine if mine[name] != default[name]]
    flagged = ("images", "val_images", "epochs", "seed")  # dart_bringup.pretrain's flags
    flags = "".join(f" --{n.replace('_', '-')} {mine[n]}" for n in differ if n in flagged)
    rest = [n for n in differ if n not in flagged]
    command = f"`ros2 run dart_bringup pretrain{flags}`"
    if rest:
        command += f" (no flag sets {', '.join(rest)}: call dart_bringup.pretrain.build_trunk)"
    return command


def load_trunk(key: str, cache: str | os.PathLike | None = None) -> Trunk:
    """The cached trunk of `key`; ValueError naming the field and the path when it is not
    there."""
    directory = cache_dir(cache) / str(key)
    if not is_cached(key, cache):
        raise ValueError(
            f"trunk {key!r}: not in the trunk cache {directory.parent} (build it with "
            f"`ros2 run dart_bringup pretrain` and the same settings, or point "
            f"{ENV_VAR} at the cache that holds it)"
        )
    meta = json.loads((directory / META).read_text())
    config = TrunkConfig(**meta["config"])
    state = torch.load(directory / WEIGHTS, map_location="cpu", weights_only=True)
    return Trunk(key, config, state, tuple(meta["mean"]), tuple(meta["std"]),
                 meta["metrics"], directory)  # fmt: skip


def cached_trunk(
    config: TrunkConfig | None = None, *, build=None, cache: str | os.PathLike | None = None
) -> Trunk:
    """The trunk of `config` (default: TrunkConfig()) from the cache. On a miss, `build(config)`
    makes it (dart_bringup.pretrain.build_trunk renders and trains) and it is cached; without
    `build`, ValueError naming the field `trunk`, its key and the command that builds it."""
    config = TrunkConfig() if config is None else config
    if is_cached(config.key, cache):
        return load_trunk(config.key, cache)
    if build is None:
        raise ValueError(
            f"trunk {config.key!r}: not built yet (not in the trunk cache {cache_dir(cache)}); "
            f"build it once with {build_command(config)}, or point {ENV_VAR} at the cache "
            f"that holds it"
        )
    trunk = build(config)
    if not isinstance(trunk, Trunk) or trunk.key != config.key:
        raise ValueError(f"build({config.key!r}) must return that config's Trunk; got "
                         f"{getattr(trunk, 'key', trunk)!r}")  # fmt: skip
    return save_trunk(trunk, cache)


def pretrained_trunk(config: TrunkConfig | None = None, *, build=None, cache=None) -> dict:
    """The features' state dict of `config`'s trunk (cached_trunk(config, ...).state)."""
    return cached_trunk(config, build=build, cache=cache).state
