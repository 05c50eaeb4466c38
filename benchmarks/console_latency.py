"""The operator console, measured in headless Chromium over a real graph.

(1) Stop latency: from just before Playwright's keyboard.up('i') to the receipt of a zero on
    hsr/cmd_vel in this process (page -> WebSocket -> console node -> dart/console/cmd -> teleop
    (source console) -> dart/supervisor/cmd_vel -> injector -> hsr/cmd_vel), `--trials` times;
    p50/p95 against the target (100 ms), and the ratio to a bare DDS round trip through a relay
    node (benchmarks/relay_node.py: two process-to-process hops) measured in the same run,
    interleaved with the trials.
(2) Camera in the page: frames drawn in the page over `--seconds` against the images the sim
    published in the same window (ratio; target >= 0.9), and the delay from an image's receipt
    by this process to its display in the page (the page records the stamp it drew and
    performance.timeOrigin + now(); both are this machine's wall clock; target p50 <= 100 ms).

Graph: sim (real time, --rate Hz, --size px), injector (mode none), teleop (source console),
console (port 0), relay. Exit 1 when a target is missed (or a node exits non-zero), 2 when
Chromium is absent. `--json PATH` writes the rows for benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/console_latency.py [--trials 20]
"""

import argparse
import re
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from bench_result import add_json_argument, finish, row
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import Image

from dart_bringup.launch import NodeProcess, Process, free_domain
from dart_bringup.probe import DEEP, GraphProbe
from dart_interface import names, qos
from dart_interface.messages import twist_to_action

HERE = Path(__file__).resolve().parent
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]  # fmt: skip
STOP_TARGET = 0.100  # s
FPS_TARGET = 0.9  # frames drawn / images published
DELAY_TARGET = 0.100  # s, p50
URL = re.compile(r"listening on (http://\S+)")


class Watch(GraphProbe):
    """Executed commands and images with their receipt times, and the relay's echo; spun in a
    thread of its own so that receipt times do not wait for the browser calls."""

    def __init__(self, context):
        super().__init__(context, "console_bench")
        self.lock = threading.Lock()
        self.executed = []  # (perf_counter, action)
        self.images = []  # (time.time(), (sec, nanosec))
        self.echo = {}  # nanosec -> perf_counter
        self.subscribe(TwistStamped, names.EXECUTED_CMD, self._executed, DEEP)
        self.subscribe(Image, names.IMAGE, self._image, qos.SENSOR_QOS)
        self.subscribe(TwistStamped, "bench/relay/out", self._echo, qos.COMMAND_QOS)
        self.relay = self.node.create_publisher(TwistStamped, "bench/relay/in", qos.COMMAND_QOS)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def _executed(self, msg):
        now = time.perf_counter()
        with self.lock:
            self.executed.append((now, twist_to_action(msg.twist)))

    def _image(self, msg):
        now = time.time()
        with self.lock:
            self.images.append((now, (msg.header.stamp.sec, msg.header.stamp.nanosec)))

    def _echo(self, msg):
        self.echo[msg.header.stamp.nanosec] = time.perf_counter()

    def _spin(self):
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.01)

    def start(self):
        self._thread.start()

    def close(self):
        self._stop.set()
        self._thread.join(5)

    def first(self, moving: bool, after: int, timeout: float):
        """(index, receipt time) of the first command from `after` on that moves (or is
        zero); None after `timeout`."""
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            with self.lock:
                for i in range(after, len(self.executed)):
                    if bool(self.executed[i][1].any()) == moving:
                        return i, self.executed[i][0]
            time.sleep(0.001)
        return None

    def round_trip(self, index: int, timeout: float = 2.0) -> float:
        msg = TwistStamped()
        msg.header.stamp.nanosec = index
        start = time.perf_counter()
        self.relay.publish(msg)
        while index not in self.echo:
            if time.perf_counter() - start > timeout:
                return float("nan")
            time.sleep(0.0002)
        return self.echo[index] - start


def start_graph(domain: int, log_dir: Path, *, rate: float, size: int, injector: dict,
                extra=()) -> list:  # fmt: skip
    sim = {"lockstep": False, "image_width": size, "image_height": size,
           "control_rate_hz": rate, "horizon": 100000}  # fmt: skip
    return [
        *extra,
        NodeProcess("hsr_sim", "sim", sim, domain=domain, log_dir=log_dir),
        NodeProcess("dart_teleop", "injector", injector, domain=domain, log_dir=log_dir),
        NodeProcess("dart_teleop", "teleop", {"source": "console"}, domain=domain,
                    log_dir=log_dir),
        NodeProcess("dart_teleop", "console", {"port": 0}, domain=domain, log_dir=log_dir),
    ]  # fmt: skip


def console_url(process, timeout: float = 60.0) -> str:
    if not process.wait_for_log("listening on http://", timeout):
        raise RuntimeError(f"the console did not start:\n{process.log()[-2000:]}")
    return URL.search(process.log()).group(1)


def launch_browser(playwright, profile: str):
    return playwright.chromium.launch_persistent_context(
        profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
        viewport={"width": 1440, "height": 900}, bypass_csp=True,
    )  # fmt: skip


def open_console(context, url: str):
    page = context.new_page()
    page.goto(url)
    page.wait_for_function("window.consoleStats.connected", timeout=30000)
    page.wait_for_function("window.consoleStats.decoded >= 3", timeout=60000)
    return page


def pct(values, q):
    return float(np.nanpercentile(values, q))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20, help="key-up trials")
    parser.add_argument("--seconds", type=float, default=10.0, help="camera window")
    parser.add_argument("--rate", type=float, default=10.0, help="sim control_rate_hz")
    parser.add_argument("--size", type=int, default=128, help="image width and height")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    if not Path(CHROMIUM).exists():
        print(f"{CHROMIUM} is absent: run launch_scripts/setup.sh", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    log_dir = Path(tempfile.mkdtemp(prefix="console_bench-"))
    profile = tempfile.mkdtemp(prefix="console_bench_chromium-")
    with free_domain() as domain:
        relay = Process([sys.executable, str(HERE / "relay_node.py"), "--ros-args",
                         "-r", "in:=bench/relay/in", "-r", "out:=bench/relay/out"],
                        name="relay", domain=domain, log_dir=log_dir)  # fmt: skip
        nodes = start_graph(domain, log_dir, rate=args.rate, size=args.size,
                            injector={"mode": "none"}, extra=[relay])  # fmt: skip
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        watch = Watch(context)
        try:
            url = console_url(nodes[-1])
            watch.wait(lambda: watch.node.count_subscribers(names.CONSOLE_CMD) > 0, 60,
                       "the teleop's console source")  # fmt: skip
            watch.wait(lambda: watch.relay.get_subscription_count() > 0, 60, "the relay")
            watch.start()
            with sync_playwright() as playwright:
                browser = launch_browser(playwright, profile)
                page = open_console(browser, url)
                stops, trips = run_trials(page, watch, args.trials)
                fps, delays = run_camera(page, watch, args.seconds)
                browser.close()
        finally:
            watch.close()
            watch.destroy()
            context.try_shutdown()
            codes = {n.name: n.stop() for n in reversed(nodes)}
    shutil.rmtree(profile, ignore_errors=True)
    return report(args, stops, trips, fps, delays, codes, log_dir)


def run_trials(page, watch: Watch, trials: int):
    for i in range(50):  # warm the relay path
        watch.round_trip(10_000 + i)
    stops, trips = [], []
    for k in range(trials):
        mark = len(watch.executed)
        page.keyboard.down("i")
        if watch.first(True, mark, 10.0) is None:
            raise RuntimeError("pressing 'i' moved nothing on hsr/cmd_vel in 10 s")
        time.sleep(0.3)
        mark = len(watch.executed)
        start = time.perf_counter()
        page.keyboard.up("i")
        zero = watch.first(False, mark, 5.0)
        stops.append(float("nan") if zero is None else zero[1] - start)
        time.sleep(0.2)
        trips += [watch.round_trip(k * 10 + j) for j in range(5)]
        time.sleep(0.1)
    return np.array(stops), np.array(trips)


def run_camera(page, watch: Watch, seconds: float):
    page.evaluate("window.consoleStats.shown = []")
    drawn0 = page.evaluate("window.consoleStats.decoded")
    t0 = time.time()
    time.sleep(seconds)
    drawn1 = page.evaluate("window.consoleStats.decoded")
    t1 = time.time()
    shown = page.evaluate("window.consoleStats.shown")
    with watch.lock:
        images = list(watch.images)
    published = sum(1 for t, _ in images if t0 <= t < t1)
    received = {stamp: t for t, stamp in images}
    delays = [s[2] / 1000.0 - received[(s[0], s[1])] for s in shown
              if (s[0], s[1]) in received]  # fmt: skip
    return ((drawn1 - drawn0) / (t1 - t0), published / (t1 - t0)), np.array(delays)


def report(args, stops, trips, fps, delays, codes, log_dir) -> int:
    lost = int(np.isnan(stops).sum())
    s50, s95 = pct(stops, 50) * 1e3, pct(stops, 95) * 1e3
    r50 = pct(trips, 50) * 1e3
    page_fps, sim_fps = fps
    ratio = page_fps / sim_fps if sim_fps else float("nan")
    d50, d95 = (pct(delays, 50) * 1e3, pct(delays, 95) * 1e3) if len(delays) else (np.nan,) * 2
    print(f"graph: sim {args.size}x{args.size} real time at {args.rate:g} Hz, injector none, "
          f"teleop source console, console node, relay; headless Chromium")  # fmt: skip
    print(f"(1) stop latency, key-up in the page -> zero on hsr/cmd_vel, {len(stops)} trials "
          f"({lost} without a zero in 5 s):")  # fmt: skip
    print(f"    p50 {s50:7.1f} ms  p95 {s95:7.1f} ms  max {np.nanmax(stops) * 1e3:7.1f} ms "
          f"(target p95 <= {STOP_TARGET * 1e3:.0f} ms)")  # fmt: skip
    print(f"    baseline: bare DDS round trip via a relay node p50 {r50:6.2f} ms "
          f"(p95 {pct(trips, 95) * 1e3:.2f} ms, {len(trips)} samples); "
          f"ratio stop p50 / relay p50 = {s50 / r50:.1f}")  # fmt: skip
    print(f"(2) camera: page draws {page_fps:.2f} frames/s, sim publishes {sim_fps:.2f} "
          f"images/s: ratio {ratio:.3f} (target >= {FPS_TARGET})")  # fmt: skip
    print(f"    delay image received here -> drawn in the page: p50 {d50:.1f} ms, "
          f"p95 {d95:.1f} ms over {len(delays)} frames (target p50 <= "
          f"{DELAY_TARGET * 1e3:.0f} ms)")  # fmt: skip
    misses = []
    if lost or s95 > STOP_TARGET * 1e3:
        misses.append("stop latency")
    if not ratio >= FPS_TARGET:
        misses.append("frame rate")
    if not d50 <= DELAY_TARGET * 1e3:
        misses.append("camera delay")
    if any(codes.values()):
        misses.append(f"node exit codes {codes} (logs in {log_dir})")
    print("targets: " + ("all met" if not misses else "NOT met: " + ", ".join(misses)))
    if not misses:
        shutil.rmtree(log_dir, ignore_errors=True)
    failed = sum(1 for code in codes.values() if code)
    rows = [
        row("console stop latency p95, key-up -> zero (vs relay round trip p95)", s95,
            pct(trips, 95) * 1e3, unit="ms", target=STOP_TARGET * 1e3, on="measured",
            ok=lost == 0),
        row("console camera frames drawn (vs images published)", page_fps, sim_fps,
            unit="frames/s", target=FPS_TARGET, op=">="),
        row("console camera delay p50, received -> drawn", d50, unit="ms",
            target=DELAY_TARGET * 1e3, on="measured"),
        row("console graph nodes exiting non-zero", failed, unit="nodes", target=0,
            on="measured"),
    ]  # fmt: skip
    return finish(args, rows)


if __name__ == "__main__":
    sys.exit(main())
