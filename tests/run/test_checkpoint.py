"""Checkpoint files: round trip, atomic replace, and refusal of damaged or foreign files."""

import json
import os

import pytest
import torch
from safetensors.torch import save_file

from advantage.run import checkpoint as ck
from advantage.run.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


def sample():
    tensors = {
        "agent.w": torch.randn(3, 4),
        "optim.steps": torch.tensor([7]),
        "rng.g": torch.ByteTensor([1, 2, 3]),
    }
    meta = {"algo": "ppo", "step": 123, "config": {"lr": 3e-4, "hidden": [64, 64]}, "big": 2**80}
    return tensors, meta


def test_round_trip(tmp_path):
    tensors, meta = sample()
    path = tmp_path / "c.safetensors"
    save_checkpoint(path, tensors, meta)
    loaded, loaded_meta = load_checkpoint(path)
    assert set(loaded) == set(tensors)
    for k in tensors:
        assert torch.equal(loaded[k], tensors[k]) and loaded[k].dtype == tensors[k].dtype
    assert {k: loaded_meta[k] for k in meta} == meta


def test_views_of_one_buffer_are_saved(tmp_path):
    flat = torch.arange(10.0)
    save_checkpoint(tmp_path / "c.safetensors", {"a": flat[:4], "b": flat[4:]}, {})
    loaded, _ = load_checkpoint(tmp_path / "c.safetensors")
    assert loaded["b"].tolist() == [4, 5, 6, 7, 8, 9]


@pytest.mark.parametrize("cut", [0, 5, 100, -1])
def test_truncated_file_is_refused(tmp_path, cut):
    path = tmp_path / "c.safetensors"
    save_checkpoint(path, *sample())
    data = path.read_bytes()
    path.write_bytes(data[:cut] if cut >= 0 else data[:-1])
    with pytest.raises(CheckpointError, match="truncated or corrupt|integrity"):
        load_checkpoint(path)


def test_flipped_tensor_byte_fails_the_integrity_check(tmp_path):
    path = tmp_path / "c.safetensors"
    save_checkpoint(path, *sample())
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="integrity"):
        load_checkpoint(path)


def test_edited_metadata_fails_the_integrity_check(tmp_path):
    path = tmp_path / "c.safetensors"
    save_checkpoint(path, *sample())
    data = path.read_bytes()
    tampered = data.replace(b'\\"step\\": 123', b'\\"step\\": 999')
    assert tampered != data
    path.write_bytes(tampered)
    with pytest.raises(CheckpointError, match="integrity"):
        load_checkpoint(path)


def test_foreign_safetensors_and_missing_files_are_refused(tmp_path):
    save_file({"x": torch.zeros(2)}, tmp_path / "other.safetensors")
    with pytest.raises(CheckpointError, match="not an advantage checkpoint"):
        load_checkpoint(tmp_path / "other.safetensors")
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.safetensors")
    (tmp_path / "pickle.pt").write_bytes(b"\x80\x04K\x01.")
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "pickle.pt")


def test_a_crash_during_save_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "c.safetensors"
    tensors, meta = sample()
    save_checkpoint(path, tensors, meta)

    def crash(*args, **kwargs):
        raise OSError("killed mid-save")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        save_checkpoint(path, {"agent.w": torch.zeros(1)}, {"step": 999})
    monkeypatch.undo()
    _, loaded_meta = load_checkpoint(path)
    assert loaded_meta["step"] == 123
    assert [p.name for p in tmp_path.iterdir()] == ["c.safetensors"]  # no temp file left


def test_load_path_never_unpickles():
    source = open(ck.__file__).read()
    assert "pickle" not in source.replace("unpickles", "").replace("Nothing here unpickles", "")
    assert "torch.load" not in source


def test_rng_state_round_trip():
    import random

    import numpy as np

    g = torch.Generator().manual_seed(3)
    tensors, meta = ck.rng_state(g)
    meta = json.loads(json.dumps(meta))
    expected = (torch.rand(3, generator=g), torch.rand(2), random.random(), np.random.rand())
    g2 = torch.Generator().manual_seed(0)
    ck.restore_rng(g2, tensors, meta)
    got = (torch.rand(3, generator=g2), torch.rand(2), random.random(), np.random.rand())
    assert torch.equal(expected[0], got[0]) and torch.equal(expected[1], got[1])
    assert expected[2:] == got[2:]


def _with_header(header: dict, body: bytes = b"") -> bytes:
    text = json.dumps(header).encode()
    return len(text).to_bytes(8, "little") + text + body


@pytest.mark.parametrize(
    ("header", "message"),
    [
        # a tensor index far larger than any checkpoint's: refused before it is parsed
        ({"__metadata__": {"advantage": "{}", "sha256": "0"}, "t": {"shape": [1] * 600_000}}, "tensor index"),
        ({"__metadata__": {"advantage": "{}", "sha256": "0", "more": "x"}}, "digest does not cover"),
        (
            {
                "__metadata__": {"advantage": "{}", "sha256": "0"},
                "t": {"dtype": "F32", "shape": [1] * 9, "data_offsets": [0, 4]},
            },
            "at most 8 dimensions",
        ),
        (
            {
                "__metadata__": {"advantage": "{}", "sha256": "0"},
                "t": {"dtype": "O", "shape": [1], "data_offsets": [0, 4]},
            },
            "a dtype of",
        ),
        ([1, 2], "not a JSON object"),
    ],
)
def test_headers_advantage_never_writes_are_refused_before_parsing(tmp_path, header, message):
    path = tmp_path / "c.safetensors"
    path.write_bytes(_with_header(header, b"\0" * 4))
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(path)


def test_a_header_past_the_limit_is_refused_without_reading_it(tmp_path):
    path = tmp_path / "c.safetensors"
    path.write_bytes((ck.HEADER_LIMIT + 1).to_bytes(8, "little") + b" " * 100)
    with pytest.raises(CheckpointError, match="header claims"):
        load_checkpoint(path)


def test_global_rngs_are_seeded_from_the_run_seed():
    import random

    import numpy as np

    ck.seed_global_rngs(7)
    first = (random.random(), np.random.rand(), torch.rand(1))
    ck.seed_global_rngs(7)
    assert first == (random.random(), np.random.rand(), torch.rand(1))
