"""`collect` as a user runs it: bad arguments refused before any node starts, and a session
continued with --resume (numbering and seeds after what is recorded)."""

import contextlib
import os
import re
import shlex
import signal
import subprocess
from pathlib import Path

import pytest

from dart_bringup.collect import parser
from dart_interface.manifest import read_manifest


def collect(*args, timeout=180):
    return subprocess.run(
        ["ros2", "run", "dart_bringup", "collect", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.parametrize("episodes", ["0", "-3", "two"])
def test_fewer_than_one_episode_is_refused_before_any_node_starts(tmp_path, episodes):
    run = collect("--episodes", episodes, "--data-dir", tmp_path, "--session", "s")
    assert run.returncode == 2, run.stdout + run.stderr
    assert "--episodes" in run.stderr and ">= 1" in run.stderr
    assert list(tmp_path.iterdir()) == []  # no session, no node logs
    assert "ROS_DOMAIN_ID" not in run.stdout


def test_help_describes_every_flag_and_starts_nothing(tmp_path):
    run = collect("--help")
    assert run.returncode == 0, run.stderr
    assert "--resume" in run.stdout and "DATA_DIR/.SESSION.logs/" in run.stdout
    undocumented = [a.dest for a in parser()._actions if not a.help]
    assert undocumented == []


def test_an_existing_session_needs_resume_and_resume_needs_a_session(tmp_path):
    (tmp_path / "s").mkdir()
    run = collect("--episodes", 1, "--data-dir", tmp_path, "--session", "s")
    assert run.returncode == 2 and "exists already; pass --resume" in run.stderr, run.stderr
    run = collect("--episodes", 1, "--data-dir", tmp_path, "--session", "t", "--resume")
    assert run.returncode == 2 and "--resume: there is no session" in run.stderr, run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]  # no node logs


@pytest.mark.graph
def test_resume_numbers_and_seeds_new_episodes_after_the_recorded_ones(tmp_path):
    common = ["--horizon", 20, "--data-dir", tmp_path, "--session", "s"]
    first = collect("--episodes", 2, "--seed", 5, *common)
    assert first.returncode == 0, first.stdout + first.stderr
    assert "the sim ended 2 of 2 episodes" in first.stdout
    assert "the recorder closed 2 episodes" in first.stdout
    assert f"node logs in {tmp_path / '.s.logs'}/" in first.stdout
    assert (tmp_path / ".s.logs" / "recorder.log").exists()

    second = collect("--episodes", 1, "--resume", *common)
    assert second.returncode == 0, second.stdout + second.stderr
    assert "from seed 7" in second.stdout and "seed 7 " in second.stdout
    episodes = read_manifest(tmp_path / "s").episodes
    assert [(e.episode, e.dir, e.seed) for e in episodes] == [
        (0, "episode_0000", 5),
        (1, "episode_0001", 6),
        (2, "episode_0002", 7),
    ]
    assert {e.status for e in episodes} == {"complete"}
    assert all(0 < e.steps <= 20 for e in episodes)
    assert "the recorder closed 1 episodes" in second.stdout  # this run's, beside the sim's


def pids_of(*words):
    """Processes whose command line holds every one of `words`."""
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        with contextlib.suppress(OSError):
            args = cmdline.read_bytes().decode(errors="replace").split("\0")
            if all(any(w in a for a in args) for w in words):
                found.append(int(cmdline.parent.name))
    return found


@pytest.mark.graph
def test_after_a_recorder_kill_the_summary_says_what_to_run_and_resume_completes(tmp_path):
    common = ["--horizon", 30, "--data-dir", tmp_path, "--session", "k"]
    command = ["ros2", "run", "dart_bringup", "collect", "--episodes", "3", *map(str, common)]
    with subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    ) as run:
        for line in run.stdout:
            if line.startswith("episode 1 of 3"):
                break
        (recorder,) = pids_of("lib/dart_teleop/recorder", f"data_dir:={tmp_path}")
        os.kill(recorder, signal.SIGKILL)
        out, err = run.communicate(timeout=120)
    assert run.returncode == 1, out + err
    assert "recorder exited with code -9" in err and f"node logs in {tmp_path}/.k.logs/" in err
    ended = 1 + out.count("\nepisode ")  # progress lines, the first one read above
    assert f"the sim ended {ended} of 3 episodes" in out, out
    closed = int(re.search(r"the recorder closed (\d+) episodes", out).group(1))
    assert closed < 3
    assert f"ros2 run dart_teleop recorder --repair {tmp_path / 'k'}" in out
    resume = re.search(r"  (ros2 run dart_bringup collect .* --resume --episodes (\d+))", out)
    assert resume and int(resume.group(2)) == 3 - closed, out

    assert "--horizon 30" in resume.group(1)  # the session's settings, not the defaults
    again = subprocess.run(
        shlex.split(resume.group(1)), capture_output=True, text=True, timeout=180
    )
    assert again.returncode == 0, again.stdout + again.stderr
    (kept,) = (tmp_path / ".k.logs").glob("before_*")  # the killed run's logs, kept
    assert "recording into" in (kept / "recorder.log").read_text()
    assert f"earlier run's node logs moved to {kept}/" in again.stdout
    episodes = read_manifest(tmp_path / "k").episodes
    assert "recording" not in {e.status for e in episodes}
    assert [e.episode for e in episodes] == list(range(len(episodes)))
    seeds = [e.seed for e in episodes]
    assert seeds == sorted(set(seeds)) and len([e for e in episodes if e.status == "complete"]) >= 3
