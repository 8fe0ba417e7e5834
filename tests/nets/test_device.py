"""The process-wide settings of a training run: the CPU threads and the float32 matmul
precision, checked and set on every run; the malloc setting that lets an update reuse the memory
the last one freed (glibc), seen in a fresh interpreter with and without it."""

import os
import platform
import subprocess
import sys

import pytest

HEAP = """
import ctypes, sys
import advantage.core.ram as ram

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
        "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
if sys.argv[1] == "keep":
    ram.keep_freed_memory()
block = 1 << 20  # a 256-wide layer's activations for 1,024 rows
mapped = libc.mallinfo2().hblks
first = libc.malloc(block)
print(libc.mallinfo2().hblks - mapped)  # 1: a block of its own from mmap, 0: on the heap
arena = libc.mallinfo2().arena
libc.free(first)
print(arena - libc.mallinfo2().arena)  # bytes the free handed back to the kernel
second = libc.malloc(block)
print(int(second == first))  # the next step's block is the last one's memory
"""


def heap(mode: str) -> list[int]:
    """(blocks mapped for a fresh 1 MiB allocation, heap bytes its free trimmed, whether the next
    one reuses it) in a fresh interpreter, with glibc's own settings or with keep_freed_memory."""
    command = [sys.executable, "-c", HEAP, mode]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=120, check=True)
    return [int(line) for line in proc.stdout.split()[-3:]]


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="the setting is glibc's mallopt")
def test_freed_memory_stays_on_the_heap_for_the_next_update():
    """An update's large tensors come back from the heap the last update freed them to, instead of
    fresh zeroed pages from mmap (a few hundred page faults per SAC update, a cold cache)."""
    assert heap("default")[0] == 1  # glibc maps a fresh block of this size on its own...
    assert heap("keep") == [0, 0, 1]  # ... with the setting it stays on the heap, untrimmed, reused


def test_threads_and_matmul_precision_are_set_on_every_run_and_checked():
    import torch

    from advantage.algos import sac
    from advantage.core.parts import configure
    from advantage.errors import UsageError
    from advantage.nets.device import configure_torch

    cfg = configure(
        sac.SACConfig, total_steps=300, buffer_size=1000, torch_threads=2, matmul_precision="medium"
    )
    try:
        sac.build(cfg).envs.close()
        assert torch.get_num_threads() == 2 and torch.get_float32_matmul_precision() == "medium"
    finally:
        configure_torch(1)  # the next run's defaults: one thread, IEEE float32
    assert torch.get_num_threads() == 1 and torch.get_float32_matmul_precision() == "highest"
    with pytest.raises(UsageError, match="matmul_precision must be one of highest, high, medium"):
        sac.build(configure(sac.SACConfig, matmul_precision="bf16"))
    for threads in (-1, 1.5, True, 1025):
        with pytest.raises(
            UsageError, match=r"torch_threads must be a whole number from 0 \(one per core\) to 1024"
        ):
            configure_torch(threads)
    configure_torch(0)  # one thread per core this process may run on
    assert torch.get_num_threads() == len(os.sched_getaffinity(0))
