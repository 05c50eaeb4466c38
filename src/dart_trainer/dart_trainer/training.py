"""Fitting the image policy to the supervisor's clean labels (DART Sec. 4-5).

`fit` takes plain arrays: uint8 images (N, H, W, 3), clean labels (N, 3) and one episode id per
sample. Whole episodes are held out for validation (frames of one episode are correlated, so a
frame-wise split would overstate how well the policy generalises), unless an explicit
validation set is given (`val=`), which then replaces the split; training minimises the MSE
to the labels and stops early on the validation loss, restoring the best epoch's weights.

A policy with `pose_input` also takes the base pose of each image (`poses=`, (N, 3)); one with
a `trunk` key starts its conv layers from that pretrained trunk (dart_trainer.pretrain, read
from its cache), optionally frozen (`freeze_trunk`).

The images are preprocessed once, in chunks, into one float tensor at the net's input size on
the training device (10,000 images at 64x64 take 490 MB); batches are gathered from it.

On the CPU equal seeds give equal weights: the seed drives the initial weights (through a
forked torch RNG, so the caller's global RNG is left as it was) and the batch order (a numpy
Generator), and torch's deterministic algorithms are on while fitting.
"""

import contextlib
import copy
import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from dart_trainer.policy_net import (
    ACTION_DIM,
    CHANNELS_LAST,
    PolicyConfig,
    PolicyNet,
    channel_stats,
    check_poses,
    preprocess,
)

__all__ = [
    "TrainConfig",
    "TrainReport",
    "fit",
    "predict",
    "preload",
    "split_episodes",
]

# Full-size float bytes converted at a time. Small enough that the allocator reuses its heap
# (glibc maps fresh, zeroed pages for each block above 32 MB: that alone took 10x longer).
PRELOAD_BYTES = 8 << 20


@dataclass(frozen=True)
class TrainConfig:
    """How to fit; validated on construction."""

    # Most passes over the training episodes; early stopping may end sooner.
    epochs: int = 30
    # Samples per gradient step.
    batch_size: int = 64
    # AdamW step size and decoupled weight decay.
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    # Share of the episodes (whole episodes, at least one) held out for validation; 0: none,
    # then every epoch runs and the last one is kept.
    val_fraction: float = 0.2
    # Epochs without a new best validation loss before stopping; None: never stop early.
    patience: int | None = 5
    # Drives the initial weights, the split and the batch order.
    seed: int = 0
    # Torch device to train on: "cpu", "cuda", "cuda:1", ...
    device: str = "cpu"
    # A tqdm bar over the epochs.
    progress: bool = True
    # Samples per forward pass when validating and predicting (no gradients kept).
    eval_batch_size: int = 256
    # Random-shift augmentation: each training image moved by up to this many pixels of the
    # net's input in x and y (edges replicated), drawn anew every batch; 0: none.
    augment_shift: int = 0
    # Keep the conv layers (the trunk) as initialised: only the head is trained.
    freeze_trunk: bool = False

    def __post_init__(self):
        for name in ("epochs", "batch_size", "eval_batch_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"{name} must be a positive integer; got {value!r}")
        shift = self.augment_shift
        if isinstance(shift, bool) or not isinstance(shift, int) or shift < 0:
            raise ValueError(f"augment_shift must be an integer >= 0; got {shift!r}")
        for name in ("learning_rate", "weight_decay"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0; got {value!r}")
        if self.learning_rate == 0:
            raise ValueError("learning_rate must be > 0; got 0")
        if not isinstance(self.val_fraction, int | float) or not 0 <= self.val_fraction < 1:
            raise ValueError(f"val_fraction must be in [0, 1); got {self.val_fraction!r}")
        if self.patience is not None and (
            isinstance(self.patience, bool)
            or not isinstance(self.patience, int)
            or self.patience <= 0
        ):
            raise ValueError(f"patience must be a positive integer or None; got {self.patience!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0; got {self.seed!r}")
        try:
            torch.device(self.device)
        except (RuntimeError, TypeError) as err:
            raise ValueError(f"device must name a torch device; got {self.device!r}") from err
        for name in ("progress", "freeze_trunk"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false; got {getattr(self, name)!r}")

    @classmethod
    def from_dict(cls, data: Mapping) -> "TrainConfig":
        """From parsed YAML/JSON/parameters; unknown keys are rejected."""
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"unknown TrainConfig keys {unknown}")
        return cls(**data)


@dataclass
class TrainReport:
    """What a fit did. Epochs are 0-based indices into the loss lists."""

    train_loss: list[float] = field(default_factory=list)  # per epoch, mean over its batches
    val_loss: list[float] = field(default_factory=list)  # per epoch; empty without validation
    best_epoch: int = -1  # the epoch whose weights the model holds
    stopped_early: bool = False
    train_episodes: list = field(default_factory=list)  # episode ids, sorted
    val_episodes: list = field(default_factory=list)
    n_train_samples: int = 0
    n_val_samples: int = 0
    samples_per_s: float = 0.0  # training samples (x epochs run) per second of the whole fit
    wall_s: float = 0.0  # the whole fit: preloading, training, validation
    preload_s: float = 0.0  # of which preprocessing the images
    val_s: float = 0.0  # and validating, every epoch
    device: str = "cpu"

    @property
    def epochs_run(self) -> int:
        return len(self.train_loss)

    @property
    def best_val_loss(self) -> float | None:
        return self.val_loss[self.best_epoch] if self.val_loss else None

    def to_dict(self) -> dict:
        """Plain JSON types, with epochs_run and best_val_loss added."""
        return {**asdict(self), "epochs_run": self.epochs_run, "best_val_loss": self.best_val_loss}


def split_episodes(episode_ids, val_fraction: float, seed: int) -> tuple[list, list]:
    """(train ids, val ids), sorted: round(val_fraction * K) of the K episodes, at least one
    when val_fraction > 0, drawn by the seed; every episode lies in exactly one list."""
    episodes = np.unique(np.asarray(episode_ids))
    if val_fraction == 0:
        return episodes.tolist(), []
    if len(episodes) < 2:
        raise ValueError(
            f"validation by episode needs at least 2 episodes; got {len(episodes)} "
            "(set val_fraction=0, `train --val-fraction 0`, to train without validation)"
        )
    n_val = min(max(1, round(val_fraction * len(episodes))), len(episodes) - 1)
    held_out = np.random.default_rng(seed).choice(len(episodes), size=n_val, replace=False)
    is_val = np.zeros(len(episodes), dtype=bool)
    is_val[held_out] = True
    return episodes[~is_val].tolist(), episodes[is_val].tolist()


def preload(
    images: np.ndarray, config: PolicyConfig, device: str = "cpu", index: np.ndarray | None = None
) -> torch.Tensor:
    """preprocess(images[index]) as one float tensor on device, converted PRELOAD_BYTES at a
    time (each uint8 chunk is moved to the device before its conversion)."""
    index = np.arange(len(images)) if index is None else np.asarray(index)
    h, w = config.input_size
    out = torch.empty((len(index), 3, h, w), device=device, memory_format=CHANNELS_LAST)
    chunk_size = max(1, PRELOAD_BYTES // (4 * int(np.prod(images.shape[1:]))))
    for start in range(0, len(index), chunk_size):
        rows = index[start : start + chunk_size]
        # A run of consecutive rows (an episode's frames) is sliced, not gathered: no copy.
        chunk = images[rows[0] : rows[-1] + 1] if np.all(np.diff(rows) == 1) else images[rows]
        batch = torch.from_numpy(np.ascontiguousarray(chunk)).to(device)
        preprocess(batch, config, out=out[start : start + len(rows)])
    return out


def _device_of(model: torch.nn.Module) -> torch.device:
    return next(model.parameters()).device


@torch.inference_mode()
def _squared_error(model: PolicyNet, x: torch.Tensor, y: torch.Tensor, batch_size: int, p=None):
    """Sum of squared errors over x (poses p or None), as a 0-d tensor on the device."""
    total = torch.zeros((), device=x.device)
    for start in range(0, len(x), batch_size):
        stop = start + batch_size
        pose = None if p is None else p[start:stop]
        total += F.mse_loss(model(x[start:stop], pose), y[start:stop], reduction="sum")
    return total


def predict(
    model: PolicyNet, images: np.ndarray, batch_size: int = 64, *, poses=None
) -> np.ndarray:
    """Actions (N, 3), float64, within +-model.config.action_limits, for uint8 images
    (N, H, W, 3), evaluated in eval mode on the model's device, batch_size at a time.

    poses: (N, 3) base poses [x, y, theta], required (finite) by a pose_input policy and
    ignored by the others."""
    if batch_size <= 0:
        raise ValueError(f"batch_size must be positive; got {batch_size}")
    pose_array = check_poses(poses, len(images), model.config)
    device = _device_of(model)
    limits = np.asarray(model.config.action_limits)
    out = np.empty((len(images), ACTION_DIM))
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            for start in range(0, len(images), batch_size):
                part = np.ascontiguousarray(images[start : start + batch_size])
                if not part.flags.writeable:  # torch warns on read-only memory; copy instead
                    part = part.copy()
                batch = torch.from_numpy(part)
                pose = None
                if pose_array is not None:
                    pose = torch.from_numpy(pose_array[start : start + batch_size]).to(device)
                actions = model(preprocess(batch.to(device), model.config), pose)
                out[start : start + len(batch)] = actions.cpu().numpy()
    finally:
        model.train(was_training)
    # float32(limit) may exceed the float64 limit by an ulp: clip to the exact bound.
    return np.clip(out, -limits, limits)


@contextlib.contextmanager
def _deterministic(seed: int):
    """Seeded CPU RNG and deterministic kernels inside; the caller's state restored after."""
    previous = (
        torch.are_deterministic_algorithms_enabled(),
        torch.is_deterministic_algorithms_warn_only_enabled(),
        torch.backends.cudnn.benchmark,
        torch.backends.cudnn.deterministic,
    )
    with torch.random.fork_rng(devices=[]):
        torch.default_generator.manual_seed(seed)
        # warn_only: CUDA kernels without a deterministic variant warn instead of failing.
        torch.use_deterministic_algorithms(True, warn_only=True)
        torch.backends.cudnn.benchmark = False
        torch.backends.cudnn.deterministic = True
        try:
            yield
        finally:
            torch.use_deterministic_algorithms(previous[0], warn_only=previous[1])
            torch.backends.cudnn.benchmark, torch.backends.cudnn.deterministic = previous[2:]


def random_shift(x: torch.Tensor, shift: int) -> torch.Tensor:
    """Each image of (B, C, h, w) moved by its own uniform offset in [-shift, shift] pixels in
    x and y, edges replicated (the random-shift augmentation of DrQ, Kostrikov et al. 2020)."""
    if shift == 0:
        return x
    n, _, h, w = x.shape
    padded = F.pad(x, (shift, shift, shift, shift), mode="replicate")
    offset = torch.randint(0, 2 * shift + 1, (2, n, 1), device=x.device)
    rows = (offset[0] + torch.arange(h, device=x.device))[:, :, None]  # (B, h, 1)
    cols = (offset[1] + torch.arange(w, device=x.device))[:, None, :]  # (B, 1, w)
    picked = padded.permute(0, 2, 3, 1)[torch.arange(n, device=x.device)[:, None, None], rows, cols]
    return picked.permute(0, 3, 1, 2).contiguous(memory_format=torch.channels_last)


def _train_epoch(
    model, optimizer, x, y, order: torch.Tensor, batch_size: int, shift: int = 0, p=None
) -> float:
    """One pass in the given order (poses p or None); the mean training loss, read back once
    at the end."""
    model.train()
    total = torch.zeros((), device=x.device)
    for start in range(0, len(order), batch_size):
        batch = order[start : start + batch_size]
        optimizer.zero_grad(set_to_none=True)
        pose = None if p is None else p[batch]
        loss = F.mse_loss(model(random_shift(x[batch], shift), pose), y[batch])
        loss.backward()
        optimizer.step()
        total += loss.detach() * len(batch)
    return float(total) / len(order)


def _check_data(images, labels, episode_ids, field="images") -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(images, np.ndarray) or images.dtype != np.uint8 or images.ndim != 4:
        raise ValueError(
            f"{field} must be a uint8 array (N, H, W, 3); got {type(images).__name__} "
            f"{getattr(images, 'dtype', '')} {getattr(images, 'shape', '')}"
        )
    labels = np.asarray(labels, dtype=np.float32)
    episode_ids = np.asarray(episode_ids)
    if labels.shape != (len(images), ACTION_DIM) or episode_ids.shape != (len(images),):
        raise ValueError(
            f"need labels (N, 3) and episode_ids (N,) for N = {len(images)} images; got "
            f"labels {labels.shape} and episode_ids {episode_ids.shape}"
        )
    if len(images) == 0:
        raise ValueError("fit needs at least one sample")
    if not np.all(np.isfinite(labels)):
        raise ValueError(f"labels hold {np.sum(~np.isfinite(labels))} non-finite values")
    return labels, episode_ids


def _policy_config(images, train_index, policy_config, init) -> PolicyConfig:
    if init is not None:
        if policy_config is not None and policy_config != init.config:
            raise ValueError("policy_config differs from init.config; pass one or the other")
        return init.config
    if policy_config is not None:
        return policy_config
    # Default: the data's image size, 64x64 net input at most, the training images' statistics.
    H, W = images.shape[1:3]
    mean, std = channel_stats(images[train_index[:: max(1, len(train_index) // 2000)]])
    return PolicyConfig(image_size=(H, W), input_size=(min(64, H), min(64, W)), mean=mean, std=std)


def _check_limits(labels, policy_config: PolicyConfig, field: str = "labels") -> None:
    outside = np.abs(labels) > np.asarray(policy_config.action_limits, dtype=np.float32)
    if np.any(outside):
        raise ValueError(
            f"{np.any(outside, axis=1).sum()} {field} lie outside the action limits "
            f"{policy_config.action_limits} (largest |label| per axis "
            f"{np.abs(labels).max(axis=0).tolist()}): the bounded policy cannot fit them"
        )


def _check_val(val, images):
    """(images, labels float32, poses or None) of an explicit validation set."""
    if not isinstance(val, tuple | list) or len(val) != 3:
        raise ValueError("val must be a tuple (images, labels, poses or None)")
    val_images, val_labels, val_poses = val
    val_labels, _ = _check_data(val_images, val_labels, np.zeros(len(val_images)), "val images")
    if val_images.shape[1:] != images.shape[1:]:
        raise ValueError(f"val images are {val_images.shape[1:]}; the training images "
                         f"{images.shape[1:]}")  # fmt: skip
    return val_images, val_labels, val_poses


def _new_model(policy_config: PolicyConfig) -> PolicyNet:
    """A fresh PolicyNet, its conv layers from the pretrained trunk when the config names one."""
    model = PolicyNet(policy_config)
    if policy_config.trunk is not None:
        from dart_trainer.pretrain import load_trunk  # the trunk's cache; imports this module

        load_trunk(policy_config.trunk).load_into(model)
    return model


def fit(
    images: np.ndarray,
    labels: np.ndarray,
    episode_ids,
    config: TrainConfig | None = None,
    policy_config: PolicyConfig | None = None,
    init: PolicyNet | None = None,
    *,
    poses=None,
    val=None,
) -> tuple[PolicyNet, TrainReport]:
    """Fit a PolicyNet to (image, clean label) pairs; returns (model in eval mode, report).

    policy_config None: image size from the data, input at most 64x64, normalisation from
    (a subsample of) the training images. init: a PolicyNet to start from (copied, never
    changed); its config is used. Labels must lie within the config's action limits.
    A config with a `trunk` key (and no init) starts the conv layers from that pretrained
    trunk; its mean, std, channels and input size must be the trunk's
    (pretrain.Trunk.policy_config builds such a config).
    poses: (N, 3) base poses [x, y, theta] aligned with images; required by a pose_input
    policy, ignored otherwise. val: (images, labels, poses or None), an explicit validation
    set for early stopping; every training episode is then trained on (config.val_fraction is
    ignored).
    """
    start_time = time.perf_counter()
    config = TrainConfig() if config is None else config
    labels, episode_ids = _check_data(images, labels, episode_ids)
    if val is None:
        train_episodes, val_episodes = split_episodes(episode_ids, config.val_fraction, config.seed)
        is_val = np.isin(episode_ids, val_episodes)
        train_index, val_index = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    else:
        val_images, val_labels, val_poses = _check_val(val, images)
        train_episodes, val_episodes = np.unique(episode_ids).tolist(), []
        train_index = np.arange(len(images))
    policy_config = _policy_config(images, train_index, policy_config, init)
    _check_limits(labels, policy_config)
    pose_array = check_poses(poses, len(images), policy_config)
    if val is None:
        val_images, val_labels = images, labels
        val_pose_array = pose_array
    else:
        _check_limits(val_labels, policy_config, "val labels")
        val_pose_array = check_poses(val_poses, len(val_images), policy_config, "val poses")
        val_index = np.arange(len(val_images))
    device = torch.device(config.device)
    report = TrainReport(
        train_episodes=train_episodes,
        val_episodes=val_episodes,
        n_train_samples=len(train_index),
        n_val_samples=len(val_index),
        device=str(device),
    )
    x_train = preload(images, policy_config, device, train_index)
    x_val = preload(val_images, policy_config, device, val_index)
    y_train = torch.from_numpy(labels[train_index]).to(device)
    y_val = torch.from_numpy(val_labels[val_index]).to(device)
    p_train = p_val = None
    if pose_array is not None:
        p_train = torch.from_numpy(pose_array[train_index]).to(device)
        p_val = torch.from_numpy(val_pose_array[val_index]).to(device)
    report.preload_s = time.perf_counter() - start_time

    rng = np.random.default_rng(config.seed)
    progress = tqdm(range(config.epochs), desc="fit", unit="epoch", disable=not config.progress)
    with _deterministic(config.seed), progress:
        model = _new_model(policy_config) if init is None else copy.deepcopy(init)
        model.to(device)
        # A frozen trunk takes no gradients at all: backward stops at the head.
        model.features.requires_grad_(not config.freeze_trunk)
        optimizer = torch.optim.AdamW(
            [p for p in model.parameters() if p.requires_grad],
            lr=config.learning_rate,
            weight_decay=config.weight_decay,
        )
        best_state, best_loss, since_best = None, math.inf, 0
        for epoch in progress:
            order = torch.from_numpy(rng.permutation(len(x_train))).to(device)
            report.train_loss.append(
                _train_epoch(
                    model,
                    optimizer,
                    x_train,
                    y_train,
                    order,
                    config.batch_size,
                    config.augment_shift,
                    p_train,
                )
            )
            if not len(x_val):
                progress.set_postfix(train=f"{report.train_loss[-1]:.3g}")
                continue
            model.eval()
            val_start = time.perf_counter()
            val_total = _squared_error(model, x_val, y_val, config.eval_batch_size, p_val)
            report.val_loss.append(float(val_total) / y_val.numel())
            report.val_s += time.perf_counter() - val_start
            progress.set_postfix(
                train=f"{report.train_loss[-1]:.3g}", val=f"{report.val_loss[-1]:.3g}"
            )
            if report.val_loss[-1] < best_loss:
                best_loss, since_best, report.best_epoch = report.val_loss[-1], 0, epoch
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
                continue
            since_best += 1
            if config.patience is not None and since_best >= config.patience:
                report.stopped_early = True
                break
    model.features.requires_grad_(True)
    if best_state is not None:
        model.load_state_dict(best_state)
    else:
        report.best_epoch = report.epochs_run - 1
    model.eval()
    report.wall_s = time.perf_counter() - start_time
    report.samples_per_s = report.n_train_samples * report.epochs_run / report.wall_s
    return model, report
