"""The generic backend (rap.sim.generic: N copies of a robot file's own Gymnasium env) against Gymnasium's own
vector envs of the same env, in one process: env steps per second of random actions.

Compared, for InvertedDoublePendulum-v5 declared by examples/robots/inverted-double-pendulum.toml:

1. `GenericBatch` of N copies (what `rap train --env FILE.toml` steps), with an adversary action added;
2. `gymnasium.vector.SyncVectorEnv` of N `gym.make` envs (the same envs, stepped in one process);
3. `gymnasium.vector.AsyncVectorEnv` of N envs (one worker process per env; on a 2-core machine they share 2).

Runs are interleaved over repeats and the medians reported.

    python benchmarks/generic_backend.py [--num-envs 16] [--steps 2000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import gymnasium as gym
import numpy as np

from rap.sim import make_batch

ROBOT_FILE = os.path.join(os.path.dirname(__file__), "..", "examples", "robots", "inverted-double-pendulum.toml")
ENV_ID = "InvertedDoublePendulum-v5"


def time_generic(num_envs: int, steps: int) -> float:
    batch = make_batch(ROBOT_FILE, num_envs, seed=0)
    batch.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, num_envs, batch.action_dim))
    start = time.perf_counter()
    for t in range(steps):
        batch.step(actions[t], 0.1 * actions[t])
    elapsed = time.perf_counter() - start
    batch.close()
    return steps * num_envs / elapsed


def time_vector(kind: str, num_envs: int, steps: int) -> float:
    factory = gym.vector.SyncVectorEnv if kind == "sync" else gym.vector.AsyncVectorEnv
    envs = factory([lambda: gym.make(ENV_ID) for _ in range(num_envs)])
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, num_envs, 1)).astype(np.float32)
    start = time.perf_counter()
    for t in range(steps):
        envs.step(actions[t])
    elapsed = time.perf_counter() - start
    envs.close()
    return steps * num_envs / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"# generic_backend: {ENV_ID}, {args.num_envs} envs x {args.steps} steps, {args.repeats} interleaved "
          f"repeats (medians); {platform.machine()}, {os.cpu_count()} cores, gymnasium {gym.__version__}")
    rates: dict[str, list[float]] = {"generic": [], "sync": [], "async": []}
    for _ in range(args.repeats):
        rates["generic"].append(time_generic(args.num_envs, args.steps))
        rates["sync"].append(time_vector("sync", args.num_envs, args.steps))
        rates["async"].append(time_vector("async", args.num_envs, args.steps))
    generic, sync, asynchronous = (float(np.median(rates[k])) for k in ("generic", "sync", "async"))
    print(f"generic backend (rap.sim.GenericBatch): {generic:,.0f} env steps/s")
    print(f"gymnasium SyncVectorEnv: {sync:,.0f} env steps/s; generic/sync {generic / sync:.2f}")
    print(f"gymnasium AsyncVectorEnv: {asynchronous:,.0f} env steps/s; generic/async {generic / asynchronous:.2f}")


if __name__ == "__main__":
    main()
