"""The teleop node: the supervisor's clean labels on dart/supervisor/cmd_vel, and the episode keys.

The supervisor is chosen by the `source` parameter from one registry, the entry-point group
`dart_interface.supervisors` (see dart_interface.supervisors): `keyboard`, `joy` and `console`
(dart_teleop), `algorithmic` and `simulated` (hsr_sim's expert, and the expert seen through a
person's delays). Only the chosen source is imported: the teleop depends on no simulator.

Episode keys (dart_interface.keys), from the source's own buttons or from dart/operator/key:
next (hsr/reset), discard (dart/recorder/discard, then the same start again), pause (recorder
paused, zero labels), quit (zero label, exit 0). Each key reports its outcome on
dart/teleop/key_results (a message each, kept for late readers) and as the latest key on
dart/teleop/status: the service's answer, or, when none comes in ANSWER_TIMEOUT s, that none
came (Fast DDS can drop an answer although the request was carried out). A reset whose answer
is lost counts once the sim announces the episode it started on hsr/episode (its message
rebuilt as the sim writes it), so "next" and "discard" report the episode all the same.
next and discard run one at a time, in order: a key that comes while the one before is under
way waits for its answers and for the episode it started to be announced (SEQUENCED). A
discard goes to the episode the recorder heard last: while this node and the recorder have not
heard the same episode start (or the last reset's has reached neither), it waits
LOST_ANSWER_GRACE s, then is refused (nothing discarded) rather than hit another episode.

  pub  dart/supervisor/cmd_vel (TwistStamped)      the clean label, stamped like its observation
  pub  dart/teleop/status      (DiagnosticStatus)  latched: source, input state, paused, last key
  pub  dart/teleop/key_results (DiagnosticStatus)  every key's result, numbered (EVENT_LOG_QOS)
  sub  dart/operator/key       (String)            episode keys from the console (or anyone)
"""

import sys
import threading
import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.srv import SetParameters
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from dart_interface import names, qos
from dart_interface.deadline import Deadline, RunClock
from dart_interface.keys import EPISODE_KEYS, check_key
from dart_interface.messages import command_msg
from dart_interface.node_main import POLL, run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_interface.status import (
    LOST_ANSWER_GRACE,
    EpisodeStatus,
    KeyResult,
    RecorderStatus,
    TeleopStatus,
    reset_episode,
    reset_message,
)
from dart_interface.supervisors import SupervisorError, load_supervisor, supervisor_names
from dart_interface.throttle import Throttle

PARAMS = (
    ParamSpec("source", "algorithmic", "who supervises: a registered supervisor source "
              "(dart_interface.supervisors entry points)", read_only=True),
    ParamSpec("sim_node", "sim", "the sim node whose seed `discard` sets to re-record a start",
              read_only=True),
)  # fmt: skip
SERVICE_TIMEOUT = 2.0  # s a key waits for its service before it says the service is missing
ANSWER_TIMEOUT = 10.0  # s a key waits for its service's answer before it says none came
ANSWER_CHECK = 0.2  # s between checks of the answers (check_answers)
# Keys that change which episode is current. Read together (a reader that ran late after a
# stall reads `n` and `d` at once), the discard went to the recorder before the sim had
# announced the episode the reset started, and the recorder discarded the episode the operator
# had kept. Each waits for the one before: its last answer, then for this node and the recorder
# (its status's `episode`, when a recorder runs) to have heard the episode that answer names
# (at most LOST_ANSWER_GRACE s). pause and quit never wait; quit drops the waiting keys.
SEQUENCED = ("next", "discard")


@dataclass(eq=False)  # compared by identity: membership in Teleop.pending is its state
class _Pending:
    """A key's service call awaiting its answer; in Teleop.pending until settled (answered,
    stood in for, or reported unanswered)."""

    client: object
    future: object
    done: object  # what to do with the answer (a response)
    key: str
    prefix: str
    deadline: Deadline  # on Teleop.run_clock
    episode: int  # the newest episode announced when the call was made (-1: none)
    newer_since: float | None = None  # when a newer episode was first seen


class Teleop(Node):
    def __init__(self, **kwargs):
        super().__init__("teleop", **kwargs)
        self.errors = Throttle(5.0)  # bad statuses: each kind once per 5 s
        source = self._source_name()
        try:
            factory = load_supervisor(source)
        except SupervisorError as err:
            raise ValueError(str(err)) from err
        values = declare_parameters(self, PARAMS + tuple(getattr(factory, "PARAMS", ())))
        self.source_name = source
        self.labels = 0
        self.quit = False
        self.paused = False
        self.episode = None  # the latest EpisodeStatus
        self.pending: list[_Pending] = []  # service calls of keys awaiting their answers
        self._pending_lock = threading.Lock()
        self.run_clock = RunClock(ANSWER_CHECK)  # answers are waited for while it runs
        self._running = None  # the SEQUENCED key under way (its final report ends it)
        self._queued: list[str] = []  # SEQUENCED keys waiting for it, in order
        self._started = None  # (episode, give-up time): a reset's episode not yet announced
        self.status = TeleopStatus(source)
        self.pub = self.create_publisher(TwistStamped, names.SUPERVISOR_CMD, qos.COMMAND_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, names.TELEOP_STATUS,
                                                qos.LATCHED_QOS)  # fmt: skip
        self.key_results = 0  # results published on dart/teleop/key_results
        self.started = time.time_ns()  # tells this process's results from a restarted one's
        self.key_result_pub = self.create_publisher(DiagnosticStatus, names.KEY_RESULTS,
                                                    qos.EVENT_LOG_QOS)  # fmt: skip
        self.reset_client = self.create_client(Trigger, names.RESET)
        self.discard_client = self.create_client(Trigger, names.RECORDER_DISCARD)
        self.pause_client = self.create_client(SetBool, names.RECORDER_PAUSE)
        self.seed_client = self.create_client(SetParameters,
                                              f"{values['sim_node']}/set_parameters")  # fmt: skip
        self.create_subscription(String, names.OPERATOR_KEY, self.key_callback, 10)
        self.create_subscription(DiagnosticStatus, names.EPISODE, self.episode_callback,
                                 qos.LATCHED_QOS)  # fmt: skip
        # The sim episode the recorder heard last (None: no recorder, or one too old to say).
        self.recorder_episode = None
        self.create_subscription(DiagnosticStatus, names.RECORDER_STATUS, self.recorder_callback,
                                 qos.LATCHED_QOS)  # fmt: skip
        self.source = factory(self, self.publish_label)
        self.create_timer(0.2, self.publish_status)
        self.create_timer(ANSWER_CHECK, self.check_answers)
        self.publish_status()
        self.get_logger().info(f"source={source}")

    def _source_name(self) -> str:
        override = self._parameter_overrides.get("source")
        return override.value if override is not None else PARAMS[0].default

    # --- labels ---------------------------------------------------------------------------
    def publish_label(self, stamp, action: np.ndarray) -> None:
        self.pub.publish(command_msg(stamp, action))
        self.labels += 1

    def episode_callback(self, msg: DiagnosticStatus) -> None:
        try:
            self.episode = EpisodeStatus.from_msg(msg)
        except ValueError as err:
            if line := self.errors.line(f"hsr/episode: {err}"):
                self.get_logger().error(line)
            return
        self._run_queued()  # a key waiting for this episode's announcement

    def recorder_callback(self, msg: DiagnosticStatus) -> None:
        try:
            self.recorder_episode = RecorderStatus.from_msg(msg).episode
        except ValueError as err:
            if line := self.errors.line(f"{names.RECORDER_STATUS}: {err}"):
                self.get_logger().error(line)
            return
        self._run_queued()  # a key waiting for the recorder to hear the new episode

    # --- episode keys ---------------------------------------------------------------------
    def key_callback(self, msg: String) -> None:
        self.request_episode_key(msg.data.strip(), origin=names.OPERATOR_KEY)

    def request_episode_key(self, key: str, origin: str = "") -> None:
        """Carry out an episode key; callable from any thread (a source's reader)."""
        try:
            check_key(key)
        except ValueError as err:
            self.get_logger().error(f"{origin or 'episode key'}: {err}")
            self._report(key, f"refused: {err}")
            return
        if key in SEQUENCED:
            with self._pending_lock:
                before = self._running or (self._queued[-1] if self._queued else None)
                if key == "discard" and before is None and not self._awaiting():
                    ahead = self._discard_target()
                    if ahead is not None:  # a moment for both to hear the same episode
                        self._started = (ahead, time.monotonic() + LOST_ANSWER_GRACE)
                if before is not None or self._awaiting():
                    self._queued.append(key)
                    waits = f"{before} to be done" if before else self._awaited()
                else:
                    self._running, waits = key, None
            if waits:
                self._report(key, f"waits for {waits}", ends=False, final=False)
                return
        getattr(self, f"_key_{key}")()

    def _awaiting(self) -> bool:
        """Whether an episode (the one the last reset started, or the newer one of this node's
        and the recorder's for a discard) has still to reach this node and the recorder, if
        one runs: a discard goes to the episode the recorder heard last. Met, it is forgotten
        (a restarted sim numbers its episodes from 0 again)."""
        if self._started is None:
            return False
        episode, give_up = self._started
        heard = self.episode is not None and self.episode.episode >= episode
        recorded = self.recorder_episode is None or self.recorder_episode >= episode
        if heard and recorded:
            self._started = None
            return False
        return time.monotonic() < give_up

    def _awaited(self) -> str:
        """What `_awaiting` waits for, in words."""
        episode = self._started[0]
        if self.episode is not None and self.episode.episode >= episode:
            return f"the recorder to hear episode {episode} start"
        return f"episode {episode} to start"

    def _discard_target(self) -> int | None:
        """The episode a discard must wait for when this node and the recorder (if one runs)
        have not both heard the same one start, or when the last reset's episode has reached
        neither yet; else None."""
        mine = self.episode.episode if self.episode is not None else -1
        its = self.recorder_episode if self.recorder_episode is not None else mine
        named = self._started[0] if self._started is not None else -1
        target = max(mine, its, named)
        return target if (mine, its) != (target, target) else None

    def _discard_refusal(self) -> str | None:
        """Why a discard now would hit another episode than the one meant (the newest one
        this node, the recorder or the last reset's answer names), or None. Consumes the
        reset's episode it waited for: a second press goes by what the nodes heard."""
        target = self._discard_target()
        self._started = None
        if target is None:
            return None
        mine = self.episode.episode if self.episode is not None else -1
        its = self.recorder_episode
        if its is not None and its < target:
            heard = "has heard no episode" if its < 0 else f"heard episode {its} last"
            why = f"the recorder has not heard episode {target} start (it {heard})"
            return f"{why}, so it would discard {'nothing' if its < 0 else 'that one'}"
        seen = "has seen no episode" if mine < 0 else f"saw episode {mine} last"
        return (f"this teleop has not heard episode {target} start (it {seen}), so it would "
                "re-record another start")  # fmt: skip

    def _run_queued(self) -> None:
        """The first waiting SEQUENCED key, once the one before is done (executor thread)."""
        with self._pending_lock:
            if self._running is not None or not self._queued or self._awaiting():
                return
            key = self._running = self._queued.pop(0)
        getattr(self, f"_key_{key}")()

    def _key_next(self) -> None:
        self._call(self.reset_client, Trigger.Request(), "next")

    def _key_discard(self) -> None:
        if self.discard_client.service_is_ready():  # (else: "no ... service", as before)
            with self._pending_lock:
                refusal = self._discard_refusal()
            if refusal is not None:  # it would hit another episode, a recorded one
                self._report("discard", f"not carried out: {refusal}; nothing discarded: "
                             "press discard again")  # fmt: skip
                return
        seed = self.episode.seed if self.episode is not None else None

        def discarded(response):
            if seed is None or seed < 0:
                self._call(self.reset_client, Trigger.Request(), "discard",
                           prefix=f"{response.message}; ")  # fmt: skip
                return
            param = Parameter("seed", Parameter.Type.INTEGER, seed).to_parameter_msg()
            self._call(self.seed_client, SetParameters.Request(parameters=[param]), "discard",
                       then=lambda _: self._call(self.reset_client, Trigger.Request(), "discard",
                                                 prefix=f"{response.message}; re-recording "
                                                        f"seed {seed}: "))  # fmt: skip

        self._call(self.discard_client, Trigger.Request(), "discard", then=discarded)

    def _key_pause(self) -> None:
        self.paused = not self.paused
        if hasattr(self.source, "set_paused"):
            self.source.set_paused(self.paused)
        self._call(self.pause_client, SetBool.Request(data=self.paused), "pause")
        self._report("pause", "paused: robot stopped, not recording" if self.paused
                     else "resumed")  # fmt: skip

    def _key_quit(self) -> None:
        with self._pending_lock:
            dropped, self._queued = self._queued, []
        for key in dropped:
            self._report(key, "not carried out: quit came first", ends=False)
        self._close_source()
        self.quit = True
        self._report("quit", "quitting")

    def _call(self, client, request, key: str, *, then=None, prefix: str = "") -> None:
        if not client.service_is_ready():
            self._report(key, f"{prefix}no {client.srv_name} service: is that node running?")
            return

        def done(response):
            ok = getattr(response, "success", True)
            if isinstance(response, SetParameters.Response):
                ok = all(r.successful for r in response.results)
            text = getattr(response, "message", "") or ("ok" if ok else "failed")
            if ok and then is not None:
                then(response)
                return
            self._report(key, f"{prefix}{text}")

        episode = self.episode.episode if self.episode is not None else -1
        future = client.call_async(request)
        pending = _Pending(client, future, done, key, prefix,
                           Deadline(self.run_clock.now() + ANSWER_TIMEOUT), episode)  # fmt: skip
        with self._pending_lock:
            self.pending.append(pending)
        future.add_done_callback(lambda f: self._claim(pending) and pending.done(f.result()))

    def _claim(self, pending: _Pending) -> bool:
        """True once per call, for whichever settles it first: its answer, or check_answers
        (a stand-in for the answer, or the report that none came)."""
        with self._pending_lock:
            if pending not in self.pending:
                return False
            self.pending.remove(pending)
            return True

    def check_answers(self) -> None:
        """Calls whose answer has not come: a reset stands answered by the episode the sim
        announced after it (LOST_ANSWER_GRACE s on); any other call, after ANSWER_TIMEOUT s,
        is reported as unanswered. The request is never sent again: it may have been carried
        out, and a second reset would start a second episode."""
        now = self.run_clock.tick()
        with self._pending_lock:
            waiting = [p for p in self.pending if not p.future.done()]
        for p in waiting:
            episode = self.episode
            started = episode is not None and episode.episode > p.episode
            if p.client is self.reset_client and started:
                p.newer_since = p.newer_since or now
                if now - p.newer_since >= LOST_ANSWER_GRACE:
                    p.client.remove_pending_request(p.future)
                    if self._claim(p):
                        self.get_logger().warning(f"{p.client.srv_name}: the answer was lost; "
                                                  f"the sim announced episode "
                                                  f"{episode.episode}")  # fmt: skip
                        message = reset_message(episode.episode, episode.seed)
                        p.done(Trigger.Response(success=True, message=message))
                    continue
            if p.deadline.passed(now):
                p.client.remove_pending_request(p.future)
                if self._claim(p):
                    self._report(p.key, f"{p.prefix}no answer from {p.client.srv_name} in "
                                 f"{ANSWER_TIMEOUT:g} s: it may have been carried out (Fast "
                                 "DDS can drop an answer); check before pressing the key "
                                 "again")  # fmt: skip
        self._run_queued()

    def _current_status(self, key: str, result: str) -> TeleopStatus:
        held = getattr(self.source, "held", None)
        return TeleopStatus(self.source_name, getattr(self.source, "input", "running"),
                            self.paused, key, result, self.labels,
                            self.pub.get_subscription_count(),
                            latched=held is not None and held.latched)  # fmt: skip

    def _report(self, key: str, result: str, *, ends: bool = True, final: bool = True) -> None:
        """Publish a key's result. `ends`: the running SEQUENCED key's last (the next waiting
        one may go); `final`: nothing more follows for this press (false: it waits its turn)."""
        self.get_logger().info(f"{key}: {result}")
        with self._pending_lock:  # numbered and sent in the order reported
            number, self.key_results = self.key_results, self.key_results + 1
            self.key_result_pub.publish(
                KeyResult(key, result, number, final, self.source_name, self.started).to_msg()
            )
            self.status = self._current_status(key, result)
            self.status_pub.publish(self.status.to_msg())
            if ends and key == self._running:  # its last answer: the next waiting key may go
                self._running = None
                if (started := reset_episode(result)) is not None:
                    self._started = (started, time.monotonic() + LOST_ANSWER_GRACE)

    def publish_status(self) -> None:
        """On a change of the input, pause or matched listeners (checked every 0.2 s)."""
        with self._pending_lock:  # not over a key's result that another thread reports
            status = self._current_status(self.status.key, self.status.result)
            changed = (status.input, status.paused, status.listeners, status.latched)
            if changed != (self.status.input, self.status.paused, self.status.listeners,
                           self.status.latched):  # fmt: skip
                self.status_pub.publish(status.to_msg())
            self.status = status

    def _close_source(self) -> None:
        if hasattr(self.source, "close"):
            self.source.close()
        self.pub.wait_for_all_acked(Duration(seconds=0.5))  # the zero label reaches the injector

    def destroy_node(self):
        """Exit, Ctrl-C, SIGTERM and a crash in a callback all end with a zero label."""
        self._close_source()
        super().destroy_node()


def _step(node: Teleop, executor):
    return None if node.quit else POLL


def help_params() -> tuple[ParamSpec, ...]:
    """The parameters of every registered source, for `--help` (each applies to its source)."""
    found = {}
    for name in supervisor_names():
        try:
            specs = getattr(load_supervisor(name), "PARAMS", ())
        except SupervisorError:
            continue
        found.update({spec.name: spec for spec in specs})
    return tuple(found.values())


def main(args=None):
    return run_node(Teleop, "teleop", args, params=PARAMS + help_params(), doc=__doc__,
                    step=_step)  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["EPISODE_KEYS", "PARAMS", "Teleop", "main"]
