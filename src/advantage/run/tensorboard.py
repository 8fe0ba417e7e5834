"""Minimal, dependency-free writer for TensorBoard scalar event files.

An event file is a sequence of TFRecords: uint64 little-endian payload length, uint32
masked CRC-32C of those 8 bytes, the payload, uint32 masked CRC-32C of the payload.
Each payload is a serialized ``tensorflow.Event`` protobuf (encoded by hand here): the
first carries ``file_version="brain.Event:2"``, later ones a Summary of simple_values.

A resumed run starts a new file with a ``SessionLog`` START event at the first step it will
log again: TensorBoard then drops the points of earlier files from that step on (what the
interrupted session logged after its last checkpoint), so every step is shown once.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import time
from types import TracebackType
from typing import SupportsFloat


def _crc32c_entry(byte: int) -> int:
    for _ in range(8):
        byte = (byte >> 1) ^ 0x82F63B78 if byte & 1 else byte >> 1
    return byte


_CRC32C_TABLE = tuple(_crc32c_entry(i) for i in range(256))


def crc32c(data: bytes) -> int:
    """Return the CRC-32C (Castagnoli) checksum of ``data``."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc = _CRC32C_TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def masked_crc32c(data: bytes) -> int:
    """Return the TFRecord "masked" CRC-32C of ``data``."""
    crc = crc32c(data)
    return ((crc >> 15 | crc << 17) + 0xA282EAD8) & 0xFFFFFFFF


def _varint(value: int) -> bytes:
    value &= 0xFFFFFFFFFFFFFFFF  # negative int64s are 10-byte two's complement
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _length_delimited(field: int, payload: bytes) -> bytes:
    return _varint(field << 3 | 2) + _varint(len(payload)) + payload


def _float32(value: float) -> bytes:
    try:
        return struct.pack("<f", value)
    except OverflowError:  # finite but beyond float32 range
        return struct.pack("<f", math.copysign(math.inf, value))


def _event(wall_time: float, step: int, body: bytes) -> bytes:
    return b"\x09" + struct.pack("<d", wall_time) + b"\x10" + _varint(step) + body


def _stamp(folder: str | os.PathLike[str]) -> int:
    """The new event file's time in its name: now, or one second past the folder's newest file.
    TensorBoard reads a folder's event files in the order of their names, and a resumed run's
    file must come after the ones it continues, even within the second they were written in."""
    stamps = []
    for name in os.listdir(folder):
        parts = name.split(".")
        if name.startswith("events.out.tfevents.") and len(parts) > 3 and parts[3].isdigit():
            stamps.append(int(parts[3]))
    return max([int(time.time()), *(t + 1 for t in stamps)])


class EventWriter:
    """Appends TensorBoard scalar events to a new event file in an existing folder."""

    def __init__(self, folder: str | os.PathLike[str], purge_step: int | None = None) -> None:
        """Create the event file in ``folder`` and write the file-version event; with
        ``purge_step``, also the START event that hides earlier files' points from that step on."""
        host, pid = socket.gethostname(), os.getpid()
        name = f"events.out.tfevents.{_stamp(folder)}.{host}.{pid}.advantage"
        self.path = os.path.join(folder, name)
        self._file = open(self.path, "ab")
        self._write(_event(time.time(), 0, _length_delimited(3, b"brain.Event:2")))
        if purge_step is not None:  # SessionLog{status: START} (Event field 7)
            self._write(_event(time.time(), purge_step, _length_delimited(7, b"\x08\x01")))
        self.flush()

    def add_scalars(
        self, step: int, scalars: dict[str, SupportsFloat | None], wall_time: float | None = None
    ) -> None:
        """Write one event with every non-None value of ``scalars``, then flush."""
        values = (
            _length_delimited(1, tag.encode()) + b"\x15" + _float32(float(value))
            for tag, value in scalars.items()
            if value is not None
        )
        summary = b"".join(_length_delimited(1, value) for value in values)
        wall_time = time.time() if wall_time is None else wall_time
        self._write(_event(wall_time, int(step), _length_delimited(5, summary)))
        self.flush()

    def _write(self, data: bytes) -> None:
        header = struct.pack("<Q", len(data))
        header_crc = struct.pack("<I", masked_crc32c(header))
        self._file.write(header + header_crc + data + struct.pack("<I", masked_crc32c(data)))

    def flush(self) -> None:
        """Flush buffered records to the operating system."""
        self._file.flush()

    def close(self) -> None:
        """Flush and close the event file; later writes raise ``ValueError``."""
        self._file.close()

    def __enter__(self) -> EventWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
