"""Recorder throughput on VGA rgb8 images versus a bare raw subscriber, in the same run.

A source process publishes 640x480 rgb8 images (each with its hsr/episode status, as the
sim does). The recorder (`ros2 run dart_teleop recorder`, mcap) and a bare raw subscriber
(another process, same QoS depth) receive the same stream. Reported: frames the recorder
wrote per second versus frames the bare subscriber received per second with the source as
fast as possible (target ratio >= 0.5), and the recorder's drops with the source at 30 Hz
for a minute (target 0); exit 1 when a target is missed. `--json PATH` writes the rows for
benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/recorder_throughput.py [--seconds 60]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_result import add_json_argument, finish, row

from dart_bringup.launch import NodeProcess, Process, free_domain, graph_env

HERE = Path(__file__).resolve().parent


def run(rate: float, seconds: float, data_dir: Path, name: str) -> tuple[int, int, int, float]:
    """(published, received by the bare subscriber, written by the recorder, seconds)."""
    with free_domain() as domain:
        recorder = NodeProcess(
            "dart_teleop",
            "recorder",
            {"data_dir": str(data_dir), "session": name},
            domain=domain,
        )
        bare = Process(
            [sys.executable, str(HERE / "raw_counter.py")],
            name="raw_counter",
            domain=domain,
            log_dir=data_dir,
        )
        try:
            source = subprocess.run(
                [
                    sys.executable,
                    str(HERE / "image_source.py"),
                    "--rate",
                    str(rate),
                    "--seconds",
                    str(seconds),
                ],
                capture_output=True,
                text=True,
                env={**os.environ, **graph_env(domain)},
                check=True,
            )
            published = int(source.stdout.split()[-1])
        finally:
            recorder.stop()
            bare.stop()
    received = int(bare.log().split("received")[-1])
    manifest = json.loads((data_dir / name / "manifest.json").read_text())
    written = sum(e["counts"].get("/hsr/head_camera/image_raw", 0) for e in manifest["episodes"])
    return published, received, written, seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast-seconds", type=float, default=10.0)
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the 30 Hz run")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="dart-bench-") as tmp:
        pub, bare, written, secs = run(0.0, args.fast_seconds, Path(tmp), "fast")
        ratio = written / max(bare, 1)
        rows = [row("recorder frames written, VGA as fast as possible (vs bare subscriber)",
                    written / secs, bare / secs, unit="frames/s", target=0.5, op=">=")]  # fmt: skip
        print(
            f"as fast as possible, {secs:g} s: published {pub / secs:.1f} fps, bare subscriber "
            f"received {bare / secs:.1f} fps, recorder wrote {written / secs:.1f} fps"
        )
        verdict = "met" if ratio >= 0.5 else "NOT met"
        print(f"ratio recorder/bare: {ratio:.3f} (target >= 0.5: {verdict})")
        t0 = time.monotonic()
        pub, bare, written, secs = run(30.0, args.seconds, Path(tmp), "steady")
        drops = pub - written
        rows.append(row(f"recorder drops, VGA at 30 Hz for {secs:g} s (vs bare subscriber)",
                        drops, pub - bare, unit="frames", target=0, on="measured"))  # fmt: skip
        print(
            f"30 Hz for {secs:g} s: published {pub}, bare received {bare}, recorder wrote "
            f"{written}: {drops} dropped (target 0: {'met' if drops == 0 else 'NOT met'}); "
            f"{time.monotonic() - t0:.0f} s wall"
        )
    return finish(args, rows)


if __name__ == "__main__":
    sys.exit(main())
