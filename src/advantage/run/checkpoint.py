"""Checkpoints: one safetensors file of tensors plus JSON metadata, written atomically.

Nothing here unpickles, and nothing here runs code a file names: a checkpoint is data.
It holds named tensors (weights, optimizer moments, normalization statistics, the torch
generator state) and, in the safetensors header, a JSON document (config, counters,
schedules, Python/NumPy RNG states, environment state). A SHA-256 digest over both is
stored with them and checked on load, so a truncated, corrupt or damaged file is refused
with a clear message instead of being half-loaded. The digest guards against damage, not
against a forger (anyone can recompute it), so what a file holds is also bounded before it
is parsed (:data:`HEADER_LIMIT`, the tensor index, the metadata keys) and checked against a
schema before a run is built from it (:mod:`advantage.run.schema`). Writes go to a temporary
file that is fsynced and renamed over the old one: a kill at any moment leaves either the
old or the new checkpoint, never a mix.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

from advantage.errors import CheckpointError, one_line

FORMAT = "advantage-checkpoint"
VERSION = 1
HEADER_LIMIT = 64 << 20  # bytes of safetensors header: the JSON metadata, then the tensor index
INDEX_LIMIT = 1 << 20  # bytes of the header outside its strings: the tensors' names, shapes, offsets
MAX_CONTAINERS = 1 << 20  # JSON arrays and objects in the metadata (~60 bytes each once parsed)
MAX_VALUES = 4 << 20  # JSON items in the metadata (up to ~32 bytes each once parsed)
MAX_DIMS = 8
DTYPES = {"F64", "F32", "F16", "BF16", "I64", "I32", "I16", "I8", "U8", "BOOL"}
# One JSON string, possibly escaped: a loop over runs of plain characters (fast in re).
_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)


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
    """Read and verify a checkpoint; raises CheckpointError naming the problem and the fix.

    Checks, in order and before anything is parsed into large objects: the header's size, the
    size of its tensor index, its structure (only the two metadata keys the digest covers,
    tensors of known dtypes and at most :data:`MAX_DIMS` dimensions); then the tensors, the
    digest over tensors and metadata, the metadata's count of lists and values (which bounds
    what parsing it takes), the format and version, and that the metadata is an object.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}; pass a run folder or a .safetensors checkpoint file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"cannot read {path} ({exc.strerror or exc})") from None
    fix = "restore it from a copy, or resume from another checkpoint of the run"
    meta_json, header_digest = _check_header(data, path, fix)
    try:
        tensors = load_tensors(data)
    except Exception as exc:  # safetensors raises its own error types for every malformation
        raise CheckpointError(f"checkpoint {path} is truncated or corrupt ({one_line(exc)}); {fix}") from None
    if header_digest != _digest(tensors, meta_json):
        raise CheckpointError(f"checkpoint {path} fails its integrity check (modified or damaged); {fix}")
    skeleton = _JSON_STRING.sub('""', meta_json)  # parsed, its lists and numbers take ~10-30x their text
    containers, values = skeleton.count("[") + skeleton.count("{"), skeleton.count(",")
    if containers > MAX_CONTAINERS or values > MAX_VALUES:
        raise CheckpointError(
            f"checkpoint {path} has metadata of {containers:,} lists and {values:,} values, more than an "
            f"advantage checkpoint may have ({MAX_CONTAINERS:,} and {MAX_VALUES:,}); {fix}"
        )
    del skeleton
    meta = _json_object(meta_json, f"the metadata of checkpoint {path}", fix)
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format {one_line(str(meta.get('format')), 40)} "
            f"v{one_line(str(meta.get('version')), 20)}; this advantage reads {FORMAT} v{VERSION}"
        )
    return tensors, meta


def _json_object(text: str, what: str, fix: str) -> dict[str, Any]:
    """``text`` parsed; CheckpointError unless it is a JSON object (nesting too deep included)."""
    try:
        value = json.loads(text)
    except (ValueError, RecursionError):
        raise CheckpointError(f"{what} is not valid JSON; {fix}") from None
    if not isinstance(value, dict):
        raise CheckpointError(f"{what} is not a JSON object; {fix}")
    return value


def _check_header(data: bytes, path: Path, fix: str) -> tuple[str, str]:
    """The header's bounds and structure; returns the JSON metadata string and the digest."""
    corrupt = f"checkpoint {path} is truncated or corrupt"
    if len(data) < 8:
        raise CheckpointError(f"{corrupt} (only {len(data)} bytes); {fix}")
    n = int.from_bytes(data[:8], "little")
    if n > HEADER_LIMIT:
        raise CheckpointError(
            f"{corrupt}: its header claims {n:,} bytes, more than the {HEADER_LIMIT:,} an advantage "
            f"checkpoint may have; {fix}"
        )
    if 8 + n > len(data):
        raise CheckpointError(f"{corrupt} (its header runs past the end of the file); {fix}")
    try:
        text = data[8 : 8 + n].decode("utf-8")
    except UnicodeDecodeError:
        raise CheckpointError(f"{corrupt} (its header is not UTF-8 text); {fix}") from None
    index = len(_JSON_STRING.sub('""', text))
    if index > INDEX_LIMIT:
        raise CheckpointError(
            f"{corrupt}: its tensor index takes {index:,} bytes, more than the {INDEX_LIMIT:,} an advantage "
            f"checkpoint may have; {fix}"
        )
    header = _json_object(text, f"the header of checkpoint {path}", fix)
    metadata = header.pop("__metadata__", None)
    if not isinstance(metadata, dict) or "advantage" not in metadata:
        raise CheckpointError(f"{path} is a safetensors file but not an advantage checkpoint")
    if set(metadata) != {"advantage", "sha256"} or not all(isinstance(v, str) for v in metadata.values()):
        extra = sorted(set(metadata) - {"advantage", "sha256"})
        raise CheckpointError(
            f"checkpoint {path} has metadata its digest does not cover ({', '.join(map(repr, extra))[:200]}) "
            f"or a malformed digest; {fix}"
        )
    for name, entry in header.items():
        ok = (
            isinstance(entry, dict)
            and set(entry) == {"dtype", "shape", "data_offsets"}
            and entry["dtype"] in DTYPES
            and isinstance(entry["shape"], list)
            and len(entry["shape"]) <= MAX_DIMS
            and all(type(d) is int and d >= 0 for d in entry["shape"])
        )
        if not ok:
            raise CheckpointError(
                f"checkpoint {path} describes tensor '{one_line(name, 60)}' in a way advantage never "
                f"writes (a dtype of {sorted(DTYPES)}, at most {MAX_DIMS} dimensions); {fix}"
            )
    return metadata["advantage"], metadata["sha256"]


def load_weights(module: torch.nn.Module, tensors: dict[str, torch.Tensor], prefix: str) -> None:
    """Copy the ``prefix.*`` tensors of a checkpoint into ``module``'s parameters; CheckpointError
    unless each one is there with the parameter's own shape and dtype (nothing is cast)."""
    own = {k[len(prefix) + 1 :]: v for k, v in tensors.items() if k.startswith(prefix + ".")}
    with torch.no_grad():
        for name, param in module.state_dict().items():
            saved = own.get(name)
            if saved is None or saved.shape != param.shape or saved.dtype != param.dtype:
                raise CheckpointError(
                    f"checkpoint does not match this network at '{prefix}.{name}'; "
                    "load it with the config it was trained with"
                )
            param.copy_(saved)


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


def seed_global_rngs(seed: int) -> None:
    """Seed Python's, NumPy's and torch's global generators from the run's seed, before its envs
    are made: a user env that draws from ``random`` or ``np.random`` repeats with the seed too."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def restore_rng(generator: torch.Generator, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    generator.set_state(tensors["rng.generator"])
    torch.set_rng_state(tensors["rng.torch_global"])
    version, state, gauss = meta["python"]
    random.setstate((version, tuple(state), gauss))
    name, keys, pos, has_gauss, cached = meta["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
