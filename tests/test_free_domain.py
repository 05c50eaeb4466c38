"""dart_bringup.launch.free_domain: a ROS_DOMAIN_ID stays taken while any process started on it
lives, also after its holder let go (or died): another run never starts a graph among a dying
one's nodes (a SIGKILLed holder's nodes shut down on their death signal, still on the
domain)."""

import contextlib
import fcntl
import os
import select
import signal
import subprocess
import sys
import time

from dart_bringup.launch import LOCK_DIR, Process, free_domain


def taken(domain: int) -> bool:
    """Whether another flock on the domain's lock file fails (it is then held elsewhere)."""
    with open(LOCK_DIR / f"{domain}.lock", "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle, fcntl.LOCK_UN)
        return False


def test_a_domain_stays_taken_until_its_last_process_exits(tmp_path):
    with free_domain() as domain:
        assert taken(domain)
        child = Process(["sleep", "60"], name="sleeper", domain=domain, log_dir=tmp_path)
    try:
        assert os.environ.get("ROS_DOMAIN_ID") != str(domain)  # the holder let go
        assert taken(domain), "the domain was free while a process on it still ran"
        with free_domain() as other:
            assert other != domain
        assert child.stop() != 0  # SIGINT ends sleep
        assert not taken(domain)
    finally:
        child.stop()


def test_a_domain_stays_taken_while_a_dead_holders_node_lives(tmp_path):
    """The holder is SIGKILLed; its node (a shell that ignores its death signal, as a node still
    shutting down would not yet have exited) keeps the domain taken until it exits."""
    script = (
        "import time\n"
        "from dart_bringup.launch import Process, free_domain\n"
        "with free_domain() as domain:\n"
        "    node = Process(['sh', '-c', 'trap \"\" TERM; echo ready; exec sleep 60'],\n"
        f"                   name='node', domain=domain, log_dir={str(tmp_path)!r})\n"
        "    assert node.wait_for_log('ready', 30), node.log()  # its trap is set\n"
        "    print(domain, node.pid, flush=True)\n"
        "    time.sleep(60)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    node = None
    try:
        ready = select.select([holder.stdout], [], [], 60)[0]
        assert ready, "the holder did not start its node in 60 s"
        domain, node = map(int, holder.stdout.readline().split())
        holder.kill()
        holder.wait(10)
        time.sleep(0.2)  # the node's death signal, ignored
        assert os.getpgid(node) == node  # still running
        assert taken(domain), "a dead holder's domain was free while its node still ran"
        os.killpg(node, signal.SIGKILL)
        deadline = time.monotonic() + 10
        while taken(domain) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not taken(domain)
    finally:
        if holder.poll() is None:
            holder.kill()
        if node is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(node, signal.SIGKILL)
