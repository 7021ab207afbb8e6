"""The population's update with packed rows against the lockstep layout, on batches a real RAP run collected.

`rap.ppo.ppo_update` trains a population's members R at a time (`rap.ppo.rows_per_step`, about half of P); the
lockstep layout it replaced is R = P, where step j holds every member's minibatch j and the rows of members that
have run out are padding. Both layouts give each member the same Adam steps in the same order (tests/test_ppo.py),
so this benchmark compares only their cost, in one process, on the same batches:

1. a Hopper RAP-n trainer (`fast` preset, seed 0) runs `--warmup` iterations, then `--batches` more, and the
   population's batch of each of those is kept (the member counts of one adversary per episode, REFERENCE 1);
2. each kept batch is updated with R = P, with the default R and with each R of `--rows`, interleaved,
   `--repeats` times (every call after a compiling one), one thread (`taskset -c 1` recommended);
3. printed per n: the member minibatch counts K_p seen, the share of slots that hold samples in each layout, and
   the median wall time per update in each; their ratio is the figure.

    python benchmarks/update_packing.py [--members 3 11] [--warmup 20] [--batches 8] [--repeats 5] [--rows 1 4 8]
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import time

import jax
import numpy as np

from rap.ppo import ppo_update, rows_per_step
from rap.train.config import make_config
from rap.train.loop import Trainer


def collect_batches(num_members: int, warmup: int, count: int):
    """The population learner of a RAP-n run (n = `num_members`; 0: the agent of a PPO run) and `count` of its
    update batches, after `warmup` iterations of training."""
    trainer = Trainer(make_config("hopper", num_adversaries=num_members, preset="fast", total_steps=10**9, seed=0,
                                  physics_threads=1))
    learner = trainer.adversaries if num_members else trainer.agent
    for _ in range(warmup):
        trainer.iterate()
    kept, update = [], learner.update

    def keep(batch):
        kept.append(batch)
        return update(batch)

    learner.update = keep
    for _ in range(count):
        trainer.iterate()
    trainer.close()
    return learner, kept


def slot_shares(batch, minibatch_size: int, num_members: int, num_rows: int) -> tuple[list[int], float]:
    """The batch's K_p and the share of the layout's R * S * M slots that hold a sample."""
    counts = np.bincount(np.asarray(batch.member_index), minlength=num_members)
    parts = [math.ceil(count / minibatch_size) for count in counts]
    steps = max(max(parts), math.ceil(sum(parts) / num_rows))
    return parts, counts.sum() / (num_rows * steps * minibatch_size)


def time_update(learner, batch, num_rows: int) -> float:
    start = time.perf_counter()
    state, diagnostics = ppo_update(learner.state, batch, jax.random.PRNGKey(0), learner.learning_rate,
                                    spec=learner.spec, hp=learner.hyperparams, num_rows=num_rows)
    jax.block_until_ready((state, diagnostics))
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--members", type=int, nargs="+", default=[3, 11])
    parser.add_argument("--warmup", type=int, default=20, help="training iterations before batches are kept")
    parser.add_argument("--batches", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rows", type=int, nargs="*", default=[], help="also time these R (at most P)")
    args = parser.parse_args()
    print(f"# update_packing: hopper RAP-n, fast preset, seed 0; population batches of iterations "
          f"{args.warmup + 1}-{args.warmup + args.batches}; {args.repeats} interleaved repeats per batch (medians); "
          f"{platform.processor() or platform.machine()}, jax {jax.__version__}")
    for num_members in args.members:
        learner, batches = collect_batches(num_members, args.warmup, args.batches)
        size = learner.hyperparams.minibatch_size
        packed_rows = rows_per_step(num_members)
        layouts = {"lockstep": num_members, "packed": packed_rows}
        layouts.update({f"R={rows}": rows for rows in args.rows if rows <= num_members and rows != packed_rows})
        times: dict[str, list[float]] = {name: [] for name in layouts}
        for rows in layouts.values():  # compile every layout
            time_update(learner, batches[0], rows)
        for batch in batches:
            for _ in range(args.repeats):
                for name, rows in layouts.items():
                    times[name].append(time_update(learner, batch, rows))
        parts = [slot_shares(batch, size, num_members, num_members)[0] for batch in batches]
        shares = {name: statistics.mean(slot_shares(batch, size, num_members, rows)[1] for batch in batches)
                  for name, rows in layouts.items()}
        medians = {name: statistics.median(values) for name, values in times.items()}
        print(f"\nn = {num_members}: K_p per member from {min(map(min, parts))} to {max(map(max, parts))}, "
              f"{min(map(sum, parts))}-{max(map(sum, parts))} minibatches an epoch")
        for name, rows in layouts.items():
            print(f"  {name:8s} R = {rows:2d}: {medians[name] * 1e3:7.1f} ms per update "
                  f"({medians[name] / medians['lockstep']:.2f} of lockstep), {shares[name]:.0%} of slots hold samples")
        print(f"  packed / lockstep: {medians['packed'] / medians['lockstep']:.2f}")


if __name__ == "__main__":
    main()
