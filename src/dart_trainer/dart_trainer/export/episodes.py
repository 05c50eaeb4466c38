"""The frames an export writes, per recorded episode, from the one bag reader.

Every format takes the same frames: `dart_trainer.dataset` pairs each recorded image with the
clean label and the executed command of its stamp (label offset 0) and the Sigma in force;
the terminal observation, which answers nothing, is not a frame. The observation state is the
base pose the reader takes from `hsr/joint_states` by joint name ([base_x, base_y,
base_theta]); an episode whose frames lack it is refused (no NaN goes into a dataset), as is
one without images. The frame rate is the recorded one: the median image period.

    for ep in read_episodes(["data/s1"]):
        ep.images, ep.state, ep.action, ep.executed, ep.sigma, ep.success
"""

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dart_interface import names
from dart_interface.manifest import ManifestError, read_manifest
from dart_trainer.dataset import BASE_JOINTS, DatasetError, list_episodes, read_episode

STATE_NAMES = list(BASE_JOINTS)
ACTION_NAMES = ["vx", "vy", "wz"]
SIGMA_NAMES = [f"sigma_{r}{c}" for r in range(3) for c in range(3)]


class ExportError(ValueError):
    """Input that gives no dataset; the message names the path, the field and what is expected."""


@dataclass(frozen=True, eq=False)
class ExportEpisode:
    source: str  # SESSION/episode_NNNN
    images: np.ndarray  # (n, H, W, 3) uint8 rgb
    state: np.ndarray  # (n, 3) float32 [base_x, base_y, base_theta]
    action: np.ndarray  # (n, 3) float32: the clean label
    executed: np.ndarray  # (n, 3) float32: the executed command
    sigma: np.ndarray  # (n, 9) float32: Sigma in force, row-major
    stamps: np.ndarray  # (n,) int64 ns
    success: bool  # from the manifest (False without one)

    def __len__(self) -> int:
        return len(self.stamps)


def read_episodes(sessions: Sequence[Path]) -> Iterator[ExportEpisode]:
    """Each loadable episode of the sessions in turn (see dataset.list_episodes)."""
    try:
        entries, _ = list_episodes(sessions)
    except DatasetError as err:
        raise ExportError(f"SESSION: {err}") from err
    success = _success(sessions)
    shape = None
    for entry in entries:
        try:
            episode = read_episode(entry)
        except DatasetError as err:
            raise ExportError(str(err)) from err
        source = f"{entry.session.name}/{entry.dir}"
        if not len(episode.stamps):
            raise ExportError(
                f"{entry.path}: no frames for observation.images.head: {episode.report.images} "
                f"{names.IMAGE} images, none with a label and an executed command; expected "
                "at least one"
            )
        if shape is not None and episode.images.shape[1:] != shape:
            raise ExportError(f"{entry.path}: images are {episode.images.shape[1:]}; "
                              f"expected {shape} like the episodes before")  # fmt: skip
        shape = episode.images.shape[1:]
        if missing := episode.report.samples_without_pose:
            raise ExportError(
                f"{entry.path}: {missing} of {len(episode.stamps)} frames have no "
                f"observation.state: expected a {names.JOINT_STATES} of the image's stamp "
                f"with joints {', '.join(BASE_JOINTS)}"
            )
        yield ExportEpisode(
            source=source,
            images=episode.images,
            state=episode.poses.astype(np.float32),
            action=episode.labels.astype(np.float32),
            executed=episode.executed.astype(np.float32),
            sigma=episode.sigma.reshape(-1, 9).astype(np.float32),
            stamps=episode.stamps,
            success=success.get((entry.session, entry.dir), False),
        )


def _success(sessions: Sequence[Path]) -> dict[tuple[Path, str], bool]:
    out = {}
    for session in map(Path, sessions):
        # without a readable manifest list_episodes took the bags as they are: no success
        with contextlib.suppress(ManifestError, OSError, ValueError):
            out |= {(session, e.dir): bool(e.success) for e in read_manifest(session).episodes}
    return out


def recorded_fps(stamps: Sequence[np.ndarray]) -> int:
    """The frame rate of the recordings (median image period), as the integer LeRobot needs."""
    periods = np.concatenate([np.diff(s) for s in stamps if len(s) > 1] or [np.empty(0)])
    periods = periods[periods > 0]
    if not len(periods):
        raise ExportError("--fps: every episode has one frame, so no rate can be measured; "
                          "expected --fps N")  # fmt: skip
    fps = 1e9 / float(np.median(periods))
    if fps < 0.5 or abs(fps - round(fps)) > 0.05 * fps:
        raise ExportError(f"--fps: the recorded rate is {fps:.3f} Hz, not a whole number; "
                          "expected --fps N")  # fmt: skip
    return round(fps)
