"""Fast DDS shared-memory files that a killed node left behind, found and removed.

Every DDS participant (one per node process) maps shared-memory segments of its own,
`/dev/shm/fastrtps_<16 hex digits>`, 32 MiB each with this project's profile (fastdds.xml),
and listening ports `fastrtps_port<N>` (with a semaphore `sem.fastrtps_port<N>_mutex`), and
holds an flock on each one's lock file (`..._el`, or `_sl`) while it lives. A clean shutdown
removes them; a node killed by a signal (SIGKILL, a crash) leaves them, and nothing removes
them (the next participants do not), so every kill kept its segments' RAM in /dev/shm until
reboot: 14 GB after a day of tests on the development machine. A file is a zombie when its
lock file can be locked, i.e. no living process holds it: the rule of Fast DDS's own
`fastdds shm clean` (in the venv too). The launcher calls `clean_zombie_segments` after a
node of its exits with a non-zero code, and before it starts one again.

A lock file younger than `min_age` seconds is left alone: a participant creates it an
instant before it locks it, and a graph starting beside this one must not lose its segment.
"""

import contextlib
import fcntl
import os
import re
import time
from pathlib import Path

__all__ = ["SHM_DIR", "clean_zombie_segments"]

SHM_DIR = Path("/dev/shm")
# A segment's or a port's lock file (exclusive or shared lock).
LOCK = re.compile(r"fastrtps_(?P<port>port\d+|[0-9a-f]{16})_(el|sl)")


def clean_zombie_segments(directory: Path = SHM_DIR, *, min_age: float = 2.0) -> list[str]:
    """Remove every Fast DDS segment and port in `directory` whose owner is dead (each with
    its lock file, a port with its semaphore too); the removed segments' and ports' names."""
    try:
        names = os.listdir(directory)
    except OSError:  # no /dev/shm (not Linux), or unreadable: nothing to do
        return []
    removed = []
    now = time.time()
    for name in names:
        match = LOCK.fullmatch(name)
        if match is None:
            continue
        lock = Path(directory) / name
        try:
            if now - lock.stat().st_mtime < min_age:
                continue
            with open(lock, "rb") as fd:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # OSError: its owner lives
                # Removed while locked, so that no participant can take it in between.
                segment = lock.with_name(name[: -len("_el")])
                extra = [lock.with_name(f"sem.{segment.name}_mutex")] if match["port"] else []
                for path in (segment, *extra):
                    with contextlib.suppress(FileNotFoundError):
                        path.unlink()
                lock.unlink()
        except OSError:  # held by a living participant, gone already, or not ours to remove
            continue
        removed.append(segment.name)
    return removed
