"""The experiment (make run) in its debug size: every method through the real graph; the same
units as Ray tasks give the same rows."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ports import free_port

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
METHODS = ["BC", "DART (alpha=3)", "DART (alpha=6)", "Isotropic", "DAgger", "DAgger-B"]
IDS = ["bc", "dart3", "dart6", "isotropic", "dagger", "dagger_b"]


def experiment(out: Path, *args: str) -> subprocess.CompletedProcess:
    command = [sys.executable, str(ROOT / "launch_scripts" / "experiment.py"), "--profile",
               "debug", "--threads", "1", *args, "--out", str(out)]  # fmt: skip
    return subprocess.run(command, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def sequential(tmp_path_factory):
    """The debug experiment, one unit after another: (its output directory, the process)."""
    out = tmp_path_factory.mktemp("sequential") / "run"
    return out, experiment(out)


def test_debug_experiment_writes_the_report(sequential):
    out, run = sequential
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())["results"]
    assert [r["method"] for r in results] == METHODS
    for r in results:
        assert r["demos"] == 5 and r["trials"] == 2 and 0 <= r["successes"] <= 2
        assert r["robot_loss"] > 0 and r["supervisor_loss"] > 0, (r, run.stdout[-3000:])
    assert [r["method_id"] for r in results] == IDS
    # DAgger retrains after each of its 2 demonstrations; the others fit twice.
    assert [r["retrains"] for r in results] == [2, 2, 2, 2, 4, 2]
    # DAgger's retrains are the trainer node's rounds, on the initial and DAgger sessions.
    rounds = sorted((out / "ckpt" / "dagger_s0_trainer").glob("round_*/round.json"))
    assert [p.parent.name for p in rounds] == ["round_01", "round_02"]
    trained_on = [json.loads(p.read_text())["trained_on"] for p in rounds]
    assert [len(t) for t in trained_on] == [4, 5]  # 3 initial + the demonstrations so far
    assert trained_on[1][-1] == "dagger_s0/episode_0001"
    assert not list((out / "ckpt").glob("dagger_b_s0_trainer"))  # DAgger-B: round 1 only
    # Every fit trains on all its demonstrations and stops early on the validation session.
    for path in rounds:
        assert json.loads(path.read_text())["validated_on"] == ["val_s0/episode_0000"]
    round1 = json.loads((out / "ckpt" / "round1_s0" / "round.json").read_text())
    assert (len(round1["trained_on"]), len(round1["heldout"])) == (2, 1)  # 3 initial
    assert round1["validated_on"] == ["val_s0/episode_0000"]
    assert [(r["trained_on"], r["validated_on"]) for r in results] == [(5, 1)] * 6
    # What the noise realised after the clip, beside what it meant.
    assert results[0]["sigma_realised"] == pytest.approx([0.0] * 9, abs=1e-12)  # BC: none
    assert results[0]["realised_fraction"] is None
    for r in results[1:4]:
        assert 0 < r["realised_fraction"] < 2, r
    # DART's noise is the relative alpha times the first round's estimate.
    dart3, dart6 = results[1], results[2]
    assert dart6["sigma"] == pytest.approx([2 * v for v in dart3["sigma"]])
    assert dart3["sigma"] == pytest.approx([3 * v for row in dart3["sigma_hat"] for v in row])
    # Evaluation starts are disjoint from every training start.
    manifests = {
        p.parent.name: json.loads(p.read_text()) for p in (out / "data").glob("*/manifest.json")
    }
    train = {
        e["seed"]
        for name, m in manifests.items()
        if not name.startswith("eval")
        for e in m["episodes"]
    }
    evaluation = {
        e["seed"] for name, m in manifests.items() if name.startswith("eval") for e in m["episodes"]
    }
    assert evaluation and train and not train & evaluation
    report = (out / "report.md").read_text()
    for method in METHODS:
        assert f"| {method} | 5 | " in report
    assert "| BC | 0.000, 0.000, 0.000 | 0.000, 0.000, 0.000 | - |" in report
    for plot in ("success.png", "covariate_shift.png", "sigma.png"):
        assert (out / plot).stat().st_size > 5000


def numbers(row: dict) -> dict:
    """A results row without what differs from run to run: the wall times. The graph's
    evaluation (the debug profile's) robot loss is compared too: its sim steps only once the
    labeller beside the policy has labelled the state (lockstep_labels). Before, the labeller
    did not gate the sim and under load labelled fewer of the states (27 and 34 of 41 in one
    fresh-clone CI run), so that loss differed between the two runs."""
    return {k: v for k, v in row.items() if "wall" not in k}


def test_units_as_ray_tasks_give_the_sequential_rows(sequential, tmp_path):
    """Two local Ray workers run the units side by side, each on its own ROS_DOMAIN_ID; an
    alpha sweep's DART (alpha=3) and (alpha=6) are the registered methods' rows."""
    out = tmp_path / "ray"
    run = experiment(out, "--ray", "--workers", "2", "--methods", "bc", "--alphas", "3", "6")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "ray: 2 CPUs, 1 a task" in run.stdout
    assert "ray: 3/3 units done" in run.stdout
    data = json.loads((out / "results.json").read_text())
    assert data["methods"] == ["bc", "dart3", "dart6"] and data["failed"] == []
    rows = data["results"]
    assert [r["method_id"] for r in rows] == ["bc", "dart3", "dart6"]
    reference = {
        r["method_id"]: r
        for r in json.loads((sequential[0] / "results.json").read_text())["results"]
    }
    for row in rows:
        assert numbers(row) == numbers(reference[row["method_id"]]), row["method_id"]
    # Side by side: the shared phase first, then the units two at a time in two workers (on
    # two ROS_DOMAIN_IDs: graphs sharing one would mix their topics, and their rows would not
    # be the sequential ones).
    schedule = {e["unit"]: e for e in data["schedule"]}
    assert set(schedule) == {"shared_s0", "bc_s0", "dart3_s0", "dart6_s0"}
    units = [schedule[u] for u in ("bc_s0", "dart3_s0", "dart6_s0")]
    assert all(u["start"] >= schedule["shared_s0"]["end"] for u in units)
    assert len({u["pid"] for u in units}) == 2
    overlapping = [(a["unit"], b["unit"]) for i, a in enumerate(units) for b in units[i + 1:]
                   if a["start"] < b["end"] and b["start"] < a["end"]]  # fmt: skip
    assert overlapping, data["schedule"]
    report = (out / "report.md").read_text()
    for label in ("BC", "DART (alpha=3)", "DART (alpha=6)"):
        assert f"| {label} | 5 | " in report


def ray_node(log: Path, *args: str) -> subprocess.Popen:
    """`ray start --block ...` in a process group of its own (SIGKILL to the group stops the
    node and everything it started, and nothing else: `ray stop` would stop every Ray here)."""
    command = [str(Path(sys.executable).with_name("ray")), "start", "--block", "--num-cpus=1",
               "--disable-usage-stats", *args]  # fmt: skip
    return subprocess.Popen(command, stdout=log.open("w"), stderr=subprocess.STDOUT,
                            start_new_session=True)  # fmt: skip


def wait_for_line(log: Path, line: str, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while line not in log.read_text():
        assert time.monotonic() < deadline, log.read_text()[-3000:]
        time.sleep(0.5)


def test_units_on_a_two_node_cluster_joined_by_address(sequential, tmp_path):
    """`--ray HOST:PORT` joins a cluster that `ray start` made (a head and a second node, one
    CPU each, started from this environment as README says): the units run in both nodes'
    workers and give the sequential rows."""
    port, nodes = free_port(), []
    try:
        nodes.append(ray_node(tmp_path / "head.log", "--head", f"--port={port}",
                              "--include-dashboard=false"))  # fmt: skip
        wait_for_line(tmp_path / "head.log", "Ray runtime started")
        nodes.append(ray_node(tmp_path / "node2.log", f"--address=127.0.0.1:{port}"))
        wait_for_line(tmp_path / "node2.log", "Ray runtime started")
        out = tmp_path / "cluster"
        run = experiment(out, "--ray", f"127.0.0.1:{port}", "--methods", "bc", "dart3")
    finally:
        for node in reversed(nodes):
            os.killpg(node.pid, signal.SIGKILL)
            node.wait(30)
        current = Path("/tmp/ray/ray_current_cluster")  # what `ray start` left for ray.init
        if current.exists() and current.read_text().strip().endswith(f":{port}"):
            current.unlink()
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "ray: 2 CPUs, 1 a task" in run.stdout and "ray: 2/2 units done" in run.stdout
    data = json.loads((out / "results.json").read_text())
    reference = {
        r["method_id"]: r
        for r in json.loads((sequential[0] / "results.json").read_text())["results"]
    }
    assert [r["method_id"] for r in data["results"]] == ["bc", "dart3"] and not data["failed"]
    for row in data["results"]:
        assert numbers(row) == numbers(reference[row["method_id"]]), row["method_id"]
    units = {e["unit"]: e for e in data["schedule"]}
    assert set(units) == {"shared_s0", "bc_s0", "dart3_s0"}
    # Both units start once the shared phase is done, one CPU each: one on each node.
    assert units["bc_s0"]["node"] != units["dart3_s0"]["node"], data["schedule"]


def test_report_merges_runs_of_several_seeds(tmp_path):
    run = json.loads((ROOT / "docs" / "results" / "paper_seed0" / "results.json").read_text())
    other = {**run, "seeds": [7], "results": [{**r, "seed": 7} for r in run["results"]]}
    paths = []
    for name, data in (("a", run), ("b", other)):
        paths.append(tmp_path / f"{name}.json")
        paths[-1].write_text(json.dumps(data))
    merged = subprocess.run(
        [
            sys.executable,
            str(ROOT / "launch_scripts" / "report.py"),
            *map(str, paths),
            "--out",
            str(tmp_path / "merged"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert merged.returncode == 0, merged.stderr
    report = (tmp_path / "merged" / "report.md").read_text()
    bc = run["results"][0]
    assert f"| BC | 40 | {2 * bc['successes']}/40 " in report  # pooled over both seeds
    assert "for 2 seed(s) (0, 7)" in report
    assert f" {bc['successes']}, {bc['successes']} |" in report  # per seed
