"""A worker process keeps the memory of its freed image-sized arrays for the next ones.

A scene unit makes thousands of temporary arrays of one 640 × 480 image (2.4 MB as
float64; the noise model's jitter 4.9 MB, ...). glibc's malloc serves blocks above its
mmap threshold (128 KiB, raised on the fly to the largest block freed so far, at most
32 MiB) from fresh ``mmap`` pages and returns heap memory above its trim threshold
(twice that) to the system at ``free``: the next array of that size then faults its
pages in again (one page fault per 4 KiB page, system CPU time). Measured on the
domestic workload: the Kinect noise of one image 68 -> 46 ms and the depth conversion of
one render 7.0 -> 1.8 ms once the pages are reused.

``keep_freed_memory`` sets the two thresholds once per process (``mallopt``): blocks up
to ``MMAP_THRESHOLD_BYTES`` come from the heap, and up to ``TRIM_THRESHOLD_BYTES`` of
free memory at its top is kept. It changes where memory comes from, never what is
computed. The cost is at most ``TRIM_THRESHOLD_BYTES`` more resident memory after a unit
than before (a worker's peak is reached while the unit runs either way). Only glibc has
``mallopt`` with these parameters; elsewhere (macOS, musl) it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

MMAP_THRESHOLD_BYTES = 32 * 2**20  # glibc's own ceiling for its dynamic threshold (64-bit)
TRIM_THRESHOLD_BYTES = 64 * 2**20
_M_TRIM_THRESHOLD = -1  # glibc malloc.h
_M_MMAP_THRESHOLD = -3

_done: list[bool] = []


def keep_freed_memory() -> bool:
    """Set glibc's mmap and trim thresholds for this process (once; later calls do
    nothing). Returns whether they are set (False where there is no glibc ``mallopt``)."""
    if _done:
        return _done[0]
    ok = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            mallopt = libc.mallopt
            mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
            ok = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and \
                bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
        except (OSError, AttributeError):
            ok = False
    _done.append(ok)
    return ok
