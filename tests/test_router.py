"""The recorder's episode router, without DDS: bytes, stamps and statuses in, bags out."""

import pytest

from dart_interface.status import EpisodeStatus
from dart_teleop.router import EpisodeRouter, Topics

T = Topics.resolved("/")
INFO = "/hsr/head_camera/camera_info"
ROBOT = "/dart/robot/cmd_vel"
START = 1000 * 10**9 + 7  # sim time runs on across episodes; odd ns catch rounding
PERIOD = 100_000_000  # 10 Hz


def s(i: int) -> int:
    """Stamp of observation i (sim time)."""
    return START + i * PERIOD


class FakeSink:
    """Bags in memory: what was opened, written, closed and saved, in order."""

    def __init__(self, fail_after: int | None = None):
        self.bags = {}  # episode -> [(topic, stamp, data)]
        self.opened, self.closed, self.saved, self.stops = [], [], [], []
        self.fail_after = fail_after  # writes before an OSError (a full disk)

    def open(self, record):
        record.dir = f"episode_{record.episode:04d}"
        self.opened.append(record.episode)
        self.bags[record.episode] = []

    def write(self, record, topic, stamp, data):
        if self.fail_after is not None and sum(map(len, self.bags.values())) >= self.fail_after:
            raise OSError(28, "No space left on device")
        self.bags[record.episode].append((topic, stamp, data))

    def close(self, record):
        self.closed.append(record)

    def save(self, record):
        self.saved.append(record.episode)

    def stop(self, reason, error):
        self.stops.append((reason, error))

    def stamps(self, episode: int, topic: str) -> list[int]:
        return [stamp for t, stamp, _ in self.bags[episode] if t == topic]


class Clock:
    def __init__(self, now: float = 100.0):
        self.now = now

    def __call__(self) -> float:
        return self.now


def status(episode, i, *, start=0, done=False, success=False, seed=7):
    return EpisodeStatus(episode=episode, stamp=s(i), start_stamp=s(start), seed=seed,
                         step=i - start, done=done, success=success)  # fmt: skip


def make(**kwargs):
    sink, clock = FakeSink(kwargs.pop("fail_after", None)), Clock()
    return EpisodeRouter(sink, topics=T, clock=clock, **kwargs), sink, clock


def observe(router, episode, i, *, start=0, done=False, label=True, executed=True):
    """One observation as the sim and teleop produce it: image, label, command, status."""
    router.message(T.image, s(i), b"image%d" % i)
    if label and not done:
        router.message(T.label, s(i), b"label%d" % i)
    if executed and not done:
        router.message(T.executed, s(i), b"exec%d" % i)
    router.status(status(episode, i, start=start, done=done, success=done), b"status%d" % i)


def test_a_label_before_its_image_and_an_image_before_its_first_status_land_in_their_episode():
    router, sink, _ = make()
    router.message(T.label, s(0), b"l0")  # label first, image second, then the status
    router.message(T.image, s(0), b"i0")
    router.message(INFO, s(0), b"c0")
    assert sink.opened == [] and len(router.pending) == 3
    router.status(status(0, 0), b"st0")
    assert sink.opened == [0] and router.pending == []
    router.message(T.executed, s(1), b"e1")  # observation 1's command ahead of its image
    router.message(T.image, s(1), b"i1")
    assert len(router.pending) == 2  # ahead of every status
    router.status(status(0, 1), b"st1")
    observe(router, 0, 2, done=True)
    # Episode 1's first image arrives before episode 1's first status: held, not put in 0.
    router.message(T.image, s(3), b"i3")
    assert sink.stamps(0, T.image) == [s(0), s(1), s(2)] and len(router.pending) == 1
    router.status(status(1, 3, start=3), b"st3")
    assert sink.opened == [0, 1]
    assert sink.stamps(1, T.image) == [s(3)]
    assert sink.stamps(0, T.label) == [s(0)] and sink.stamps(0, T.executed) == [s(1)]
    router.tick(router.clock() + 1.0)
    (record,) = [r for r in sink.closed if r.episode == 0]
    assert record.steps == 2 and record.success and record.seed == 7
    assert record.counts == {T.label: 1, T.image: 3, INFO: 1, T.episode: 3, T.executed: 1}
    # Observation 1 lacks its label, 0 its command; 2 is terminal and needs neither.
    assert record.unmatched == {"images_without_label": 1, "images_without_executed": 1,
                                "labels_without_image": 0, "executed_without_image": 0}  # fmt: skip


def test_statuses_missed_under_load_still_place_every_observation():
    router, sink, _ = make()
    observe(router, 0, 0)
    observe(router, 0, 1)
    observe(router, 0, 2)
    for i in range(3, 8):  # statuses of steps 3..7 never reach the recorder (latched, depth 1)
        router.message(T.image, s(i), b"i")
        router.message(T.label, s(i), b"l")
        router.message(T.executed, s(i), b"e")
    assert len(router.pending) == 15
    observe(router, 0, 8, done=True)
    assert router.pending == []
    assert sink.stamps(0, T.image) == [s(i) for i in range(9)]
    assert sink.stamps(0, T.episode) == [s(0), s(1), s(2), s(8)]
    # Episode 1's statuses for steps 0..4 are missed too: the first one seen (step 5) carries
    # start_stamp, which still places the episode's first observation.
    for i in range(9, 14):
        router.message(T.image, s(i), b"i")
    observe(router, 1, 14, start=9)
    assert sink.stamps(1, T.image) == [s(i) for i in range(9, 15)]
    router.tick(router.clock() + 1.0)
    (first,) = [r for r in sink.closed if r.episode == 0]
    assert first.note == "" and first.counts[T.image] == 9
    assert router.current.record.note == "first status seen at step 5"
    assert router.unassigned == 0


def test_a_message_after_its_episode_closed_is_counted_late_not_written():  # or duplicate
    router, sink, clock = make(close_grace=0.5)
    observe(router, 0, 0)
    observe(router, 0, 1, done=True)
    clock.now += 0.2
    router.message(ROBOT, s(0), b"r0")
    assert sink.stamps(0, ROBOT) == [s(0)]  # within close_grace: written
    clock.now += 0.3
    assert [r.episode for r in router.tick()] == [0]
    router.message(T.label, s(1), b"too late")
    router.message(T.image, s(0), b"too late")  # its stamp is in the bag: a resend
    (record,) = sink.closed
    assert (record.late, record.duplicates) == (1, 1) and sink.saved.count(0) == 2
    assert sink.stamps(0, T.label) == [s(0)]  # the late ones never reach the bag
    assert record.counts[T.image] == 2


def test_a_resent_observation_is_a_duplicate_written_once():
    router, sink, _ = make()
    observe(router, 0, 0)
    router.message(T.image, s(1), b"i1")
    router.status(status(0, 1), b"st1")
    router.message(T.image, s(1), b"i1 again")  # the sim resends an unanswered observation
    router.status(status(0, 1), b"st1 again")
    router.message(T.label, s(1), b"l1")
    router.message(T.executed, s(1), b"e1")
    assert sink.stamps(0, T.image) == [s(0), s(1)]
    assert sink.stamps(0, T.episode) == [s(0), s(1)]
    assert router.current.record.duplicates == 2
    assert [d for t, _, d in sink.bags[0] if t == T.image] == [b"image0", b"i1"]


def test_a_reset_mid_episode_closes_it_after_close_grace_and_starts_the_next():
    router, sink, clock = make(close_grace=0.5)
    for i in range(4):
        observe(router, 0, i)  # never done
    router.message(T.image, s(4), b"i4")  # unanswered when the reset comes
    clock.now = 200.0
    observe(router, 1, 5, start=5)  # a reset: episode 1 begins before 0 ended
    assert router.closing.record.episode == 0 and router.current.record.episode == 1
    router.message(T.label, s(4), b"l4")  # beyond episode 0's last status: held
    assert sink.stamps(1, T.label) == [s(5)] and len(router.pending) == 1
    clock.now = 200.4
    assert router.tick() == []
    clock.now = 200.5
    (closed,) = router.tick()
    assert closed.episode == 0 and closed.status == "complete"
    assert closed.steps == 3 and not closed.success
    assert closed.counts[T.image] == 4  # observations 0..3; 4 came after its last status
    assert not any(closed.unmatched.values())
    assert router.current.record.episode == 1 and sink.closed == [closed]


def test_close_grace_is_measured_on_the_injected_clock():
    router, sink, clock = make(close_grace=0.5)
    clock.now = 10.0
    observe(router, 0, 0)
    observe(router, 0, 1, done=True)
    assert router.tick(10.49) == [] and sink.closed == []
    observe(router, 0, 1, done=True)  # a repeat of the done status: the wait does not restart
    assert [r.episode for r in router.tick(10.5)] == [0]
    assert sink.closed[0].wall_duration_s == pytest.approx(0.0)  # the fake clock stood still
    assert sink.closed[0].sim_duration_s == pytest.approx(0.1)
    assert router.tick(99.0) == []


def test_unassigned_messages_are_counted():
    router, sink, _ = make(pending_limit=5)
    for i in range(8):  # nobody announces their episode: the oldest 3 fall out
        router.message(T.image, s(i), b"i")
    assert router.unassigned == 3 and len(router.pending) == 5
    observe(router, 0, 10, start=10)  # the 5 held ones are older than the first episode
    assert router.unassigned == 8 and router.pending == []
    observe(router, 0, 11, done=True, start=10)
    router.tick(router.clock() + 1.0)
    router.status(status(0, 12, start=10), b"st")  # a status of a closed episode
    assert router.unassigned == 9 and sink.opened == [0]


def test_pause_counts_instead_of_writing_and_sigma_starts_every_bag():
    router, sink, _ = make()
    router.sigma(b"sigma A")  # before any episode: kept for the first bag
    observe(router, 0, 0)
    router.paused = True
    observe(router, 0, 1)
    router.paused = False
    router.sigma(b"sigma B")  # mid-episode: written at the latest stamp seen
    observe(router, 0, 2, done=True)
    observe(router, 1, 3, start=3)
    assert [(st, d) for t, st, d in sink.bags[0] if t == T.sigma] == [
        (s(0), b"sigma A"), (s(1), b"sigma B")
    ]  # fmt: skip
    assert [(st, d) for t, st, d in sink.bags[1] if t == T.sigma] == [(s(3), b"sigma B")]
    paused = router.closing.record.paused
    assert paused == {T.image: 1, T.label: 1, T.executed: 1, T.episode: 1}
    assert sink.stamps(0, T.image) == [s(0), s(2)]


def test_a_resumed_session_numbers_on_after_its_last_episode():
    router, sink, _ = make(episode_offset=3)
    observe(router, 0, 0)
    observe(router, 1, 1, start=1)
    assert sink.opened == [3, 4] and router.closing.record.dir == "episode_0003"


def test_discard_closes_the_current_episode_as_discarded():
    router, sink, _ = make()
    assert router.discard() is None
    observe(router, 0, 0)
    record = router.discard()
    assert record.episode == 0 and record.status == "discarded" and sink.closed == [record]
    observe(router, 0, 1)  # the rest of the discarded episode is not recorded
    assert router.unassigned == 1 and sink.opened == [0]  # its status; its messages wait
    assert len(router.pending) == 3 and sink.stamps(0, T.image) == [s(0)]


def test_a_failed_write_stops_recording_and_closes_what_is_open():
    router, sink, _ = make(fail_after=5)
    observe(router, 0, 0)  # 4 messages written
    observe(router, 0, 1)  # its status is the 5th; the disk is full for the image it releases
    assert router.stopped == "write failed: [Errno 28] No space left on device"
    (record,) = sink.closed
    assert record.note == f"recording stopped: {router.stopped}" and record.status == "complete"
    assert record.counts == {T.image: 1, T.label: 1, T.executed: 1, T.episode: 2}
    assert sink.stops == [(router.stopped, None)] and router.open_episodes() == []
    observe(router, 0, 2)  # ignored from now on
    assert len(sink.bags[0]) == 5 and router.pending == []


def answered_episode(router, steps: int = 3, *, terminal_info: bool = True):
    """Episode 0 as a real-time graph records it: every observation, the terminal one too,
    with its camera_info, label and executed command; the done status after the terminal."""
    for i in range(steps + 1):
        done = i == steps
        router.message(T.image, s(i), b"image%d" % i)
        if terminal_info or not done:
            router.message(INFO, s(i), b"info%d" % i)
        if not done:
            router.message(T.label, s(i), b"label%d" % i)
            router.message(T.executed, s(i), b"exec%d" % i)
        router.status(status(0, i, done=done, success=done), b"status%d" % i)
    router.message(T.label, s(steps), b"terminal label")  # the teleop answers it too


def test_an_ended_episode_with_nothing_more_due_closes_at_once_without_the_grace():
    router, sink, _ = make(close_grace=0.5)
    answered_episode(router)
    assert sink.closed == []  # the terminal's executed command is still due
    router.message(T.executed, s(3), b"terminal exec")
    (record,) = sink.closed  # no tick, no grace: a kill now leaves nothing to repair
    assert record.status == "complete" and record.counts[T.image] == 4
    assert not any(record.unmatched.values()) and router.open_episodes() == []
    router.message(T.label, s(3), b"resent")  # a resend of a sample the bag holds
    router.message(T.executed, s(2), b"resent")
    assert (record.late, record.duplicates) == (0, 2)
    assert sink.stamps(0, T.label) == [s(0), s(1), s(2), s(3)]


def test_an_ended_episode_missing_a_sample_waits_for_it_or_for_the_grace():
    router, sink, _ = make(close_grace=0.5)
    answered_episode(router, terminal_info=False)
    router.message(T.executed, s(3), b"terminal exec")
    assert sink.closed == []  # the terminal's camera_info has not come
    router.message(INFO, s(3), b"info3")
    assert [r.episode for r in sink.closed] == [0]
    router2, sink2, clock2 = make(close_grace=0.5)
    answered_episode(router2, terminal_info=False)  # and it never comes: the grace closes it
    clock2.now += 0.5
    assert [r.episode for r in router2.tick()] == [0] and sink2.closed[0].status == "complete"


def test_discard_after_an_early_close_takes_the_episode_that_ended():
    router, sink, _ = make(close_grace=0.5)
    answered_episode(router)
    router.message(T.executed, s(3), b"terminal exec")  # closed at once
    record = router.discard()  # the operator judged it after its end
    assert record is sink.closed[0] and record.status == "discarded"
    assert router.discard() is None  # once


def test_while_draining_the_open_episode_goes_on_and_no_new_one_begins():
    router, sink, clock = make(close_grace=0.5)
    observe(router, 0, 0)
    router.draining = True  # the recorder got a stop signal and takes in its backlog
    observe(router, 0, 1)
    observe(router, 0, 2, done=True)  # the open episode still ends, with its success
    observe(router, 1, 3, start=3)  # the sim's next episode: no bag for it
    assert sink.opened == [0] and router.unassigned == 1
    assert sink.stamps(0, T.image) == [s(0), s(1), s(2)]
    assert router.current.record.episode == 0 and sink.closed == []
    clock.now += 0.5
    (closed,) = router.tick()  # episode 0 closes after its grace, as ever
    assert closed.episode == 0 and closed.steps == 2 and closed.success
    assert router.shutdown() == [] and len(sink.closed) == 1


def test_messages_held_for_an_episode_never_announced_count_as_unassigned_at_shutdown():
    router, sink, _ = make()
    observe(router, 0, 0)
    router.draining = True
    observe(router, 1, 3, start=3)  # image, label, command held; the status begins nothing
    assert router.unassigned == 1 and len(router.pending) == 3
    router.shutdown()
    assert router.unassigned == 4 and router.pending == [] and sink.opened == [0]
