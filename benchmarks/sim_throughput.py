"""Env steps per second of the batched simulator against its two baselines, measured in one process.

For each robot, with the same batch size N and the same thread count:

  (a) `rap.sim.RobotBatch.step` with agent and adversary actions: composition, physics, observation, reward,
      termination and same-step autoreset;
  (b) physics only: a loop of `mujoco.rollout` (MuJoCo's thread pool, `skip_checks=True`, preallocated
      outputs), one agent step (frame_skip substeps) per call, feeding back the final state: the physics limit;
  (c) Gymnasium's own v5 env in a `gymnasium.vector.SyncVectorEnv` of N envs.

Runs are interleaved (a, b, c, a, b, c, ...) and each figure is the median over the repeats, so that load on a
shared machine hits all three alike. Prints a table and the ratios a/b and a/c.

    python benchmarks/sim_throughput.py [--num-envs 64] [--threads 2] [--steps 300] [--repeats 3]
"""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium as gym
import mujoco
import numpy as np
from rap.envs.robots import ROBOTS
from rap.sim.batched import RobotBatch

from physics_baseline import time_rollout


def time_batched(robot: str, num_envs: int, threads: int, steps: int) -> float:
    sim = RobotBatch(robot, num_envs, num_threads=threads, seed=0)
    sim.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, num_envs, sim.action_dim))
    adversary = rng.uniform(-1, 1, size=(steps, num_envs, sim.action_dim))
    start = time.perf_counter()
    for t in range(steps):
        sim.step(actions[t], adversary[t])
    elapsed = time.perf_counter() - start
    sim.close()
    return num_envs * steps / elapsed


def time_gymnasium(robot: str, num_envs: int, steps: int) -> float:
    spec = ROBOTS[robot]
    kwargs = {"include_cfrc_ext_in_observation": False} if robot == "ant" else {}
    envs = gym.vector.SyncVectorEnv([lambda: gym.make(spec.gymnasium_id, **kwargs) for _ in range(num_envs)])
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, num_envs, envs.single_action_space.shape[0]))
    start = time.perf_counter()
    for t in range(steps):
        envs.step(actions[t])
    elapsed = time.perf_counter() - start
    envs.close()
    return num_envs * steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS))
    args = parser.parse_args()
    print(f"# sim_throughput: N={args.num_envs} envs, {args.threads} threads, {args.steps} agent steps x "
          f"{args.repeats} interleaved repeats (medians); {platform.processor() or platform.machine()}, "
          f"mujoco {mujoco.__version__}, gymnasium {gym.__version__}")
    print(f"{'robot':<12} {'(a) rap':>10} {'(b) rollout':>12} {'(c) gym sync':>13} {'a/b':>6} {'a/c':>6}")
    for robot in args.robots:
        runs: dict[str, list[float]] = {"a": [], "b": [], "c": []}
        for _ in range(args.repeats):
            runs["a"].append(time_batched(robot, args.num_envs, args.threads, args.steps))
            runs["b"].append(time_rollout(robot, args.num_envs, args.threads, args.steps))
            runs["c"].append(time_gymnasium(robot, args.num_envs, max(args.steps // 3, 20)))
        a, b, c = (float(np.median(runs[k])) for k in "abc")
        print(f"{robot:<12} {a:>10.0f} {b:>12.0f} {c:>13.0f} {a / b:>6.2f} {a / c:>6.2f}", flush=True)


if __name__ == "__main__":
    main()
