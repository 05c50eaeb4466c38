"""Training arrays from recorded sessions (one rosbag2 bag per episode), paired by stamp.

ROS-free: reads the bags with rosbags. A session directory holds `manifest.json` (episode
order and status) and `episode_NNNN/` bags; `discarded/` is ignored. Only episodes whose
status is `complete` or `repaired` are read; the others (`incomplete`, still `recording`,
`discarded`) are skipped and reported. Within an episode the images, ordered by stamp, are the
frames. With `label_offset` k the image of frame i is paired with the label and the executed
command of frame i + k (those stamped like frame i + k's image): the last k images have none
(offset tail), the first k frames' labels answer no image (offset head). Sigma is the latest
/dart/sigma logged at or before the command's stamp (the bag's first before one arrives).
Nothing unmatched is dropped silently: each episode has an `EpisodeReport` of what could not
be paired, and why; a pair holding a NaN or an infinity is not kept either, and is counted.
The base pose of a frame, [base_x, base_y, base_theta] (by joint name) from the
hsr/joint_states stamped like its image (the observation it describes, whatever the offset),
is NaN where the bag has none (the report counts those samples: `samples_without_pose`).
An episode whose bag cannot be read (truncated, no metadata.yaml, missing, images of another
size than the first episode's) stops the load with one DatasetError naming every such
episode, not only the first; with `skip_unreadable` those are skipped instead and listed in
the report (`skipped`, status `unreadable: <why>`), so the rest trains and says what it left.

    data = load_session(["data/s1", "data/s2"], label_offset=5)
    data.images[j], data.labels[j], data.executed[j], data.sigma[j], data.episode[j]
    data.poses[j]  # [base_x, base_y, base_theta] of image j, NaN when not recorded
    for ep in iter_episodes("data/s1"):  # one episode in memory at a time
        ...
"""

import os
import sqlite3
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from dart_interface import names
from dart_interface.actions import twist_to_action
from dart_interface.manifest import LOADABLE as MANIFEST_LOADABLE
from dart_interface.manifest import ManifestError, read_manifest
from dart_interface.status import EpisodeStatus

__all__ = [
    "Dataset",
    "DatasetError",
    "Episode",
    "EpisodeEntry",
    "EpisodeReport",
    "Report",
    "iter_episodes",
    "list_episodes",
    "load_session",
    "read_episode",
]

# The contract's names of what a bag must hold; resolved in the namespace the graph ran in
# (`/robot2/hsr/cmd_vel` for a session recorded under `-r __ns:=/robot2`).
READ = (
    names.IMAGE,
    names.CAMERA_INFO,
    names.SUPERVISOR_CMD,
    names.EXECUTED_CMD,
    names.SIGMA,
    names.EPISODE,
    names.JOINT_STATES,
)
BASE_JOINTS = ("base_x", "base_y", "base_theta")  # the pose, by name in a JointState
NO_POSE = (np.nan, np.nan, np.nan)
LOADABLE = (*MANIFEST_LOADABLE, "unlisted")  # else: incomplete, recording, discarded
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)  # for bags without embedded definitions
BAG_ERRORS = (AnyReaderError, ReaderError, SerdeError, OSError, sqlite3.Error, struct.error)

PathLike = str | os.PathLike


class DatasetError(ValueError):
    """A session, bag or message that gives no training data; the message names the path."""


@dataclass(frozen=True)
class EpisodeEntry:
    session: Path  # the session directory
    episode: int  # the episode number of the manifest
    dir: str  # the bag's directory name in the session
    status: str  # the manifest's (complete, repaired, ...); unlisted without a manifest
    sigma: tuple[float, ...] | None = None  # the manifest's Sigma, used when the bag has none

    @property
    def path(self) -> Path:
        return self.session / self.dir


ERRORS = (
    "images_without_label",
    "images_without_executed",
    "labels_without_image",
    "executed_without_image",
    "nonfinite",
)
NOT_ERRORS = ("terminal", "offset_head", "offset_tail", "duplicates", "samples_without_pose",
              "camera_info_mismatch")  # fmt: skip
COUNTS = ("images", "samples", *ERRORS, *NOT_ERRORS)


@dataclass(frozen=True)
class EpisodeReport:
    session: str
    episode: int
    dir: str
    images: int  # observations in the bag
    samples: int  # (image, label, executed) triples kept
    images_without_label: int  # an error: the label frame has no label
    images_without_executed: int  # an error: the label frame has no executed command
    labels_without_image: int  # an error: a label stamped like no image
    executed_without_image: int  # an error: an executed command stamped like no image
    nonfinite: int  # an error: the label or the executed command holds a NaN or an infinity
    terminal: int  # by design: the label frame is the episode's done observation, which
    # needs no answer (kept as a sample only when it has both a label and a command)
    offset_head: int  # by design: label frames before frame label_offset answer no image
    offset_tail: int  # by design: the label frame lies past the episode's end
    duplicates: int  # a message whose topic had its stamp already (a resent one): ignored
    samples_without_pose: int = 0  # kept samples whose image has no hsr/joint_states of its
    # stamp carrying base_x, base_y, base_theta: their pose is NaN (a pose_input policy
    # refuses them; the others do not need it)
    camera_info_mismatch: int = 0  # images whose camera_info of the same stamp gives another
    # width or height: the images train as they are, but the recorded intrinsics are not theirs
    camera_info_note: str = ""  # the first mismatch, naming the fields

    @property
    def unmatched(self) -> int:
        """The errors: what is unpaired but for the terminal observation and the offset."""
        return sum(getattr(self, name) for name in ERRORS)


@dataclass(frozen=True)
class Report:
    episodes: tuple[EpisodeReport, ...]  # loaded, in order; Dataset.episode indexes this
    skipped: tuple[EpisodeEntry, ...]  # not loaded: incomplete, recording, discarded

    @property
    def total(self) -> dict[str, int]:
        return {name: sum(getattr(e, name) for e in self.episodes) for name in COUNTS}

    def summary(self) -> str:
        lines = [f"{len(self.episodes)} episodes, {self.total}"]
        for e in self.episodes:
            if e.unmatched:
                bad = {n: getattr(e, n) for n in ERRORS if getattr(e, n)}
                lines.append(f"  {e.session}/{e.dir}: {bad}")
        if no_pose := self.total["samples_without_pose"]:
            lines.append(
                f"  {no_pose} of {self.total['samples']} samples have no base pose (no "
                f"{names.JOINT_STATES} of the image's stamp): poses are NaN there, which a "
                "policy with pose_input refuses"
            )
        lines += [f"  {e.session}/{e.dir}: {e.camera_info_note}" for e in self.episodes
                  if e.camera_info_mismatch]  # fmt: skip
        lines += [f"  skipped {e.path} (status {e.status})" for e in self.skipped]
        return "\n".join(lines)


@dataclass(frozen=True, eq=False)
class Episode:
    images: np.ndarray  # (n, H, W, 3) uint8, rgb
    labels: np.ndarray  # (n, 3) clean labels [vx, vy, wz]
    executed: np.ndarray  # (n, 3) executed commands
    sigma: np.ndarray  # (n, 3, 3) Sigma in force for the executed command
    stamps: np.ndarray  # (n,) int64 ns, the image's stamp
    report: EpisodeReport
    poses: np.ndarray = None  # (n, 3) [base_x, base_y, base_theta] of the image, NaN if none

    def __post_init__(self):
        _check_lengths(self)


@dataclass(frozen=True, eq=False)
class Dataset:
    images: np.ndarray  # (N, H, W, 3) uint8
    labels: np.ndarray  # (N, 3)
    executed: np.ndarray  # (N, 3)
    sigma: np.ndarray  # (N, 3, 3)
    episode: np.ndarray  # (N,) int64: index into report.episodes
    stamps: np.ndarray  # (N,) int64 ns, the image's stamp
    report: Report
    poses: np.ndarray = None  # (N, 3) [base_x, base_y, base_theta] of the image, NaN if none

    def __post_init__(self):
        _check_lengths(self)

    def __len__(self) -> int:
        return len(self.stamps)


def _check_lengths(arrays) -> None:
    if arrays.poses is None:  # built without poses: none recorded
        object.__setattr__(arrays, "poses", np.full((len(arrays.stamps), 3), np.nan))
    sizes = {f.name: len(getattr(arrays, f.name)) for f in fields(arrays) if f.name != "report"}
    if len(set(sizes.values())) > 1:
        raise ValueError(f"arrays of different lengths: {sizes}")


def _as_paths(paths: PathLike | Sequence[PathLike]) -> list[Path]:
    if isinstance(paths, str | os.PathLike):
        return [Path(paths)]
    return [Path(p) for p in paths]


def list_episodes(paths) -> tuple[list[EpisodeEntry], list[EpisodeEntry]]:
    """(to load, skipped) episodes of one or several sessions, in manifest order."""
    load, skipped = [], []
    for session in _as_paths(paths):
        entries = _session_entries(session)
        load += [e for e in entries if e.status in LOADABLE]
        skipped += [e for e in entries if e.status not in LOADABLE]
    if not load:
        statuses = sorted({e.status for e in skipped})
        raise DatasetError(
            f"{', '.join(map(str, _as_paths(paths)))}: no episodes to load "
            f"({len(skipped)} skipped, status {', '.join(statuses)})"
        )
    return load, skipped


def _session_entries(session: Path) -> list[EpisodeEntry]:
    if not session.is_dir():
        raise DatasetError(f"{session}: no such session directory")
    manifest = session / "manifest.json"
    if not manifest.exists():  # a recorder that died before writing it: take the bags
        dirs = sorted(p.name for p in session.glob("episode_*") if (p / "metadata.yaml").exists())
        if not dirs:
            raise DatasetError(f"{session}: no episodes (no manifest.json, no episode_* bags)")
        return [EpisodeEntry(session, i, d, "unlisted") for i, d in enumerate(dirs)]
    try:
        listed = read_manifest(session).episodes
        entries = [
            EpisodeEntry(session, e.episode, e.dir, e.status,
                         tuple(map(float, e.sigma)) if e.sigma else None)
            for e in listed
        ]  # fmt: skip
    except (ManifestError, ValueError, TypeError) as err:
        raise DatasetError(str(err) if isinstance(err, ManifestError)
                           else f"{manifest}: unreadable manifest: {err!r}") from err  # fmt: skip
    if not entries:
        raise DatasetError(f"{session}: no episodes (manifest.json lists none)")
    return sorted(entries, key=lambda e: e.episode)


def iter_episodes(paths, *, label_offset: int = 0) -> Iterator[Episode]:
    """Yield each loadable episode's arrays in turn (incomplete ones: see list_episodes)."""
    _check_offset(label_offset)
    return _read_all(list_episodes(paths)[0], label_offset)


def _read_all(entries: list[EpisodeEntry], label_offset: int,
              unreadable: list | None = None) -> Iterator[Episode]:  # fmt: skip
    """The episodes of `entries`; with a list `unreadable`, one that cannot be read is
    appended to it as (entry, reason) instead of raising, and the rest are still read."""
    first = None  # (bag, image shape) of the first episode with images
    for entry in entries:
        try:
            episode = read_episode(entry, label_offset=label_offset)
            shape = episode.images.shape[1:]
            if episode.report.images and first is not None and shape != first[1]:
                raise DatasetError(f"{entry.path}: images are {_hw(shape)}; "
                                   f"{first[0]} has {_hw(first[1])}")  # fmt: skip
        except DatasetError as err:
            if unreadable is None:
                raise
            unreadable.append((entry, str(err)))
            continue
        if episode.report.images and first is None:
            first = (entry.path, shape)
        yield episode


def load_session(paths, *, label_offset: int = 0, skip_unreadable: bool = False) -> Dataset:
    """All loadable episodes of one or several sessions, concatenated.

    DatasetError naming every episode that cannot be read, unless `skip_unreadable`: then
    they are left out and listed in `report.skipped` with status `unreadable: <why>`.
    """
    _check_offset(label_offset)
    load, skipped = list_episodes(paths)
    unreadable = []
    episodes = list(_read_all(load, label_offset, unreadable))
    if unreadable and not skip_unreadable:
        lines = [f"  {reason}" for _, reason in unreadable]
        raise DatasetError(
            f"{len(unreadable)} of {len(load)} episodes cannot be read:\n"
            + "\n".join(lines)
            + "\n(skip_unreadable / train --skip-unreadable trains on the others and lists "
            "these; `ros2 run dart_teleop recorder --repair SESSION_DIR` salvages what it can)"
        )
    skipped = [*skipped, *(replace(e, status=f"unreadable: {why}") for e, why in unreadable)]
    if not episodes:
        raise DatasetError(f"{', '.join(map(str, _as_paths(paths)))}: no episode could be "
                           f"read ({len(unreadable)} unreadable)")  # fmt: skip
    shape = next((e.images.shape[1:] for e in episodes if e.report.images), (0, 0, 3))

    def cat(name, tail=()):
        parts = [getattr(e, name) for e in episodes if len(e.stamps)]
        return np.concatenate(parts) if parts else np.empty((0, *tail))

    return Dataset(
        images=cat("images", shape).astype(np.uint8, copy=False),
        labels=cat("labels", (3,)),
        executed=cat("executed", (3,)),
        sigma=cat("sigma", (3, 3)),
        episode=np.repeat(np.arange(len(episodes)), [len(e.stamps) for e in episodes]),
        stamps=cat("stamps").astype(np.int64, copy=False),
        report=Report(tuple(e.report for e in episodes), tuple(skipped)),
        poses=cat("poses", (3,)),
    )


def _check_offset(label_offset) -> None:
    if isinstance(label_offset, bool) or not isinstance(label_offset, int) or label_offset < 0:
        raise DatasetError(f"label_offset must be a non-negative integer; got {label_offset!r}")


def _hw(shape) -> str:
    return f"{shape[0]}x{shape[1]}"


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _image(msg, bag: Path) -> np.ndarray:
    where = f"{bag}: image at stamp {_stamp_ns(msg)}"
    if msg.encoding != "rgb8":
        raise DatasetError(f"{where} has encoding {msg.encoding!r}; expected 'rgb8'")
    height, width, step, data = msg.height, msg.width, msg.step, np.asarray(msg.data)
    if step < 3 * width or data.size < step * height:
        raise DatasetError(f"{where}: {data.size} bytes, step {step}, do not hold {height}x{width}")
    return data[: step * height].reshape(height, step)[:, : 3 * width].reshape(height, width, 3)


def _namespace(bag: Path, topics) -> str:
    """The namespace the recorded graph ran in; a bag of several graphs is refused."""
    try:
        return names.graph_namespace(topics)
    except ValueError as err:
        raise DatasetError(f"{bag}: {err}") from err


def _base_pose(msg) -> tuple[float, float, float]:
    """[base_x, base_y, base_theta] of a JointState by joint name; NaN when one is missing."""
    positions = dict(zip(msg.name, np.asarray(msg.position, dtype=float).tolist(), strict=False))
    if not all(name in positions for name in BASE_JOINTS):
        return NO_POSE
    return tuple(positions[name] for name in BASE_JOINTS)


def _read_bag(bag: Path):
    """Images, labels, commands, base poses and camera_info sizes by stamp, Sigmas by log
    time, the done stamp, duplicates."""
    if not (bag / "metadata.yaml").is_file():
        raise DatasetError(f"{bag}: not a rosbag2 bag (no metadata.yaml)")
    by_topic = {names.IMAGE: {}, names.SUPERVISOR_CMD: {}, names.EXECUTED_CMD: {},
                names.JOINT_STATES: {}, names.CAMERA_INFO: {}}  # fmt: skip
    sigmas, done, duplicates = [], None, 0
    try:
        with AnyReader([bag], default_typestore=TYPESTORE) as reader:
            namespace = _namespace(bag, [c.topic for c in reader.connections])
            contract = {names.resolve(name, namespace): name for name in READ}
            wanted = [c for c in reader.connections if c.topic in contract]
            for conn, log_ns, raw in reader.messages(connections=wanted):
                msg, name = reader.deserialize(raw, conn.msgtype), contract[conn.topic]
                if name == names.SIGMA:
                    values = np.asarray(msg.data, dtype=float)
                    if values.size != 9:
                        raise DatasetError(f"{bag}: {conn.topic} at {log_ns} ns has "
                                           f"{values.size} values; expected 9")  # fmt: skip
                    sigmas.append((log_ns, values.reshape(3, 3)))
                elif name == names.EPISODE:
                    try:
                        status = EpisodeStatus.from_msg(msg)
                    except ValueError as err:
                        raise DatasetError(f"{bag}: {conn.topic} at {log_ns} ns: {err}") from err
                    if status.done and done is None:
                        done = status.stamp
                else:
                    store, stamp = by_topic[name], _stamp_ns(msg)
                    if stamp in store:
                        duplicates += 1
                        continue
                    if name == names.IMAGE:
                        store[stamp] = _image(msg, bag)
                    elif name == names.JOINT_STATES:
                        store[stamp] = _base_pose(msg)
                    elif name == names.CAMERA_INFO:
                        store[stamp] = (int(msg.height), int(msg.width))
                    else:
                        store[stamp] = tuple(twist_to_action(msg.twist))
    except BAG_ERRORS as err:
        raise DatasetError(f"{bag}: cannot read bag: {err}") from err
    sigmas.sort(key=lambda s: s[0])
    return *by_topic.values(), sigmas, done, duplicates


def read_episode(entry: EpisodeEntry, *, label_offset: int = 0) -> Episode:
    """One episode's bag as arrays paired by stamp, with its report."""
    _check_offset(label_offset)
    bag = entry.path
    if not bag.is_dir():
        raise DatasetError(f"{bag}: no such bag directory (episode {entry.episode}, "
                           f"status {entry.status})")  # fmt: skip
    images, labels, executed, joints, infos, sigmas, done, duplicates = _read_bag(bag)
    frames = np.array(sorted(images), dtype=np.int64)
    shapes = {img.shape for img in images.values()}
    if len(shapes) > 1:
        raise DatasetError(f"{bag}: images of different sizes: "
                           f"{', '.join(sorted(map(_hw, shapes)))}")  # fmt: skip
    terminal_frame = None
    if done is not None and len(frames):
        terminal_frame = int(np.searchsorted(frames, done)) if done in images else len(frames) - 1
    counts = dict.fromkeys((*ERRORS, *NOT_ERRORS), 0)
    keep, keep_at = [], []  # image frame i, label frame j = i + label_offset
    for i in range(len(frames)):
        j = i + label_offset
        if j >= len(frames):
            counts["offset_tail"] += 1
            continue
        stamp = int(frames[j])
        has_label, has_executed = stamp in labels, stamp in executed
        if j == terminal_frame and not (has_label and has_executed):  # needs no answer
            counts["terminal"] += 1
            continue
        counts["images_without_label"] += not has_label
        counts["images_without_executed"] += not has_executed
        if has_label and has_executed:
            if not np.isfinite((*labels[stamp], *executed[stamp])).all():
                counts["nonfinite"] += 1  # never trained on, never averaged into a loss
                continue
            keep.append(i)
            keep_at.append(stamp)
    image_stamps = set(images)
    counts["labels_without_image"] = len(labels.keys() - image_stamps)
    counts["executed_without_image"] = len(executed.keys() - image_stamps)
    counts["duplicates"] = duplicates
    counts["offset_head"] = min(label_offset, len(frames))
    stamps = frames[keep]
    poses = np.array([joints.get(s, NO_POSE) for s in stamps.tolist()], dtype=float)
    poses = poses.reshape(-1, 3)
    counts["samples_without_pose"] = int(np.sum(~np.all(np.isfinite(poses), axis=1)))
    counts["camera_info_mismatch"], note = _camera_info_mismatch(images, infos)
    report = EpisodeReport(str(entry.session), entry.episode, entry.dir, len(frames),
                           len(keep), **counts, camera_info_note=note)  # fmt: skip
    shape = next(iter(shapes), (0, 0, 3))
    return Episode(
        images=np.stack([images[s] for s in stamps.tolist()])
        if keep
        else np.empty((0, *shape), np.uint8),
        labels=np.array([labels[s] for s in keep_at], dtype=float).reshape(-1, 3),
        executed=np.array([executed[s] for s in keep_at], dtype=float).reshape(-1, 3),
        sigma=_sigma_at(np.array(keep_at, dtype=np.int64), sigmas, entry),
        stamps=stamps,
        report=report,
        poses=poses,
    )


def _camera_info_mismatch(images: dict, infos: dict) -> tuple[int, str]:
    """How many images a camera_info of their stamp gives another size; the first, in words."""
    bad = sorted(s for s, size in infos.items() if s in images and images[s].shape[:2] != size)
    if not bad:
        return 0, ""
    (height, width), image = infos[bad[0]], images[bad[0]]
    return len(bad), (
        f"{names.CAMERA_INFO} at stamp {bad[0]} has width {width}, height {height}; expected "
        f"the image's width {image.shape[1]}, height {image.shape[0]} ({len(bad)} of "
        f"{len(images)} images)"
    )


def _sigma_at(stamps: np.ndarray, sigmas: list, entry: EpisodeEntry) -> np.ndarray:
    """The latest Sigma logged at or before each stamp; the bag's first one before it came."""
    if not sigmas:
        if entry.sigma is None or len(entry.sigma) != 9:
            if not len(stamps):
                return np.empty((0, 3, 3))
            raise DatasetError(f"{entry.path}: no /dart/sigma in the bag and no 9-value sigma "
                               "in the manifest")  # fmt: skip
        sigmas = [(0, np.reshape(entry.sigma, (3, 3)))]
    times = np.array([t for t, _ in sigmas], dtype=np.int64)
    values = np.stack([s for _, s in sigmas])
    index = np.searchsorted(times, stamps, side="right") - 1
    return values[np.maximum(index, 0)]
