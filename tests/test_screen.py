"""The in-process screen (launch_scripts/screen.py) runs the protocol and writes its numbers."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_screen_runs_bc_and_dart_and_writes_json(tmp_path):
    out = tmp_path / "screen.json"
    run = subprocess.run(
        [sys.executable, str(ROOT / "launch_scripts" / "screen.py"), "--n0", "3", "--n1", "2",
         "--evaluations", "2", "--epochs", "1", "--horizon", "20", "--image-size", "64",
         "--methods", "bc", "dart3", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    (result,) = json.loads(out.read_text())["runs"]
    assert set(result["methods"]) == {"bc", "dart3"}
    for numbers in result["methods"].values():
        assert 0 <= numbers["successes"] <= 2 and 0 <= numbers["supervisor_successes"] <= 2
        assert numbers["robot_loss"] > 0
    assert "bc" in run.stdout and "95% interval" in run.stdout


def test_screen_refuses_an_unknown_method():
    run = subprocess.run(
        [sys.executable, str(ROOT / "launch_scripts" / "screen.py"), "--methods", "dagger"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2 and "method must be bc, dart<multiple> or iso<std>" in run.stderr
