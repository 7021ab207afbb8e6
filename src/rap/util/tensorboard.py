"""TensorBoard scalars, written with tensorboardX.

`ScalarWriter` writes scalar curves (a tag, a step and a float per point) to a TensorBoard event file, so rap
needs neither torch.utils.tensorboard nor TensorFlow to log training. `pip install tensorboard` and then
`tensorboard --logdir runs/` shows them; every value is also a column of the run's `metrics.csv`, which is the
file to read them back from.

The event file's format (TFRecords of `Event` protobufs, with masked CRC-32C checksums) is tensorboardX's:
its `EventsWriter` frames and names the file, its protobuf classes encode each record. This module uses that
synchronous writer rather than tensorboardX's `SummaryWriter`, which hands every scalar to a background thread
through a multiprocessing queue and writes it out up to two minutes later: one `Event` holds all of an
iteration's scalars here, written when it is added (0.34 ms for 60 scalars on this machine, against 10.6 ms for
60 `SummaryWriter.add_scalar` calls, 7% of a fast-preset iteration; docs/research/speed-history.md).
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Mapping

__all__ = ["ScalarWriter"]

FLOAT32_MAX = 3.4028234663852886e38
_WRITERS = itertools.count()  # this process's writers, so that two in one folder never share a file name


def _as_float32(value: float) -> float | None:
    """`value` as a float, or None where it is NaN, infinite, or too large for a float32 (TensorBoard would show
    that as infinity, which no chart scales to)."""
    value = float(value)
    return value if math.isfinite(value) and abs(value) <= FLOAT32_MAX else None


class ScalarWriter:
    """Writes scalars to one new TensorBoard event file in a folder.

    `ScalarWriter(log_dir)` creates `log_dir` (and its parents) and opens
    `events.out.tfevents.<unix time>.<host>.<pid>[.<n>].rap` in it (n counts this process's earlier writers);
    TensorBoard reads every file whose name contains `tfevents`, and shows each folder under `--logdir` as one
    run. Each `add_*` call writes one complete record; `flush()` hands everything so far to the disk (the
    training loop calls it with each checkpoint, so the file holds at least what the checkpoint covers), and
    `close()` does too. Use it as a context manager, or call `close()`.
    """

    def __init__(self, log_dir: str | os.PathLike):
        # imported here: tensorboardX imports torch where it is installed, which only training should pay for
        from tensorboardX.event_file_writer import EventsWriter
        from tensorboardX.proto.event_pb2 import Event
        from tensorboardX.proto.summary_pb2 import Summary

        self._event, self._summary = Event, Summary
        self.log_dir = os.fspath(log_dir)
        os.makedirs(self.log_dir, exist_ok=True)
        serial = next(_WRITERS)
        suffix = f".{os.getpid()}{f'.{serial}' if serial else ''}.rap"
        self._writer = EventsWriter(os.path.join(self.log_dir, "events"), suffix)  # writes the file_version record
        self._closed = False

    def add_scalars(self, step: int, values: Mapping[str, float], wall_time: float | None = None) -> None:
        """Write one Event at int `step` holding every `tag: value` of `values` (values are anything `float()`
        takes). NaN, infinite, and values beyond float32's range are left out; if none is left, nothing is
        written. `wall_time` is seconds since the epoch, now by default.

        Unlike torch's `SummaryWriter.add_scalars`, this makes no sub-runs: each tag is its own curve in this
        file, exactly as `add_scalar` for each would make it, but in one record."""
        if self._closed:
            raise ValueError("ScalarWriter is closed")
        scalars = []
        for tag, value in values.items():
            if not isinstance(tag, str):
                raise TypeError(f"tag must be a str, not {type(tag).__name__}: {tag!r}")
            value = _as_float32(value)
            if value is not None:
                scalars.append(self._summary.Value(tag=tag, simple_value=value))
        if scalars:
            self._writer.write_event(self._event(wall_time=time.time() if wall_time is None else float(wall_time),
                                                 step=int(step), summary=self._summary(value=scalars)))

    def add_scalar(self, tag: str, value: float, step: int, wall_time: float | None = None) -> None:
        """Write the float `value` under the str `tag` at int `step` (see `add_scalars`)."""
        self.add_scalars(step, {tag: value}, wall_time)

    def flush(self) -> None:
        """Hand everything written so far to the disk (tensorboardX flushes and fsyncs)."""
        if not self._closed:
            self._writer.flush()

    def close(self) -> None:
        """Flush and close the file; closing again does nothing, adding afterwards raises ValueError."""
        if not self._closed:
            self._writer.close()
            self._closed = True

    def __enter__(self) -> ScalarWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
