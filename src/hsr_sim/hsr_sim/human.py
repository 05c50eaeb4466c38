"""A simulated human supervisor: the expert seen through a person's delay, rate and imprecision.

Registered as `simulated` (dart_interface.supervisors). It drives the same path as a person
(dart_interface.human.HumanSource: the held command, a label per observation, the episode keys),
so the real-time session runs end to end without one, and an experiment can ask the paper's
question: does more noise hurt a slower supervisor more than a fast one?

A person is modelled by three figures, each a parameter (defaults from the literature):

- `reaction_delay` 0.25 s: the command answers what the expert would have done that long ago.
  Card, Moran & Newell (1983, The Psychology of Human-Computer Interaction) put a simple
  reaction at perceptual 100 + cognitive 70 + motor 70 ms, about 240 ms.
- `update_rate` 2 Hz: the command changes only that often and is held between (intermittent
  control: Craik 1947, "Theory of the human operator in control systems", about two
  corrections a second; the psychological refractory period of ~0.3-0.5 s).
- `imprecision` 0.1: each axis of a new command is off by a Gaussian error whose standard
  deviation is that fraction of its size (signal-dependent motor noise: Harris & Wolpert 1998,
  Nature 394:780; force variability grows linearly with force, Schmidt et al. 1979).

The person does not copy the expert's gain-4 corrections: with a delay, that loop hunts
(4/s x 0.5 s is past the stability margin) and a delayed gain-4 expert finished 11-14 of 20
demonstrations. People adapt their gain to their delay instead (McRuer & Jex 1967, the
crossover model: the operator makes the open loop ~ w_c e^{-tau s}/s, w_c well below 1/tau), so
the expert the person follows uses the gain whose crossover keeps a 45 degree phase margin at
the person's effective delay tau = reaction_delay + half an update period: (pi/4)/tau, 1.57/s
with the defaults (`adapted_gain`). Slower corrections than the expert's are the point: the
paper's supervisors were people.

Time is the sim's (observation stamps), so a lockstep sim gives the same supervisor per sim
second as a real-time one, reproducibly for a `human_seed`. After an episode ends it presses
`next` after `next_delay` seconds (wall clock), and `quit` after `episodes` ended episodes.
"""

import collections

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node

from dart_interface import names, qos
from dart_interface.human import HumanSource
from dart_interface.params import ParamSpec
from dart_interface.status import EpisodeStatus
from dart_interface.throttle import Throttle
from hsr_sim.expert import GAIN
from hsr_sim.supervisor import TOP_SPEED, ExpertSource

__all__ = ["PersonModel", "SimulatedHuman", "adapted_gain"]

BUFFER_S = 10.0  # s of the expert's labels kept for the delay
PHASE_MARGIN = np.pi / 4  # rad the person keeps at crossover (McRuer & Jex 1967)


def adapted_gain(reaction_delay: float, update_rate: float) -> float:
    """The position gain (1/s) a person with this delay and update rate corrects with: the
    crossover model's w_c = (pi/2 - PHASE_MARGIN) / tau, tau = delay + half an update period;
    never more than the expert's own GAIN."""
    tau = reaction_delay + 0.5 / update_rate
    return float(min(GAIN, (np.pi / 2 - PHASE_MARGIN) / tau))


class PersonModel:
    """The expert's labels in, a person's commands out (ROS-free; time in seconds)."""

    def __init__(self, reaction_delay=0.25, update_rate=2.0, imprecision=0.1, seed=0):
        if reaction_delay < 0 or update_rate <= 0 or imprecision < 0:
            raise ValueError(
                f"reaction_delay must be >= 0, update_rate > 0 and imprecision >= 0; got "
                f"{reaction_delay}, {update_rate}, {imprecision}"
            )
        self.delay, self.period, self.imprecision = reaction_delay, 1.0 / update_rate, imprecision
        self.gain = adapted_gain(reaction_delay, update_rate)  # of the expert the person follows
        self.rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        """A new episode: nothing seen yet, so no reaction yet (the person starts still)."""
        self.seen = collections.deque()  # (time, expert label)
        self.command = None
        self.next_update = -np.inf

    def observe(self, t: float, label) -> np.ndarray:
        """The expert's label for the observation at `t`; returns the person's command at `t`."""
        self.seen.append((t, np.asarray(label, dtype=float)))
        while self.seen and self.seen[0][0] < t - max(BUFFER_S, self.delay + self.period):
            self.seen.popleft()
        if t >= self.next_update:
            perceived = [label for when, label in self.seen if when <= t - self.delay + 1e-9]
            if perceived:
                target = perceived[-1]
                error = self.rng.normal(size=target.shape) * self.imprecision * np.abs(target)
                self.command = target + error
                self.next_update = t + self.period
        return np.zeros_like(self.seen[-1][1]) if self.command is None else self.command.copy()


class SimulatedHuman(HumanSource):
    PARAMS = (
        ParamSpec("reaction_delay", 0.25, "simulated: s between an observation and the "
                  "person's answer to it (Card, Moran & Newell 1983: ~240 ms)", low=0.0, high=5.0),
        ParamSpec("update_rate", 2.0, "simulated: command changes per s, held between "
                  "(intermittent control, Craik 1947: ~2/s)", low=0.1, high=1000.0),
        ParamSpec("imprecision", 0.1, "simulated: error sd as a fraction of each command axis "
                  "(signal-dependent noise, Harris & Wolpert 1998)", low=0.0, high=2.0),
        ParamSpec("human_seed", 0, "simulated: seed of the person's imprecision",
                  low=0, high=2**31 - 1),
        ParamSpec("next_delay", 0.5, "simulated: wall-clock s after an episode ends before it "
                  "presses next; -1: never", low=-1.0, high=600.0),
        ParamSpec("episodes", 0, "simulated: press quit once this many episodes ended; 0: never",
                  low=0, high=1_000_000),
        TOP_SPEED,  # of the expert the person watches
    )  # fmt: skip
    KEY_HELP = "simulated human: no keys; it presses next after each episode (next_delay)"

    def __init__(self, node: Node, publish):
        super().__init__(node, publish)
        p = {spec.name: node.get_parameter(spec.name).value for spec in self.PARAMS}
        self.model = PersonModel(p["reaction_delay"], p["update_rate"], p["imprecision"],
                                 p["human_seed"])  # fmt: skip
        self.next_delay, self.quit_after = p["next_delay"], p["episodes"]
        self.episode = None  # the episode number being driven
        self.errors = Throttle(5.0)  # bad statuses: each kind once per 5 s
        self.ended = set()
        self.timer = None
        self.expert = ExpertSource(node, self._expert_label, gain=self.model.gain)
        node.create_subscription(DiagnosticStatus, names.EPISODE, self._episode_callback,
                                 qos.LATCHED_QOS)  # fmt: skip
        self.held.input = "simulated human: waiting for the first observation"

    def _observation_callback(self, msg) -> None:
        """Labels go out from the expert's pairing below, one per observation it answers."""

    def _expert_label(self, stamp, label) -> None:
        command = self.model.observe(stamp_ns_of(stamp) * 1e-9, label)
        self.set_command(command, input=f"simulated human (delay {self.model.delay:g} s, "
                                        f"{1 / self.model.period:g} Hz)")  # fmt: skip
        # This observation's label is the person's command as of now: sent at once, so the
        # change-flush finds it sent and a lockstep sim steps on it (not on the one before).
        self.stamp = stamp
        self._send(self._action())

    def _episode_callback(self, msg: DiagnosticStatus) -> None:
        try:
            status = EpisodeStatus.from_msg(msg)
        except ValueError as err:
            if line := self.errors.line(f"hsr/episode: {err}"):
                self.node.get_logger().error(line)
            return
        if (
            status.episode != self.episode
            and self.episode is not None
            and self.episode not in self.ended
        ):
            self.model.reset()  # a reset mid-episode (next, discard): what it saw is gone
        self.episode = status.episode
        if not status.done or status.episode in self.ended:
            return
        self.ended.add(status.episode)
        self.model.reset()  # the next episode's first observation starts a fresh reaction
        self.stop(f"simulated human: episode {status.episode} ended ({status.message})")
        if self.quit_after and len(self.ended) >= self.quit_after:
            self.episode_key("quit")
        elif self.next_delay >= 0:
            self._after(self.next_delay, lambda: self.episode_key("next"))

    def _after(self, seconds: float, action) -> None:
        def fire():
            self.node.destroy_timer(self.timer)
            self.timer = None
            action()

        if self.timer is not None:
            self.node.destroy_timer(self.timer)
        self.timer = self.node.create_timer(max(seconds, 1e-3), fire)


def stamp_ns_of(stamp) -> int:
    """Nanoseconds of a bare builtin_interfaces/Time (labels come with the stamp alone)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec
