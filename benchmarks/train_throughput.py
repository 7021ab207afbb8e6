"""Training throughput, updates included, against the physics-only rate of the same batch, in one process.

1. Hopper, RAP with 3 adversaries, `fast` preset: env steps per second of whole training iterations
   (rollout with the agent and adversary policies, GAE, the agent's and the population's PPO updates), against
   `mujoco.rollout` stepping the same number of envs on the same threads (benchmarks/physics_baseline.py).
2. The wall time of n = 11 adversaries against n = 1 for the same number of steps: the population is a tensor
   axis, so RAP-11 should cost about what RAP-1 costs (DESIGN decision 2).

Runs are interleaved and the medians reported, so that load on a shared machine hits every variant alike.

    python benchmarks/train_throughput.py [--iterations 4] [--repeats 3] [--phases]

`--phases` also prints where an iteration's time goes for n = 1 and n = 11 (rollout, physics within it, update),
from the timing columns `Trainer.iterate` writes into metrics.csv.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch

from rap.train.config import make_config
from rap.train.loop import Trainer

from physics_baseline import time_rollout


def time_training(num_adversaries: int, iterations: int) -> tuple[float, float]:
    """(env steps per second, wall seconds) over `iterations` iterations after one warm-up iteration."""
    trainer = Trainer(make_config("hopper", num_adversaries=num_adversaries, preset="fast",
                                  total_steps=10**7, seed=0))
    trainer.iterate()  # warm-up: first-touch allocations, thread pools
    start = time.perf_counter()
    for _ in range(iterations):
        trainer.iterate()
    elapsed = time.perf_counter() - start
    trainer.sim.close()
    return iterations * trainer.config.samples_per_iteration / elapsed, elapsed


def phase_seconds(num_adversaries: int, iterations: int) -> dict[str, float]:
    """Mean rollout, physics, update and whole-iteration seconds over `iterations` iterations after a warm-up."""
    trainer = Trainer(make_config("hopper", num_adversaries=num_adversaries, preset="fast",
                                  total_steps=10**7, seed=0))
    trainer.iterate()
    rows = [trainer.iterate() for _ in range(iterations)]
    trainer.sim.close()
    phases = {name: float(np.mean([row[f"{name}_seconds"] for row in rows]))
              for name in ("rollout", "physics", "update")}
    phases["iteration"] = float(np.mean([trainer.config.samples_per_iteration / row["steps_per_second"]
                                         for row in rows]))
    return phases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--phases", action="store_true", help="also print the per-phase breakdown, n = 1 and 11")
    args = parser.parse_args()
    config = make_config("hopper", num_adversaries=3, preset="fast")
    print(f"# train_throughput: hopper, fast preset: {config.num_envs} envs x {config.rollout_len} steps = "
          f"{config.samples_per_iteration} samples/iteration, {config.agent.epochs} epochs x "
          f"minibatch {config.agent.minibatch_size}, {config.physics_threads} physics threads, "
          f"{config.torch_threads} torch thread(s) per learner; {args.iterations} iterations x {args.repeats} "
          f"interleaved repeats (medians); {platform.machine()}, torch {torch.__version__}")
    rates = {"rap3": [], "physics": []}
    walls = {1: [], 11: []}
    for _ in range(args.repeats):
        rates["rap3"].append(time_training(3, args.iterations)[0])
        rates["physics"].append(time_rollout("hopper", config.num_envs, config.physics_threads, 300))
        for n in (1, 11):
            walls[n].append(time_training(n, args.iterations)[1])
    rap3, physics = np.median(rates["rap3"]), np.median(rates["physics"])
    wall1, wall11 = np.median(walls[1]), np.median(walls[11])
    print(f"RAP-3 training: {rap3:,.0f} env steps/s; physics only (mujoco.rollout, same batch): {physics:,.0f}; "
          f"ratio {rap3 / physics:.2f}")
    print(f"wall time for {args.iterations} iterations: n=1 {wall1:.2f} s, n=11 {wall11:.2f} s; "
          f"ratio n=11/n=1 {wall11 / wall1:.2f}")
    if args.phases:
        for n in (1, 11):
            phases = phase_seconds(n, args.iterations)
            print(f"phases, n={n}: " + ", ".join(f"{name} {seconds:.3f} s" for name, seconds in phases.items()))


if __name__ == "__main__":
    main()
