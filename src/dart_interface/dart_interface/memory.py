"""Keep freed memory in the process instead of handing it back to the kernel at once.

Every VGA image a node takes is two 0.9 MB blocks alive at once: the middleware's serialized
buffer and Python's copy of it. glibc maps the first block that large for itself, then raises
its mmap threshold to it and serves the next from the heap; but once both are freed, the
heap's free top (1.8 MB) exceeds glibc's trim threshold (twice the mmap threshold) and is handed
back to the kernel. The next image maps ~450 fresh pages, each a page fault the kernel zeroes
(on a virtual machine the host backs them again): 83,658 faults for 200 images
(tests/test_memory.py), 450 with the settings below.

Measured on this project's VM, 200 VGA images/s for 5-20 s (docs/results/throughput): a bare
raw subscriber spent 1.6-1.7 ms of CPU per image, 1.0 ms of it in the kernel, and 0.7
ms with these settings (glibc's MALLOC_ environment variables); the recorder 2.9-3.0 ms, and
2.4 ms with them; its peak RSS unchanged (142-149 MB).

`keep_freed_memory()` sets glibc's mmap threshold to its maximum (32 MiB: blocks below it come
from the heap and are reused) and stops the heap trimming below 256 MiB free at its top.
The recorder calls it once at start (its main); so does the benchmarks' bare subscriber, so
that the comparison stays one of the recorder's own work. Elsewhere than glibc it does nothing
and says so (False). Not applied to every node: during one full test run with it in every
node, two nodes' Fast DDS async writer threads spun at 100% CPU from start-up (the busy loop
of ros2/rmw_fastrtps#666, not reproduced since); whether the allocator setting made it more
likely is not known, so it stays where it was measured.
"""

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 2**20  # glibc's largest (DEFAULT_MMAP_THRESHOLD_MAX on 64-bit)
TRIM_THRESHOLD = 256 * 2**20


def keep_freed_memory() -> bool:
    """True when glibc took both settings."""
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )
