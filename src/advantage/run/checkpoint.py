"""Checkpoints: one safetensors file of tensors plus JSON metadata, written atomically.

Nothing here unpickles. A checkpoint holds named tensors (weights, optimizer moments,
normalization statistics, the torch generator state) and, in the safetensors header,
a JSON document (config, counters, schedules, Python/NumPy RNG states, environment
state). A SHA-256 digest over both is stored with them and checked on load, so a
truncated, corrupt or edited file is refused with a clear message instead of being
half-loaded. Writes go to a temporary file that is fsynced and renamed over the old
one: a kill at any moment leaves either the old or the new checkpoint, never a mix.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

from advantage.errors import UsageError

FORMAT = "advantage-checkpoint"
VERSION = 1


class CheckpointError(UsageError):
    """A checkpoint that cannot be trusted or read."""


def _digest(tensors: dict[str, torch.Tensor], meta_json: str) -> str:
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name]
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
    h.update(meta_json.encode())
    return h.hexdigest()


def save_checkpoint(path: str | os.PathLike, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    """Write ``tensors`` and ``meta`` (JSON-serializable) to ``path`` atomically."""
    path = Path(path)
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in tensors.items()}
    meta_json = json.dumps({"format": FORMAT, "version": VERSION, **meta}, sort_keys=True)
    header = {"advantage": meta_json, "sha256": _digest(tensors, meta_json)}
    data = save_tensors(tensors, metadata=header)
    atomic_write_bytes(path, data)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write via temp file + fsync + rename, then fsync the folder so the rename is durable."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes 0600; a run folder is meant to be shared and read
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read and verify a checkpoint; raises CheckpointError naming the problem and the fix."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}; pass a run folder or a .safetensors checkpoint file")
    data = path.read_bytes()
    fix = "restore it from a copy, or resume from another checkpoint of the run"
    try:
        tensors = load_tensors(data)
        header = _read_header(data)
    except Exception as exc:  # safetensors raises its own error types for every malformation
        raise CheckpointError(f"checkpoint {path} is truncated or corrupt ({exc}); {fix}") from None
    meta_json = header.get("advantage")
    if meta_json is None:
        raise CheckpointError(f"{path} is a safetensors file but not an advantage checkpoint")
    if header.get("sha256") != _digest(tensors, meta_json):
        raise CheckpointError(f"checkpoint {path} fails its integrity check (modified or damaged); {fix}")
    meta = json.loads(meta_json)
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format {meta.get('format')} v{meta.get('version')}; "
            f"this advantage reads {FORMAT} v{VERSION}"
        )
    return tensors, meta


def _read_header(data: bytes) -> dict[str, str]:
    n = int.from_bytes(data[:8], "little")
    return json.loads(data[8 : 8 + n]).get("__metadata__", {})


def rng_state(generator: torch.Generator) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The state of every RNG a run draws from: the run's torch generator as a tensor,
    torch's, Python's and NumPy's global generators (user envs may use them) as JSON."""
    py_version, py_state, py_gauss = random.getstate()
    np_name, np_keys, np_pos, np_has_gauss, np_gauss = np.random.get_state()
    tensors = {"rng.generator": generator.get_state(), "rng.torch_global": torch.get_rng_state()}
    meta = {
        "python": [py_version, list(py_state), py_gauss],
        "numpy": [np_name, np_keys.tolist(), int(np_pos), int(np_has_gauss), float(np_gauss)],
    }
    return tensors, meta


def restore_rng(generator: torch.Generator, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    generator.set_state(tensors["rng.generator"])
    torch.set_rng_state(tensors["rng.torch_global"])
    version, state, gauss = meta["python"]
    random.setstate((version, tuple(state), gauss))
    name, keys, pos, has_gauss, cached = meta["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
