"""rap.util.tensorboard: the files it writes (through tensorboardX) are read back by TensorBoard's own readers with
every value as written (to float32 precision), non-finite values left out, and a training run logs every numeric
metrics.csv column there."""

import math
import os
import re
import socket
import struct

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.backend.event_processing.event_file_loader import LegacyEventFileLoader

from rap.train.run import read_metrics, start_run
from rap.util.tensorboard import ScalarWriter
from test_train import tiny_config


def event_files(log_dir) -> list[str]:
    return sorted(os.path.join(log_dir, name) for name in os.listdir(log_dir) if "tfevents" in name)


def events(path) -> list:
    """Every Event of one file, as TensorBoard's loader parses it (no conversion of the summaries)."""
    return list(LegacyEventFileLoader(str(path)).Load())


def scalars(log_dir) -> list[tuple[int, str, float]]:
    """(step, tag, value) of every scalar in the folder's event files, in the order written."""
    return [(event.step, value.tag, value.simple_value) for path in event_files(log_dir) for event in events(path)
            for value in event.summary.value]


def float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def test_scalars_round_trip_to_float32_precision_and_non_finite_values_are_skipped(tmp_path):
    with ScalarWriter(tmp_path) as writer:
        for step in range(4):
            writer.add_scalars(step * 1000, {"loss": 1.0 / (step + 1), "reward": -2.5 * step + 0.1},
                               wall_time=100.0 + step)
        writer.add_scalars(5000, {"loss": math.nan, "reward": math.inf, "other": -math.inf, "big": 1e300,
                                  "ok": 7.25})
        writer.add_scalars(6000, {"loss": math.nan})  # nothing finite: no record at all
        writer.add_scalar("big_step", 3.0, 2**40 + 1)
        writer.add_scalar("negative_step", 4.0, -7)
        writer.add_scalar("zero", 0.0, 0)
    expected = [(step * 1000, tag, value) for step in range(4)
                for tag, value in (("loss", 1.0 / (step + 1)), ("reward", -2.5 * step + 0.1))]
    expected += [(5000, "ok", 7.25), (2**40 + 1, "big_step", 3.0), (-7, "negative_step", 4.0), (0, "zero", 0.0)]
    assert scalars(tmp_path) == [(step, tag, float32(value)) for step, tag, value in expected]
    (path,) = event_files(tmp_path)
    written = events(path)
    # the file_version record first, then one record per add_* call that had a finite value
    assert [event.file_version for event in written[:1]] == ["brain.Event:2"] and not written[0].summary.value
    assert len(written) == 1 + 4 + 1 + 3
    assert [event.wall_time for event in written[1:5]] == [100.0, 101.0, 102.0, 103.0]


def test_the_file_is_named_for_tensorboard_and_closing_twice_is_harmless(tmp_path):
    log_dir = tmp_path / "a" / "b"  # parents are created
    writer = ScalarWriter(log_dir)
    writer.add_scalar("loss", 1.0, 1)
    writer.close()
    writer.close()
    with pytest.raises(ValueError):
        writer.add_scalar("loss", 2.0, 2)
    (path,) = event_files(log_dir)
    pattern = rf"events\.out\.tfevents\.\d{{10}}\.{re.escape(socket.gethostname())}\.{os.getpid()}(\.\d+)?\.rap"
    assert re.fullmatch(pattern, os.path.basename(path)), path
    assert scalars(log_dir) == [(1, "loss", 1.0)]


def test_flush_puts_every_record_in_the_file_before_close(tmp_path):
    writer = ScalarWriter(tmp_path)
    writer.add_scalar("loss", 2.0, 1)
    writer.add_scalars(2, {"loss": 3.0})
    writer.flush()
    assert scalars(tmp_path) == [(1, "loss", 2.0), (2, "loss", 3.0)]  # as a run killed after a checkpoint leaves it
    writer.close()


def test_two_writers_in_one_folder_get_separate_files(tmp_path):
    with ScalarWriter(tmp_path) as first, ScalarWriter(tmp_path) as second:
        first.add_scalar("a", 1.0, 1)
        second.add_scalar("b", 2.0, 2)
    assert len(event_files(tmp_path)) == 2
    assert sorted(scalars(tmp_path)) == [(1, "a", 1.0), (2, "b", 2.0)]


def test_tensorboard_reads_the_scalars(tmp_path):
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
        events_of_tag = accumulator.Scalars(tag)
        assert [event.step for event in events_of_tag] == [0, 4096, 8192]
        assert [event.wall_time for event in events_of_tag] == [1000.0, 1001.0, 1002.0]
        assert [event.value for event in events_of_tag] == [float32(value) for value in series]


def test_a_training_run_logs_every_metrics_column_against_env_steps(tmp_path):
    run_dir = start_run(tiny_config(), tmp_path / "run", progress=False)
    logged = {(step, tag): value for step, tag, value in scalars(run_dir / "tensorboard")}
    expected = {(int(row["env_steps"]), tag): float32(value) for row in read_metrics(run_dir)
                for tag, value in row.items() if tag not in ("iteration", "env_steps") and math.isfinite(value)}
    assert logged == expected and len(expected) > 3 * 20
