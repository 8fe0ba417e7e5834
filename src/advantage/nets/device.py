"""Where networks run, and the process-wide torch settings every training run makes."""

from __future__ import annotations

import os

import torch

from advantage.core import ram
from advantage.errors import UsageError

LARGE_NETWORK = 1_000_000  # parameters; from here on a GPU beats the CPU's per-op overhead


MATMUL_PRECISIONS = ("highest", "high", "medium")
MAX_THREADS = 1024


def configure_torch(threads: int, matmul_precision: str = "highest") -> None:
    """CPU threads, float32 matmul precision, denormal floats flushed to zero, and freed
    memory kept for reuse (:func:`advantage.core.ram.keep_freed_memory`).

    ``matmul_precision`` is ``torch.set_float32_matmul_precision``'s: below "highest" the
    products inside a float32 matmul may be rounded to TF32 or bfloat16 (sums stay float32,
    and so do every tensor and every other op), where the hardware has a faster unit for
    them; elsewhere it is ignored. Set on every run, so one run's choice never leaks into
    the next in the same process.

    Adam's second moments of tiny gradients decay into the denormal range, where every CPU
    op on them runs tens of times slower. Results stay exact and deterministic; nothing a
    policy computes depends on values below 1e-38.
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or not 0 <= threads <= MAX_THREADS:
        raise UsageError(
            f"torch_threads must be a whole number from 0 (one per core) to {MAX_THREADS}, got {threads!r}"
        )
    threads = threads or len(os.sched_getaffinity(0))
    if matmul_precision not in MATMUL_PRECISIONS:
        raise UsageError(
            f"matmul_precision must be one of {', '.join(MATMUL_PRECISIONS)}, got '{matmul_precision}'"
        )
    torch.set_num_threads(threads)
    torch.set_float32_matmul_precision(matmul_precision)
    torch.set_flush_denormal(True)
    ram.keep_freed_memory()


def resolve_device(name: str, network: torch.nn.Module) -> torch.device:
    """``auto`` → CUDA only for networks that gain from it (convolutions, recurrences, or more
    than ``LARGE_NETWORK`` parameters), the CPU for small MLPs; else the named device."""
    if name == "auto":
        heavy = any(isinstance(m, torch.nn.Conv2d | torch.nn.RNNBase) for m in network.modules())
        large = sum(p.numel() for p in network.parameters()) >= LARGE_NETWORK
        use_cuda = torch.cuda.is_available() and (heavy or large)
        return torch.device("cuda" if use_cuda else "cpu")
    index = name.partition(":")[2]
    if name not in ("cpu", "cuda") and not (name.startswith("cuda:") and index.isdigit()):
        raise UsageError(f"device must be auto, cpu, cuda or cuda:N, got '{name}'")
    if name.startswith("cuda"):
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise UsageError(
                f"--device {name} was asked for but torch sees no CUDA device; use --device cpu or auto"
            )
        if index and int(index) >= count:
            raise UsageError(
                f"--device {name}: torch sees {count} CUDA device(s), cuda:0 to cuda:{count - 1}"
            )
    return torch.device(name)
