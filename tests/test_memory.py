"""dart_interface.memory: a node keeps the memory it frees, so its next image needs no fresh
pages from the kernel."""

import subprocess
import sys

import pytest

from dart_interface.memory import keep_freed_memory

# 200 images of VGA size, each taken as a node takes one: the middleware's serialized buffer
# and Python's copy of it live at once, then both are freed; counting the page faults.
FAULTS = """
import resource, sys
from dart_interface.memory import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
image = b"x" * 921600
start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(200):
    serialized = image + b"y"
    taken = serialized + b"z"
    del taken, serialized
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start)
"""


def faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", FAULTS, mode], capture_output=True, text=True,
                         check=True)  # fmt: skip
    return int(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_images_are_reused_without_page_faults():
    default, kept = faults("default"), faults("keep")
    # Kept: only the first image's pages (~450 of 4 KiB for its two blocks) are ever faulted.
    assert kept < 1000, kept
    # glibc's default trims the two freed blocks off the heap's top and maps them afresh for
    # the next image (83,658 faults for the 200 when run alone; 7,999 in one full `make test`,
    # why fewer there is not known).
    assert default > 5 * kept, (default, kept)


def test_it_says_whether_glibc_took_the_settings():
    assert keep_freed_memory() is True
