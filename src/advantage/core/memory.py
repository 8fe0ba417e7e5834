"""Memory checks before large allocations: a clear error instead of a crash or a swap storm.

Whatever a config sizes (replay buffers, rollouts, networks, the number of envs) is checked
against the memory the machine has free before it is allocated, so that a typo such as
``num_envs=1000000000`` is one line naming the field, not minutes of thrashing or the kernel's
OOM killer.
"""

from __future__ import annotations

import os

from advantage.errors import UsageError

HEADROOM = 0.9  # of the free memory one allocation may take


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
