"""Which episode's bag each recorded message goes to: the recorder's routing, without ROS.

    router = EpisodeRouter(sink, topics=Topics.resolved("/"), close_grace=0.5)
    router.status(EpisodeStatus.from_msg(msg), data)   # hsr/episode: opens, extends, ends
    router.message(topic, header_stamp(data), data)    # any stamped message
    router.sigma(data)                                 # dart/sigma (unstamped)
    router.tick()                                      # closes episodes past close_grace

An episode covers the stamps from its first status's `start_stamp` to its latest status's
`stamp`. The sim publishes each observation's status after the observation, so a message
ahead of every status is held (`pending`) until a status covers it: a new episode's first
image is never mistaken for the end of the previous one, whatever the cross-topic arrival
order. The status is latched with depth 1, so under load a reader may miss some but never the
latest; `start_stamp` still places the first observation. A message for an episode whose bag
is closed is counted `late` in that episode's record; one older than the first episode seen,
and a status of an episode already closed (the rest of a discarded one), are counted
`unassigned`; a second sample of a topic and stamp (the sim resends an unanswered observation)
is counted as a duplicate, not written.

An episode ends when its status says done (its bag stays open `close_grace` seconds more for
late messages), or when a status of another episode supersedes it (a reset mid-episode). An
episode ended by its done status closes at once, without the grace, when nothing more is due:
every observation, the terminal one too, has its label and its executed command, and every
other stamped topic holds one sample per observation. A recorder killed then loses nothing
and leaves nothing to repair, where before a kill up to close_grace plus one housekeeping
period after each end left a whole episode `recording`. A second sample of a stamp already
in a closed bag is a duplicate there, not late. While `draining` (the recorder stops, taking in
what the middleware delivered before) a status of a new episode begins none and is counted
`unassigned`. The router does no I/O: it calls its sink,
which opens, writes and closes the bags.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from dart_interface import names
from dart_interface.manifest import EpisodeRecord

if TYPE_CHECKING:
    from dart_interface.status import EpisodeStatus

__all__ = ["EpisodeRouter", "EpisodeSink", "OpenEpisode", "Topics", "stamp_report"]

PENDING_LIMIT = 500  # stamped messages held until the episode they belong to is announced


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


# Topics' fields -> the contract names they resolve.
ROLES = {
    "image": names.IMAGE,
    "label": names.SUPERVISOR_CMD,
    "executed": names.EXECUTED_CMD,
    "episode": names.EPISODE,
    "sigma": names.SIGMA,
}


@dataclass(frozen=True)
class Topics:
    """The resolved names of the topics the router treats apart from the others."""

    image: str
    label: str
    executed: str
    episode: str
    sigma: str

    @classmethod
    def resolved(cls, namespace: str = "/") -> Topics:
        """The contract's names in `namespace` (`/robot2` or `/`)."""
        return cls(**{role: names.resolve(name, namespace) for role, name in ROLES.items()})


class EpisodeSink(Protocol):
    """Where the router's episodes go (the recorder: one bag per episode in a session)."""

    def open(self, record: EpisodeRecord) -> None:
        """Open the bag of a new episode; set `record.dir`; note the record."""

    def write(self, record: EpisodeRecord, topic: str, stamp: int, data: bytes) -> None:
        """Write one serialized message at log time `stamp`; OSError stops the recording."""

    def close(self, record: EpisodeRecord) -> None:
        """Close the episode's bag; `record` is final (status, counts, unmatched)."""

    def save(self, record: EpisodeRecord) -> None:
        """The record of an episode changed (late messages, metadata): note it."""

    def stop(self, reason: str, error: OSError | None) -> None:
        """Recording stopped for good (`error`: what failed while closing, if anything)."""


@dataclass
class OpenEpisode:
    record: EpisodeRecord
    start_stamp: int
    last_stamp: int
    wall_start: float
    images: set = field(default_factory=set)  # stamps written per kind, for stamp_report
    labels: set = field(default_factory=set)
    executed: set = field(default_factory=set)
    terminal: int | None = None  # stamp of the observation that ended it
    done_at: float | None = None  # clock time it ended (done, or superseded)
    seen: set = field(default_factory=set)  # (topic, stamp) written: one sample per stamp
    counts: Counter = field(default_factory=Counter)  # topic -> messages written

    def covers(self, stamp: int) -> bool:
        return self.start_stamp <= stamp <= self.last_stamp


class EpisodeRouter:
    """Routes stamped messages and statuses to per-episode bags through `sink`.

    `clock` gives the time (s) that `close_grace` is measured in; `episode_offset` is added to
    every status's episode number (a resumed session numbers on after its last episode).
    """

    def __init__(
        self,
        sink: EpisodeSink,
        *,
        topics: Topics,
        close_grace: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
        episode_offset: int = 0,
        pending_limit: int = PENDING_LIMIT,
    ):
        self.sink, self.topics, self.clock = sink, topics, clock
        self.close_grace, self.episode_offset = close_grace, episode_offset
        self.pending_limit = pending_limit
        self.current: OpenEpisode | None = None
        self.closing: OpenEpisode | None = None  # ended, open close_grace for late messages
        self.last_closed: OpenEpisode | None = None
        self.finished: set[int] = set()  # numbers of the episodes whose bags are closed
        self.pending: list[tuple[str, int, bytes]] = []  # ahead of their episode's status
        self.latest_sigma: bytes | None = None  # written at the start of every bag
        self.latest_stamp = 0
        self.unassigned = 0  # messages that belong to no recorded episode
        self.paused = False  # count messages in their record instead of writing them
        self.stopped: str | None = None  # why recording stopped for good
        # The recorder is stopping and takes in what was delivered before: the open episodes
        # go on, no new one is begun (its statuses are counted unassigned).
        self.draining = False

    # --- input --------------------------------------------------------------------------
    def message(self, topic: str, stamp: int, data: bytes) -> None:
        """A stamped message (`stamp`: its header stamp, ns)."""
        if self.stopped:
            return
        self.latest_stamp = max(self.latest_stamp, stamp)
        episode = self.episode_of(stamp)
        if episode is None:
            self.pending.append((topic, stamp, data))
            if len(self.pending) > self.pending_limit:
                self.unassigned += len(self.pending) - self.pending_limit
                del self.pending[: -self.pending_limit]
        elif episode == "late":
            self._count_late(topic, stamp)
        else:
            self._write(episode, topic, stamp, data)
            self._close_if_whole(episode)

    def sigma(self, data: bytes) -> None:
        """A new Sigma: into the current bag (at the latest stamp seen) and every later one."""
        if self.stopped:
            return
        self.latest_sigma = data
        if self.current:
            self._write(self.current, self.topics.sigma, self.latest_stamp, data)

    def status(self, status: EpisodeStatus, data: bytes) -> None:
        """An hsr/episode status (`data`: its serialized bytes, written into the bag)."""
        if self.stopped:
            return
        number = status.episode + self.episode_offset
        if number in self.finished:  # e.g. the rest of a discarded episode: not recorded
            self.unassigned += 1
            return
        if self.current is None or number != self.current.record.episode:
            if self.draining:
                self.unassigned += 1
                return
            if self.current:
                self._finish(self.current)
            self._start(number, status)
        cur = self.current
        cur.last_stamp = max(cur.last_stamp, status.stamp)
        self._write(cur, self.topics.episode, status.stamp, data)
        if self.stopped:
            return
        cur.record.steps, cur.record.success = status.step, status.success
        if status.done and cur.done_at is None:
            cur.done_at = self.clock()
            cur.terminal = status.stamp
        self._release_pending()
        if self.current is cur:
            self._close_if_whole(cur)

    def episode_of(self, stamp: int) -> OpenEpisode | str | None:
        """The open episode a stamp belongs to; "late" if its episode closed; None if ahead."""
        for episode in (self.current, self.closing):
            if episode and episode.covers(stamp):
                return episode
        if self.last_closed and stamp <= self.last_closed.last_stamp:
            return "late"
        return None

    # --- time and control -----------------------------------------------------------------
    def tick(self, now: float | None = None) -> list[EpisodeRecord]:
        """Close the episodes that ended `close_grace` ago or more; their records."""
        now = self.clock() if now is None else now
        due = [
            e
            for e in (self.closing, self.current)
            if e and e.done_at is not None and now - e.done_at >= self.close_grace
        ]
        for episode in due:
            self._close(episode)
        return [e.record for e in due]

    def open_episodes(self) -> list[OpenEpisode]:
        return [e for e in (self.closing, self.current) if e]

    def discard(self) -> EpisodeRecord | None:
        """Close the current (or else the closing) episode as `discarded`; its record. With
        none open, the last closed one is marked `discarded` (the operator judges an episode
        once it has ended); None when there is none or it is discarded already."""
        episode = self.current or self.closing
        if episode is None:
            last = self.last_closed
            if last is None or last.record.status == "discarded":
                return None
            last.record.status = "discarded"
            return last.record
        self._close(episode, status="discarded")
        return episode.record

    def stop(self, reason: str) -> None:
        """Stop recording for good: close what is open, ignore everything after."""
        if self.stopped:
            return
        self.stopped, error = reason, None
        try:
            for episode in self.open_episodes():
                episode.record.note = f"recording stopped: {reason}"
                self._close(episode)
        except OSError as err:  # the disk is full: what is flushed stays for --repair
            error = err
        self.closing = self.current = None
        self.sink.stop(reason, error)

    def shutdown(self) -> list[tuple[EpisodeRecord, Exception]]:
        """Close every open episode (each one even if another fails); the failures. Messages
        still held for an episode never announced are counted unassigned."""
        self.unassigned += len(self.pending)
        self.pending = []
        failed = []
        for episode in self.open_episodes():
            try:
                self._close(episode)
            except Exception as err:  # the others still close
                failed.append((episode.record, err))
        self.closing = self.current = None
        return failed

    # --- internals ------------------------------------------------------------------------
    def _start(self, number: int, status: EpisodeStatus) -> None:
        record = EpisodeRecord(episode=number, dir="", seed=status.seed)
        if status.step > 0:
            record.note = f"first status seen at step {status.step}"
        start = status.start_stamp
        self.current = OpenEpisode(record, start, start, self.clock())
        self.sink.open(record)
        if self.latest_sigma is not None:
            self._write(self.current, self.topics.sigma, start, self.latest_sigma)

    def _release_pending(self) -> None:
        held, self.pending = self.pending, []
        for topic, stamp, data in held:
            if self.stopped:
                return
            episode = self.episode_of(stamp)
            if episode is None and stamp < self.current.start_stamp:
                self.unassigned += 1  # older than the first episode we saw
            elif episode is None:
                self.pending.append((topic, stamp, data))
            elif episode == "late":
                self._count_late(topic, stamp)
            else:
                self._write(episode, topic, stamp, data)

    def _whole(self, episode: OpenEpisode) -> bool:
        """Ended by its done status, and nothing more is due (see the module's text)."""
        if episode.terminal is None or not episode.images:
            return False
        if not episode.images <= episode.labels or not episode.images <= episode.executed:
            return False
        unstamped = (self.topics.episode, self.topics.sigma)
        n = len(episode.images)
        return all(count == n for topic, count in episode.counts.items() if topic not in unstamped)

    def _close_if_whole(self, episode: OpenEpisode) -> None:
        open_now = episode is self.current or episode is self.closing
        if not self.stopped and open_now and self._whole(episode):
            self._close(episode)

    def _write(self, episode: OpenEpisode, topic: str, stamp: int, data: bytes) -> None:
        record = episode.record
        if self.paused:
            record.paused[topic] = record.paused.get(topic, 0) + 1
            return
        if topic != self.topics.sigma:
            if (topic, stamp) in episode.seen:  # the sim resent an unanswered observation
                record.duplicates += 1
                return
            episode.seen.add((topic, stamp))
        try:
            self.sink.write(record, topic, stamp, data)
        except OSError as err:
            self.stop(f"write failed: {err}")
            return
        episode.counts[topic] += 1
        kind = {
            self.topics.image: episode.images,
            self.topics.label: episode.labels,
            self.topics.executed: episode.executed,
        }.get(topic)
        if kind is not None:
            kind.add(stamp)

    def _count_late(self, topic: str, stamp: int) -> None:
        """A message for an episode whose bag is closed: counted in its record, as a duplicate
        when the bag holds that topic's sample of that stamp already (a resend), else late."""
        closed = self.last_closed
        if (topic, stamp) in closed.seen:
            closed.record.duplicates += 1
        else:
            closed.record.late += 1
        self.sink.save(closed.record)

    def _finish(self, episode: OpenEpisode) -> None:
        """Close (or keep for close_grace) an episode superseded by a new one."""
        if self.closing:
            self._close(self.closing)
        self.closing = episode
        if episode.done_at is None:  # superseded before it ended (a reset mid-episode)
            episode.done_at = self.clock()
        self.current = None

    def _close(self, episode: OpenEpisode, status: str = "complete") -> None:
        record = episode.record
        record.counts = dict(episode.counts)
        record.unmatched = stamp_report(
            episode.images, episode.labels, episode.executed, episode.terminal
        )
        record.sim_duration_s = (episode.last_stamp - episode.start_stamp) * 1e-9
        record.wall_duration_s = self.clock() - episode.wall_start
        record.status = status
        self.last_closed = episode
        self.finished.add(record.episode)
        if self.closing is episode:
            self.closing = None
        if self.current is episode:
            self.current = None
        self.sink.close(record)
