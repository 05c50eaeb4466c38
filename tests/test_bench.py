"""The benchmark runner (benchmarks/run_all.py) on fake benchmarks, and the real ones' --json.

The fakes are real scripts in tmp_path run by the runner as real processes: one meeting its
target, one missing it, one crashing, one hanging past its timeout with a child of its own
(the runner must kill the whole group), one passing only in its first run, one whose exit
code contradicts its rows. Nothing here times a real benchmark.
"""

import ast
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "benchmarks"


def load(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


run_all = load("run_all")
bench_result = load("bench_result")

HEAD = "import argparse, sys, time\nfrom bench_result import add_json_argument, finish, row\n"
PARSE = "p = argparse.ArgumentParser(); add_json_argument(p); args = p.parse_args()\n"
FAKES = {
    "good": PARSE + "sys.exit(finish(args, [row('hop', 1.0, 2.0, unit='s', target=1.3)]))\n",
    "miss": PARSE + "sys.exit(finish(args, [row('slow', 3.0, 1.0, unit='s', target=1.3)]))\n",
    "crash": PARSE + "raise RuntimeError('broken before any row')\n",
    "hang": PARSE
    + "import subprocess\n"
    + "child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)'])\n"
    + "open(args.json.with_name('child.pid'), 'w').write(str(child.pid))\n"
    + "time.sleep(120)\n",
    # measured 1 then 3 against a baseline of 2: ratio 0.5 (pass), then 1.5 (miss)
    "flaky": PARSE
    + "import os\nmark = args.json.with_name('flaky.ran')\nfirst = not mark.exists()\n"
    + "mark.touch()\n"
    + "sys.exit(finish(args, [row('hop', 1.0 if first else 3.0, 2.0, target=1.3)]))\n",
    "liar": PARSE + "finish(args, [row('slow', 3.0, 1.0, target=1.3)])\nsys.exit(0)\n",
    "info": PARSE + "sys.exit(finish(args, [row('rate', 250.0, unit='steps/s')]))\n",
}


@pytest.fixture
def fakes(tmp_path):
    """name -> run_all.Bench of the fake script (timeout 3 s for `hang`, else 60 s), all in
    tmp_path/bench."""
    folder = tmp_path / "bench"
    folder.mkdir()
    shutil.copy(BENCH / "bench_result.py", folder)
    benches = {}
    for name, body in FAKES.items():
        (folder / f"{name}.py").write_text(HEAD + body)
        # Only the hanging one needs a short timeout; the others get room on a loaded machine.
        benches[name] = run_all.Bench(name, timeout=3.0 if name == "hang" else 60.0,
                                      script=folder / f"{name}.py",
                                      quick=name == "good")  # fmt: skip
    return benches


def lines_of(path: Path) -> dict[str, str]:
    """The table's lines by 'benchmark | figure'."""
    rows = [line for line in path.read_text().splitlines() if line.startswith("| ")]
    return {" | ".join(c.strip() for c in line.split("|")[1:3]): line for line in rows}


def gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except FileNotFoundError:
        return True
    return state in ("Z", "X")


def test_pass_miss_crash_and_timeout(fakes, tmp_path):
    out = tmp_path / "bench.md"
    chosen = [fakes[n] for n in ("good", "miss", "crash", "hang")]
    argv = ["--repeat", "1", "--out", str(out), "--log-dir", str(tmp_path / "logs")]
    code = run_all.main(argv, benchmarks=chosen)
    assert code == 1
    table = lines_of(out)
    assert table["good | hop"] == (
        "| good | hop | 1 s | 2 s | 0.5 | ratio <= 1.3 | 0.5 / 0.5 / 0.5 | 1 | pass |"
    )
    assert table["miss | slow"] == (
        "| miss | slow | 3 s | 1 s | 3 | ratio <= 1.3 | 3 / 3 / 3 | 1 | **FAIL** |"
    )
    assert table["crash | run 0: no rows (exit 1)"].endswith("| 1 | **FAIL** |")
    assert table["hang | run 0: timed out after 3 s"].endswith("| 1 | **FAIL** |")
    text = out.read_text()
    assert "| benchmark | run | load | wall s | exit | status |" in text
    assert f"{os.cpu_count()} CPUs (nproc" in text and "UTC" in text
    # the hanging benchmark's own child went with it: the runner killed the process group
    assert gone(int((tmp_path / "logs" / "child.pid").read_text()))
    assert "broken before any row" in (tmp_path / "logs" / "crash.0.log").read_text()


def test_all_met_exits_zero_and_info_rows_do_not_fail(fakes, tmp_path):
    out = tmp_path / "bench.md"
    code = run_all.main(["--repeat", "2", "--out", str(out), "--log-dir", str(tmp_path / "l")],
                        benchmarks=[fakes["good"], fakes["info"]])  # fmt: skip
    assert code == 0
    table = lines_of(out)
    assert table["good | hop"].endswith("| 0.5 / 0.5 / 0.5 | 2 | pass |")
    assert table["info | rate"] == (
        "| info | rate | 250 steps/s | - | - | - | 250 / 250 / 250 | 2 | info |"
    )


def test_a_smoke_run_writes_no_results_table_unless_told(fakes, tmp_path, monkeypatch):
    default = tmp_path / "results" / "bench.md"
    monkeypatch.setattr(run_all, "OUT", default)
    args = ["--smoke", "--repeat", "1", "--log-dir", str(tmp_path / "l")]
    assert run_all.main(args, benchmarks=[fakes["good"]]) == 0
    assert not default.exists()  # smoke numbers are not results
    out = tmp_path / "smoke.md"
    assert run_all.main([*args, "--out", str(out)], benchmarks=[fakes["good"]]) == 0
    assert "good | hop" in out.read_text() and not default.exists()
    assert run_all.main(["--repeat", "1", "--log-dir", str(tmp_path / "m")],
                        benchmarks=[fakes["good"]]) == 0  # fmt: skip
    assert "good | hop" in default.read_text()


def test_a_figure_passes_only_when_every_repeat_passes(fakes, tmp_path):
    out = tmp_path / "bench.md"
    assert (
        run_all.main(
            ["--repeat", "2", "--out", str(out), "--log-dir", str(tmp_path)],
            benchmarks=[fakes["flaky"]],
        )
        == 1
    )
    assert lines_of(out)["flaky | hop"] == (
        "| flaky | hop | 2 | 2 | 1 | ratio <= 1.3 | 0.5 / 1 / 1.5 | 2 | **FAIL** |"
    )


def test_an_exit_code_contradicting_the_rows_fails(fakes, tmp_path):
    out = tmp_path / "bench.md"
    assert (
        run_all.main(
            ["--repeat", "1", "--out", str(out), "--log-dir", str(tmp_path)],
            benchmarks=[fakes["liar"]],
        )
        == 1
    )
    assert "liar | run 0: exit 0 but a row failed" in lines_of(out)


def test_quick_and_only_select(fakes, tmp_path, capsys):
    out = tmp_path / "bench.md"
    benches = [fakes["good"], fakes["miss"]]
    assert (
        run_all.main(
            ["--quick", "--repeat", "1", "--out", str(out), "--log-dir", str(tmp_path / "a")],
            benchmarks=benches,
        )
        == 0
    )
    assert "Not run: miss (not in --quick)." in out.read_text()
    assert (
        run_all.main(
            ["--only", "miss", "--repeat", "1", "--no-write", "--log-dir", str(tmp_path / "b")],
            benchmarks=benches,
        )
        == 1
    )
    with pytest.raises(SystemExit) as error:
        run_all.main(["--only", "nosuch"], benchmarks=benches)
    assert error.value.code == 2
    assert "unknown benchmark(s) ['nosuch']" in capsys.readouterr().err


def test_rows_carry_the_verdict_and_finish_agrees(tmp_path):
    row = bench_result.row
    assert row("a", 1.0, 2.0, target=1.3)["ratio"] == 0.5
    assert row("a", 1.0, 2.0, target=1.3)["pass"] is True
    assert row("a", 1.0, 2.0, target=0.7, op=">=")["pass"] is False
    assert row("a", 80.0, 1.0, unit="ms", target=100, on="measured")["pass"] is True
    assert row("a", 80.0, 1.0, target=100, on="measured", ok=False)["pass"] is False
    nan = row("a", float("nan"), 2.0, target=1.3)
    assert nan["measured"] is None and nan["ratio"] is None and nan["pass"] is False
    assert row("a", 5.0)["pass"] is None and row("a", 5.0, 0.0)["ratio"] is None
    with pytest.raises(ValueError, match="op must be"):
        row("a", 1.0, op="<")
    args = type("Args", (), {"json": tmp_path / "rows.json"})()
    assert bench_result.finish(args, [row("a", 5.0), row("b", 1.0, 2.0, target=1.3)]) == 0
    assert bench_result.finish(args, [row("b", 3.0, 2.0, target=1.3)]) == 1
    assert '"pass": false' in args.json.read_text()


def calls(path: Path) -> set[str]:
    return {node.func.id for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)}  # fmt: skip


def test_every_benchmark_is_run_and_takes_json():
    """Each benchmarks/*.py is a registered benchmark or a named helper; each benchmark (and
    every file with a TARGET) takes --json and returns finish(...): its rows and exit code."""
    registered = {b.name for b in run_all.BENCHMARKS}
    scripts = {p.stem: p for p in BENCH.glob("*.py")}
    assert set(scripts) == registered | set(run_all.HELPERS)
    assert not registered & set(run_all.HELPERS)
    with_target = {n for n, p in scripts.items() if "TARGET =" in p.read_text()}
    assert with_target <= registered and {"injector_latency", "sim_rate"} <= with_target
    for name in registered:
        assert {"add_json_argument", "finish"} <= calls(scripts[name]), name
    # and their parsers really have it (cheap imports only: torch, mujoco and rclpy load once each)
    for name in ("injector_latency", "trainer_throughput", "expert_success"):
        done = subprocess.run([sys.executable, str(scripts[name]), "--help"],
                              capture_output=True, text=True, timeout=60)  # fmt: skip
        assert done.returncode == 0 and "--json PATH" in done.stdout, (name, done.stderr)
