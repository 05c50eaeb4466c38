"""The locomotion experiment's core (dart_locomotion): ARS supervisors and the paper's protocol.

Runs on one core in well under a minute: a tiny ARS run, the quick protocol (3 iterations,
200-step demonstrations) with the committed Hopper supervisor, and the CLI at its quick size.
"""

import json
import subprocess

import numpy as np
import pytest

from dart_locomotion.ars import ARSConfig, ARSTrainer
from dart_locomotion.config import METHOD_NAMES, ProtocolConfig, random_method, random_trace
from dart_locomotion.envs import make_env
from dart_locomotion.executors import make_executor
from dart_locomotion.protocol import run_method, surrogate_loss, wishart_sigma
from dart_locomotion.supervisor import (
    SUPERVISOR_DIR,
    MLPPolicy,
    load_supervisor,
    save_supervisor,
)
from dart_teleop.noise import NoiseConfig, make_noise_model
from dart_trainer.dart_math import expected_deviation, relative_alpha, scale_sigma

TINY_ARS = dict(
    env="hopper", max_steps=10_000, horizon=200, eval_every=100, eval_episodes=2, alive_bonus=0.0
)


@pytest.fixture(autouse=True)
def one_thread():
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_a_tiny_ars_run_beats_the_zero_policy_it_starts_from():
    trainer = ARSTrainer(ARSConfig(**TINY_ARS))
    zero = trainer.evaluate()
    trainer.train(log=lambda _: None)
    assert trainer.steps >= 10_000
    assert trainer.evaluate() > zero + 20.0


def test_ars_resumed_from_a_checkpoint_follows_the_same_course(tmp_path):
    config = dict(TINY_ARS, max_steps=3000)
    straight = ARSTrainer(ARSConfig(**config))
    straight.train(log=lambda _: None)
    first = ARSTrainer(ARSConfig(**dict(config, max_steps=1500)))
    first.train(log=lambda _: None, checkpoint=tmp_path / "ckpt.npz")
    resumed = ARSTrainer.from_checkpoint(tmp_path / "ckpt.npz", max_steps=3000)
    resumed.train(log=lambda _: None)
    assert resumed.steps == straight.steps and resumed.updates == straight.updates
    np.testing.assert_array_equal(resumed.weights, straight.weights)
    np.testing.assert_array_equal(resumed.stat.mean, straight.stat.mean)


def test_train_supervisor_takes_ars_settings_for_a_new_run_only(tmp_path, capsys):
    from dart_locomotion.ars_cli import main

    ckpt, out = tmp_path / "ckpt.npz", tmp_path / "hopper.npz"
    settings = ["--n-directions", "2", "--n-top", "1", "--step-size", "0.05",
                "--noise-std", "0.02", "--alive-bonus", "0"]  # fmt: skip
    base = ["--env", "hopper", "--max-steps", "1500", "--final-episodes", "1"]
    assert main([*base, *settings, "--checkpoint", str(ckpt), "--out", str(out)]) == 0
    config = json.loads(out.with_suffix(".json").read_text())["config"]
    assert {k: config[k] for k in ("n_directions", "n_top", "step_size", "noise_std",
            "alive_bonus")} == {"n_directions": 2, "n_top": 1, "step_size": 0.05,
                                "noise_std": 0.02, "alive_bonus": 0.0}  # fmt: skip
    capsys.readouterr()
    # Resumed: the same settings (or none) go on; another one is refused, naming it.
    assert main([*base, "--max-steps", "2500", "--checkpoint", str(ckpt)]) == 0
    assert main([*base, "--n-top", "2", "--checkpoint", str(ckpt)]) == 2
    err = capsys.readouterr().err
    assert "'n_top': 1" in err and "'n_top': 2" in err and "keeps its settings" in err
    assert main(["--env", "walker2d", "--checkpoint", str(ckpt)]) == 2
    assert "'env': 'hopper'" in capsys.readouterr().err
    # A new run with settings ARS cannot use: exit 2, naming them.
    assert main([*base, "--n-directions", "2", "--n-top", "3"]) == 2
    assert "n_top (3) must be <= n_directions (2)" in capsys.readouterr().err


def test_best_policy_keeps_the_best_evaluation_and_survives_a_resume(tmp_path):
    from dart_locomotion.supervisor import BestPolicy

    best = BestPolicy()
    policies = [ARSTrainer(ARSConfig(**TINY_ARS)).policy() for _ in range(3)]
    assert best.offer(float("nan"), 1, policies[0]) is False  # a NaN is never the best
    assert best.offer(5.0, 10, policies[0]) and best.offer(7.5, 20, policies[1])
    assert best.offer(7.5, 30, policies[2]) is False and best.offer(-1.0, 40, policies[2]) is False
    assert (best.value, best.steps, best.policy) == (7.5, 20, policies[1])
    BestPolicy().save(tmp_path / "none.npz")  # nothing offered: nothing written
    assert not BestPolicy.path(tmp_path / "none.npz").exists()
    assert BestPolicy.load(tmp_path / "none.npz").policy is None
    # A run's: every evaluation offered; the kept one is the history's maximum, and a
    # resumed run knows it from the file beside the checkpoint.
    ckpt = tmp_path / "ckpt.npz"
    trainer = ARSTrainer(ARSConfig(**dict(TINY_ARS, max_steps=4000, eval_every=1)))
    trainer.train(log=lambda _: None, checkpoint=ckpt)
    returns = [h["return"] for h in trainer.history]
    top = int(np.argmax(returns))
    assert len(returns) >= 3 and trainer.best.value == returns[top]
    assert trainer.best.steps == trainer.history[top]["steps"]
    assert trainer.best.policy.weights is not trainer.weights  # a copy, not the live weights
    assert trainer.evaluate() == returns[-1]
    resumed = ARSTrainer.from_checkpoint(ckpt)
    assert (resumed.best.value, resumed.best.steps) == (trainer.best.value, trainer.best.steps)
    np.testing.assert_array_equal(resumed.best.policy.weights, trainer.best.policy.weights)


def test_train_supervisor_keep_best_writes_the_best_evaluated_policy(tmp_path, capsys):
    from dart_locomotion.ars_cli import main

    ckpt, out = tmp_path / "ckpt.npz", tmp_path / "best.npz"
    base = ["--env", "hopper", "--max-steps", "3000", "--eval-every", "1", "--final-episodes",
            "2", "--alive-bonus", "0", "--checkpoint", str(ckpt)]  # fmt: skip
    assert main([*base, "--keep", "best", "--out", str(out)]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    returns = [h["return"] for h in meta["history"]]
    top = int(np.argmax(returns))
    assert meta["keep"] == "best" and meta["kept_eval_return"] == returns[top]
    assert meta["kept_steps"] == meta["history"][top]["steps"] <= meta["steps"]
    policy, _ = load_supervisor(out)
    best = ARSTrainer.from_checkpoint(ckpt).best.policy
    np.testing.assert_array_equal(policy.weights, best.weights)
    # the written return is the kept policy's on the final seeds, not the evaluations' value
    env = make_env("hopper", horizon=1000)
    from dart_locomotion.ars import mean_return

    assert meta["return"] == mean_return(env, best, episodes=2, seed=20_000)
    assert "(best, at " in capsys.readouterr().out
    # --keep last (the default) writes the policy training left
    last = tmp_path / "last.npz"
    assert main([*base, "--out", str(last)]) == 0
    assert json.loads(last.with_suffix(".json").read_text())["keep"] == "last"
    # a checkpoint without a kept policy (from before --keep): exit 2, saying what to do
    ckpt.with_name(ckpt.name + ".best.npz").unlink()
    capsys.readouterr()
    assert main([*base, "--keep", "best", "--out", str(tmp_path / "x.npz")]) == 2
    assert "--keep best: this run has no evaluation on record" in capsys.readouterr().err


@pytest.mark.parametrize("squash", [False, True])
def test_a_tiny_ppo_run_exports_the_actor_sb3_runs_and_resumes(tmp_path, squash):
    """The exported MLPPolicy is stable-baselines3's deterministic action on the same
    observations (VecNormalize's statistics, the tanh actor, the clip or, with squash, the
    tanh of the mean); a checkpoint resumes, squashed or not."""
    from dart_locomotion.ppo import PPOConfig, PPOTrainer

    config = PPOConfig(env="hopper", max_steps=256, horizon=100, eval_every=1, eval_episodes=1,
                       n_steps=128, squash=squash)  # fmt: skip
    trainer = PPOTrainer(config)
    trainer.train(log=lambda _: None, checkpoint=tmp_path / "ppo.zip")
    assert trainer.steps == 256 and trainer.updates == 2 and len(trainer.history) == 2
    policy = trainer.policy()
    assert [w.shape for w, _ in policy.layers] == [(64, 11), (64, 64), (3, 64)]
    obs = np.random.default_rng(0).normal(0.0, 2.0, (50, 11))
    obs[0] = 100.0  # beyond VecNormalize's clip
    expected, _ = trainer.model.predict(trainer.venv.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(policy(obs), expected, atol=1e-5)
    assert np.all(np.abs(policy(obs)) <= 1.0)
    assert policy.squash is squash
    if squash:  # the mean itself is squashed: strictly inside, and no clip has a say
        stats = {"obs_mean": policy.obs_mean, "obs_std": policy.obs_std, "obs_clip": 10.0}
        wide = MLPPolicy(layers=policy.layers, limits=np.full(3, 9.0), squash=True, **stats)
        np.testing.assert_allclose(wide(obs), 9.0 * policy(obs))
        assert np.all(np.abs(policy(obs)) < 1.0)
    returns = [h["return"] for h in trainer.history]
    assert trainer.best.value == max(returns)  # every evaluation offered to the kept best
    resumed = PPOTrainer.from_checkpoint(tmp_path / "ppo.zip", max_steps=384)
    np.testing.assert_allclose(resumed.policy()(obs), policy(obs))
    assert (resumed.best.value, resumed.best.steps) == (trainer.best.value, trainer.best.steps)
    np.testing.assert_allclose(resumed.best.policy(obs), trainer.best.policy(obs))
    resumed.train(log=lambda _: None)
    assert resumed.steps == 384 and len(resumed.history) == 3
    saved = tmp_path / "sup.npz"
    save_supervisor(policy, saved, {"env": "hopper"})
    loaded, meta = load_supervisor(saved)
    np.testing.assert_allclose(loaded(obs), policy(obs))
    assert meta == {"env": "hopper"} and loaded.squash is squash
    assert resumed.config.squash is squash and resumed.policy().squash is squash


def test_train_supervisor_ppo_refuses_ars_settings_and_other_checkpoints(tmp_path, capsys):
    from dart_locomotion.ars_cli import main
    from dart_locomotion.ppo import PPOConfig, PPOTrainer

    assert main(["--algo", "ppo", "--env", "hopper", "--n-top", "2"]) == 2
    assert "--n-top: ARS settings; --algo ppo takes none" in capsys.readouterr().err
    assert main(["--algo", "ppo", "--env", "hopper", "--checkpoint", str(tmp_path / "c.npz")]) == 2
    assert "must end in .zip" in capsys.readouterr().err
    assert main(["--env", "hopper", "--squash"]) == 2
    assert "--squash is a PPO setting" in capsys.readouterr().err
    # --squash on a run made without it: a resumed run keeps its settings, so it is refused
    plain = tmp_path / "plain.zip"
    PPOTrainer(PPOConfig(env="hopper", max_steps=128, n_steps=128)).save_checkpoint(plain)
    assert main(["--algo", "ppo", "--env", "hopper", "--squash", "--checkpoint", str(plain)]) == 2
    assert f"{plain} is a run without --squash" in capsys.readouterr().err


def test_a_fixed_exploration_std_stays_fixed_through_training_and_a_resume(tmp_path, capsys):
    """--exploration-std holds the Gaussian's std at the value given (training moves the rest
    of the actor, never it, a resumed run included); the supervisor file says so; bad values,
    ARS runs and a resume with another std are refused with the reason."""
    import math

    import torch

    from dart_locomotion.ars_cli import main
    from dart_locomotion.ppo import PPOConfig, PPOTrainer

    ckpt, out = tmp_path / "fixed.zip", tmp_path / "fixed.npz"
    base = ["--algo", "ppo", "--env", "hopper", "--squash", "--exploration-std", "0.3",
            "--checkpoint", str(ckpt), "--eval-every", "1", "--final-episodes", "1"]  # fmt: skip
    trainer = PPOTrainer(PPOConfig(env="hopper", max_steps=128, n_steps=128, squash=True,
                                   exploration_std=0.3, eval_every=1, eval_episodes=1))  # fmt: skip
    before = [p.detach().clone() for p in trainer.model.policy.parameters()]
    trainer.train(log=lambda _: None, checkpoint=ckpt)
    after = list(trainer.model.policy.parameters())
    np.testing.assert_allclose(trainer.model.policy.log_std.exp().detach(), [0.3] * 3, rtol=1e-6)
    moved = [not torch.equal(a.detach(), b) for a, b in zip(after, before, strict=True)]
    assert sum(moved) >= len(moved) - 1  # every parameter but the std moved
    assert main([*base, "--max-steps", "256", "--out", str(out)]) == 0
    resumed = PPOTrainer.from_checkpoint(ckpt)
    assert resumed.steps == 256 and resumed.config.exploration_std == 0.3
    assert math.isclose(float(resumed.model.policy.log_std.exp()[0]), 0.3, rel_tol=1e-6)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["config"]["exploration_std"] == 0.3
    assert meta["algorithm"].endswith("trained with the Gaussian's std fixed at 0.3")
    capsys.readouterr()
    other = [("0.5" if a == "0.3" else a) for a in base]
    assert main(other) == 2
    assert "is a run with exploration_std 0.3; given --exploration-std 0.5" in (
        capsys.readouterr().err
    )
    assert main(["--env", "hopper", "--exploration-std", "0.3"]) == 2
    assert "--exploration-std is a PPO setting" in capsys.readouterr().err
    for bad in (0.0, -1.0, math.inf, math.nan, True, "0.3"):
        with pytest.raises(ValueError, match="exploration_std must be a positive number"):
            PPOConfig(exploration_std=bad)
    assert main(["--algo", "ppo", "--env", "hopper", "--exploration-std", "0"]) == 2
    assert "exploration_std must be a positive number or None; got 0.0" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["hopper", "halfcheetah", "walker2d", "humanoid"])
def test_the_committed_supervisors_say_what_made_them(name):
    policy, meta = load_supervisor(name)
    env = make_env(name)
    obs, _ = env.reset(seed=0)
    assert policy(obs).shape == env.action_space.shape
    assert policy(np.stack([obs, obs])).shape == (2, *env.action_space.shape)
    assert meta["command"].startswith("ros2 run dart_locomotion train_supervisor")
    assert meta["env"] == name and meta["steps"] > 0 and np.isfinite(meta["return"])
    assert (SUPERVISOR_DIR / f"{name}.json").exists()


@pytest.mark.parametrize("mode", ["none", "gaussian", "isotropic", "dagger"])
def test_the_executor_is_the_projects_noise_model_at_any_size(mode):
    rng = np.random.default_rng(0)
    for dim in (3, 6):
        a = rng.standard_normal((dim, dim))
        sigma, limits = a @ a.T, np.linspace(0.5, 2.0, dim)
        executor = make_executor(mode, limits=limits, sigma=sigma, beta=0.3)
        same = make_noise_model(NoiseConfig(mode=mode, sigma=sigma, beta=0.3, limits=limits))
        assert type(executor).__module__ == "dart_teleop.noise"
        r1, r2 = np.random.default_rng(5), np.random.default_rng(5)
        for _ in range(20):
            label, robot = rng.uniform(-1, 1, dim), rng.uniform(-1, 1, dim)
            out = executor(label, r1, robot)
            np.testing.assert_array_equal(out, same(label, r2, robot))
            assert np.all(np.abs(out) <= limits)


def test_config_rejects_unknown_keys_and_bad_values():
    with pytest.raises(ValueError, match="unknown ProtocolConfig keys"):
        ProtocolConfig.from_dict({"env": "hopper", "alpah": 3})
    with pytest.raises(ValueError, match="unknown FitConfig keys"):
        ProtocolConfig.from_dict({"fit": {"step": 3}})
    with pytest.raises(ValueError, match="methods"):
        ProtocolConfig(methods=("bc", "dart2"))
    with pytest.raises(ValueError, match="random_<trace>"):
        ProtocolConfig(methods=("bc", "random_0"))
    assert ProtocolConfig(methods=("dart", "random_0.005", "random_5")).methods[1] == "random_0.005"
    assert (random_trace("random_0.5"), random_trace("random_5e-05"), random_trace("dart")) == (
        0.5,
        5e-05,
        None,
    )
    with pytest.raises(ValueError, match="trace must be a finite number > 0"):
        random_method(-1.0)
    with pytest.raises(ValueError, match="eval_iterations"):
        ProtocolConfig(iterations=4)
    with pytest.raises(ValueError, match="unknown ARS config keys"):
        ARSConfig.from_dict({"env": "hopper", "directions": 3})
    paper = ProtocolConfig()
    assert (paper.iterations, paper.eval_iterations, paper.update_iterations) == (
        20,
        (5, 10, 15, 20),
        (2, 8),
    )
    assert (paper.pairs_per_demo, paper.beta, paper.alpha_multiple) == (50, 0.5, 1.0)
    assert (paper.fit.hidden, paper.fit.layers) == (64, 2)


QUICK = ProtocolConfig.quick()


@pytest.fixture(scope="module")
def runs():
    import torch

    torch.set_num_threads(1)
    env = make_env(QUICK.env, horizon=QUICK.horizon)
    supervisor, _ = load_supervisor(QUICK.env)
    names = (*METHOD_NAMES, RANDOM)
    return {name: run_method(name, QUICK, env, supervisor) for name in names}


RANDOM = random_method(0.01)


def test_every_method_records_its_iterations_and_evaluations(runs):
    for name, run in runs.items():
        assert [i["iteration"] for i in run.iterations] == [1, 2, 3], name
        assert [e["iteration"] for e in run.evaluations] == list(QUICK.eval_iterations), name
        for e in run.evaluations:
            assert len(e["rewards"]) == QUICK.eval_episodes and np.isfinite(e["reward"])
            assert e["fit_seconds"] > 0 and e["fits"] >= 1
        for demo in run.demos:
            assert len(demo.sampled) == min(QUICK.pairs_per_demo, len(demo.states))
        # Iteration 1 is the clean supervisor for every method, on the same start.
        assert run.iterations[0]["realised_deviation"] == 0.0
        assert (
            run.iterations[0]["collection_reward"] == runs["bc"].iterations[0]["collection_reward"]
        )


def test_bc_executes_the_supervisors_labels(runs):
    for demo in runs["bc"].demos:
        np.testing.assert_array_equal(demo.executed, demo.labels)
    assert runs["bc"].evaluations[-1]["fits"] == 1  # fitted only to be evaluated


def test_dagger_executes_the_robot_about_one_minus_beta_of_the_time(runs):
    dagger = runs["dagger"]
    assert dagger.iterations[0]["robot_rate"] == 0.0
    steps = sum(i["steps"] for i in dagger.iterations[1:])
    rate = sum(i["robot_rate"] * i["steps"] for i in dagger.iterations[1:]) / steps
    assert abs(rate - (1 - QUICK.beta)) < 3 * np.sqrt(0.25 / steps) + 0.02
    assert dagger.evaluations[-1]["fits"] == QUICK.iterations  # a full retrain per demo
    # DAgger-B refits only at the update iterations (plus the evaluation fit).
    assert runs["dagger_b"].evaluations[-1]["fits"] == len(QUICK.update_iterations) + 1
    assert runs["dagger_b"].iterations[1]["robot_rate"] > 0.2


def test_dart_sigma_is_the_scaled_estimate_of_held_out_errors(runs):
    dart = runs["dart"]
    (update,) = dart.sigma_updates
    sigma_hat, sigma = np.array(update["sigma_hat"]), np.array(update["sigma"])
    horizon = QUICK.horizon
    assert update["iteration"] == 2 and update["held_out"]
    assert update["alpha"] == pytest.approx(relative_alpha(1.0, sigma_hat, horizon))
    assert np.trace(sigma) == pytest.approx(update["alpha"] / horizon)
    np.testing.assert_allclose(sigma, scale_sigma(sigma_hat, update["alpha"], horizon))
    np.testing.assert_allclose(sigma, sigma_hat)  # alpha = T tr(Sigma_hat): no extra knowledge
    assert expected_deviation(sigma, horizon) == pytest.approx(update["alpha"])
    assert dart.iterations[0]["intended_trace"] == 0.0
    for record in dart.iterations[1:]:
        assert record["intended_trace"] == pytest.approx(np.trace(sigma))
        assert record["realised_deviation"] > 0.0
    assert runs["isotropic"].iterations[1]["intended_trace"] == pytest.approx(3.0)


def test_a_random_covariance_is_a_wishart_draw_of_the_asked_trace(runs):
    sigma = wishart_sigma(0.5, 6, np.random.default_rng(0))
    np.testing.assert_allclose(sigma, sigma.T)
    assert np.trace(sigma) == pytest.approx(0.5) and np.linalg.eigvalsh(sigma).min() > 0
    assert not np.allclose(sigma, np.diag(np.diag(sigma)))  # a shape, not an isotropic ball
    run = runs[RANDOM]
    (update,) = run.sigma_updates
    assert np.trace(update["sigma"]) == pytest.approx(0.01)
    assert [i["intended_trace"] for i in run.iterations] == [0.0, 0.01, 0.01]
    # A small simulated error is hardly clipped: what is executed deviates by about tr(Sigma).
    steps = sum(i["steps"] for i in run.iterations[1:])
    realised = sum(i["realised_deviation"] * i["steps"] for i in run.iterations[1:]) / steps
    assert 0.7 * 0.01 < realised < 1.3 * 0.01


def test_evaluations_record_the_loss_on_both_distributions(runs):
    for name, run in runs.items():
        for e in run.evaluations:
            assert e["robot_loss"] >= 0 and e["supervisor_loss"] >= 0, name
        last = run.evaluations[-1]
        assert last["supervisor_loss"] == pytest.approx(surrogate_loss(run.policy, run.demos))
    # BC's learner errs more on its own states than on the supervisor's: covariate shift.
    assert runs["bc"].evaluations[-1]["robot_loss"] > runs["bc"].evaluations[-1]["supervisor_loss"]


def test_the_cli_writes_raw_results_a_summary_and_a_figure(tmp_path):
    from dart_locomotion.cli import main

    out = tmp_path / "run"
    args = [
        "--envs",
        "hopper",
        "--seeds",
        "0",
        "1",
        "--iterations",
        "2",
        "--methods",
        "bc",
        "dart",
        "--random-traces",
        "0.05",
        "--quick",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    record = json.loads((out / "raw" / "hopper_seed1.json").read_text())
    assert set(record["methods"]) == {"bc", "dart", "random_0.05"}
    summary = json.loads((out / "summary.json").read_text())
    point = summary["hopper"]["methods"]["dart"]["reward"][-1]
    assert point["n"] == 2 and point["low"] <= point["mean"] <= point["high"]
    assert "robot_loss" in summary["hopper"]["methods"]["random_0.05"]
    assert "| random_0.05 |" in (out / "summary.md").read_text()
    assert (out / "locomotion.png").stat().st_size > 10_000
    assert main(args) == 0  # existing seeds are kept, the figure redrawn


def test_the_cli_takes_a_weight_decay_and_keeps_results_made_before_it(tmp_path, capsys):
    """--weight-decay fits the learner with AdamW (0: Adam, as every committed run); a raw
    result written before the field existed is the same config (its default), so it is kept."""
    from dart_locomotion.cli import main

    out = tmp_path / "run"
    args = ["--envs", "hopper", "--seeds", "0", "--iterations", "2", "--methods", "bc",
            "--fit-steps", "20", "--eval-episodes", "1", "--horizon", "50",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    path = out / "raw" / "hopper_seed0.json"
    record = json.loads(path.read_text())
    assert record["config"]["fit"]["weight_decay"] == 0.0
    del record["config"]["fit"]["weight_decay"]  # as written before the field existed
    path.write_text(json.dumps(record))
    capsys.readouterr()
    assert main(args) == 0
    assert f"{path}: kept" in capsys.readouterr().out
    assert main([*args, "--weight-decay", "0.01"]) == 2  # another config: refused, not mixed
    assert "was made with another config" in capsys.readouterr().err
    assert main([*args, "--weight-decay", "1500", "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert "fit weight_decay must be >= 0 and below 1/learning_rate (1000); got 1500" in err


def test_weight_decay_shrinks_the_fitted_weights():
    from dart_locomotion.learner import FitConfig, fit_policy

    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(200, 5)), np.tanh(rng.normal(size=(200, 2)))
    limits = np.ones(2)
    plain, _ = fit_policy(x, y, limits, FitConfig(steps=300), seed=0)
    again, _ = fit_policy(x, y, limits, FitConfig(steps=300, weight_decay=0.0), seed=0)
    decayed, _ = fit_policy(x, y, limits, FitConfig(steps=300, weight_decay=0.5), seed=0)
    norm = lambda p: sum(float(np.sum(w**2)) for w, _ in p.layers)  # noqa: E731
    np.testing.assert_array_equal(again.layers[0][0], plain.layers[0][0])  # 0: plain Adam
    assert norm(decayed) < 0.9 * norm(plain)


def test_the_cli_runs_another_supervisor_file_for_one_environment(tmp_path, capsys):
    from dart_locomotion.cli import main

    policy, meta = load_supervisor("hopper")
    other = tmp_path / "hopper_other.npz"
    save_supervisor(policy, other, {**meta, "return": 123.0})
    out = tmp_path / "run"
    base = ["--seeds", "0", "--iterations", "1", "--methods", "bc", "--quick", "--out", str(out)]
    assert main(["--envs", "hopper", "--supervisor", str(other), *base]) == 0
    record = json.loads((out / "raw" / "hopper_seed0.json").read_text())
    assert record["config"]["supervisor"] == str(other)
    assert record["supervisor"]["file_return"] == 123.0
    assert main(["--envs", "hopper", "walker2d", "--supervisor", str(other), *base]) == 2
    assert "--supervisor is one environment's" in capsys.readouterr().err
    assert main(["--envs", "hopper", "--supervisor", str(tmp_path / "none.npz"), *base]) == 2
    assert "no such file" in capsys.readouterr().err


def test_the_table_gives_the_collection_reward_against_the_supervisors_early_and_late():
    from dart_locomotion.results import markdown, summarise

    def record(seed, collection):
        iterations = [{"iteration": k + 1, "collection_reward": r}
                      for k, r in enumerate(collection)]  # fmt: skip
        method = {"evaluations": [{"iteration": 8, "reward": 60.0, "fit_seconds": 2.0}],
                  "iterations": iterations}  # fmt: skip
        return {"env": "hopper", "seed": seed, "supervisor": {"eval_reward": 200.0},
                "methods": {"dagger": method}}  # fmt: skip

    # Iterations 2..8: early (2..5) 100 in seed 0, 140 in seed 1; later ones 200 and 180.
    table = markdown(summarise([record(0, [200] + [100] * 4 + [200] * 3),
                                record(1, [200] + [140] * 4 + [180] * 3)]))  # fmt: skip
    row = next(line for line in table.splitlines() if line.startswith("| dagger |"))
    mean = (4 * 120 + 3 * 190) / 7
    assert row == f"| dagger | 60 ± 0 | {mean:.0f} | {mean / 200:.0%} | 120 | 2.0 ± 0.0 |", row
    assert "| of the supervisor's | iterations 2..5 |" in table


def test_dart_is_paired_with_every_method_seed_by_seed():
    """The paired comparison: DART's reward minus each method's within a seed (same first
    demonstration, same evaluation starts), its t-interval over seeds and DART's wins; a seed
    where the seed's own difficulty moves both methods cancels out of it."""
    from dart_locomotion.results import interval, markdown, paired, summarise

    def record(seed, dart, bc):
        def method(rewards):
            return {"evaluations": [{"iteration": k, "reward": r, "fit_seconds": 1.0}
                                    for k, r in zip((5, 10), rewards, strict=True)],
                    "iterations": [{"iteration": 1, "collection_reward": 10.0}]}  # fmt: skip

        return {"env": "hopper", "seed": seed, "supervisor": {"eval_reward": 100.0},
                "methods": {"bc": method(bc), "dart": method(dart)}}  # fmt: skip

    # Seeds 0-2: hard, middling, easy starts (both methods move with them); DART ahead by
    # 18, 20, 22 after 10 and behind by 5 in one seed after 5.
    records = [record(0, [40, 118], [45, 100]), record(1, [60, 520], [50, 500]),
               record(2, [90, 922], [80, 900])]  # fmt: skip
    at5, at10 = paired(records, "dart", "bc")
    assert at10 == {"iteration": 10, "higher": 3, **interval([18, 20, 22])}
    assert at10["low"] > 0  # beyond the interval paired, though the two intervals overlap:
    side_by_side = interval([118, 520, 922]), interval([100, 500, 900])
    assert side_by_side[0]["low"] < side_by_side[1]["high"]
    assert at5["higher"] == 2 and at5["mean"] == pytest.approx(5)
    assert paired(records, "dart", "dagger") == []  # a method no seed ran
    summary = summarise(records)["hopper"]
    assert list(summary["paired"]) == ["bc"] and summary["paired"]["bc"][1] == at10
    row = next(ln for ln in markdown(summarise(records)).splitlines() if "dart − bc" in ln)
    assert row == f"| dart − bc | 5 ± {at5['high'] - 5:.0f} (2 of 3) | 20 ± 5 (3 of 3) |", row
    without = [{**r, "methods": {"bc": r["methods"]["bc"]}} for r in records]
    assert "paired" not in summarise(without)["hopper"]
    assert "dart − " not in markdown(summarise(without))


def test_each_environment_defaults_to_the_papers_size():
    """Appendix: 20 iterations (evaluations 5, 10, 15, 20; updates 2, 8); Humanoid 200, with
    evaluations 50, 100, 150, 200 and DAgger-B and DART retrained after 50 supervisor
    demonstrations, then every 25 iterations."""
    from dart_locomotion.cli import make_config, parse_args

    def size(env, *extra):
        config = make_config(parse_args(["--envs", env, "--out", "x", *extra]), env, 0)
        return config.iterations, config.eval_iterations, config.update_iterations

    assert size("walker2d") == (20, (5, 10, 15, 20), (2, 8))
    assert size("humanoid") == (200, (50, 100, 150, 200), (51, 76, 101, 126, 151, 176))
    assert size("humanoid", "--iterations", "120") == (120, (50, 100, 120), (51, 76, 101))
    assert size("hopper", "--iterations", "12") == (12, (5, 10, 12), (2, 8))


def test_ros2_run_locomotion_help():
    done = subprocess.run(
        ["ros2", "run", "dart_locomotion", "locomotion", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert "--envs" in done.stdout and "--iterations" in done.stdout
