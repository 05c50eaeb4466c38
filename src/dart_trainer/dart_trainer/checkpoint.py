"""A trained policy on disk: a directory holding `model.pt` (the state dict) and `meta.json`.

meta.json (format version 1):
  format_version   1
  policy           the PolicyConfig: image_size, input_size, channels, hidden, action_limits,
                   mean, std (everything needed to rebuild the net and preprocess its images),
                   trunk (the pretrained trunk's cache key, or null: a record only, the
                   weights are all in model.pt) and pose_input (whether the net takes the
                   base pose); a policy without the last two (written before they existed)
                   reads as trunk null, pose_input false: the same net as before
  episodes         the episodes it was trained on, as the caller names them (strings or ints)
  sigma_history    the Sigmas of the rounds so far, each 3x3 over [vx, vy, wz]
  train_report     TrainReport.to_dict() of the fit, or null
  versions         {"dart_trainer": package version, "torch": torch version}
  saved_at         UTC time of saving, ISO 8601

A checkpoint is written into a temporary sibling directory and renamed into place, so a reader
never sees half of one; an existing checkpoint is replaced only with overwrite=True.
"""

import importlib.metadata
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from dart_interface.sigma import validate_sigma
from dart_trainer.policy_net import PolicyConfig, PolicyNet
from dart_trainer.training import TrainReport

__all__ = [
    "FORMAT_VERSION",
    "META_FILE",
    "MODEL_FILE",
    "Checkpoint",
    "CheckpointError",
    "code_versions",
    "load_checkpoint",
    "save_checkpoint",
]

FORMAT_VERSION = 1
MODEL_FILE = "model.pt"
META_FILE = "meta.json"
META_KEYS = (
    "format_version",
    "policy",
    "episodes",
    "sigma_history",
    "train_report",
    "versions",
    "saved_at",
)


class CheckpointError(ValueError):
    """A checkpoint that cannot be written or read as asked; the message names the path."""


@dataclass(frozen=True, eq=False)
class Checkpoint:
    path: Path
    model: PolicyNet  # in eval mode, on the device asked for
    episodes: list  # the episodes it was trained on
    sigma_history: list[np.ndarray]  # each (3, 3)
    train_report: dict | None  # TrainReport.to_dict() of its fit
    versions: dict  # code versions that wrote it
    meta: dict  # meta.json as read

    @property
    def config(self) -> PolicyConfig:
        return self.model.config


def code_versions() -> dict[str, str]:
    try:
        package = importlib.metadata.version("dart_trainer")
    except importlib.metadata.PackageNotFoundError:
        package = "0+unknown"
    return {"dart_trainer": package, "torch": torch.__version__}


def _episode_list(episodes) -> list:
    out = []
    for episode in episodes:
        if isinstance(episode, np.generic):
            episode = episode.item()
        if isinstance(episode, bool) or not isinstance(episode, str | int):
            raise CheckpointError(f"episodes must be strings or integers; got {episode!r}")
        out.append(episode)
    return out


def _sigma_list(sigma_history, where: str) -> list[np.ndarray]:
    sigmas = []
    for k, sigma in enumerate(sigma_history):
        try:
            sigmas.append(validate_sigma(sigma))
        except ValueError as err:
            raise CheckpointError(f"{where}: sigma_history[{k}]: {err}") from err
    return sigmas


def save_checkpoint(
    path,
    model: PolicyNet,
    *,
    episodes,
    sigma_history=(),
    report: TrainReport | dict | None = None,
    overwrite: bool = False,
) -> Path:
    """Write model and metadata to the directory `path`; returns it."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise CheckpointError(
            f"{path} exists; pass overwrite=True (`train --overwrite`) to replace it"
        )
    if isinstance(report, TrainReport):
        report = report.to_dict()
    meta = {
        "format_version": FORMAT_VERSION,
        "policy": model.config.to_dict(),
        "episodes": _episode_list(episodes),
        "sigma_history": [s.tolist() for s in _sigma_list(sigma_history, str(path))],
        "train_report": report,
        "versions": code_versions(),
        "saved_at": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        torch.save(state, staging / MODEL_FILE)
        (staging / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")
        if path.exists():  # overwrite: move the old one aside first, delete it after
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old.", dir=path.parent))
            os.replace(path, old / path.name)
            os.replace(staging, path)
            shutil.rmtree(old)
        else:
            os.replace(staging, path)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return path


def _read_meta(path: Path) -> dict:
    meta_path = path / META_FILE
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{meta_path}: not valid JSON: {err}") from err
    if not isinstance(meta, dict):
        raise CheckpointError(f"{meta_path}: expected a JSON object")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{meta_path}: format version {meta.get('format_version')!r} is not supported "
            f"(this code reads format version {FORMAT_VERSION})"
        )
    missing = [k for k in META_KEYS if k not in meta]
    unknown = sorted(set(meta) - set(META_KEYS))
    if missing or unknown:
        raise CheckpointError(f"{meta_path}: missing keys {missing}, unknown keys {unknown}")
    return meta


def _check_state(state, model: PolicyNet, model_path: Path) -> None:
    if not isinstance(state, dict):
        raise CheckpointError(f"{model_path}: expected a state dict; got {type(state).__name__}")
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise CheckpointError(
            f"{model_path}: state dict does not fit the policy of {META_FILE}: missing "
            f"{missing}, unexpected {unexpected}"
        )
    for name, tensor in expected.items():
        found = getattr(state[name], "shape", None)
        if found != tensor.shape:
            raise CheckpointError(
                f"{model_path}: state dict shape mismatch for {name!r}: {META_FILE}'s policy "
                f"expects {tuple(tensor.shape)}, found {tuple(found or ())}"
            )


def load_checkpoint(path, *, expect_image_size=None, device: str = "cpu") -> Checkpoint:
    """Read a checkpoint written by save_checkpoint, or raise CheckpointError saying what
    differs. expect_image_size (H, W): the camera's image size, which must be the trained one."""
    path = Path(path)
    if not path.is_dir():
        raise CheckpointError(f"no checkpoint directory at {path}")
    for name in (META_FILE, MODEL_FILE):
        if not (path / name).is_file():
            raise CheckpointError(f"{path}: missing {name}")
    meta = _read_meta(path)
    try:
        config = PolicyConfig.from_dict(meta["policy"])
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path / META_FILE}: bad policy: {err}") from err
    if expect_image_size is not None and tuple(expect_image_size) != config.image_size:
        (eh, ew), (fh, fw) = expect_image_size, config.image_size
        raise CheckpointError(
            f"{path}: image size mismatch: expected {eh}x{ew} (H x W), "
            f"the checkpoint was trained on {fh}x{fw}"
        )
    model_path = path / MODEL_FILE
    try:
        state = torch.load(model_path, map_location=device, weights_only=True)
    except Exception as err:  # torch raises many kinds for a damaged file
        raise CheckpointError(
            f"{model_path}: not a checkpoint's weights (expected a state dict written by "
            f"dart_trainer, loadable with weights_only=True); torch says: {_torch_reason(err)}"
        ) from err
    model = PolicyNet(config)
    _check_state(state, model, model_path)
    model.load_state_dict(state)
    model.to(device)
    return Checkpoint(
        path=path,
        model=model.eval(),
        episodes=_episode_list(meta["episodes"]),
        sigma_history=_sigma_list(meta["sigma_history"], str(path / META_FILE)),
        train_report=meta["train_report"],
        versions=meta["versions"],
        meta=meta,
    )


def _torch_reason(err: Exception) -> str:
    """torch's reason in one line, without its advice (load with weights_only=False, or allow
    the file's globals): both run code from the file, and a checkpoint never needs them."""
    text = " ".join(str(err).split())
    if found := re.search(r"Unsupported global: GLOBAL ([\w.]+)", text):
        return f"it holds a pickled Python object ({found.group(1)}), which a checkpoint never does"
    if "weights_only" in text.lower() or "weights only" in text.lower():
        return "it is not a plain state dict of tensors"
    return text[:200] or type(err).__name__
