"""What logging one training iteration's scalars to TensorBoard costs: rap's ScalarWriter against tensorboardX's
SummaryWriter.

A training iteration logs every numeric metrics.csv column (about 60 for RAP-3) at its env steps. Measured, per
iteration, median of `--repeats` runs of `--iterations` iterations each:

1. `rap.util.tensorboard.ScalarWriter.add_scalars`: one Event holding every scalar, through tensorboardX's
   synchronous `EventsWriter` (what `rap train` does), with and without a `flush()` (which fsyncs) each iteration;
2. tensorboardX's `SummaryWriter.add_scalar` once per tag (its documented use), which queues each scalar to a
   background thread, with and without `flush()`.

    python benchmarks/tensorboard_writer.py [--tags 60] [--iterations 300] [--repeats 3]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time

from tensorboardX import SummaryWriter

from rap.util.tensorboard import ScalarWriter


def ours(log_dir: str, tags: list[str], iterations: int, flush: bool) -> None:
    with ScalarWriter(log_dir) as writer:
        for step in range(iterations):
            writer.add_scalars(step, {tag: step * 0.5 for tag in tags})
            if flush:
                writer.flush()


def summary_writer(log_dir: str, tags: list[str], iterations: int, flush: bool) -> None:
    writer = SummaryWriter(log_dir)
    for step in range(iterations):
        for tag in tags:
            writer.add_scalar(tag, step * 0.5, step)
        if flush:
            writer.flush()
    writer.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tags", type=int, default=60)
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    tags = [f"metric_{i}" for i in range(args.tags)]
    print(f"{platform.processor() or platform.machine()}, {args.tags} scalars an iteration, {args.iterations} "
          f"iterations, median of {args.repeats}")
    for name, write in (("ScalarWriter", ours), ("tensorboardX SummaryWriter.add_scalar", summary_writer)):
        for flush in (False, True):
            times = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                write(tempfile.mkdtemp(prefix="rap-tb-bench-"), tags, args.iterations, flush)
                times.append((time.perf_counter() - start) / args.iterations)
            print(f"{name:<40} {'flush each iteration' if flush else 'no flush':<22} "
                  f"{1000 * statistics.median(times):7.3f} ms an iteration")


if __name__ == "__main__":
    main()
