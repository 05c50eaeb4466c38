"""Zombie Fast DDS segments and ports: a killed node's are removed by the launcher, a living
one's kept."""

import contextlib
import fcntl
import os
import signal
import time

import pytest
from hang_watchdog import descendants  # beside this file: the suite's process-tree walk

from dart_bringup.launch import NodeProcess
from dart_bringup.shm import SHM_DIR, clean_zombie_segments

SEGMENT = "fastrtps_0123456789abcdef"


def make_segment(directory, name: str, age: float) -> None:
    (directory / name).write_bytes(b"\0" * 64)
    lock = directory / f"{name}_el"
    lock.touch()
    os.utime(lock, (time.time() - age, time.time() - age))


def test_only_old_unlocked_segments_are_removed(tmp_path):
    make_segment(tmp_path, SEGMENT, age=60)  # its owner is dead: removed
    make_segment(tmp_path, "fastrtps_00000000000000aa", age=60)  # held below: kept
    make_segment(tmp_path, "fastrtps_00000000000000bb", age=0)  # just made: kept
    make_segment(tmp_path, "fastrtps_port7411", age=60)  # a dead participant's port
    (tmp_path / "sem.fastrtps_port7411_mutex").touch()
    (tmp_path / "fastrtps_port7413").touch()  # a port without its lock file: not touched
    (tmp_path / "other_el").touch()
    with open(tmp_path / "fastrtps_00000000000000aa_el", "rb") as held:
        fcntl.flock(held, fcntl.LOCK_SH)  # as a living participant holds it
        assert sorted(clean_zombie_segments(tmp_path)) == [SEGMENT, "fastrtps_port7411"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "fastrtps_00000000000000aa", "fastrtps_00000000000000aa_el",
        "fastrtps_00000000000000bb", "fastrtps_00000000000000bb_el",
        "fastrtps_port7413", "other_el",
    ]  # fmt: skip
    assert clean_zombie_segments(tmp_path / "missing") == []


def segments() -> set[str]:
    return {n for n in os.listdir(SHM_DIR) if n.startswith("fastrtps_") and n.endswith("_el")}


def inodes(names) -> dict[str, int]:
    """The inode of each of these files of SHM_DIR that exists."""
    found = {}
    for name in names:
        with contextlib.suppress(FileNotFoundError):
            found[name] = os.stat(SHM_DIR / name).st_ino
    return found


def held_by(pid: int) -> set[str]:
    """The segment and port lock files (fastrtps_*_el) that process `pid` and its descendants
    hold open: a participant holds its own open (and locked) while it lives. Told by owner,
    not by what appeared meanwhile: other tests' nodes (make test runs two files at once) make
    and remove segments of their own all the time."""
    held = set()
    for member in {pid} | descendants(pid):
        try:
            targets = [os.readlink(f"/proc/{member}/fd/{fd}")
                       for fd in os.listdir(f"/proc/{member}/fd")]  # fmt: skip
        except OSError:  # gone meanwhile, or a descriptor closed while read
            continue
        names = [t.removeprefix(f"{SHM_DIR}/") for t in targets if t.startswith(f"{SHM_DIR}/")]
        held |= {n for n in names if n.startswith("fastrtps_") and n.endswith("_el")}
    return held


def locked(name: str) -> bool:
    """Whether a living process holds the lock file `name` of SHM_DIR (the launcher's rule)."""
    try:
        with open(SHM_DIR / name, "rb") as fd:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except FileNotFoundError:
        return False
    return False


def wait_for_held(pid: int, timeout: float = 30.0) -> set[str]:
    deadline = time.monotonic() + timeout
    while not held_by(pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    return held_by(pid)


@pytest.mark.graph
@pytest.mark.skipif(not SHM_DIR.is_dir(), reason="no /dev/shm on this system")
def test_a_sigkilled_nodes_segments_go_when_it_is_stopped_a_living_ones_stay(domain, tmp_path):
    params = {"image_width": 16, "image_height": 16}
    (tmp_path / "alive").mkdir()
    alive = NodeProcess("hsr_sim", "sim", params, domain=domain, log_dir=tmp_path / "alive")
    try:
        assert alive.wait_for_log("lockstep=", 60), alive.log()
        wait_for_held(alive.pid)
        time.sleep(1.0)  # every file of its participant made
        living = held_by(alive.pid)
        assert living, "the sim made no shared-memory segment"
        node = NodeProcess("hsr_sim", "sim", params, domain=domain, log_dir=tmp_path)
        assert node.wait_for_log("lockstep=", 60), node.log()
        wait_for_held(node.pid)
        time.sleep(2.5)  # every file made, and older than clean_zombie_segments' min_age
        own = held_by(node.pid) - living
        assert own, "the sim made no shared-memory segment"
        os.killpg(node.pid, signal.SIGKILL)  # no clean shutdown: its files stay ...
        node.process.wait(30)
        assert own <= segments()
        files = inodes(own)
        assert node.stop() == -signal.SIGKILL  # ... until the launcher sees it was killed
        # Gone: a name seen again is a new file of another participant (a port number is
        # taken again at once: the living sim, or another test's node, opens it anew), or
        # the same file that another participant took over before the launcher looked: the
        # kill freed its lock, and a new participant locks a free port's files as it finds
        # them. Locked, it is not the killed one's. (CI35 failed here on
        # fastrtps_port7001_el, locked or not is not known; unlocked, it still fails.)
        left = {name for name, inode in inodes(own).items()
                if files[name] == inode and not locked(name)}  # fmt: skip
        assert not left, left
        # The living sim's (locked) files are all still there, and it still runs.
        assert living <= segments() and alive.alive(), living - segments()
        assert not (alive.stop() or alive.log().count("Traceback"))
    finally:
        alive.stop()
