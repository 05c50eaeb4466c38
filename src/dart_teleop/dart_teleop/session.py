"""A recording session on disk: its directory, its manifest, and its repair after a crash.

    DATA_DIR/SESSION/manifest.json      rewritten atomically after every change
    DATA_DIR/SESSION/episode_0000/      one rosbag2 bag per episode
    DATA_DIR/SESSION/discarded/         episodes moved aside (never deleted)
    DATA_DIR/SESSION/broken/            unclosed bags kept after their salvage

The manifest is dart_interface.manifest's (`Manifest`, `EpisodeRecord`): an episode's status is
`recording` while its bag is open, then `complete`; after a kill, `recorder --repair` turns
`recording` into `repaired` (or `incomplete` when nothing was readable), and `discarded` marks
an episode moved aside.
"""

import os
import re
import shutil
from pathlib import Path

from rosbags.highlevel import AnyReaderError

from dart_interface import names
from dart_interface.manifest import EpisodeRecord, Manifest, read_manifest, write_manifest
from dart_interface.status import EpisodeStatus
from dart_teleop.bag import (
    TYPESTORE,
    Salvaged,
    SalvageError,
    recorded_namespace,
    salvage,
    summarize,
)
from dart_teleop.router import stamp_report

STATUS_TYPE = "diagnostic_msgs/msg/DiagnosticStatus"
EPISODE_DIR = re.compile(r"episode_(\d+)")

__all__ = ["Session", "check_data_dir", "repair_session", "stamp_report"]


def check_data_dir(data_dir: Path) -> None:
    """ValueError (exit 2, naming data_dir) unless `data_dir` is, or can be made, a writable
    directory: a file in its place or a read-only filesystem would fail at the first bag."""
    if data_dir.exists() and not data_dir.is_dir():
        raise ValueError(f"data_dir: {data_dir} is a file; expected a directory for sessions")
    try:
        data_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"data_dir: cannot create {data_dir}: {err.strerror}") from err
    if not os.access(data_dir, os.W_OK | os.X_OK):
        raise ValueError(f"data_dir: {data_dir} is not writable (read-only filesystem or "
                         "permissions); expected a directory this user can write")  # fmt: skip


class Session:
    """The manifest of one session directory; creating it refuses an existing directory."""

    def __init__(self, root: Path, *, storage: str, create: bool = True):
        self.root = Path(root)
        if create:
            if self.root.exists():
                raise FileExistsError(f"{self.root} exists already; not overwriting a session")
            self.root.mkdir(parents=True)
            self.manifest = Manifest(session=self.root.name, storage=storage)
            self.save()
        else:
            self.manifest = read_manifest(self.root)

    @classmethod
    def open(cls, root: Path) -> "Session":
        """An existing session; ManifestError when it has no readable manifest."""
        return cls(root, storage="", create=False)

    def episode_dir(self, episode: int) -> Path:
        return self.root / f"episode_{episode:04d}"

    def next_episode(self) -> int:
        """One above every episode number the manifest or an `episode_NNNN` directory uses."""
        used = [e.episode for e in self.manifest.episodes]
        used += [int(m[1]) for p in self.root.iterdir() if (m := EPISODE_DIR.fullmatch(p.name))]
        return max(used, default=-1) + 1

    def put(self, record: EpisodeRecord) -> None:
        """Add or replace the record of `record.episode`, and save."""
        self.manifest.put(record)
        self.save()

    def save(self) -> None:
        """Write the manifest atomically: a reader sees the old one or the new one, whole."""
        write_manifest(self.root, self.manifest)

    def move_aside(self, episode_dir: Path, folder: str) -> Path:
        target = self.root / folder / episode_dir.name
        target.parent.mkdir(exist_ok=True)
        shutil.move(str(episode_dir), str(target))
        return target


def repair_session(root: Path, log=print) -> list[EpisodeRecord]:
    """Salvage every episode the manifest still lists as `recording`; return their records.

    A salvaged episode's record is rebuilt from what was salvaged: message counts, unmatched
    stamps, and steps, success and seed from its last episode status (so is the record of a
    bag found closed after all, marked `complete`, but not returned). ManifestError when the
    directory has no readable manifest.
    """
    session = Session.open(root)
    repaired = []
    for record in session.manifest.episodes:
        if record.status != "recording":
            continue
        bag = session.root / record.dir
        if (bag / "metadata.yaml").exists():  # closed after all: the manifest lagged its close
            try:
                notes = _rebuild(record, summarize(bag))
            except (AnyReaderError, OSError) as err:
                notes = [f"closed, but unreadable: {err}"]
            record.note = " ".join([record.note, *notes]).strip()
            record.status = "complete"
            continue
        out = bag.with_name(bag.name + ".salvage")
        shutil.rmtree(out, ignore_errors=True)
        try:
            result = salvage(bag, out)
        except SalvageError as err:
            record.status, record.note = "incomplete", f"nothing readable: {err}"
            log(f"{bag.name}: incomplete ({err})")
        else:
            kept = session.move_aside(bag, "broken")
            out.rename(bag)
            note = _rebuild(record, result)
            record.status = "repaired"
            record.note = " ".join(
                [f"salvaged after an unclean stop; unreadable tail: {result.lost_bytes} bytes;",
                 f"the unclosed bag is kept in {kept.relative_to(session.root)}", *note]
            )  # fmt: skip
            log(f"{bag.name}: repaired, {sum(result.counts.values())} messages")
        repaired.append(record)
    session.save()
    return repaired


def _rebuild(record: EpisodeRecord, result: Salvaged) -> list[str]:
    """Fill `record` from what a bag holds; notes on what could not be read back."""
    namespace = recorded_namespace(result.counts)
    record.counts = dict(result.counts)
    last, notes = None, []
    if (data := result.latest.get(names.resolve(names.EPISODE, namespace))) is not None:
        try:
            last = EpisodeStatus.from_msg(TYPESTORE.deserialize_cdr(data, STATUS_TYPE))
        except (ValueError, KeyError, IndexError) as err:  # rosbags' or the status's complaint
            notes.append(f"(its last {names.EPISODE} is unreadable: {err})")
    if last is not None:
        record.steps, record.success, record.seed = last.step, last.success, last.seed
        record.sim_duration_s = (last.stamp - last.start_stamp) * 1e-9
    times = result.log_times  # the recorder logs stamped messages at their stamps

    def stamps(name: str) -> set:
        return times.get(names.resolve(name, namespace), set())

    record.unmatched = stamp_report(
        stamps(names.IMAGE),
        stamps(names.SUPERVISOR_CMD),
        stamps(names.EXECUTED_CMD),
        # An ended episode's terminal observation needs no answer; an interrupted one's last
        # observation may well be unanswered, and counts.
        terminal=last.stamp if last is not None and last.done else None,
    )
    return notes
