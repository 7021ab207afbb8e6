"""A dependency-free TensorBoard scalar writer, and a reader for the files it writes.

`ScalarWriter` writes scalar curves (a tag, a step and a float per point) to a TensorBoard event file, so rap
needs neither torch.utils.tensorboard nor TensorFlow to log training. `pip install tensorboard` and then
`tensorboard --logdir runs/` shows them; `read_scalars` gives them back as a list without TensorBoard.

The file follows TensorBoard's event-file format. It is a sequence of TFRecords, each framed as

    uint64 length (little-endian) | uint32 masked CRC32C of those 8 bytes | data | uint32 masked CRC32C of data

where masked(crc) = ((crc >> 15) | (crc << 17)) + 0xa282ead8 (mod 2**32) and CRC32C is CRC-32 with the
Castagnoli polynomial. Each record's data is one serialized `Event` protobuf. Only these fields are used (field
numbers from tensorflow/core/util/event.proto and tensorflow/core/framework/summary.proto):

    Event          1 wall_time double | 2 step int64 | 3 file_version string | 5 summary Summary
    Summary        1 value repeated Summary.Value
    Summary.Value  1 tag string | 2 simple_value float

The first record of a file is an Event with only `wall_time` and `file_version = "brain.Event:2"`; every later
record is an Event with `wall_time`, `step` and a Summary holding one Value per scalar. The protobufs are so
small that they are encoded by hand here, which is what keeps the module free of protobuf and TensorFlow.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import time
from collections.abc import Iterator, Mapping

__all__ = ["ScalarWriter", "crc32c", "masked_crc32c", "read_scalars"]

FILE_VERSION = "brain.Event:2"

# Protobuf wire types (https://protobuf.dev/programming-guides/encoding/).
_VARINT, _FIXED64, _LENGTH_DELIMITED, _FIXED32 = 0, 1, 2, 5

_UINT32 = 0xFFFFFFFF
_UINT64 = 0xFFFFFFFFFFFFFFFF


# -------------------------------------------------------------------------------------------------- CRC-32C
def _crc32c_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82F63B78 if crc & 1 else 0)  # reflected Castagnoli polynomial
        table.append(crc)
    return tuple(table)


_CRC32C_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    """The CRC-32C (Castagnoli) checksum of the bytes `data`, as an unsigned 32-bit int."""
    crc = _UINT32
    table = _CRC32C_TABLE  # a local name: this loop runs once per byte of every record
    for byte in data:
        crc = table[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ _UINT32


def masked_crc32c(data: bytes) -> int:
    """The masked CRC-32C of the bytes `data`, as TFRecord framing stores it.

    TFRecord masks the CRC because a CRC computed over data that itself embeds CRCs is weak; rotating and adding
    a constant breaks that relation."""
    crc = crc32c(data)
    return ((((crc >> 15) | (crc << 17)) & _UINT32) + 0xA282EAD8) & _UINT32


def _frame(data: bytes) -> bytes:
    header = struct.pack("<Q", len(data))
    return header + struct.pack("<I", masked_crc32c(header)) + data + struct.pack("<I", masked_crc32c(data))


# -------------------------------------------------------------------------------------------------- encoding
def _varint(value: int) -> bytes:
    value &= _UINT64  # a negative int64 is sent as its 64-bit two's complement (ten bytes), as protobuf does
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _key(field: int, wire_type: int) -> bytes:
    return _varint((field << 3) | wire_type)


def _length_delimited(field: int, payload: bytes) -> bytes:
    return _key(field, _LENGTH_DELIMITED) + _varint(len(payload)) + payload


def _encode_event(wall_time: float, step: int | None = None, file_version: str | None = None,
                  summary: bytes | None = None) -> bytes:
    out = _key(1, _FIXED64) + struct.pack("<d", wall_time)
    if step is not None:
        out += _key(2, _VARINT) + _varint(step)
    if file_version is not None:
        out += _length_delimited(3, file_version.encode("utf-8"))
    if summary is not None:
        out += _length_delimited(5, summary)
    return out


def _encode_value(tag: str, value: float) -> bytes:
    return _length_delimited(1, tag.encode("utf-8")) + _key(2, _FIXED32) + struct.pack("<f", value)


def _as_float32(value: float) -> float | None:
    """`value` rounded to float32, or None where it is NaN, infinite, or too large for a float32 (TensorBoard
    would show that as infinity, which no chart scales to)."""
    value = float(value)
    if not math.isfinite(value):
        return None
    try:
        packed = struct.pack("<f", value)
    except OverflowError:
        return None
    return struct.unpack("<f", packed)[0]


# -------------------------------------------------------------------------------------------------- writer
class ScalarWriter:
    """Writes scalars to one new TensorBoard event file in a folder.

    `ScalarWriter(log_dir)` creates `log_dir` (and its parents) and opens
    `events.out.tfevents.<unix time>.<host>.<pid>.rap` in it; TensorBoard reads every file whose name contains
    `tfevents`, and shows each folder under `--logdir` as one run. Every `add_*` call writes one complete record
    and flushes it to the operating system, so scalars survive a killed process. Use it as a context manager, or
    call `close()`.
    """

    def __init__(self, log_dir: str | os.PathLike):
        self.log_dir = os.fspath(log_dir)
        os.makedirs(self.log_dir, exist_ok=True)
        stem = f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}.{os.getpid()}"
        # Two writers opened by one process in the same second would get the same name; "x" refuses to reuse a
        # file, so the second one takes a numbered name rather than appending to, or truncating, the first.
        attempt = 0
        while True:
            name = f"{stem}.rap" if attempt == 0 else f"{stem}.{attempt}.rap"
            self.path = os.path.join(self.log_dir, name)
            try:
                self._file = open(self.path, "xb")
                break
            except FileExistsError:
                attempt += 1
        self._write(_encode_event(time.time(), file_version=FILE_VERSION))

    def add_scalars(self, step: int, values: Mapping[str, float], wall_time: float | None = None) -> None:
        """Write one Event at int `step` holding every `tag: value` of `values` (values are anything `float()`
        takes). NaN, infinite, and values beyond float32's range are left out; if none is left, nothing is
        written. `wall_time` is seconds since the epoch, now by default.

        Unlike torch's `SummaryWriter.add_scalars`, this makes no sub-runs: each tag is its own curve in this
        file, exactly as `add_scalar` for each would make it, but in one record."""
        encoded = bytearray()
        for tag, value in values.items():
            if not isinstance(tag, str):
                raise TypeError(f"tag must be a str, not {type(tag).__name__}: {tag!r}")
            value = _as_float32(value)
            if value is not None:
                encoded += _length_delimited(1, _encode_value(tag, value))
        if not encoded:
            return
        self._write(_encode_event(time.time() if wall_time is None else float(wall_time),
                                  step=int(step), summary=bytes(encoded)))

    def add_scalar(self, tag: str, value: float, step: int, wall_time: float | None = None) -> None:
        """Write the float `value` under the str `tag` at int `step` (see `add_scalars`)."""
        self.add_scalars(step, {tag: value}, wall_time)

    def flush(self) -> None:
        """Hand everything written so far to the operating system (each `add_*` already does)."""
        self._file.flush()

    def close(self) -> None:
        """Flush and close the file; closing again does nothing, adding afterwards raises ValueError."""
        self._file.close()

    def __enter__(self) -> ScalarWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def _write(self, data: bytes) -> None:
        # One write() of the whole framed record: a kill leaves at most a torn last record, never a torn middle.
        self._file.write(_frame(data))
        # flush, not fsync: a killed process loses nothing the kernel already holds, and an fsync per scalar
        # would cost a disk round-trip each training iteration.
        self._file.flush()


# -------------------------------------------------------------------------------------------------- reader
def read_scalars(path_or_dir: str | os.PathLike) -> list[tuple[int, str, float]]:
    """The scalars in an event file, or in every `*tfevents*` file directly inside a folder (in name order), as
    `(step, tag, value)` tuples in the order written.

    Reads files from `ScalarWriter` and any other writer that stores `simple_value` scalars (torch's
    SummaryWriter does); other summaries (images, histograms, tensor-valued scalars) are skipped. Raises
    ValueError on a CRC mismatch, a truncated record or a malformed protobuf, and FileNotFoundError for a folder
    with no event files."""
    path = os.fspath(path_or_dir)
    if os.path.isdir(path):
        names = sorted(name for name in os.listdir(path)
                       if "tfevents" in name and os.path.isfile(os.path.join(path, name)))
        if not names:
            raise FileNotFoundError(f"no tfevents files in {path}")
        files = [os.path.join(path, name) for name in names]
    else:
        files = [path]
    scalars = []
    for file in files:
        with open(file, "rb") as handle:
            content = handle.read()
        for data in _records(content, file):
            scalars.extend(_scalars_of_event(data))
    return scalars


def _records(content: bytes, name: str) -> Iterator[bytes]:
    offset = 0
    while offset < len(content):
        if len(content) - offset < 12:
            raise ValueError(f"{name}: truncated record header at byte {offset}")
        header = content[offset:offset + 8]
        (length,) = struct.unpack("<Q", header)
        (header_crc,) = struct.unpack("<I", content[offset + 8:offset + 12])
        if header_crc != masked_crc32c(header):
            raise ValueError(f"{name}: length CRC mismatch in the record at byte {offset}")
        start, end = offset + 12, offset + 12 + length
        if end + 4 > len(content):
            raise ValueError(f"{name}: truncated record at byte {offset}")
        data = content[start:end]
        (data_crc,) = struct.unpack("<I", content[end:end + 4])
        if data_crc != masked_crc32c(data):
            raise ValueError(f"{name}: data CRC mismatch in the record at byte {offset}")
        yield data
        offset = end + 4


def _read_varint(buffer: bytes, offset: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if offset >= len(buffer) or shift > 63:
            raise ValueError("malformed protobuf: bad varint")
        byte = buffer[offset]
        offset += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value & _UINT64, offset


def _fields(buffer: bytes) -> Iterator[tuple[int, int, int | bytes]]:
    """(field number, wire type, value) for each field of a serialized message: an int for a varint, the raw
    bytes for the fixed-size and length-delimited types."""
    offset = 0
    while offset < len(buffer):
        key, offset = _read_varint(buffer, offset)
        field, wire_type = key >> 3, key & 7
        if wire_type == _VARINT:
            value, offset = _read_varint(buffer, offset)
        elif wire_type in (_FIXED64, _FIXED32, _LENGTH_DELIMITED):
            if wire_type == _LENGTH_DELIMITED:
                size, offset = _read_varint(buffer, offset)
            else:
                size = 8 if wire_type == _FIXED64 else 4
            if offset + size > len(buffer):
                raise ValueError("malformed protobuf: field runs past the end of its message")
            value, offset = buffer[offset:offset + size], offset + size
        else:  # groups (3, 4) are deprecated and appear in none of these messages
            raise ValueError(f"malformed protobuf: unsupported wire type {wire_type}")
        yield field, wire_type, value


def _scalars_of_event(data: bytes) -> list[tuple[int, str, float]]:
    step, summaries = 0, []  # proto3 leaves out a zero step, so absence means 0
    for field, wire_type, value in _fields(data):
        if field == 2 and wire_type == _VARINT:
            step = value - (1 << 64) if value >> 63 else value  # back from two's complement
        elif field == 5 and wire_type == _LENGTH_DELIMITED:
            summaries.append(value)  # fields may come in any order, so the step may still follow
    scalars = []
    for summary in summaries:
        for field, wire_type, value in _fields(summary):
            if field != 1 or wire_type != _LENGTH_DELIMITED:
                continue
            tag, simple_value = "", None
            for value_field, value_type, item in _fields(value):
                if value_field == 1 and value_type == _LENGTH_DELIMITED:
                    try:
                        tag = item.decode("utf-8")
                    except UnicodeDecodeError as error:
                        raise ValueError(f"malformed protobuf: tag is not UTF-8: {item!r}") from error
                elif value_field == 2 and value_type == _FIXED32:
                    (simple_value,) = struct.unpack("<f", item)
            if simple_value is not None:
                scalars.append((step, tag, simple_value))
    return scalars
