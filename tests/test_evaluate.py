"""Evaluation in one process gives the graph's numbers on the same checkpoint and starts.

A small policy is fitted on three expert demonstrations; the graph's evaluation (sim in
lockstep, the policy node on hsr/cmd_vel, the recorder) and `dart_bringup.evaluate` run it
from the same starts. Every start's outcome and step count, and the robot loss, must agree.
"""

import json
import subprocess

import numpy as np
import pytest

from dart_bringup.config import load_profile, seeds_of
from dart_bringup.evaluate import evaluate_checkpoint
from dart_bringup.experiment import Experiment
from dart_bringup.screen import Supervisor, collect
from dart_interface.manifest import read_manifest
from dart_teleop.noise import NoiseConfig, make_noise_model
from dart_trainer.checkpoint import save_checkpoint
from dart_trainer.dataset import load_session
from dart_trainer.training import TrainConfig, fit
from hsr_sim.env import HsrClutterEnv

pytestmark = pytest.mark.graph
HORIZON = 60
STARTS = 4


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    import torch

    torch.set_num_threads(1)
    profile = load_profile("debug")
    with HsrClutterEnv(horizon=HORIZON) as env:
        supervisor = Supervisor(profile, env.action_limits, 0)
        clean = make_noise_model(NoiseConfig(mode="none"))
        demos = collect(env, supervisor, [5, 6, 7], clean, np.random.default_rng(0))
    config = TrainConfig(epochs=4, val_fraction=0.0, progress=False)
    model, _ = fit(demos.images, demos.labels, demos.episodes, config)
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "c", model, episodes=[0, 1, 2])


def test_in_process_evaluation_gives_the_graphs_outcomes(tmp_path, checkpoint):
    profile = load_profile("debug").override({"horizon": HORIZON, "evaluations": STARTS})
    experiment = Experiment(profile, tmp_path, log=lambda _: None)
    method = next(iter(experiment.methods))
    graph = experiment.evaluate_graph(method, str(checkpoint), 0)
    manifest = read_manifest(tmp_path / "data" / f"eval_{method.id}_s0")
    graph_starts = [(e.seed, e.success, e.steps) for e in manifest.episodes]

    seeds = range(seeds_of(0, "eval"), seeds_of(0, "eval") + STARTS)
    local = evaluate_checkpoint(checkpoint, seeds, horizon=HORIZON)
    local_starts = [(s["seed"], s["success"], s["steps"]) for s in local.starts]
    assert local_starts == graph_starts
    assert (local.successes, local.trials) == (graph["successes"], graph["trials"])
    # Step by step, the same commands on the same states: every command of every step is
    # recorded, and it is the in-process one (issue 12: the policy holds its first commands
    # until the sim and the recorder have matched its writer; the lockstep camera writer
    # keeps every image until the recorder has it).
    data = load_session(tmp_path / "data" / f"eval_{method.id}_s0")
    for k, commands in enumerate(local.commands):
        recorded = data.executed[data.episode == k]
        assert len(recorded) == len(commands), k
        np.testing.assert_allclose(recorded, np.asarray(commands), rtol=0, atol=1e-12)
    # Every state the policy met is labelled: the sim steps only once the labeller beside the
    # policy has labelled it (lockstep_labels), so the robot loss is over the same states.
    assert data.report.total["images_without_label"] == 0, data.report.summary()
    assert local.robot_loss == pytest.approx(graph["robot_loss"], rel=1e-9)
    policy_log = next(tmp_path.rglob("policy.log")).read_text()
    assert "hsr/cmd_vel: wait_for_subscribers=2 matched" in policy_log, policy_log
    # Not a degenerate policy: it moves the robot and its commands vary with what it sees.
    assert np.abs(data.executed).mean(axis=0).max() > 0.01
    assert data.executed.std(axis=0).max() > 1e-3


def test_the_evaluate_command_prints_the_interval_and_every_start(tmp_path, checkpoint):
    out = tmp_path / "eval.json"
    run = subprocess.run(
        ["ros2", "run", "dart_bringup", "evaluate", str(checkpoint), "--starts", "2",
         "--horizon", "20", "--json", str(out), "--snapshot", str(tmp_path / "fail.png")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert "95% Wilson interval" in run.stdout
    data = json.loads(out.read_text())
    assert data["trials"] == 2 and [s["seed"] for s in data["starts"]] == [900_000, 900_001]
    assert data["low"] <= data["successes"] / 2 <= data["high"]
    if data["successes"] < 2:
        assert (tmp_path / "fail.png").stat().st_size > 1000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--starts", "0"], "--starts must be >= 1"),
        (["--seed", "90"], "--seed must be an integer in [0, 89]"),
    ],
)
def test_the_evaluate_command_refuses_bad_arguments(tmp_path, checkpoint, args, message):
    run = subprocess.run(["ros2", "run", "dart_bringup", "evaluate", str(checkpoint), *args],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 2 and message in run.stderr


def test_the_evaluate_command_names_a_checkpoint_that_is_not_one(tmp_path):
    run = subprocess.run(["ros2", "run", "dart_bringup", "evaluate", str(tmp_path / "none")],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 2 and "evaluate: checkpoint: no checkpoint directory" in run.stderr
