"""A recording session on disk: its directory, its manifest, and its repair after a crash.

    DATA_DIR/SESSION/manifest.json      rewritten atomically after every change
    DATA_DIR/SESSION/episode_0000/      one rosbag2 bag per episode
    DATA_DIR/SESSION/discarded/         episodes moved aside (never deleted)
    DATA_DIR/SESSION/broken/            unclosed bags kept after their salvage

An episode's manifest status is `recording` while its bag is open, then `complete`; after a
kill, `recorder --repair` turns `recording` into `repaired` (or `incomplete` when nothing was
readable), and `discarded` marks an episode moved aside.
"""

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from dart_teleop.bag import SalvageError, salvage

MANIFEST = "manifest.json"
IMAGE_TOPIC = "/hsr/head_camera/image_raw"
LABEL_TOPIC = "/dart/supervisor/cmd_vel"
EXECUTED_TOPIC = "/hsr/cmd_vel"

__all__ = ["EpisodeRecord", "Session", "repair_session"]


@dataclass
class EpisodeRecord:
    episode: int
    dir: str
    seed: int | None = None
    steps: int = 0
    success: bool = False
    mode: str = "unknown"  # the injector's noise mode while the episode was recorded
    sigma: list | None = None  # the Sigma in force at its start, 9 values row-major
    counts: dict = field(default_factory=dict)  # topic -> messages written
    unmatched: dict = field(default_factory=dict)  # see stamp_report()
    paused: dict = field(default_factory=dict)  # topic -> messages not written while paused
    late: int = 0  # messages that came after their episode's bag closed
    duplicates: int = 0  # repeats of a (topic, stamp) already written, e.g. resent observations
    status: str = "recording"
    sim_duration_s: float = 0.0
    wall_duration_s: float = 0.0
    note: str = ""


def stamp_report(images: set, labels: set, executed: set, terminal) -> dict:
    """Every observation must have a label and an executed command with its stamp.

    The terminal observation (the one that ended the episode) is answered by no one by design
    and is not counted as unmatched.
    """
    answered = images - {terminal}
    return {
        "images_without_label": len(answered - labels),
        "images_without_executed": len(answered - executed),
        "labels_without_image": len(labels - images),
        "executed_without_image": len(executed - images),
    }


class Session:
    """The manifest of one session directory; creating it refuses an existing directory."""

    def __init__(self, root: Path, *, storage: str, create: bool = True):
        self.root = Path(root)
        if create:
            if self.root.exists():
                raise FileExistsError(f"{self.root} exists already; not overwriting a session")
            self.root.mkdir(parents=True)
            self.data = {
                "session": self.root.name,
                "storage": storage,
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "stopped": None,
                "episodes": [],
            }
            self.save()
        else:
            self.data = json.loads((self.root / MANIFEST).read_text())

    @classmethod
    def open(cls, root: Path) -> "Session":
        if not (Path(root) / MANIFEST).is_file():
            raise FileNotFoundError(f"{root}: no {MANIFEST}; not a recording session")
        return cls(root, storage="", create=False)

    def episode_dir(self, episode: int) -> Path:
        return self.root / f"episode_{episode:04d}"

    def put(self, record: EpisodeRecord) -> None:
        """Add or replace the record of `record.episode`, and save."""
        episodes = [e for e in self.data["episodes"] if e["episode"] != record.episode]
        episodes.append(asdict(record))
        self.data["episodes"] = sorted(episodes, key=lambda e: e["episode"])
        self.save()

    def save(self) -> None:
        """Write the manifest atomically: a reader sees the old one or the new one, whole."""
        tmp = self.root / f".{MANIFEST}.tmp"
        with open(tmp, "w") as f:
            json.dump(self.data, f, indent=2)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.root / MANIFEST)

    def move_aside(self, episode_dir: Path, folder: str) -> Path:
        target = self.root / folder / episode_dir.name
        target.parent.mkdir(exist_ok=True)
        shutil.move(str(episode_dir), str(target))
        return target


def repair_session(root: Path, log=print) -> list[dict]:
    """Salvage every episode the manifest still lists as `recording`; return their records."""
    session = Session.open(root)
    repaired = []
    for record in session.data["episodes"]:
        if record["status"] != "recording":
            continue
        bag = session.root / record["dir"]
        if (bag / "metadata.yaml").exists():  # closed after all (e.g. the manifest lagged)
            record["status"] = "complete"
            continue
        out = bag.with_name(bag.name + ".salvage")
        shutil.rmtree(out, ignore_errors=True)
        try:
            result = salvage(bag, out)
        except SalvageError as err:
            record["status"], record["note"] = "incomplete", f"nothing readable: {err}"
            log(f"{bag.name}: incomplete ({err})")
        else:
            kept = session.move_aside(bag, "broken")
            out.rename(bag)
            record["status"] = "repaired"
            record["counts"] = result.counts
            times = result.log_times  # the recorder logs stamped messages at their stamps
            record["unmatched"] = stamp_report(
                times.get(IMAGE_TOPIC, set()),
                times.get(LABEL_TOPIC, set()),
                times.get(EXECUTED_TOPIC, set()),
                terminal=None,  # interrupted: its last observation may well be unanswered
            )
            record["note"] = (
                f"salvaged after an unclean stop; unreadable tail: {result.lost_bytes} bytes; "
                f"the unclosed bag is kept in {kept.relative_to(session.root)}"
            )
            log(f"{bag.name}: repaired, {sum(result.counts.values())} messages")
        repaired.append(record)
    session.save()
    return repaired
