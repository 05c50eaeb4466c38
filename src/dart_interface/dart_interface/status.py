"""The status messages of the contract as dataclasses: hsr/episode, dart/recorder/status,
dart/trainer/status, dart/teleop/status, dart/teleop/key_results and dart/injector/status.

All travel as diagnostic_msgs/DiagnosticStatus with string key/values. `from_msg` takes a
live rclpy message or one deserialised from a bag by rosbags (anything with `.message` and
`.values` of `.key`/`.value`), and raises ValueError naming the key and the expected value.
"""

import re
from dataclasses import dataclass, field, fields

__all__ = [
    "EpisodeStatus",
    "InjectorStatus",
    "KeyResult",
    "NewKeyResults",
    "RecorderStatus",
    "TeleopStatus",
    "TrainerStatus",
    "reset_episode",
    "reset_message",
]


# s a reset's answer may follow the episode it started (announced on hsr/episode) before the
# answer counts as lost: Fast DDS can drop a service's answer ("failed to send response"), and
# the announced episode then stands for it (the probe's and the teleop's resets).
LOST_ANSWER_GRACE = 2.0


def reset_message(episode: int, seed: int) -> str:
    """The message of hsr/reset's answer: the episode the reset started and its seed."""
    return f"episode {episode} seed {seed}"


RESET_EPISODE = re.compile(r"episode (-?\d+) seed -?\d+")


def reset_episode(text: str) -> int | None:
    """The episode the last reset_message in `text` names (a key's result may quote several);
    None when there is none."""
    found = RESET_EPISODE.findall(text)
    return int(found[-1]) if found else None


def _values(msg) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.values}


def _int(values: dict, key: str, default=None) -> int:
    raw = values.get(key)
    if raw is None:
        if default is None:
            raise ValueError(f"hsr/episode lacks the value {key!r} (an integer)")
        return default
    try:
        return int(raw)
    except ValueError:
        raise ValueError(f"hsr/episode value {key!r} must be an integer; got {raw!r}") from None


def _flag(values: dict, key: str, topic: str) -> bool:
    raw = values.get(key, "false")
    if raw not in ("true", "false"):
        raise ValueError(f"{topic} value {key!r} must be 'true' or 'false'; got {raw!r}")
    return raw == "true"


def _bool(values: dict, key: str) -> bool:
    return _flag(values, key, "hsr/episode")


@dataclass(frozen=True)
class EpisodeStatus:
    """One hsr/episode message: where the sim's current episode stands."""

    episode: int
    stamp: int  # ns: sim time of the observation this status follows (routes stamped data)
    start_stamp: int  # ns: stamp of the episode's first observation
    seed: int = -1
    step: int = 0
    done: bool = False
    success: bool = False
    goal_visible: bool = False
    path_clear: bool = False
    goal_pixels: int = 0

    @property
    def message(self) -> str:
        if not self.done:
            return "running"
        return "success" if self.success else "horizon reached"

    def to_msg(self):
        """A diagnostic_msgs/DiagnosticStatus (imported here: reading needs no ROS)."""
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        values = [KeyValue(key=f.name, value=_text(getattr(self, f.name))) for f in fields(self)]
        return DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name="hsr/episode",
            message=self.message,
            hardware_id="hsr_sim",
            values=values,
        )

    @classmethod
    def from_msg(cls, msg) -> "EpisodeStatus":
        v = _values(msg)
        stamp = _int(v, "stamp")
        return cls(
            episode=_int(v, "episode"),
            stamp=stamp,
            start_stamp=min(_int(v, "start_stamp", stamp), stamp),
            seed=_int(v, "seed", -1),
            step=_int(v, "step", 0),
            done=_bool(v, "done"),
            success=_bool(v, "success"),
            goal_visible=_bool(v, "goal_visible"),
            path_clear=_bool(v, "path_clear"),
            goal_pixels=_int(v, "goal_pixels", 0),
        )


def _text(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


@dataclass(frozen=True)
class RecorderStatus:
    """dart/recorder/status: publishers matched per recorded topic, whether it records, and
    what it could not record so far.

    On the wire, topic keys are resolved names (they start with `/`); `paused` is
    `true`/`false`; each drop count is `drops/<kind>`; `episode` is the sim's episode of the
    latest hsr/episode status taken in (-1: none yet; absent from older recorders, read as
    None: who heard what is then not known).
    """

    matched: dict = field(default_factory=dict)  # resolved topic -> matched publishers
    stopped: str | None = None  # why recording stopped for good; None while recording
    paused: bool = False
    # counts over the session so far: late (after their episode closed), duplicates,
    # unassigned (no stamp), paused (not written while paused), unmatched (observations or
    # commands without their partner, in closed episodes)
    drops: dict = field(default_factory=dict)
    episode: int | None = -1  # the sim's episode it heard last: a discard now goes to that one

    @property
    def message(self) -> str:
        if self.stopped:
            return self.stopped
        return "paused" if self.paused else "recording"

    def to_msg(self):
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        msg = DiagnosticStatus(name="recorder", message=self.message)
        msg.values = [KeyValue(key=t, value=str(n)) for t, n in self.matched.items()]
        msg.values.append(KeyValue(key="paused", value=_text(self.paused)))
        if self.episode is not None:
            msg.values.append(KeyValue(key="episode", value=str(self.episode)))
        msg.values += [KeyValue(key=f"drops/{k}", value=str(n)) for k, n in self.drops.items()]
        return msg

    @classmethod
    def from_msg(cls, msg) -> "RecorderStatus":
        matched, drops = {}, {}
        values = _values(msg)
        paused = _flag(values, "paused", "dart/recorder/status")
        for key, value in values.items():
            if key == "paused":
                continue
            try:
                number = int(value)
            except ValueError:
                raise ValueError(
                    f"dart/recorder/status value for {key!r} must be an integer; got {value!r}"
                ) from None
            if key.startswith("drops/"):
                drops[key[len("drops/") :]] = number
            elif key != "episode":
                matched[key] = number
        stopped = None if msg.message in ("recording", "paused") else msg.message
        episode = int(values["episode"]) if "episode" in values else None
        return cls(matched, stopped, paused, drops, episode)


TRAINER_STATES = ("idle", "training", "done", "failed")


@dataclass(frozen=True)
class TrainerStatus:
    """dart/trainer/status: the trainer's latest round and how it stands."""

    round: int = 0  # 0 before the first round
    state: str = "idle"  # one of TRAINER_STATES
    message: str = ""  # what it trains on, how it ended, or why it failed
    checkpoint: str = ""  # the round's checkpoint directory, once done

    def __post_init__(self):
        if self.state not in TRAINER_STATES:
            raise ValueError(f"state must be one of {list(TRAINER_STATES)}; got {self.state!r}")

    def to_msg(self):
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        level = DiagnosticStatus.ERROR if self.state == "failed" else DiagnosticStatus.OK
        msg = DiagnosticStatus(level=level, name="trainer", message=self.message)
        msg.values = [KeyValue(key="round", value=str(self.round)),
                      KeyValue(key="state", value=self.state),
                      KeyValue(key="checkpoint", value=self.checkpoint)]  # fmt: skip
        return msg

    @classmethod
    def from_msg(cls, msg) -> "TrainerStatus":
        v = _values(msg)
        try:
            number = int(v.get("round", "0"))
        except ValueError:
            raise ValueError(f"dart/trainer/status value 'round' must be an integer; "
                             f"got {v['round']!r}") from None  # fmt: skip
        return cls(number, v.get("state", "idle"), msg.message, v.get("checkpoint", ""))


@dataclass(frozen=True)
class TeleopStatus:
    """dart/teleop/status: who supervises, what their input does now, the latest episode key."""

    source: str
    input: str = ""  # what the source reads now: "'i' held", "deadman released: stopped", ...
    paused: bool = False
    key: str = ""  # the latest episode key
    result: str = ""  # what that key did, or why it failed
    labels: int = 0  # labels published so far
    listeners: int = 0  # subscribers the label publisher is matched with (recorder, injector)
    # A hold ran out (a stall of the console or joy driver): moving commands are refused until
    # a release (HeldCommand's latch); `input` says so in words.
    latched: bool = False

    def to_msg(self):
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        msg = DiagnosticStatus(name="teleop", message=self.input, hardware_id=self.source)
        msg.values = [KeyValue(key=f.name, value=_text(getattr(self, f.name)))
                      for f in fields(self)]  # fmt: skip
        return msg

    @classmethod
    def from_msg(cls, msg) -> "TeleopStatus":
        v = _values(msg)
        counts = {}
        for key in ("labels", "listeners"):
            try:
                counts[key] = int(v.get(key, "0"))
            except ValueError:
                raise ValueError(f"dart/teleop/status value {key!r} must be an integer; "
                                 f"got {v[key]!r}") from None  # fmt: skip
        return cls(v.get("source", msg.hardware_id), v.get("input", msg.message),
                   _flag(v, "paused", "dart/teleop/status"), v.get("key", ""),
                   v.get("result", ""), **counts,
                   latched=_flag(v, "latched", "dart/teleop/status"))  # fmt: skip


@dataclass(frozen=True)
class KeyResult:
    """dart/teleop/key_results: one message per result an episode key reports, in order.

    The teleop's status holds only the latest key and result, on a latched writer of depth 1:
    a reader that could not take a result in when it was sent (its buffers full while it was
    starved of CPU) gets only the newest. Here each result is its own message
    (qos.EVENT_LOG_QOS), numbered from 0 by the teleop process that `started` (its start
    time, ns) names, so a reader can tell a result it has taken in (resent, say, after the
    match was lost and found again) from a new one. `final`: nothing more follows for this
    press (false for "waits for next to be done": its answer comes later)."""

    key: str
    result: str
    number: int  # 0, 1, 2, ... per teleop process
    final: bool = True
    source: str = ""
    started: int = 0  # the teleop process's start, ns since the epoch

    def to_msg(self):
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        msg = DiagnosticStatus(name="teleop key", message=self.result, hardware_id=self.source)
        msg.values = [KeyValue(key="key", value=self.key),
                      KeyValue(key="result", value=self.result),
                      KeyValue(key="number", value=str(self.number)),
                      KeyValue(key="final", value=_text(self.final)),
                      KeyValue(key="started", value=str(self.started))]  # fmt: skip
        return msg

    @classmethod
    def from_msg(cls, msg) -> "KeyResult":
        v = _values(msg)
        topic = "dart/teleop/key_results"
        if "key" not in v:
            raise ValueError(f"{topic} lacks the value 'key'")
        numbers = {}
        for name, default in (("number", None), ("started", "0")):
            raw = v.get(name, default)
            if raw is None:
                raise ValueError(f"{topic} lacks the value {name!r} (an integer)")
            try:
                numbers[name] = int(raw)
            except ValueError:
                raise ValueError(f"{topic} value {name!r} must be an integer; got "
                                 f"{raw!r}") from None  # fmt: skip
        final = _flag({"final": v.get("final", "true")}, "final", topic)
        return cls(v["key"], v.get("result", msg.message), numbers["number"], final,
                   msg.hardware_id, numbers["started"])  # fmt: skip


class NewKeyResults:
    """Tells a reader's new key results from ones it has taken in already (a history resent
    after a match lost and found again): per teleop process (`started`), the highest number."""

    def __init__(self):
        self._last = {}  # started -> the highest number taken in

    def take(self, result: KeyResult) -> bool:
        """Whether `result` is new; from now on it is taken in."""
        if result.number <= self._last.get(result.started, -1):
            return False
        self._last[result.started] = result.number
        return True


@dataclass(frozen=True)
class InjectorStatus:
    """dart/injector/status: the noise model in force and whether it perturbs labels now."""

    mode: str
    noise_on: bool  # false for none, gaussian/isotropic with a zero Sigma, epsilon 0, beta 1
    sigma: tuple = ()  # 9 values, row-major
    beta: float = 0.5
    epsilon: float = 0.1

    def to_msg(self):
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        msg = DiagnosticStatus(name="injector", message=f"{self.mode}, noise "
                               f"{'on' if self.noise_on else 'off'}")  # fmt: skip
        msg.values = [KeyValue(key="mode", value=self.mode),
                      KeyValue(key="noise_on", value=_text(self.noise_on)),
                      KeyValue(key="sigma", value=" ".join(repr(float(x)) for x in self.sigma)),
                      KeyValue(key="beta", value=repr(float(self.beta))),
                      KeyValue(key="epsilon", value=repr(float(self.epsilon)))]  # fmt: skip
        return msg

    @classmethod
    def from_msg(cls, msg) -> "InjectorStatus":
        v = _values(msg)
        try:
            sigma = tuple(float(x) for x in v.get("sigma", "").split())
            beta, epsilon = float(v.get("beta", "0.5")), float(v.get("epsilon", "0.1"))
        except ValueError as err:
            raise ValueError(f"dart/injector/status values sigma, beta and epsilon must be "
                             f"numbers: {err}") from None  # fmt: skip
        if sigma and len(sigma) != 9:
            raise ValueError(f"dart/injector/status value 'sigma' must have 9 numbers; "
                             f"got {len(sigma)}")  # fmt: skip
        return cls(v.get("mode", ""), _flag(v, "noise_on", "dart/injector/status"), sigma,
                   beta, epsilon)  # fmt: skip
