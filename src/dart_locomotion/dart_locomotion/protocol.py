"""The paper's locomotion protocol (Sec. 5.1 and appendix), one environment and seed at a time.

Every method collects one demonstration per iteration from the supervisor, executing what its
noise model gives instead of the clean label (`executors.make_executor`, i.e. the project's
dart_teleop.noise), keeps `pairs_per_demo` (state, clean label) pairs sub-sampled from it, and
is evaluated after the evaluation iterations with a learner fitted on all pairs so far.
Iteration 1 is always a clean supervisor demonstration.

  bc         no noise.
  dagger     the supervisor with probability beta, else the robot's policy; a full retrain
             after every demonstration.
  dagger_b   as dagger, but the robot's policy is refitted only before the update iterations.
  isotropic  N(label, v I) at every iteration after the first.
  dart       before each update iteration k: fit on the pairs of demonstrations 1..k-1,
             Sigma_hat = dart_math.estimate_sigma on their held-out states (those not
             sub-sampled into the training pairs), then Sigma = dart_math.scale_sigma(Sigma_hat,
             alpha, T) with alpha = dart_math.relative_alpha(alpha_multiple, Sigma_hat, T), so
             alpha_multiple = 1 is the paper's alpha = T tr(Sigma_hat): no extra knowledge.
  random_<t> (appendix) N(label, Sigma) at every iteration after the first, Sigma a Wishart
             draw (d degrees of freedom, identity scale; one per method and seed) scaled to
             trace t: the simulated error E ||u - pi*(x)||^2 = tr(Sigma) of the appendix.

Every evaluation also records the surrogate loss (mean ||pi_hat(x) - pi*(x)||^2, the fit's
squared error summed over axes) on the robot's distribution (the states the learner visits in
its evaluation episodes) and on the supervisor's (every state of the demonstrations collected
so far, executed with that method's noise): the appendix's covariate-shift figure.

Compute time is the CPU time of the learner's fits (all of them: DAgger's per demonstration,
DAgger-B's and DART's at the updates, and the evaluation fits), cumulative per iteration.
"""

import time
import zlib
from dataclasses import dataclass, field

import numpy as np

from dart_locomotion.config import METHOD_NAMES, ProtocolConfig, random_trace
from dart_locomotion.envs import action_limits, make_env
from dart_locomotion.executors import make_executor
from dart_locomotion.learner import fit_policy
from dart_locomotion.supervisor import MLPPolicy, load_supervisor
from dart_trainer.dart_math import estimate_sigma, relative_alpha, scale_sigma

__all__ = [
    "METHODS",
    "Demo",
    "MethodRun",
    "collect",
    "evaluate",
    "method_for",
    "run_method",
    "run_protocol",
    "wishart_sigma",
]

EVAL_SEED = 1_000_000  # evaluation episode i of seed s resets with EVAL_SEED + 1000 s + i


@dataclass
class Demo:
    """One executed demonstration: what was seen, labelled, executed and earned."""

    states: np.ndarray  # (T, d)
    labels: np.ndarray  # (T, m): the supervisor's clean labels pi*(x_t)
    executed: np.ndarray  # (T, m): what the robot executed
    rewards: np.ndarray  # (T,)
    sampled: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # kept pairs

    @property
    def reward(self) -> float:
        return float(self.rewards.sum())

    @property
    def held_out(self) -> np.ndarray:
        return np.setdiff1d(np.arange(len(self.states)), self.sampled)


def collect(env, supervisor, executor, rng, *, seed: int, robot=None) -> Demo:
    """One demonstration: label each state with the supervisor, execute the model's command."""
    obs, _ = env.reset(seed=seed)
    states, labels, executed, rewards = [], [], [], []
    done = False
    while not done:
        label = supervisor(obs)
        command = executor(label, rng, robot(obs) if executor.needs_robot else None)
        states.append(obs)
        labels.append(label)
        executed.append(command)
        obs, reward, terminated, truncated, _ = env.step(command)
        rewards.append(reward)
        done = terminated or truncated
    return Demo(np.array(states), np.array(labels), np.array(executed), np.array(rewards))


def evaluate(env, policy, *, seed: int, episodes: int, supervisor=None):
    """Returns of `policy` over the evaluation episodes of a seed (common to all methods);
    with `supervisor`, (returns, mean ||policy(x) - supervisor(x)||^2 over the visited x)."""
    out, errors = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + 1000 * seed + i)
        total, done = 0.0, False
        while not done:
            action = policy(obs)
            if supervisor is not None:
                errors.append(float(np.sum((action - supervisor(obs)) ** 2)))
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        out.append(total)
    return out if supervisor is None else (out, float(np.mean(errors)))


def surrogate_loss(policy, demos) -> float:
    """Mean ||policy(x) - pi*(x)||^2 over every state of `demos` (the supervisor's
    distribution under the noise they were executed with)."""
    states = np.concatenate([d.states for d in demos])
    labels = np.concatenate([d.labels for d in demos])
    return float(np.mean(np.sum((policy(states) - labels) ** 2, axis=1)))


def wishart_sigma(trace: float, dim: int, rng) -> np.ndarray:
    """A Wishart(dim, I) draw A A^T scaled to trace `trace`."""
    a = rng.standard_normal((dim, dim))
    sigma = a @ a.T
    return sigma * (trace / np.trace(sigma))


class MethodRun:
    """The state of one method on one seed: its demonstrations, policy, Sigma and records."""

    def __init__(self, name: str, config: ProtocolConfig, env, supervisor):
        self.name, self.config, self.env, self.supervisor = name, config, env, supervisor
        self.limits = action_limits(env)
        self.rng = np.random.default_rng([config.seed, zlib.crc32(name.encode())])
        self.demos: list[Demo] = []
        self.policy: MLPPolicy | None = None
        self.policy_demos = 0  # how many demonstrations the current policy was fitted on
        self.sigma: np.ndarray | None = None  # DART's current Sigma (None: no noise yet)
        self.fit_seconds = 0.0
        self.fits = 0
        self.iterations: list[dict] = []
        self.evaluations: list[dict] = []
        self.sigma_updates: list[dict] = []

    def pairs(self, upto: int) -> tuple[np.ndarray, np.ndarray]:
        demos = self.demos[:upto]
        states = np.concatenate([d.states[d.sampled] for d in demos])
        labels = np.concatenate([d.labels[d.sampled] for d in demos])
        return states, labels

    def fit(self, upto: int) -> MLPPolicy:
        """Fit a fresh learner on the pairs of the first `upto` demonstrations (counted)."""
        states, labels = self.pairs(upto)
        self.policy, seconds = fit_policy(
            states, labels, self.limits, self.config.fit, seed=1000 * self.config.seed + upto
        )
        self.policy_demos = upto
        self.fit_seconds += seconds
        self.fits += 1
        return self.policy


class Method:
    """What distinguishes a method: its executor per iteration, and when it fits."""

    def executor(self, k: int, run: MethodRun):
        return make_executor("none", limits=run.limits), None

    def before(self, k: int, run: MethodRun) -> None:
        """Called before collecting demonstration k."""

    def intended_trace(self, k: int, run: MethodRun) -> float:
        """tr(Sigma) of the noise meant for demonstration k, before the clip."""
        return 0.0

    def after(self, k: int, run: MethodRun) -> None:
        """Called after demonstration k joined the data."""


class BehaviorCloning(Method):
    pass


class DAgger(Method):
    def executor(self, k, run):
        if run.policy is None:  # nothing learned yet: the supervisor's demonstration
            return super().executor(k, run)
        model = make_executor("dagger", limits=run.limits, beta=run.config.beta)
        return model, run.policy

    def after(self, k, run):
        run.fit(k)


class DAggerB(DAgger):
    def before(self, k, run):
        if k in run.config.update_iterations:
            run.fit(k - 1)

    def after(self, k, run):
        pass


class Isotropic(Method):
    def executor(self, k, run):
        if k == 1:
            return super().executor(k, run)
        dim = len(run.limits)
        sigma = run.config.isotropic_variance * np.eye(dim)
        return make_executor("isotropic", limits=run.limits, sigma=sigma), None

    def intended_trace(self, k, run):
        return run.config.isotropic_variance * len(run.limits) if k > 1 else 0.0


class RandomCovariance(Method):
    """The appendix's supervisor with a random covariance of a given simulated error."""

    def __init__(self, trace: float):
        self.trace = trace

    def _sigma(self, run):
        if run.sigma is None:  # drawn once per method and seed, from the method's own stream
            run.sigma = wishart_sigma(self.trace, len(run.limits), run.rng)
            run.sigma_updates.append({"iteration": 2, "sigma": run.sigma.tolist()})
        return run.sigma

    def executor(self, k, run):
        if k == 1:
            return super().executor(k, run)
        return make_executor("gaussian", limits=run.limits, sigma=self._sigma(run)), None

    def intended_trace(self, k, run):
        return self.trace if k > 1 else 0.0


class DART(Method):
    def executor(self, k, run):
        if run.sigma is None:
            return super().executor(k, run)
        return make_executor("gaussian", limits=run.limits, sigma=run.sigma), None

    def intended_trace(self, k, run):
        return 0.0 if run.sigma is None else float(np.trace(run.sigma))

    def before(self, k, run):
        if k not in run.config.update_iterations:
            return
        policy = run.fit(k - 1)
        held = [(d, d.held_out) for d in run.demos[: k - 1]]
        held = [(d, idx) for d, idx in held if len(idx)]
        used_held_out = bool(held)
        if not held:  # every state was sub-sampled (short demonstrations): use them all
            held = [(d, np.arange(len(d.states))) for d in run.demos[: k - 1]]
        sigma_hat = estimate_sigma([(policy(d.states[i]), d.labels[i]) for d, i in held])
        horizon = run.config.horizon
        if np.trace(sigma_hat) <= 0:  # the learner matched every label: keep the old Sigma
            run.sigma_updates.append({"iteration": k, "skipped": "zero trace"})
            return
        alpha = relative_alpha(run.config.alpha_multiple, sigma_hat, horizon)
        run.sigma = scale_sigma(sigma_hat, alpha, horizon)
        run.sigma_updates.append(
            {
                "iteration": k,
                "horizon": horizon,
                "alpha": alpha,
                "sigma_hat": sigma_hat.tolist(),
                "sigma": run.sigma.tolist(),
                "held_out_states": int(sum(len(i) for _, i in held)),
                "held_out": used_held_out,
                "fitted_on_demos": k - 1,
            }
        )


METHODS: dict[str, Method] = {
    "bc": BehaviorCloning(),
    "dagger": DAgger(),
    "dagger_b": DAggerB(),
    "isotropic": Isotropic(),
    "dart": DART(),
}
if tuple(METHODS) != METHOD_NAMES:
    raise RuntimeError(f"METHODS {tuple(METHODS)} must match config.METHOD_NAMES")


def method_for(name: str) -> Method:
    """The method of a name: one of METHODS, or random_<trace>."""
    if name in METHODS:
        return METHODS[name]
    trace = random_trace(name)
    if trace is None:
        raise ValueError(f"unknown method {name!r}; known: {list(METHODS)} or random_<trace>")
    return RandomCovariance(trace)


def run_method(name: str, config: ProtocolConfig, env, supervisor) -> MethodRun:
    """Run one method for config.iterations demonstrations; the records are on the result."""
    method, run = method_for(name), MethodRun(name, config, env, supervisor)
    for k in range(1, config.iterations + 1):
        method.before(k, run)
        executor, robot = method.executor(k, run)
        t0 = time.perf_counter()
        demo = collect(env, supervisor, executor, run.rng, seed=1000 * config.seed + k, robot=robot)
        n = min(config.pairs_per_demo, len(demo.states))
        demo.sampled = np.sort(run.rng.choice(len(demo.states), size=n, replace=False))
        run.demos.append(demo)
        deviation = np.sum((demo.executed - demo.labels) ** 2, axis=1)
        run.iterations.append(
            {
                "iteration": k,
                "collection_reward": demo.reward,
                "steps": len(demo.states),
                "robot_rate": float(np.mean(np.any(demo.executed != demo.labels, axis=1)))
                if robot is not None
                else 0.0,
                "intended_trace": method.intended_trace(k, run),
                "realised_deviation": float(deviation.mean()),
                "collect_seconds": time.perf_counter() - t0,
            }
        )
        method.after(k, run)
        if k in config.eval_iterations:
            if run.policy is None or run.policy_demos != k:
                run.fit(k)
            rewards, robot_loss = evaluate(
                env, run.policy, seed=config.seed, episodes=config.eval_episodes,
                supervisor=supervisor,
            )  # fmt: skip
            run.evaluations.append(
                {
                    "iteration": k,
                    "demonstrations": k,
                    "reward": float(np.mean(rewards)),
                    "rewards": rewards,
                    "robot_loss": robot_loss,
                    "supervisor_loss": surrogate_loss(run.policy, run.demos),
                    "fit_seconds": run.fit_seconds,
                    "fits": run.fits,
                }
            )
    return run


def _warm_up(config: ProtocolConfig) -> None:
    """One tiny uncounted fit, so the first method's compute time excludes torch's start-up."""
    x = np.zeros((2, 3))
    fit_policy(x, x, np.ones(3), config.fit.__class__(steps=2), seed=0)


def run_protocol(config: ProtocolConfig, *, log=print) -> dict:
    """All of config.methods on one environment and seed; a JSON-ready record."""
    env = make_env(config.env, horizon=config.horizon)
    supervisor, meta = load_supervisor(config.supervisor or config.env)
    t0 = time.perf_counter()
    _warm_up(config)
    sup_rewards = evaluate(env, supervisor, seed=config.seed, episodes=config.eval_episodes)
    record = {
        "env": config.env,
        "seed": config.seed,
        "config": config.to_dict(),
        "supervisor": {
            "file_return": meta.get("return"),
            "command": meta.get("command"),
            "eval_rewards": sup_rewards,
            "eval_reward": float(np.mean(sup_rewards)),
        },
        "methods": {},
    }
    for name in config.methods:
        start = time.perf_counter()
        run = run_method(name, config, env, supervisor)
        record["methods"][name] = {
            "iterations": run.iterations,
            "evaluations": run.evaluations,
            "sigma_updates": run.sigma_updates,
            "wall_seconds": time.perf_counter() - start,
        }
        final = run.evaluations[-1]
        log(
            f"{config.env} seed {config.seed} {name}: reward {final['reward']:.1f} after "
            f"{final['demonstrations']} demos, fits {final['fits']} ({final['fit_seconds']:.1f} "
            f"s CPU)"
        )
    record["wall_seconds"] = time.perf_counter() - t0
    return record
