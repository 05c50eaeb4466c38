"""The learner: a 2 x 64 tanh MLP fitted by Adam on squared error (paper Sec. 5.1).

Every fit starts from fresh weights (the paper's full retrain), seeded, on inputs standardised
by the training set's own mean and standard deviation (no knowledge of the supervisor's).
The fitted network is copied to numpy (supervisor.MLPPolicy, the PPO supervisors' kind too)
so that rollouts do not pay torch's per-call overhead.
"""

import itertools
import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from dart_locomotion.supervisor import MLPPolicy

__all__ = ["FitConfig", "fit_policy"]


@dataclass(frozen=True)
class FitConfig:
    """How the learner is fitted."""

    hidden: int = 64  # units per hidden layer
    layers: int = 2  # hidden layers
    steps: int = 2000  # full-batch Adam steps per fit
    learning_rate: float = 1e-3  # Adam's step size
    weight_decay: float = 0.0  # AdamW's decoupled decay (x lr a step); 0: plain Adam, as ever

    def __post_init__(self):
        for name in ("hidden", "layers", "steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"fit {name} must be >= 1; got {getattr(self, name)}")
        if self.learning_rate <= 0:
            raise ValueError(f"fit learning_rate must be positive; got {self.learning_rate}")
        if not (self.weight_decay >= 0 and self.weight_decay * self.learning_rate < 1):
            raise ValueError(f"fit weight_decay must be >= 0 and below 1/learning_rate "
                             f"({1 / self.learning_rate:g}); got {self.weight_decay}")  # fmt: skip


def _network(obs_dim: int, act_dim: int, config: FitConfig) -> nn.Sequential:
    sizes = [obs_dim] + [config.hidden] * config.layers
    modules: list[nn.Module] = []
    for a, b in itertools.pairwise(sizes):
        modules += [nn.Linear(a, b), nn.Tanh()]
    modules.append(nn.Linear(sizes[-1], act_dim))
    return nn.Sequential(*modules).double()


def fit_policy(
    states: np.ndarray, labels: np.ndarray, limits, config: FitConfig, *, seed: int
) -> tuple[MLPPolicy, float]:
    """(policy, CPU seconds of the fit) for states (N, d) and clean labels (N, m)."""
    states, labels = np.asarray(states, dtype=float), np.asarray(labels, dtype=float)
    if states.ndim != 2 or labels.ndim != 2 or len(states) != len(labels) or len(states) == 0:
        raise ValueError(
            f"need states (N>0, d) and labels (N, m); got {states.shape}, {labels.shape}"
        )
    start = time.process_time()
    mean = states.mean(axis=0)
    std = states.std(axis=0)
    std = np.where(std < 1e-8, 1.0, std)
    torch.manual_seed(seed)
    net = _network(states.shape[1], labels.shape[1], config)
    x = torch.from_numpy((states - mean) / std)
    y = torch.from_numpy(labels)
    if config.weight_decay:
        optimizer = torch.optim.AdamW(
            net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
        )
    else:
        optimizer = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
    for _ in range(config.steps):
        optimizer.zero_grad()
        loss = ((net(x) - y) ** 2).sum(dim=1).mean()
        loss.backward()
        optimizer.step()
    linears = [m for m in net if isinstance(m, nn.Linear)]
    layers = [(m.weight.detach().numpy().copy(), m.bias.detach().numpy().copy()) for m in linears]
    policy = MLPPolicy(layers=layers, obs_mean=mean, obs_std=std, limits=limits)
    return policy, time.process_time() - start
