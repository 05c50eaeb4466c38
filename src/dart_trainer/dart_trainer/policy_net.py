"""The image policy: a small CNN from a head-camera RGB image to a base velocity [vx, vy, wz].

`preprocess` turns uint8 images (N, H, W, 3) into the net's input (N, 3, h, w): an area
downsample to the configured net input size, then per-channel normalisation with the mean and
standard deviation stored in the config (in units of the full 0..255 range, as fractions).
`PolicyNet` maps that input through stride-2 convolutions (`features`, the *trunk*) and one
hidden layer (`head`) to 3 outputs bounded to the action limits by `limits * tanh(.)`.

Two optional inputs (config fields whose defaults give the original net, so old checkpoints
load exactly as before):
  trunk       the cache key of a pretrained trunk (dart_trainer.pretrain) whose weights
              initialise `features` when fitting; a record only once a checkpoint holds weights.
  pose_input  the head also receives the base pose [x, y, theta] (world frame, as the sim's
              hsr/joint_states give it) as `pose_features`: [(x - cx) / sx, (y - cy) / sy,
              cos theta, sin theta], concatenated after the flattened conv features.

The config is part of a checkpoint's metadata: everything needed to rebuild the net and to
feed it the same images it was trained on.
"""

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from dart_interface.actions import limits

__all__ = [
    "ACTION_DIM",
    "CHANNELS_LAST",
    "POSE_CENTRE",
    "POSE_SCALE",
    "PolicyConfig",
    "PolicyNet",
    "channel_stats",
    "check_poses",
    "pose_features",
    "preprocess",
]

ACTION_DIM = 3  # [vx, vy, wz]
# Memory order of the net's input and conv weights. Measured on 2 CPU cores (oneDNN) for the
# default net: training 1.1-1.2x, inference up to 2x faster than contiguous NCHW. cuDNN
# supports it as well (not timed here).
CHANNELS_LAST = torch.channels_last
# Base x, y (m) normalisation of the pose input: about the centre and half-width of the region
# the expert's episodes cover (x -0.11..0.33, y -0.59..0.35 over 12 noisy episodes).
POSE_CENTRE = (0.1, -0.1)
POSE_SCALE = (0.25, 0.5)
POSE_FEATURES = 4  # [x, y, cos theta, sin theta], normalised


def _int_pair(name: str, value) -> tuple[int, int]:
    pair = tuple(value) if isinstance(value, Sequence) else ()
    if len(pair) != 2 or not all(
        isinstance(v, int | np.integer) and not isinstance(v, bool) and v > 0 for v in pair
    ):
        raise ValueError(f"{name} must be 2 positive integers (height, width); got {value!r}")
    return int(pair[0]), int(pair[1])


def _float_triple(name: str, value, *, positive: bool) -> tuple[float, float, float]:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        array = np.empty(0)
    ok = array.shape == (ACTION_DIM,) and np.all(np.isfinite(array))
    if not ok or (positive and not np.all(array > 0)):
        kind = "positive finite numbers" if positive else "finite numbers"
        raise ValueError(f"{name} must be 3 {kind}; got {value!r}")
    return tuple(float(v) for v in array)


@dataclass(frozen=True)
class PolicyConfig:
    """The net's shape and its input convention; validated on construction."""

    # (height, width) of the images the data holds (the camera's).
    image_size: tuple[int, int] = (128, 128)
    # (height, width) the images are area-downsampled to before the first convolution.
    input_size: tuple[int, int] = (64, 64)
    # Output channels of each stride-2 convolution (5x5 first, 3x3 after).
    channels: tuple[int, ...] = (16, 32, 64, 64)
    # Width of the fully connected hidden layer.
    hidden: int = 128
    # Symmetric limits |u_i| <= limits_i of [vx, vy, wz], m/s, m/s, rad/s: outputs lie within.
    action_limits: tuple[float, float, float] = tuple(limits().tolist())
    # Per-channel (r, g, b) mean and standard deviation of pixel / 255, used to normalise.
    mean: tuple[float, float, float] = (0.5, 0.5, 0.5)
    std: tuple[float, float, float] = (0.25, 0.25, 0.25)
    # Cache key of the pretrained trunk that initialises the conv layers (None: random init).
    trunk: str | None = None
    # The head also receives the normalised base pose (see pose_features).
    pose_input: bool = False

    def __post_init__(self):
        if self.trunk is not None and (not isinstance(self.trunk, str) or not self.trunk.isalnum()):
            raise ValueError(
                f"trunk must be None or a pretrained trunk's cache key (letters and digits, "
                f"as dart_trainer.pretrain prints it); got {self.trunk!r}"
            )
        if not isinstance(self.pose_input, bool):
            raise ValueError(f"pose_input must be true or false; got {self.pose_input!r}")
        image_size = _int_pair("image_size", self.image_size)
        input_size = _int_pair("input_size", self.input_size)
        if input_size[0] > image_size[0] or input_size[1] > image_size[1]:
            raise ValueError(
                f"input_size {input_size} must not exceed image_size {image_size} "
                "(the net downsamples, never upsamples)"
            )
        channels = tuple(self.channels) if isinstance(self.channels, Sequence) else ()
        if not channels or not all(
            isinstance(c, int | np.integer) and not isinstance(c, bool) and c > 0 for c in channels
        ):
            raise ValueError(
                f"channels must be a non-empty list of positive integers; got {self.channels!r}"
            )
        if isinstance(self.hidden, bool) or not isinstance(self.hidden, int) or self.hidden <= 0:
            raise ValueError(f"hidden must be a positive integer; got {self.hidden!r}")
        object.__setattr__(self, "image_size", image_size)
        object.__setattr__(self, "input_size", input_size)
        object.__setattr__(self, "channels", tuple(int(c) for c in channels))
        object.__setattr__(
            self, "action_limits", _float_triple("action_limits", self.action_limits, positive=True)
        )
        object.__setattr__(self, "mean", _float_triple("mean", self.mean, positive=False))
        object.__setattr__(self, "std", _float_triple("std", self.std, positive=True))

    def to_dict(self) -> dict:
        """Plain JSON types: tuples become lists."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Mapping) -> "PolicyConfig":
        """The inverse of to_dict; unknown keys are rejected."""
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"unknown PolicyConfig keys {unknown}")
        return cls(**data)


def channel_stats(
    images: np.ndarray, *, batch_size: int = 512
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Per-channel mean and standard deviation of uint8 images (N, H, W, 3), as pixel / 255.

    Accumulated in float64 over batches, so memory stays at one batch of floats.
    """
    images = _check_uint8(images)
    total = np.zeros(3)
    squares = np.zeros(3)
    for start in range(0, len(images), batch_size):
        batch = images[start : start + batch_size].reshape(-1, 3).astype(np.float64) / 255.0
        total += batch.sum(axis=0)
        squares += np.square(batch).sum(axis=0)
    count = len(images) * images.shape[1] * images.shape[2]
    if count == 0:
        raise ValueError("channel_stats needs at least one image")
    mean = total / count
    std = np.sqrt(np.maximum(squares / count - mean**2, 0.0))
    # A constant channel would divide by zero; any positive scale normalises it to 0.
    std = np.where(std > 1e-6, std, 1.0)
    return tuple(float(m) for m in mean), tuple(float(s) for s in std)


def _check_uint8(images) -> np.ndarray | torch.Tensor:
    dtype_ok = images.dtype in (np.uint8, torch.uint8)
    if not dtype_ok or images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(
            f"images must be uint8 RGB of shape (N, H, W, 3); got {images.dtype} "
            f"{tuple(images.shape)}"
        )
    return images


def _block_sum(images: torch.Tensor, fh: int, fw: int) -> torch.Tensor:
    """Integer sums over fh x fw pixel blocks of uint8 (n, H, W, 3) -> (n, H/fh, W/fw, 3).

    Rows, then columns, each as a few strided adds in int16 (exact up to 128 pixels a
    block): on the CPU several times faster than avg_pool2d on floats in this layout.
    """
    n, H, W, _ = images.shape
    dtype = torch.int16 if fh * fw <= 128 else torch.int32
    rows = images.contiguous().view(n, H // fh, fh, W * 3)
    acc = rows[:, :, 0].to(dtype)
    for i in range(1, fh):
        acc += rows[:, :, i]
    cols = acc.view(n, H // fh, W // fw, fw * 3)
    out = cols[..., :3].clone()
    for j in range(1, fw):
        out += cols[..., 3 * j : 3 * j + 3]
    return out


def preprocess(
    images: np.ndarray | torch.Tensor, config: PolicyConfig, *, out: torch.Tensor | None = None
) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> normalised float32 (N, 3, h, w) on the images' device, stored
    channels-last (the images' own order; the net runs fastest on it).

    A numpy array is read without a copy (and lands on the CPU); move a torch tensor to the
    GPU first to preprocess there (4x fewer bytes to transfer than floats). Temporaries are
    of the images' size: pass a few MB of images at a time. out: a float32
    (N, 3, h, w) tensor on the same device to write into (and return) instead of a new one.
    """
    images = _check_uint8(images)
    if tuple(images.shape[1:3]) != config.image_size:
        raise ValueError(
            f"images are {images.shape[1]}x{images.shape[2]} (H x W); the policy expects "
            f"{config.image_size[0]}x{config.image_size[1]}"
        )
    if isinstance(images, np.ndarray):
        images = torch.from_numpy(np.ascontiguousarray(images))
    (H, W), (h, w) = config.image_size, config.input_size
    if H % h == 0 and W % w == 0:  # area downsample, exactly: block sums / count
        x, count = _block_sum(images, H // h, W // w), (H // h) * (W // w)
    else:
        x, count = images.permute(0, 3, 1, 2).float(), 1
        x = F.interpolate(x, size=(h, w), mode="area").permute(0, 2, 3, 1)
    mean = torch.tensor(config.mean, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(config.std, device=x.device).view(1, 3, 1, 1)
    if out is None:
        out = torch.empty((len(x), 3, h, w), device=x.device, memory_format=CHANNELS_LAST)
    elif out.shape != (len(x), 3, h, w):
        raise ValueError(f"out must have shape {(len(x), 3, h, w)}; got {tuple(out.shape)}")
    # (x / count / 255 - mean) / std as one multiply-add.
    return torch.addcmul(-mean / std, x.permute(0, 3, 1, 2), 1.0 / (255.0 * count * std), out=out)


def pose_features(poses: torch.Tensor) -> torch.Tensor:
    """Base poses (N, 3) [x, y, theta] -> the net's pose input (N, 4), float32."""
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must be (N, 3) [base_x, base_y, base_theta]; got "
                         f"{tuple(poses.shape)}")  # fmt: skip
    poses = poses.float()
    centre = torch.tensor(POSE_CENTRE, device=poses.device)
    scale = torch.tensor(POSE_SCALE, device=poses.device)
    theta = poses[:, 2:3]
    return torch.cat([(poses[:, :2] - centre) / scale, torch.cos(theta), torch.sin(theta)], 1)


def check_poses(poses, n: int, config: PolicyConfig, field: str = "poses") -> np.ndarray | None:
    """poses as a float32 (n, 3) array when config.pose_input, else None (they are unused).

    A pose-input policy needs finite poses: a missing argument or a NaN (a bag recorded
    without hsr/joint_states) is a ValueError naming `field`."""
    if not config.pose_input:
        return None
    if poses is None:
        raise ValueError(
            f"{field}: the policy takes the base pose (pose_input=True); pass {field} "
            f"(N, 3) [base_x, base_y, base_theta] aligned with the images"
        )
    array = np.asarray(poses, dtype=np.float32)
    if array.shape != (n, 3):
        raise ValueError(f"{field} must be (N, 3) [base_x, base_y, base_theta] for N = {n} "
                         f"images; got {array.shape}")  # fmt: skip
    bad = ~np.all(np.isfinite(array), axis=1)
    if np.any(bad):
        raise ValueError(
            f"{field}: {int(bad.sum())} of {n} poses are not finite (NaN: no hsr/joint_states "
            f"of the image's stamp in the bag?); the policy has pose_input=True and needs "
            f"finite [base_x, base_y, base_theta]"
        )
    return array


class PolicyNet(nn.Module):
    """Preprocessed image (N, 3, h, w) [and base pose (N, 3) when config.pose_input] ->
    [vx, vy, wz] (N, 3) within +-config.action_limits."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.config = config
        layers, in_channels = [], 3
        height, width = config.input_size
        for i, out_channels in enumerate(config.channels):
            kernel = 5 if i == 0 else 3
            layers += [
                nn.Conv2d(in_channels, out_channels, kernel, stride=2, padding=kernel // 2),
                nn.ReLU(inplace=True),
            ]
            in_channels = out_channels
            # Output size of a stride-2 convolution padded by kernel // 2 (odd kernel).
            height, width = (height + 1) // 2, (width + 1) // 2
        self.features = nn.Sequential(*layers)
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(
                in_channels * height * width + POSE_FEATURES * config.pose_input, config.hidden
            ),
            nn.ReLU(inplace=True),
            nn.Linear(config.hidden, ACTION_DIM),
        )
        limits = torch.tensor(config.action_limits, dtype=torch.float32)
        # Not in the state dict: the limits live in the config (and so in meta.json).
        self.register_buffer("limits", limits, persistent=False)
        self.to(memory_format=CHANNELS_LAST)

    def forward(self, x: torch.Tensor, pose: torch.Tensor | None = None) -> torch.Tensor:
        """pose: raw base poses (N, 3), required when config.pose_input, else ignored."""
        x = x.contiguous(memory_format=CHANNELS_LAST)  # a no-op for preprocess's output
        if not self.config.pose_input:
            return self.limits * torch.tanh(self.head(self.features(x)))
        if pose is None:
            raise ValueError("pose: this PolicyNet has pose_input=True; pass the base poses")
        flat = torch.cat([self.head[0](self.features(x)), pose_features(pose)], dim=1)
        return self.limits * torch.tanh(self.head[1:](flat))
