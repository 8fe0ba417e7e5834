import math
import struct
from pathlib import Path

import numpy as np
import pytest

from advantage.run.tensorboard import EventWriter, crc32c


def _load(folder: Path):
    accumulator_module = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    accumulator = accumulator_module.EventAccumulator(str(folder), size_guidance={"scalars": 0})
    accumulator.Reload()
    return accumulator


def test_crc32c_known_answers():
    assert crc32c(b"123456789") == 0xE3069283
    assert crc32c(b"") == 0


def test_scalars_round_trip(tmp_path):
    written = {
        0: {"loss": 1.5, "reward": -3},
        1: {"loss": np.float32(0.25), "reward": np.int64(7), "skipped": None},
        5: {"loss": 1e-3, "reward": 123456.789},
    }
    with EventWriter(tmp_path) as writer:
        for step, scalars in written.items():
            writer.add_scalars(step, scalars)
    accumulator = _load(tmp_path)

    assert sorted(accumulator.Tags()["scalars"]) == ["loss", "reward"]
    for tag in ("loss", "reward"):
        events = accumulator.Scalars(tag)
        assert [e.step for e in events] == list(written)
        expected = [float(s[tag]) for s in written.values()]
        assert [e.value for e in events] == pytest.approx(expected, rel=1e-6)


def test_records_match_reference_protobuf(tmp_path):
    event_pb2 = pytest.importorskip("tensorboard.compat.proto.event_pb2")
    summary_pb2 = pytest.importorskip("tensorboard.compat.proto.summary_pb2")
    with EventWriter(tmp_path) as writer:
        writer.add_scalars(-2, {"a": 0.5, "b/c": 3}, wall_time=12.5)
    data = Path(writer.path).read_bytes()
    (length,) = struct.unpack("<Q", data[:8])
    data = data[8 + 4 + length + 4 :]  # skip the file-version record
    (length,) = struct.unpack("<Q", data[:8])

    summary = summary_pb2.Summary(
        value=[
            summary_pb2.Summary.Value(tag="a", simple_value=0.5),
            summary_pb2.Summary.Value(tag="b/c", simple_value=3.0),
        ]
    )
    expected = event_pb2.Event(wall_time=12.5, step=-2, summary=summary)
    assert data[12 : 12 + length] == expected.SerializeToString()


def test_nan_and_float32_overflow(tmp_path):
    with EventWriter(tmp_path) as writer:
        writer.add_scalars(3, {"nan": math.nan, "big": -1e300})
    accumulator = _load(tmp_path)
    assert math.isnan(accumulator.Scalars("nan")[0].value)
    assert accumulator.Scalars("big")[0].value == -math.inf


def test_truncated_tail_keeps_earlier_events(tmp_path):
    with EventWriter(tmp_path) as writer:
        for step in range(3):
            writer.add_scalars(step, {"x": float(step)})
    path = Path(writer.path)
    path.write_bytes(path.read_bytes()[:-10])  # cut inside the last record's data

    events = _load(tmp_path).Scalars("x")
    assert [(e.step, e.value) for e in events] == [(0, 0.0), (1, 1.0)]


def test_wall_time_round_trips(tmp_path):
    with EventWriter(tmp_path) as writer:
        writer.add_scalars(1, {"x": 1.0}, wall_time=1234567890.125)
        writer.add_scalars(2, {"x": 2.0}, wall_time=1700000000.5)
    events = _load(tmp_path).Scalars("x")
    assert [e.wall_time for e in events] == [1234567890.125, 1700000000.5]
