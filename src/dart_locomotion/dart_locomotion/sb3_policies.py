"""A stable-baselines3 actor-critic whose Gaussian mean is squashed into the action limits.

PPO's default `MlpPolicy` has a linear mean head; the environment clips what it is given, so
nothing keeps the mean inside the limits, and a trained mean often sits far outside them: run
deterministically, that supervisor is bang-bang (half the Walker2d PPO supervisor's labels at
+-1, its kinks where the learner errs most). `SquashedMeanPolicy` puts the mean through
`high * tanh(.)`: the same network and the same Gaussian exploration, a mean that stays smooth
inside the limits. Imported only where stable-baselines3 is (`ppo.py`); a module of its own so
that saved models name it by reference.
"""

import torch
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy

__all__ = ["SquashedMeanPolicy"]


class SquashedMeanPolicy(ActorCriticPolicy):
    """ActorCriticPolicy with mean = high * tanh(action_net(latent)) (symmetric Box only)."""

    def __init__(self, observation_space, action_space, *args, **kwargs):
        if (action_space.low != -action_space.high).any():
            raise ValueError(f"SquashedMeanPolicy needs symmetric limits; got {action_space}")
        super().__init__(observation_space, action_space, *args, **kwargs)
        if not isinstance(self.action_dist, DiagGaussianDistribution):
            raise ValueError(
                f"SquashedMeanPolicy needs a diagonal Gaussian; got {self.action_dist}"
            )
        self.register_buffer("high", torch.as_tensor(action_space.high, dtype=torch.float32))

    def _get_action_dist_from_latent(self, latent_pi):
        mean = self.high * torch.tanh(self.action_net(latent_pi))
        return self.action_dist.proba_distribution(mean, self.log_std)
