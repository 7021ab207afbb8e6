"""rap.util.tensorboard: CRC-32C matches its published vectors, records are framed byte-for-byte as TFRecord, scalars
round-trip through read_scalars, corruption is caught, and TensorBoard itself reads the files."""

import math
import os
import re
import socket
import struct

import pytest

from rap.util.tensorboard import ScalarWriter, crc32c, masked_crc32c, read_scalars

# An Event encoded by hand from event.proto / summary.proto:
# wall_time=1.5 (field 1, fixed64), step=3 (field 2, varint),
# summary (field 5) { value (field 1) { tag (field 1) = "loss", simple_value (field 2, fixed32) = 0.5 } }.
HAND_EVENT = bytes.fromhex("09" "000000000000f83f" "1003" "2a0d" "0a0b" "0a046c6f7373" "15" "0000003f")
# That Event framed by TensorBoard's own RecordWriter (tensorboard.summary.writer.record_writer), an implementation
# independent of ours: length 26, masked CRC of the length, the data, masked CRC of the data.
HAND_RECORD = bytes.fromhex("1a00000000000000" "129bd82d") + HAND_EVENT + bytes.fromhex("80655ee3")


def _records(path):
    """The data of each TFRecord in `path`, split by the length fields alone (no CRC checks)."""
    content = open(path, "rb").read()
    records, offset = [], 0
    while offset < len(content):
        (length,) = struct.unpack("<Q", content[offset:offset + 8])
        records.append(content[offset:offset + 12 + length + 4])
        offset += 12 + length + 4
    assert offset == len(content)
    return records


def test_crc32c_matches_the_published_test_vectors():
    assert crc32c(b"123456789") == 0xE3069283  # the standard check value
    assert crc32c(b"") == 0
    # RFC 3720 (iSCSI) appendix B.4
    assert crc32c(bytes(32)) == 0x8A9136AA
    assert crc32c(b"\xff" * 32) == 0x62A8AB43
    assert crc32c(bytes(range(32))) == 0x46DD794E
    assert crc32c(bytes(range(31, -1, -1))) == 0x113FDB5C


def test_masked_crc_rotates_right_by_15_and_adds_the_constant():
    crc = 0xE3069283
    rotated = ((crc >> 15) | (crc << 17)) & 0xFFFFFFFF
    assert masked_crc32c(b"123456789") == (rotated + 0xA282EAD8) & 0xFFFFFFFF
    assert masked_crc32c(b"123456789") != crc


def test_a_scalar_is_framed_exactly_as_a_hand_written_record(tmp_path):
    with ScalarWriter(tmp_path) as writer:
        writer.add_scalar("loss", 0.5, 3, wall_time=1.5)
    records = _records(writer.path)
    assert len(records) == 2
    assert records[1] == HAND_RECORD
    # the framing fields, taken apart
    record = records[1]
    assert struct.unpack("<Q", record[:8])[0] == len(HAND_EVENT)
    assert struct.unpack("<I", record[8:12])[0] == masked_crc32c(record[:8])
    assert record[12:-4] == HAND_EVENT
    assert struct.unpack("<I", record[-4:])[0] == masked_crc32c(HAND_EVENT)


def test_the_file_is_named_for_tensorboard_and_starts_with_the_file_version(tmp_path):
    log_dir = tmp_path / "a" / "b"  # parents are created
    writer = ScalarWriter(log_dir)
    writer.close()
    writer.close()  # closing twice is harmless
    name = os.path.basename(writer.path)
    assert os.path.dirname(writer.path) == str(log_dir)
    assert re.fullmatch(rf"events\.out\.tfevents\.\d+\.{re.escape(socket.gethostname())}\.{os.getpid()}\.rap",
                        name), name
    (first,) = _records(writer.path)
    data = first[12:-4]
    assert data[0] == 0x09  # field 1, wire type 1: wall_time
    (wall_time,) = struct.unpack("<d", data[1:9])
    assert abs(wall_time - os.path.getmtime(writer.path)) < 60
    assert data[9:] == b"\x1a\x0d" + b"brain.Event:2"  # field 3, length-delimited: file_version, and no step
    assert read_scalars(writer.path) == []


def test_scalars_round_trip_to_float32_precision_and_non_finite_values_are_skipped(tmp_path):
    with ScalarWriter(tmp_path) as writer:
        for step in range(4):
            writer.add_scalars(step * 1000, {"loss": 1.0 / (step + 1), "reward": -2.5 * step + 0.1})
        writer.add_scalars(5000, {"loss": math.nan, "reward": math.inf, "other": -math.inf, "big": 1e300,
                                  "ok": 7.25})
        writer.add_scalars(6000, {"loss": math.nan})  # nothing finite: no record at all
        writer.add_scalar("big_step", 3.0, 2**40 + 1)
        writer.add_scalar("negative_step", 4.0, -7)
        writer.add_scalar("zero", 0.0, 0)
    scalars = read_scalars(tmp_path)
    expected = [(step * 1000, tag, value) for step in range(4)
                for tag, value in (("loss", 1.0 / (step + 1)), ("reward", -2.5 * step + 0.1))]
    expected += [(5000, "ok", 7.25), (2**40 + 1, "big_step", 3.0), (-7, "negative_step", 4.0), (0, "zero", 0.0)]
    assert [(step, tag) for step, tag, _ in scalars] == [(step, tag) for step, tag, _ in expected]
    for (_, tag, got), (_, _, want) in zip(scalars, expected):
        assert got == struct.unpack("<f", struct.pack("<f", want))[0], tag  # exactly the float32 rounding
        assert got == pytest.approx(want, rel=1e-7, abs=1e-7)
    # one record per add_scalars call, plus the file_version record; the all-NaN call wrote nothing
    assert len(_records(writer.path)) == 1 + 4 + 1 + 3


def test_each_add_reaches_the_file_before_close(tmp_path):
    writer = ScalarWriter(tmp_path)
    writer.add_scalar("loss", 2.0, 1)
    assert read_scalars(writer.path) == [(1, "loss", 2.0)]  # as a killed run would leave it
    writer.add_scalars(2, {"loss": 3.0})
    assert read_scalars(writer.path) == [(1, "loss", 2.0), (2, "loss", 3.0)]
    writer.close()
    with pytest.raises(ValueError):
        writer.add_scalar("loss", 4.0, 3)


def test_two_writers_in_one_folder_get_separate_files(tmp_path):
    with ScalarWriter(tmp_path) as first, ScalarWriter(tmp_path) as second:
        first.add_scalar("a", 1.0, 1)
        second.add_scalar("b", 2.0, 2)
    assert first.path != second.path
    assert all("tfevents" in name for name in os.listdir(tmp_path))
    assert sorted(read_scalars(tmp_path)) == [(1, "a", 1.0), (2, "b", 2.0)]
    assert read_scalars(first.path) == [(1, "a", 1.0)]


def test_a_folder_without_event_files_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_scalars(tmp_path)


@pytest.mark.parametrize("where", ["length", "length_crc", "data", "data_crc"])
def test_a_corrupted_byte_makes_read_scalars_raise(tmp_path, where):
    with ScalarWriter(tmp_path) as writer:
        writer.add_scalar("loss", 0.5, 3, wall_time=1.5)
        writer.add_scalar("loss", 0.25, 4, wall_time=2.5)
    content = bytearray(open(writer.path, "rb").read())
    start = len(_records(writer.path)[0])  # corrupt the second record, the first scalar
    offset = start + {"length": 0, "length_crc": 9, "data": 12 + 20, "data_crc": 12 + len(HAND_EVENT) + 1}[where]
    content[offset] ^= 0x01
    open(writer.path, "wb").write(bytes(content))
    with pytest.raises(ValueError, match="CRC mismatch"):
        read_scalars(writer.path)


def test_a_truncated_file_makes_read_scalars_raise(tmp_path):
    with ScalarWriter(tmp_path) as writer:
        writer.add_scalar("loss", 0.5, 3)
    content = open(writer.path, "rb").read()
    open(writer.path, "wb").write(content[:-3])
    with pytest.raises(ValueError, match="truncated"):
        read_scalars(writer.path)


def test_tensorboard_reads_the_scalars(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    values = {"loss": [0.9, 0.5, 0.25], "episode_return_mean": [-120.5, 10.0, 333.125]}
    with ScalarWriter(tmp_path / "run") as writer:
        for i, step in enumerate((0, 4096, 8192)):
            writer.add_scalars(step, {tag: series[i] for tag, series in values.items()}, wall_time=1000.0 + i)
        writer.add_scalar("nan_only", math.nan, 9000)
    accumulator = EventAccumulator(str(tmp_path / "run"))
    accumulator.Reload()
    assert accumulator.file_version == 2.0
    assert sorted(accumulator.Tags()["scalars"]) == sorted(values)
    for tag, series in values.items():
        events = accumulator.Scalars(tag)
        assert [event.step for event in events] == [0, 4096, 8192]
        assert [event.wall_time for event in events] == [1000.0, 1001.0, 1002.0]
        assert [event.value for event in events] == pytest.approx(series, rel=1e-6)
