"""The process-wide settings of a training run: the CPU threads and the float32 matmul
precision, checked and set on every run; SAC's updates reuse freed memory instead of faulting
in fresh pages (glibc), measured in a fresh interpreter with and without them."""

import os
import platform
import subprocess
import sys

import pytest

FAULTS_PER_UPDATE = """
import resource, sys
import advantage.core.ram as memory
if sys.argv[1] == "default":
    memory.keep_freed_memory = lambda: None  # glibc's own malloc settings
from advantage.algos import sac
from advantage.algos.offpolicy import act_and_store
learner = sac.build(sac.SACConfig(total_steps=300, learning_starts=300, buffer_size=1000, seed=0))
for _ in range(300):
    act_and_store(learner, None)
for _ in range(5):
    sac.update(learner)
for _ in range(3):  # three windows of 20 updates: page faults per update in each
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):
        sac.update(learner)
    print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 20)
"""


def faults_per_update(mode: str) -> list[float]:
    command = [sys.executable, "-c", FAULTS_PER_UPDATE, mode]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=120, check=True)
    return [float(line) for line in proc.stdout.split()[-3:]]


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="the setting is glibc's mallopt")
def test_updates_reuse_freed_memory_instead_of_faulting_in_pages():
    kept = faults_per_update("keep")
    # glibc's threshold settles at a point that varies from process to process (once in the
    # first window, leaving almost nothing to see): up to three fresh processes of it
    default: list[float] = []
    for _ in range(3):
        default += faults_per_update("default")
        if max(default) > 5 * max(min(kept), 1.0):
            break
    # The steady state with the setting: its best window (a one-off growth of the heap, first
    # touching its padding, may fall into one). glibc alone faults hundreds per update in the
    # first or second window, until its dynamic mmap threshold settles, and about 0 after that.
    assert min(kept) < 20, f"{kept} page faults per SAC update with freed memory kept"
    assert max(default) > 5 * max(min(kept), 1.0), (kept, default)


def test_threads_and_matmul_precision_are_set_on_every_run_and_checked():
    import torch

    from advantage.algos import sac
    from advantage.errors import UsageError
    from advantage.nets.device import configure_torch

    cfg = sac.SACConfig(total_steps=300, buffer_size=1000, torch_threads=2, matmul_precision="medium")
    try:
        sac.build(cfg).envs.close()
        assert torch.get_num_threads() == 2 and torch.get_float32_matmul_precision() == "medium"
    finally:
        configure_torch(1)  # the next run's defaults: one thread, IEEE float32
    assert torch.get_num_threads() == 1 and torch.get_float32_matmul_precision() == "highest"
    with pytest.raises(UsageError, match="matmul_precision must be one of highest, high, medium"):
        sac.build(sac.SACConfig(matmul_precision="bf16"))
    for threads in (-1, 1.5, True, 1025):
        with pytest.raises(
            UsageError, match=r"torch_threads must be a whole number from 0 \(one per core\) to 1024"
        ):
            configure_torch(threads)
    configure_torch(0)  # one thread per core this process may run on
    assert torch.get_num_threads() == len(os.sched_getaffinity(0))
