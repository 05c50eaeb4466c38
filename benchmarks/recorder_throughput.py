"""Recorder throughput on VGA rgb8 images versus a bare raw subscriber, in the same run.

A source process publishes 640x480 rgb8 images (each with its hsr/episode status, as the
sim does). The recorder (`ros2 run dart_teleop recorder`, mcap) and a bare raw subscriber
(another process, same QoS depth) receive the stream. Reported:

- frames the recorder wrote per second, with the source as fast as possible, versus a bare
  raw subscriber that appends what it takes to a file (the same bytes to disk, no bag format:
  the least any recorder does; target ratio >= 0.8), and versus one that writes nothing (the
  issue's first baseline, reported without a target: the recorder writes 0.9 MB per frame
  and this machine takes 300-700 MB/s into fresh page cache and 280 MB/s to disk, the first
  row, while a bare subscriber takes 800-1,100 frames/s; docs/results/throughput);
- the highest rate each of the three sustains alone with zero drops, of `--rates` (5 s each;
  informational);
- the recorder's drops in a 3-camera session at 30 Hz for a minute (the head camera and two
  more, recorded with `cameras:=[...]`: 90 VGA frames/s, 83 MB/s; target 0).

Exit 1 when a target is missed. `--json PATH` writes the rows for benchmarks/run_all.py
(bench_result.py). The 2 cores are shared by all the processes: the source as fast as
possible takes one (1,500-2,400 frames/s published), and the readers share the rest.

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
from image_source import camera_topics

from dart_bringup.launch import NodeProcess, Process, free_domain, graph_env

HERE = Path(__file__).resolve().parent
TARGET = 0.8
FRAME = 640 * 480 * 3  # bytes of a VGA rgb8 image


def run(rate: float, seconds: float, data_dir: Path, name: str, cameras: int = 1,
        readers=("recorder", "bare")) -> dict:  # fmt: skip
    """{"published", "bare", "recorder"}: images published, received by the bare subscriber
    and written by the recorder (those of `readers` that ran), all cameras together."""
    topics = camera_topics(cameras)
    extra = [t.rsplit("/", 1)[0] for t in topics[1:]]
    found = {}
    with free_domain() as domain:
        running = {}
        if "recorder" in readers:
            params = {"data_dir": str(data_dir), "session": name}
            running["recorder"] = NodeProcess(
                "dart_teleop", "recorder", {**params, **({"cameras": extra} if extra else {})},
                domain=domain)  # fmt: skip
        if "bare" in readers:
            running["bare"] = Process(
                [sys.executable, str(HERE / "raw_counter.py"), *topics],
                name=f"raw_counter_{name}", domain=domain, log_dir=data_dir)  # fmt: skip
        if "writer" in readers:
            write = ["--write", str(data_dir / f"{name}.raw")]
            running["writer"] = Process(
                [sys.executable, str(HERE / "raw_counter.py"), *write, *topics],
                name=f"raw_writer_{name}", domain=domain, log_dir=data_dir)  # fmt: skip
        try:
            command = [sys.executable, str(HERE / "image_source.py"), "--rate", str(rate),
                       "--seconds", str(seconds), "--cameras", str(cameras),
                       "--subscribers", str(len(readers))]  # fmt: skip
            source = subprocess.run(command, capture_output=True, text=True, check=True,
                                    env={**os.environ, **graph_env(domain)})  # fmt: skip
            found["published"] = int(source.stdout.split()[-1])
        finally:
            for process in running.values():
                process.stop()
    for reader in ("bare", "writer"):
        if reader in readers:
            found[reader] = int(running[reader].log().split("received")[-1])
    if "recorder" in readers:
        manifest = json.loads((data_dir / name / "manifest.json").read_text())
        found["recorder"] = sum(e["counts"].get(f"/{t}", 0)
                                for e in manifest["episodes"] for t in topics)  # fmt: skip
    return found


def disk_write_rate(data_dir: Path, frames: int = 1000) -> float:
    """VGA frames per second that this process writes to a file in `data_dir` and fsyncs."""
    image = os.urandom(FRAME)
    path = data_dir / "disk_write_rate.bin"
    start = time.perf_counter()
    with open(path, "wb") as out:
        for _ in range(frames):
            out.write(image)
        out.flush()
        os.fsync(out.fileno())
    elapsed = time.perf_counter() - start
    path.unlink()
    return frames / elapsed


def sustained(reader: str, rates, data_dir: Path) -> float:
    """The highest of `rates` (ascending) at which `reader` alone loses nothing in 5 s; 0 if
    none. Stops at the first rate with a loss."""
    best = 0.0
    for rate in rates:
        got = run(rate, 5.0, data_dir, f"{reader}_{rate:g}", readers=(reader,))
        print(f"  {reader} alone at {rate:g} Hz: {got['published']} published, {got[reader]} "
              "taken", flush=True)  # fmt: skip
        if got[reader] < got["published"]:
            break
        best = rate
    return best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast-seconds", type=float, default=10.0)
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the 30 Hz run")
    parser.add_argument("--cameras", type=int, default=3, help="cameras in the 30 Hz run")
    parser.add_argument("--rates", type=float, nargs="*", default=[150, 250, 350, 500, 700, 900],
                        help="rates (Hz) tried alone for zero drops; none: skip")  # fmt: skip
    add_json_argument(parser)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="dart-bench-") as tmp:
        secs = args.fast_seconds
        # The same bytes to disk, as fast as this machine takes them: what bounds any recorder.
        disk = disk_write_rate(Path(tmp))
        rows = [row("this machine: VGA images written to one file and fsynced", disk,
                    unit="frames/s")]  # fmt: skip
        print(f"disk: {disk:.0f} VGA frames/s written and fsynced ({disk * FRAME / 1e6:.0f} MB/s)")
        for baseline, figure in (
            ("writer", "recorder frames written, VGA as fast as possible (vs a bare subscriber "
                       "writing what it takes)"),
            ("bare", "recorder frames written, VGA as fast as possible (vs a bare subscriber)"),
        ):  # fmt: skip
            got = run(0.0, secs, Path(tmp), f"fast_{baseline}", readers=("recorder", baseline))
            written, base = got["recorder"], got[baseline]
            gated = baseline == "writer"
            rows.append(row(figure, written / secs, base / secs, unit="frames/s",
                            target=TARGET if gated else None, op=">="))  # fmt: skip
            verdict = ("met" if written >= TARGET * base else "NOT met") if gated else "no target"
            print(f"as fast as possible, {secs:g} s, beside the {baseline}: published "
                  f"{got['published'] / secs:.1f} fps, {baseline} took {base / secs:.1f} fps, "
                  f"recorder wrote {written / secs:.1f} fps: ratio {written / max(base, 1):.3f} "
                  f"({verdict})")  # fmt: skip
        if args.rates:
            rates = sorted(args.rates)
            alone = {r: sustained(r, rates, Path(tmp)) for r in ("recorder", "writer", "bare")}
            print("zero-drop rate alone: " + ", ".join(
                f"{r} {v:g} Hz" + (" (the top rate tried)" if v == rates[-1] else "")
                for r, v in alone.items()))  # fmt: skip
            for baseline, name in (
                ("writer", "a bare subscriber writing"),
                ("bare", "a bare subscriber"),
            ):
                rows.append(row(f"recorder highest zero-drop VGA rate alone (vs {name})",
                                alone["recorder"], alone[baseline], unit="Hz"))  # fmt: skip
        t0 = time.monotonic()
        got = run(30.0, args.seconds, Path(tmp), "steady", args.cameras)
        pub, bare, written = got["published"], got["bare"], got["recorder"]
        drops = pub - written
        rows.append(row(f"recorder drops, {args.cameras} VGA cameras at 30 Hz for "
                        f"{args.seconds:g} s (vs bare subscriber)", drops, pub - bare,
                        unit="frames", target=0, on="measured"))  # fmt: skip
        print(f"{args.cameras} cameras at 30 Hz for {args.seconds:g} s: published {pub}, bare "
              f"received {bare}, recorder wrote {written}: {drops} dropped (target 0: "
              f"{'met' if drops == 0 else 'NOT met'}); "
              f"{time.monotonic() - t0:.0f} s wall")  # fmt: skip
    return finish(args, rows)


if __name__ == "__main__":
    sys.exit(main())
