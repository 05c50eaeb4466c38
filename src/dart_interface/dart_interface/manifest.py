"""The session manifest (`DATA_DIR/SESSION/manifest.json`): one reader, one writer.

    manifest = read_manifest(session_dir)          # ManifestError names the path and field
    manifest.episodes[0].status                    # an EpisodeRecord
    write_manifest(session_dir, manifest)          # atomic: a reader sees old or new, whole

An episode's status is `recording` while its bag is open, then `complete`; after a kill the
repair turns `recording` into `repaired` (or `incomplete` when nothing was readable), and
`discarded` marks an episode moved aside.
"""

import json
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from dart_interface.files import write_json_atomically

MANIFEST = "manifest.json"
STATUSES = ("recording", "complete", "repaired", "incomplete", "discarded")
LOADABLE = ("complete", "repaired")

__all__ = [
    "LOADABLE",
    "MANIFEST",
    "STATUSES",
    "EpisodeRecord",
    "Manifest",
    "ManifestError",
    "read_manifest",
    "write_manifest",
]


class ManifestError(ValueError):
    """A manifest that cannot be read; the message names the file and what is wrong."""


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
    unmatched: dict = field(default_factory=dict)  # see stamp_report() of the recorder
    paused: dict = field(default_factory=dict)  # topic -> messages not written while paused
    late: int = 0  # messages that came after their episode's bag closed
    duplicates: int = 0  # repeats of a (topic, stamp) already written, e.g. resent observations
    status: str = "recording"
    sim_duration_s: float = 0.0
    wall_duration_s: float = 0.0
    note: str = ""

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {list(STATUSES)}; got {self.status!r}")

    @classmethod
    def from_dict(cls, data: dict) -> "EpisodeRecord":
        names = {f.name for f in fields(cls)}
        if unknown := sorted(set(data) - names):
            raise ValueError(f"unknown episode keys {unknown}")
        if missing := [n for n in ("episode", "dir") if n not in data]:
            raise ValueError(f"episode record lacks {missing}")
        record = cls(**data)
        if isinstance(record.episode, bool) or not isinstance(record.episode, int):
            raise ValueError(f"episode must be an integer; got {record.episode!r}")
        return record


@dataclass
class Manifest:
    session: str
    storage: str
    created: str = field(default_factory=lambda: time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    stopped: str | None = None  # why the recorder stopped ("shut down", disk space, ...)
    unassigned: int = 0  # messages that belonged to no recorded episode
    episodes: list[EpisodeRecord] = field(default_factory=list)

    def put(self, record: EpisodeRecord) -> None:
        """Add or replace the record of `record.episode`, keeping episode order."""
        kept = [e for e in self.episodes if e.episode != record.episode]
        self.episodes = sorted([*kept, record], key=lambda e: e.episode)

    def record(self, episode: int) -> EpisodeRecord | None:
        return next((e for e in self.episodes if e.episode == episode), None)

    def loadable(self) -> list[EpisodeRecord]:
        return [e for e in self.episodes if e.status in LOADABLE]

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "Manifest":
        if not isinstance(data, dict):
            raise ValueError(f"a manifest is a JSON object; got {type(data).__name__}")
        names = {f.name for f in fields(cls)}
        if unknown := sorted(set(data) - names):
            raise ValueError(f"unknown manifest keys {unknown}")
        if missing := [n for n in ("session", "episodes") if n not in data]:
            raise ValueError(f"manifest lacks {missing}")
        episodes = data["episodes"]
        if not isinstance(episodes, list):
            raise ValueError("episodes must be a list")
        rest = {k: v for k, v in data.items() if k != "episodes"}
        rest.setdefault("storage", "")
        return cls(**rest, episodes=[EpisodeRecord.from_dict(e) for e in episodes])


def manifest_path(session_dir) -> Path:
    return Path(session_dir) / MANIFEST


def read_manifest(session_dir) -> Manifest:
    """The manifest of a session directory; ManifestError when missing or unreadable."""
    path = manifest_path(session_dir)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ManifestError(f"{path}: no such manifest; not a recording session") from None
    except OSError as err:
        raise ManifestError(f"{path}: unreadable manifest: {err}") from err
    try:
        return Manifest.from_dict(json.loads(text))
    except (ValueError, TypeError) as err:  # json.JSONDecodeError is a ValueError
        raise ManifestError(f"{path}: unreadable manifest: {err}") from err


def write_manifest(session_dir, manifest: Manifest) -> Path:
    """Write atomically (temporary file, fsync, rename) and return the path."""
    return write_json_atomically(manifest_path(session_dir), manifest.to_dict())
