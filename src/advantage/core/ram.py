"""Memory: checks before large allocations (a clear error instead of a crash or a swap storm),
and the malloc setting that lets training reuse its freed memory.

Whatever a config sizes (replay buffers, rollouts, networks, the number of envs) is checked
against the memory the machine has free before it is allocated, so that a typo such as
``num_envs=1000000000`` is one line naming the field, not minutes of thrashing or the kernel's
OOM killer.
"""

from __future__ import annotations

import ctypes
import os
import sys

from advantage.errors import UsageError

HEADROOM = 0.9  # of the free memory one allocation may take

# glibc's mallopt parameters (malloc.h)
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
MMAP_THRESHOLD = 32 << 20  # glibc's largest; bigger blocks (a replay buffer) still get their own mapping
TRIM_THRESHOLD = 1 << 30
TOP_PAD = 64 << 20


def available_memory() -> int | None:
    """Bytes of memory the system can give without swapping (Linux MemAvailable), if known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def resident_memory() -> int | None:
    """Bytes of this process's memory in RAM (Linux), if known."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def require_memory(need: int, what: str, fix: str) -> None:
    """UsageError unless ``need`` bytes (for ``what``) fit in the free memory; ``fix`` says how."""
    free = available_memory()
    if free is not None and need > HEADROOM * free:
        raise UsageError(
            f"{what} needs {need / 2**30:,.1f} GiB but only {free / 2**30:.1f} GiB of memory is free; {fix}"
        )


def require_parameters(numbers: int, what: str, fix: str) -> None:
    """:func:`require_memory` for a network of ``numbers`` trained parameters: 16 bytes each
    (weights, their gradients and Adam's two moments, in float32)."""
    require_memory(16 * numbers, what, fix)


def keep_freed_memory() -> None:
    """Stop glibc's malloc from handing freed tensors back to the kernel (Linux/glibc only).

    A 256-wide layer's activations for a batch of 256 are 256 KiB per tower: by default glibc
    serves such blocks from their own ``mmap`` or trims them off the heap when freed, so the
    next step's tensors fault in fresh zeroed pages, a few hundred page faults per SAC update
    and a cold cache. Keeping blocks under 32 MiB on the heap, untrimmed, lets every step reuse
    the last one's memory (the effect jemalloc or tcmalloc give). The process keeps its peak
    heap, which for training is its working size anyway.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc (e.g. musl without mallopt)
        return
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)
    mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    mallopt(M_TOP_PAD, TOP_PAD)
