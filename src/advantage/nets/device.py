"""Where networks run, and the process-wide torch settings every training run makes."""

from __future__ import annotations

import torch

from advantage.errors import UsageError

LARGE_NETWORK = 1_000_000  # parameters; from here on a GPU beats the CPU's per-op overhead


def configure_torch(threads: int) -> None:
    """CPU threads, and flush denormal floats to zero.

    Adam's second moments of tiny gradients decay into the denormal range, where every CPU
    op on them runs tens of times slower. Results stay exact and deterministic; nothing a
    policy computes depends on values below 1e-38.
    """
    torch.set_num_threads(threads)
    torch.set_flush_denormal(True)


def resolve_device(name: str, num_params: int) -> torch.device:
    """``auto`` → CUDA only for networks large enough to gain from it; else the named device."""
    if name == "auto":
        use_cuda = torch.cuda.is_available() and num_params >= LARGE_NETWORK
        return torch.device("cuda" if use_cuda else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise UsageError(
            "--device cuda was asked for but torch sees no CUDA device; use --device cpu or auto"
        )
    if name not in ("cpu", "cuda") and not name.startswith("cuda:"):
        raise UsageError(f"device must be auto, cpu or cuda, got '{name}'")
    return torch.device(name)
