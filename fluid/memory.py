"""Freed memory kept in the process for reuse (glibc's allocator), set once by the fluid.

Each MUMPS factorisation allocates its factors and workspace and frees them at the next (about
200 MB at 40k triangles with two fluids). glibc serves a block that large by ``mmap`` and gives
it back to the kernel when freed, so every factorisation faults its pages in again, one 4 KiB
page at a time, each zeroed by the kernel: on the two-fluid 40k-triangle step
(bench/freed_memory.py) 1.1 million page faults and 3.3-3.8 s of system time in a 15 s run on
one rank. With ``mmap`` off for the heap (``M_MMAP_MAX = 0``) and its top given back only
beyond 2 GiB (``M_TRIM_THRESHOLD``), freed blocks stay mapped and are reused: 0.14 million
faults, 0.6-0.9 s, the step 0.74 times as long, the peak resident size the same. The resident
size then stays at its peak instead of falling between factorisations, which is the price.

Set ``SPARGE_KEEP_FREED_MEMORY=0`` (or ``false``, ``no``, ``off``) to leave the allocator as it
is; glibc's own settings (``MALLOC_MMAP_MAX_``, ``MALLOC_TRIM_THRESHOLD_``, or ``glibc.malloc.``
tunables in ``GLIBC_TUNABLES``), when given, are left to rule. Other C libraries (musl, macOS)
are left alone.
"""

import ctypes
import functools
import os
import platform

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
M_MMAP_MAX = -4
_GLIBC_VARIABLES = ("MALLOC_MMAP_MAX_", "MALLOC_TRIM_THRESHOLD_")


@functools.cache
def keep_freed_memory() -> bool:
    """Keep freed memory for reuse (see the module's docstring), once per process; whether it
    is kept. Process-wide and local to each rank (no communication)."""
    return _set_glibc()


def _set_glibc() -> bool:
    """Set glibc's ``M_TRIM_THRESHOLD`` (2 GiB: the heap's top is given back only beyond it) and
    ``M_MMAP_MAX`` (0) unless told not to; whether both took."""
    if os.environ.get("SPARGE_KEEP_FREED_MEMORY", "1").lower() in ("0", "false", "no", "off"):
        return False
    if any(name in os.environ for name in _GLIBC_VARIABLES):
        return False
    if "glibc.malloc." in os.environ.get("GLIBC_TUNABLES", ""):
        return False
    if platform.libc_ver()[0] != "glibc":
        return False
    mallopt = ctypes.CDLL(None).mallopt  # the process's own glibc
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    trim = mallopt(M_TRIM_THRESHOLD, 2**31 - 1)
    mmap = mallopt(M_MMAP_MAX, 0)
    return trim == 1 and mmap == 1
