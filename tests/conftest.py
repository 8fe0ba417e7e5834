import sys
from pathlib import Path

import pytest
import torch

# tests/envs/toy_envs.py is importable as `toy_envs` (also by the CLI in subprocesses: see cli tests).
TOY_ENVS = Path(__file__).parent / "envs"
sys.path.insert(0, str(TOY_ENVS))


@pytest.fixture(autouse=True)
def _float32_matmuls_after_each_test():
    """A run with ``matmul_precision`` below "highest" sets it process-wide; the tests after it
    compare against IEEE float32 (e.g. hand-written gradients against autograd)."""
    yield
    torch.set_float32_matmul_precision("highest")
