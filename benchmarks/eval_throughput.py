"""Time the Hopper validation grid (121 cells x 20 episodes) evaluated batched against the Gymnasium way.

  (a) rap's batched evaluation: `rap.eval.run_suite(target, "grid")`, all 2,420 episodes in one `RobotBatch`,
      one onnxruntime call per step over the active envs, finished envs left out of the step;
  (b) one Gymnasium `Hopper-v5` env per episode with the cell's dynamics applied to its model and the same ONNX
      policy called once per step, on a sample of cells (half of the sample before (a), half after, so that load
      on a shared machine hits both alike).

The policy is built here: a `rap.nets.PopulationGaussianPolicy` with random (Xavier) weights, exported with
`rap.nets.export.export_member_onnx`; it is not trained, so its episodes end early (tens to hundreds of steps).
Rates are env steps per second; the script also projects both ways to the worst case, every episode running
the full 1000 steps (2.42M env steps), at the measured rates.

    python benchmarks/eval_throughput.py [--episodes 20] [--sample-cells 12] [--sample-episodes 3] [--threads N]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

import gymnasium as gym
import numpy as np

from rap.envs import apply_dynamics, validation_grid
from rap.envs.robots import get_robot, nominal_model
from rap.eval import OnnxPolicy, SuiteOptions, run_suite, target_from_onnx
from rap.nets import PolicySpec, init_population_policy
from rap.nets.export import export_member_onnx


def random_policy(path: str, obs_dim: int, action_dim: int, seed: int) -> str:
    spec = PolicySpec(obs_dim, action_dim)
    params = init_population_policy(spec, 1, np.random.default_rng(seed), init="xavier", out_gain=0.3)
    export_member_onnx(spec, params, 0, np.zeros(obs_dim), np.ones(obs_dim), path, action_bound=1.0)
    return path


def gymnasium_episodes(policy: OnnxPolicy, settings, episodes_per_cell: int, seed: int) -> tuple[int, float, float]:
    """(env steps, seconds stepping, seconds making envs) of one fresh Gymnasium Hopper-v5 per episode."""
    steps, stepping_seconds, making_seconds = 0, 0.0, 0.0
    nominal = nominal_model("hopper")
    for cell, setting in enumerate(settings):
        for episode in range(episodes_per_cell):
            start = time.perf_counter()
            env = gym.make("Hopper-v5")
            friction, mass = setting.resolve("hopper")
            apply_dynamics(env.unwrapped.model, nominal, friction, mass)
            made = time.perf_counter()
            obs, _ = env.reset(seed=seed + 1000 * cell + episode)
            previous_action, done = np.zeros(3), False
            while not done:
                action = np.clip(policy.act(np.concatenate([obs, previous_action])[None])[0], -1.0, 1.0)
                obs, _, terminated, truncated, _ = env.step(action)
                previous_action, done = action, terminated or truncated
                steps += 1
            env.close()
            making_seconds += made - start
            stepping_seconds += time.perf_counter() - made
    return steps, stepping_seconds, making_seconds


def cpu_name() -> str:
    with open("/proc/cpuinfo") as file:
        names = [line.split(":", 1)[1].strip() for line in file if line.startswith("model name")]
    return names[0] if names else platform.processor()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20, help="episodes per grid cell (batched run)")
    parser.add_argument("--sample-cells", type=int, default=12, help="grid cells run the Gymnasium way")
    parser.add_argument("--sample-episodes", type=int, default=3, help="episodes per sampled cell")
    parser.add_argument("--threads", type=int, default=None, help="physics threads of the batch")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    robot = get_robot("hopper")
    grid = validation_grid(robot)
    sample = [grid[i] for i in np.linspace(0, len(grid) - 1, args.sample_cells).round().astype(int)]
    with tempfile.TemporaryDirectory() as folder:
        path = random_policy(os.path.join(folder, "agent.onnx"), 11 + 3, 3, args.seed)
        target = target_from_onnx(path, robot)
        policy = OnnxPolicy(path)
        print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {cpu_name()}; "
              f"load average {os.getloadavg()[0]:.2f} at start")

        half = len(sample) // 2
        first = gymnasium_episodes(policy, sample[:half], args.sample_episodes, args.seed)
        start = time.perf_counter()
        result = run_suite(target, "grid", SuiteOptions(episodes=args.episodes, seed=args.seed, stochastic=False),
                           num_threads=args.threads, progress=False)
        batched_seconds = time.perf_counter() - start
        second = gymnasium_episodes(policy, sample[half:], args.sample_episodes, args.seed)

    batched_steps = int(result.episodes["length"].sum())
    batched_rate = batched_steps / batched_seconds
    gym_steps, gym_stepping, gym_making = (a + b for a, b in zip(first, second))
    gym_rate = gym_steps / (gym_stepping + gym_making)
    episodes = len(result.episodes)
    full_length_steps = episodes * robot.max_episode_steps
    print(f"batched grid: {len(grid)} cells x {args.episodes} episodes = {episodes} episodes, {batched_steps:,} env "
          f"steps (mean episode length {batched_steps / episodes:.0f}) in {batched_seconds:.1f} s = "
          f"{batched_rate:,.0f} steps/s")
    print(f"gymnasium, one Hopper-v5 per episode: {len(sample)} cells x {args.sample_episodes} episodes, "
          f"{gym_steps:,} env steps in {gym_stepping + gym_making:.1f} s = {gym_rate:,.0f} steps/s "
          f"({gym_steps / gym_stepping:,.0f} steps/s counting only the stepping, not gym.make)")
    print(f"ratio batched / gymnasium: {batched_rate / gym_rate:.1f}x ({batched_rate * gym_stepping / gym_steps:.1f}x "
          "against the stepping alone)")
    gym_episode_seconds = (gym_stepping + gym_making) / (len(sample) * args.sample_episodes)
    print(f"projected full grid the gymnasium way, same episodes: {batched_steps / gym_rate:.0f} s "
          f"(or {gym_episode_seconds * episodes:.0f} s from its mean time per episode)")
    print(f"projected worst case, every episode 1000 steps ({full_length_steps / 1e6:.2f}M steps): batched "
          f"{full_length_steps / batched_rate:.0f} s, gymnasium {full_length_steps * gym_stepping / gym_steps:.0f} s")


if __name__ == "__main__":
    main()
