"""The protocol's supervisor in one process, as the graph's teleop source would run it.

The screen collects with it, so every path uses the supervisor the profile names: the
algorithmic expert at the profile's `top_speed`, or the simulated human
(hsr_sim.human.PersonModel) with its delay, update rate and imprecision, following an expert at
the gain a person with that delay can use (hsr_sim.human.adapted_gain), as the `simulated`
teleop source does. The evaluation's labels on the policy's own states (the robot loss) are
the expert's at the profile's top speed (`labelling_expert`), as the graph's evaluation teleop
(`algorithmic` with that `top_speed`) gives them.
"""

import numpy as np

from hsr_sim.env import ACTION_LIMITS
from hsr_sim.expert import SPEED, Expert
from hsr_sim.human import PersonModel

__all__ = ["PERSON_PARAMS", "SCREEN_PARAMS", "Supervisor", "labelling_expert", "top_speed"]

PERSON_PARAMS = ("reaction_delay", "update_rate", "imprecision")
SCREEN_PARAMS = (*PERSON_PARAMS, "top_speed")  # the supervisor parameters modelled here


def top_speed(profile) -> float:
    """The expert's top speed the profile's supervisor runs at (m/s)."""
    return float(profile.supervisor_params.get("top_speed", SPEED))


def labelling_expert(profile, limits=ACTION_LIMITS) -> Expert:
    """The expert whose labels score a policy on its own states (the robot loss)."""
    return Expert(limits=limits, top_speed=top_speed(profile))


class Supervisor:
    """`supervisor(observation) -> command`: the expert, or the simulated human watching it,
    with the graph's parameters and seeding (one person per phase, seeded with the phase's
    first start seed, reset every episode)."""

    def __init__(self, profile, limits=ACTION_LIMITS, human_seed: int = 0):
        self.limits = np.asarray(limits, dtype=float)
        self.person = None
        if profile.supervisor == "simulated":
            params = {k: v for k, v in profile.supervisor_params.items() if k in PERSON_PARAMS}
            self.person = PersonModel(**params, seed=human_seed)
        gain = {} if self.person is None else {"gain": self.person.gain}
        self.expert = Expert(limits=self.limits, top_speed=top_speed(profile), **gain)

    def reset(self) -> None:
        if self.person is not None:
            self.person.reset()

    def __call__(self, observation) -> np.ndarray:
        label = self.expert.act(observation.base_pose, observation.object_poses)
        if self.person is None:
            return label
        # As the teleop's HumanSource: the person's command, clipped to the limits.
        return np.clip(self.person.observe(observation.time, label), -self.limits, self.limits)
