"""The operator console in headless Chromium, over a real graph: sim (real time), injector,
teleop with source:=console, the console node, and a probe.

The page loads and its camera image updates; a held 'i' moves the robot and its key-up stops
it (a zero on hsr/cmd_vel), as do a window blur and closing the page. Bound off loopback, the
console refuses requests without its token (pages, static files, the WebSocket) and takes them
with it; it refuses a WebSocket from another site's page, answers malformed and oversize
messages with an error naming the field and stays up, serves no path outside its named files,
takes a gamepad's raw values (deadman, stick, episode buttons), and stops a page that falls
silent. A console node stopped for 1.5 s while a key is held stops the robot, which moves again
only after the key is released and pressed again.
"""

import asyncio
import http.client
import json
import os
import re
import shutil
import signal
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dart_bringup.launch import NodeProcess
from dart_bringup.probe import DEEP, GraphProbe
from dart_interface import names, qos
from dart_interface.messages import twist_to_action
from dart_interface.status import TeleopStatus

pytestmark = pytest.mark.graph

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]  # fmt: skip
SIM = {"lockstep": False, "image_width": 32, "image_height": 32, "control_rate_hz": 10.0,
       "horizon": 100000}  # fmt: skip
TOKEN = "test-token-0123456789"
# The console's and the console source's timeouts in the driving test (defaults 0.5 s): longer,
# so that a test machine's stall of the browser or the console stops nothing but the stall
# the test makes on purpose (after one, the robot waits for a new press). 1 s was not enough:
# in a fresh-clone CI run (CI31) a held 'i' stopped after 1.1 s of its 1.5 s, as either
# timeout stops a hold whose page or console went silent that long.
TIMEOUT = 2.0
URL = re.compile(r"listening on (http://\S+)")


def console_url(process, timeout: float = 30.0) -> str:
    assert process.wait_for_log("listening on http://", timeout), process.log()[-2000:]
    return URL.search(process.log()).group(1)


@pytest.fixture
def browser_context():
    """A Playwright persistent context of Debian's Chromium, with a fresh user-data dir."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is absent (launch_scripts/setup.sh installs Debian's chromium)")
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="dart_console_chromium-")
    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            profile,
            executable_path=CHROMIUM,
            headless=True,
            args=CHROMIUM_ARGS,
            bypass_csp=True,  # wait_for_function evaluates strings; the page's CSP forbids it
        )
        try:
            yield context
        finally:
            context.close()
    shutil.rmtree(profile, ignore_errors=True)


class ConsoleProbe(GraphProbe):
    """Executed commands in arrival order, the base pose, the teleop's status, the console's
    own command and episode keys."""

    def __init__(self, context, *, graph=None):
        super().__init__(context, "console_probe", graph=graph)
        self.executed = []  # (monotonic time, [vx, vy, wz])
        self.console = []  # dart/console/cmd, likewise
        self.keys = []  # dart/operator/key
        self.base = None  # (base_x, base_y, base_theta)
        self.teleop = None
        self.subscribe(TwistStamped, names.EXECUTED_CMD, self._cmd(self.executed), DEEP)
        self.subscribe(TwistStamped, names.CONSOLE_CMD, self._cmd(self.console), DEEP)
        self.subscribe(String, names.OPERATOR_KEY, lambda m: self.keys.append(m.data), DEEP)
        self.subscribe(JointState, names.JOINT_STATES, self._joints, qos.SENSOR_QOS)
        self.subscribe(DiagnosticStatus, names.TELEOP_STATUS, self._teleop, qos.LATCHED_QOS)

    @staticmethod
    def _cmd(store):
        return lambda msg: store.append((time.monotonic(), twist_to_action(msg.twist)))

    def _joints(self, msg):
        pos = dict(zip(msg.name, msg.position, strict=True))
        self.base = np.array([pos["base_x"], pos["base_y"], pos["base_theta"]])

    def _teleop(self, msg):
        self.teleop = TeleopStatus.from_msg(msg)

    def wait_command(self, store, moving: bool, after: int, timeout: float, what: str) -> int:
        """Index of the first command in `store` from `after` on that moves (or is zero)."""

        def found():
            return any(bool(a.any()) == moving for _, a in store[after:])

        self.wait(found, timeout, what)
        return next(i for i in range(after, len(store)) if bool(store[i][1].any()) == moving)


def _status(url: str, headers=None) -> int:
    request = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=10) as reply:
            return reply.status
    except urllib.error.HTTPError as err:
        return err.code


def test_the_page_drives_the_robot_and_every_release_stops_it(tmp_path, domain, ros_context,
                                                               browser_context):  # fmt: skip
    logs = tmp_path / "logs"
    logs.mkdir()
    nodes = [
        NodeProcess("hsr_sim", "sim", SIM, domain=domain, log_dir=logs),
        NodeProcess("dart_teleop", "injector", {"mode": "none"}, domain=domain, log_dir=logs),
        NodeProcess(
            "dart_teleop",
            "teleop",
            {"source": "console", "console_timeout": TIMEOUT},
            domain=domain,
            log_dir=logs,
        ),
        NodeProcess(
            "dart_teleop",
            "console",
            {"port": 0, "stale_timeout": TIMEOUT},
            domain=domain,
            log_dir=logs,
        ),
    ]
    probe = ConsoleProbe(ros_context)
    try:
        url = console_url(nodes[-1])
        port = int(url.rsplit(":", 1)[1].strip("/"))
        # Loopback: no token needed, but a Host that is not loopback (DNS rebinding) is refused.
        assert _status(url) == 200
        assert _status(url, {"Host": f"evil.example:{port}"}) == 403

        page = browser_context.new_page()
        page.goto(url)
        assert page.title().startswith("DART teleop")
        page.wait_for_function("window.consoleStats.connected", timeout=20000)
        page.wait_for_function("document.getElementById('keyhelp').textContent.length > 0")
        # The image updates: frames with different stamps are drawn.
        page.wait_for_function("window.consoleStats.decoded >= 3", timeout=30000)
        shown = page.evaluate("window.consoleStats.shown.map(s => s[0] * 1e9 + s[1])")
        assert len(set(shown)) >= 3, shown
        page.wait_for_function("window.consoleStats.states >= 2", timeout=10000)

        probe.wait(lambda: probe.teleop is not None and probe.teleop.source == "console", 30,
                   "the teleop's status")  # fmt: skip
        probe.wait(lambda: probe.base is not None, 30, "hsr/joint_states")

        # A held 'i' moves the robot forward; key-up stops it.
        start = probe.base.copy()
        mark = len(probe.executed)
        page.keyboard.down("i")
        first = probe.wait_command(probe.executed, True, mark, 30, "a moving hsr/cmd_vel")
        assert probe.executed[first][1][0] > 0 and probe.executed[first][1][1] == 0
        probe.spin_for(1.5)
        assert all(a[0] > 0 for _, a in probe.executed[first:]), probe.executed[first:]
        moved = np.hypot(*(probe.base[:2] - start[:2]))
        assert moved > 0.05, (start, probe.base)
        # The teleop's status says what it does (checked every 0.2 s on its executor: on a loaded
        # machine that can come later than the commands themselves).
        probe.wait(lambda: probe.teleop.input.startswith("console: vx +0.20"), 10,
                   "the teleop's status to say 'console: vx +0.20'")  # fmt: skip
        mark = len(probe.executed)
        page.keyboard.up("i")
        zero = probe.wait_command(probe.executed, False, mark, 10, "a zero after key-up")
        probe.spin_for(0.7)
        assert not any(a.any() for _, a in probe.executed[zero:]), probe.executed[zero:]
        probe.wait(lambda: probe.teleop.input == "console: released", 10,
                   "the teleop's status to say 'console: released'")  # fmt: skip

        # Shift+J strafes left (holonomic): the one table, in Python.
        mark = len(probe.executed)
        page.keyboard.down("Shift")
        page.keyboard.down("J")
        first = probe.wait_command(probe.executed, True, mark, 10, "a strafing hsr/cmd_vel")
        np.testing.assert_allclose(probe.executed[first][1], [0.0, 0.2, 0.0])
        page.keyboard.up("Shift")  # Shift first: the letter's key-up still releases it
        page.keyboard.up("j")
        probe.wait_command(probe.executed, False, first, 10, "a zero after the strafe")

        # A blurred window releases the keys it held.
        mark = len(probe.executed)
        page.keyboard.down("i")
        first = probe.wait_command(probe.executed, True, mark, 10, "moving again")
        page.evaluate("window.dispatchEvent(new Event('blur'))")
        zero = probe.wait_command(probe.executed, False, first, 10, "a zero after blur")
        probe.spin_for(0.5)
        assert not any(a.any() for _, a in probe.executed[zero:])
        page.keyboard.up("i")

        # A console starved of CPU (stopped here for 1.5 s) while 'i' is held: the teleop's hold
        # runs out (zero). What the console reads and sends once it runs again was sent before
        # or during its stop, so it moves nothing, though the key is still down, until the key
        # is released and pressed again (HumanSource.LATCH; OperatorInput's latch on a page
        # found silent). Read late, the same messages would undo a key-up made meanwhile.
        mark = len(probe.executed)
        page.keyboard.down("i")
        first = probe.wait_command(probe.executed, True, mark, 10, "moving before the stall")
        os.killpg(nodes[-1].pid, signal.SIGSTOP)
        try:
            probe.spin_for(TIMEOUT + 0.5)  # past console_timeout and stale_timeout
        finally:
            os.killpg(nodes[-1].pid, signal.SIGCONT)
        zero = probe.wait_command(probe.executed, False, first, 10, "a zero after the stall")
        probe.spin_for(1.0)  # the console runs again; the page still holds 'i'
        assert not any(a.any() for _, a in probe.executed[zero:]), probe.executed[zero:]
        # The operator's line says why: the console's latch, or the teleop's (whichever caught
        # the stall).
        page.wait_for_function(
            "/press again|after a release/.test(document.getElementById('input').textContent)",
            timeout=10000,
        )
        page.keyboard.up("i")
        probe.spin_for(0.2)
        mark = len(probe.executed)
        page.keyboard.down("i")
        first = probe.wait_command(probe.executed, True, mark, 10, "moving after a new press")
        page.keyboard.up("i")
        probe.wait_command(probe.executed, False, first, 10, "a zero after its key-up")

        # Each episode key's result reaches the page (dart/teleop/key_results), not only the
        # latest: two resets at once, both answered, are both shown.
        page.keyboard.press("n")
        page.keyboard.press("n")
        page.wait_for_function(
            "(document.getElementById('lastkey').textContent.match(/next: episode \\d+ seed/g)"
            " || []).length >= 2",
            timeout=30000,
        )

        # Closing the page while a key is held stops the robot.
        mark = len(probe.executed)
        page.keyboard.down("i")
        first = probe.wait_command(probe.executed, True, mark, 10, "moving before close")
        page.close()
        zero = probe.wait_command(probe.executed, False, first, 10, "a zero after close")
        probe.spin_for(0.7)
        assert not any(a.any() for _, a in probe.executed[zero:])
        assert all(n.alive() for n in nodes), [n.log()[-1500:] for n in nodes if not n.alive()]
    finally:
        probe.destroy()
        codes = [node.stop() for node in reversed(nodes)]
    assert codes == [0, 0, 0, 0], [n.log()[-2000:] for n in nodes]


class Spinner:
    """Spins a probe in a thread while the test talks HTTP and WebSocket."""

    def __init__(self, probe):
        self.probe, self.stop = probe, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.is_set():
            self.probe.executor.spin_once(timeout_sec=0.02)

    def close(self):
        self.stop.set()
        self.thread.join(5)


async def _socket_checks(base: str, origin: str) -> dict:
    """Talk to the console's WebSocket as a client; what it answered."""
    import aiohttp

    out = {}
    async with aiohttp.ClientSession() as session:
        for name, url, headers in (
            ("no token", f"{base}/ws", {}),
            ("wrong token", f"{base}/ws?token=wrong-token-123", {}),
            ("foreign origin", f"{base}/ws?token={TOKEN}", {"Origin": "http://evil.example"}),
        ):
            try:
                async with session.ws_connect(url, headers=headers):
                    out[name] = 101
            except aiohttp.WSServerHandshakeError as err:
                out[name] = err.status
        async with session.ws_connect(f"{base}/ws?token={TOKEN}",
                                      headers={"Origin": origin}) as ws:  # fmt: skip
            hello = await ws.receive_json(timeout=10)
            out["hello"] = hello["type"]
            # What the page sends on open: the keys it holds (none). Keys already held in a
            # page's first message move nothing until pressed again (OperatorInput).
            await ws.send_str(json.dumps({"type": "keys", "held": []}))

            async def reply_to(data, binary=False):
                await (ws.send_bytes(data) if binary else ws.send_str(data))
                while True:
                    msg = json.loads((await ws.receive(timeout=10)).data)
                    if msg["type"] == "error":
                        return msg

            out["not json"] = await reply_to("{not json")
            out["bad held"] = await reply_to(json.dumps({"type": "keys", "held": "i"}))
            out["bad type"] = await reply_to(json.dumps({"type": "fly"}))
            out["bad axes"] = await reply_to(
                json.dumps({"type": "gamepad", "axes": [0, "x"], "buttons": []})
            )
            out["bad key"] = await reply_to(json.dumps({"type": "episode", "key": "reboot"}))
            out["binary"] = await reply_to(b"\x00\x01", binary=True)
            out["oversize"] = await reply_to(json.dumps({"type": "keys", "held": ["i"] * 2000}))

            # The episode keys reach only subscriptions the console's key writer has matched on
            # its own side (the probe seeing the console's writer is the other side, matched
            # apart): a key sent sooner is lost, as 'discard' once was. Its state says when.
            async def state_where(predicate):
                while True:
                    msg = await ws.receive(timeout=10)
                    if msg.type == aiohttp.WSMsgType.TEXT:
                        data = json.loads(msg.data)
                        if data["type"] == "state" and predicate(data["console"]):
                            return data["console"]

            ready = state_where(lambda console: console["listeners"]["keys"] >= 1)
            out["listeners"] = (await asyncio.wait_for(ready, 30))["listeners"]
            # Still connected and served. A gamepad (standard layout, raw Gamepad API values):
            # LB held and the left stick up is forward at half speed; B (button 1) discards.
            # First the pad at rest (its first message may not move: it was not seen pressed).
            pad = {"type": "gamepad", "axes": [0, -1, 0, 0], "buttons": [0, 0, 0, 0, 1]}
            await ws.send_str(json.dumps({"type": "gamepad", "axes": [0] * 4, "buttons": [0] * 5}))
            await ws.send_str(json.dumps(pad))
            await asyncio.sleep(0.15)
            await ws.send_str(json.dumps({**pad, "buttons": [0, 1, 0, 0, 0]}))
            await asyncio.sleep(0.15)
            await ws.send_str(json.dumps({"type": "gamepad", "axes": [], "buttons": []}))
            # A held key moves, then silence stops it.
            await ws.send_str(json.dumps({"type": "keys", "held": ["i"]}))
            await asyncio.sleep(0.3)
            await ws.send_str(json.dumps({"type": "episode", "key": "next"}))
            out["silent from"] = time.monotonic()
            while True:  # the page goes silent: keep reading state, send nothing
                msg = await ws.receive(timeout=10)
                if msg.type == aiohttp.WSMsgType.TEXT and json.loads(msg.data)["type"] == "state":
                    state = json.loads(msg.data)
                    if "silent" in state["console"]["input"]:
                        out["stale input"] = state["console"]["input"]
                        break
            out["open"] = not ws.closed
    return out


def test_off_loopback_needs_the_token_and_bad_input_is_refused(tmp_path, domain, ros_context):
    node = NodeProcess("dart_teleop", "console",
                       {"host": "0.0.0.0", "port": 0, "token": TOKEN, "stale_timeout": 0.3},
                       domain=domain, log_dir=tmp_path)  # fmt: skip
    probe = ConsoleProbe(ros_context)
    spinner = None
    try:
        url = console_url(node)
        assert url.endswith(f"/?token={TOKEN}"), url
        port = int(url.split(":")[2].split("/")[0])
        base = f"http://127.0.0.1:{port}"
        # The bind address decides: requests to 127.0.0.1 need the token too.
        assert _status(f"{base}/") == 403
        assert _status(f"{base}/static/console.js") == 403
        assert _status(f"{base}/?token=wrong-token-123") == 403
        assert _status(f"{base}/?token={TOKEN}") == 200
        assert _status(f"{base}/static/console.js?token={TOKEN}") == 200
        with urllib.request.urlopen(f"{base}/?token={TOKEN}", timeout=10) as reply:
            page = reply.read().decode()
            assert reply.headers["X-Frame-Options"] == "DENY"
        assert f"/static/console.js?token={TOKEN}" in page

        # No path leaves the named static files, whatever its encoding.
        for path in ("/static/../../etc/passwd", "/static/%2e%2e/%2e%2e/etc/passwd",
                     "/static/..%2f..%2fetc%2fpasswd", "/static/%2e%2e%2f%2e%2e%2fetc%2fpasswd",
                     "/static/..%5c..%5cetc%5cpasswd", "/static/console.js/../../../etc/passwd",
                     "/static/%252e%252e/etc/passwd", "/static//etc/passwd",
                     "/static/index.html", "/etc/passwd"):  # fmt: skip
            connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
            connection.request("GET", f"{path}?token={TOKEN}")
            reply = connection.getresponse()
            body = reply.read()
            connection.close()
            assert reply.status in (400, 403, 404), (path, reply.status)
            assert b"root:" not in body, path

        probe.wait(lambda: probe.subscriptions[names.CONSOLE_CMD].get_publisher_count() > 0,
                   30, "the console's command publisher")  # fmt: skip
        spinner = Spinner(probe)
        out = asyncio.run(_socket_checks(base, origin=f"http://127.0.0.1:{port}"))
        spinner.close()
        assert out["no token"] == out["wrong token"] == out["foreign origin"] == 403, out
        assert out["hello"] == "hello"
        assert out["not json"]["field"] == "message" and "JSON" in out["not json"]["message"]
        assert out["bad held"]["field"] == "held"
        assert out["bad type"]["field"] == "type" and "'fly'" in out["bad type"]["message"]
        assert out["bad axes"]["field"] == "axes" and "axes[1]" in out["bad axes"]["message"]
        assert out["bad key"]["field"] == "key" and "'reboot'" in out["bad key"]["message"]
        assert out["binary"]["field"] == "message"
        assert out["oversize"]["field"] == "message" and "2048" in out["oversize"]["message"]
        assert out["open"] and out["stale input"].startswith("page silent")
        assert out["listeners"] == {"keys": 1, "command": 1}, out  # the probe's, on each
        probe.spin_until(lambda: "next" in probe.keys, 10)
        assert probe.keys == ["discard", "next"]
        pad = [i for i, (_, a) in enumerate(probe.console) if np.allclose(a, [0.1, 0, 0])]
        assert pad, probe.console
        released = [a for _, a in probe.console[pad[-1] :]]
        assert not released[1].any(), released  # the deadman's release: zero at once
        # The held key moved, then the silent page was stopped: the last command is zero.
        moving = [t for t, a in probe.console if a[0] > 0]
        assert moving, probe.console
        probe.spin_until(lambda: not probe.console[-1][1].any(), 5)
        assert not probe.console[-1][1].any() and probe.console[-1][0] > moving[-1]
        assert node.alive(), node.log()[-2000:]
    finally:
        if spinner is not None:
            spinner.close()
        probe.destroy()
        code = node.stop()
    assert code == 0, node.log()[-2000:]
