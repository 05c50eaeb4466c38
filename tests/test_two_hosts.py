"""A graph split over two hosts: two network namespaces joined by a veth pair stand for them.

Host A runs the session (sim, teleop, injector, recorder and the session's driver); host B runs
the trainer, started from A by `--prefix 'trainer=ip netns exec B'` with the shared-memory
transport off, as on a machine of its own. The trainer finds the graph over the link
(`--discovery-range subnet`), fits after the first episodes and publishes Sigma; the injector
on A applies it to the episodes that follow. Nothing leaves the two namespaces: the root
namespace, on the same domain, sees none of the graph's nodes.

Needs root (ip netns); skipped with the reason where that is not possible.
"""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from dart_interface.manifest import read_manifest

pytestmark = pytest.mark.graph
SUBNET = "10.213.0"  # only inside the two namespaces: their stacks are their own


@dataclass(frozen=True)
class Hosts:
    a: str  # network namespace names
    b: str
    dev_a: str  # the veth ends
    dev_b: str


def _ip(*args: str) -> str:
    return subprocess.run(["ip", *args], check=True, capture_output=True, text=True).stdout


@pytest.fixture
def two_hosts():
    if shutil.which("ip") is None:
        pytest.skip("two hosts: no `ip` (iproute2) on this machine")
    if os.geteuid() != 0:
        pytest.skip("two hosts: `ip netns` needs root (CAP_SYS_ADMIN); run the suite as root")
    tag = str(os.getpid() % 100000)
    hosts = Hosts(f"dart{tag}a", f"dart{tag}b", f"v{tag}a", f"v{tag}b")
    try:
        _ip("netns", "add", hosts.a)
    except subprocess.CalledProcessError as err:
        pytest.skip(f"two hosts: `ip netns add` failed: {err.stderr.strip()}")
    try:
        _ip("netns", "add", hosts.b)
        _ip("link", "add", hosts.dev_a, "netns", hosts.a, "type", "veth",
            "peer", "name", hosts.dev_b, "netns", hosts.b)  # fmt: skip
        for ns, dev, host in ((hosts.a, hosts.dev_a, 1), (hosts.b, hosts.dev_b, 2)):
            _ip("-n", ns, "addr", "add", f"{SUBNET}.{host}/24", "dev", dev)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)  # DDS discovery multicast
        yield hosts
    finally:
        for ns in (hosts.a, hosts.b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


# Host B as a machine of its own: no shared memory. Without the graph's Fast DDS profile
# (launch_scripts/env.sh), whose transports would win over FASTDDS_BUILTIN_TRANSPORTS.
UDP_ONLY = "env -u FASTRTPS_DEFAULT_PROFILES_FILE FASTDDS_BUILTIN_TRANSPORTS=UDPv4"


def bytes_received(ns: str, dev: str) -> int:
    (link,) = json.loads(_ip("-n", ns, "-j", "-s", "link", "show", dev))
    return link["stats64"]["rx"]["bytes"]


def netns_inode(path: str) -> int:
    return os.stat(path).st_ino


def test_a_dart_round_with_the_trainer_on_another_host(tmp_path, two_hosts, monkeypatch):
    hosts = two_hosts
    prefix = f"trainer={UDP_ONLY} ip netns exec {hosts.b}"
    command = ["ip", "netns", "exec", hosts.a, sys.executable, "-m", "dart_bringup.session",
               "--data-dir", str(tmp_path / "data"), "--session", "s", "--no-console",
               "--source", "simulated", "--mode", "dart3", "--lockstep", "--train-after", "3",
               "--epochs", "2", "--horizon", "60", "--image", "48x48",
               "-p", "next_delay:=0.3", "--discovery-range", "subnet",
               "--prefix", prefix]  # fmt: skip
    before = bytes_received(hosts.a, hosts.dev_a)
    lines, seen = [], {}
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, cwd=tmp_path)  # fmt: skip
    started = threading.Event()

    def read():
        for line in process.stdout:
            lines.append(line)
            if match := re.search(r"node pids: (.*)", line):
                for item in match.group(1).split(", "):
                    name, pid = item.rsplit(" ", 1)
                    try:  # which network namespace each node runs in, while it runs
                        seen[name] = netns_inode(f"/proc/{pid.strip()}/ns/net")
                    except FileNotFoundError:
                        seen[name] = None
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert started.wait(180), "".join(lines)
        domain = int(re.search(r"ROS_DOMAIN_ID=(\d+)", "".join(lines)).group(1))
        # The root namespace, on the graph's domain with subnet discovery: it sees no node.
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            outsider = rclpy.create_node("outsider", context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(outsider)
            for _ in range(30):
                executor.spin_once(timeout_sec=0.1)
            visible = {name for name, _ in outsider.get_node_names_and_namespaces()}
            outsider.destroy_node()
        finally:
            context.try_shutdown()
        # Collection goes on while host B trains (9 episodes were over before the Sigma came
        # in one run of 5): the session runs until an episode recorded with it has closed.
        manifest = tmp_path / "data" / "s" / "manifest.json"

        def noisy_episode() -> bool:
            episodes = read_manifest(manifest.parent).episodes if manifest.exists() else []
            return any(r.status == "complete" and any(r.sigma or ()) for r in episodes)

        deadline = time.monotonic() + 300
        while not noisy_episode():
            assert process.poll() is None and time.monotonic() < deadline, "".join(lines)
            time.sleep(0.5)
        process.send_signal(signal.SIGINT)  # Ctrl-C: the session ends cleanly
        assert process.wait(600) == 0, "".join(lines)
    finally:
        if process.poll() is None:
            process.terminate()
            process.wait(60)
        reader.join(10)
    output = "".join(lines)
    assert visible <= {"outsider"}, visible
    host_b = netns_inode(f"/var/run/netns/{hosts.b}")
    host_a = netns_inode(f"/var/run/netns/{hosts.a}")
    assert seen["trainer"] == host_b, (seen, host_a, host_b)
    assert {seen[n] for n in ("sim", "injector", "teleop", "recorder")} == {host_a}, seen
    assert f"trainer runs under: {UDP_ONLY} ip netns exec {hosts.b}" in output
    assert "Sigma of round 1 published" in output, output
    assert bytes_received(hosts.a, hosts.dev_a) > before  # B's traffic came over the link
    records = read_manifest(tmp_path / "data" / "s").episodes
    assert not any(records[0].sigma)  # no noise before the round
    noisy = [r for r in records if r.status == "complete" and any(r.sigma)]
    assert noisy and all(r.mode == "gaussian" for r in noisy), records
