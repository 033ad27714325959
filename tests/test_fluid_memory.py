"""Freed memory kept for reuse (``fluid.memory``): a large block freed and allocated again is not
faulted in again page by page, as each MUMPS factorisation's factors were (glibc only)."""

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCK = 64 * 2**20  # bytes: above glibc's largest mmap threshold (32 MiB)

PROBE = f"""
import ctypes, importlib.util, json, resource
spec = importlib.util.spec_from_file_location("memory", {str(ROOT / "fluid" / "memory.py")!r})
memory = importlib.util.module_from_spec(spec)
spec.loader.exec_module(memory)
kept = memory.keep_freed_memory()
libc = ctypes.CDLL(None)
libc.prctl(41, 1, 0, 0, 0)  # PR_SET_THP_DISABLE: 4 KiB pages, whatever the kernel's THP mode
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]

def touched_faults():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = libc.malloc({BLOCK})
    ctypes.memset(block, 1, {BLOCK})
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    libc.free(block)
    return faults

touched_faults()
print(json.dumps({{"kept": kept, "faults": touched_faults()}}))
"""


def _second_allocation(keep: str) -> dict:
    env = {
        k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != "GLIBC_TUNABLES"
    }
    env["SPARGE_KEEP_FREED_MEMORY"] = keep
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.splitlines()[-1])


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's allocator only")
def test_a_freed_block_is_reused_without_faulting_its_pages_again():
    pages = BLOCK // os.sysconf("SC_PAGE_SIZE")
    kept = _second_allocation("1")
    default = _second_allocation("0")
    assert kept["kept"] and not default["kept"]
    assert default["faults"] > 0.9 * pages  # glibc unmapped it: every page faulted again
    assert kept["faults"] < 0.05 * pages
