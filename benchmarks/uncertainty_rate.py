"""The evaluation rate of a 3-parameter uncertainty set, against the paper's grid in the same process.

  (a) `rap eval --suite uncertainty --set m2td3-3d`: M2TD3's Hopper set (floor friction x torso mass x thigh
      mass, absolute values; 6 points per axis, 216 points), every point x episode one env of one batch;
  (b) the baseline: the paper's 11 x 11 validation grid (121 cells) with the same policy and episodes, run
      before and after (a) so that load on a shared machine hits both alike.

Both use a trained policy (default: the committed RAP-3 Hopper agent of results/hopper-small), so episodes are
long, as they are in real evaluations. Rates are env steps per second of the whole suite (planning, batch
construction, stepping, policy calls); the ratio a/b says what the generic parameter path (five model fields
written per env instead of two) costs per step.

    python benchmarks/uncertainty_rate.py [--policy PATH.onnx] [--episodes 2] [--threads N]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

from rap.eval import SuiteOptions, run_suite, target_from_onnx

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_POLICY = os.path.join(ROOT, "results", "hopper-small", "runs", "hopper", "rap3", "seed0", "agent.onnx")


def cpu_name() -> str:
    with open("/proc/cpuinfo") as file:
        names = [line.split(":", 1)[1].strip() for line in file if line.startswith("model name")]
    return names[0] if names else platform.processor()


def timed(target, suite: str, options: SuiteOptions, threads: int | None) -> tuple[int, int, float]:
    """(points, env steps, seconds) of one suite run."""
    start = time.perf_counter()
    result = run_suite(target, suite, options, num_threads=threads, progress=False)
    seconds = time.perf_counter() - start
    return len(result.plan.cases), int(result.episodes["length"].sum()), seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=DEFAULT_POLICY, help="an agent.onnx of a Hopper run")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per point / cell")
    parser.add_argument("--threads", type=int, default=None, help="physics threads [default: all cores, at most 8]")
    args = parser.parse_args()
    target = target_from_onnx(args.policy, "hopper")
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores; policy {os.path.relpath(args.policy, ROOT)}; "
          f"{args.episodes} episodes per point, stochastic=False")
    grid_options = SuiteOptions(episodes=args.episodes, stochastic=False)
    set_options = SuiteOptions(episodes=args.episodes, uncertainty_set="m2td3-3d", stochastic=False)
    runs = {"grid (before)": timed(target, "grid", grid_options, args.threads),
            "m2td3-3d": timed(target, "uncertainty", set_options, args.threads),
            "grid (after)": timed(target, "grid", grid_options, args.threads)}
    for name, (points, steps, seconds) in runs.items():
        print(f"{name:>14}: {points} points, {steps:,} env steps in {seconds:.1f} s = {steps / seconds:,.0f} "
              f"env steps/s, {points * args.episodes / seconds:.1f} episodes/s")
    grid_rate = sum(runs[k][1] for k in ("grid (before)", "grid (after)")) / \
        sum(runs[k][2] for k in ("grid (before)", "grid (after)"))
    set_rate = runs["m2td3-3d"][1] / runs["m2td3-3d"][2]
    print(f"m2td3-3d / grid env-step rate: {set_rate / grid_rate:.2f} (grid: {grid_rate:,.0f}, set: "
          f"{set_rate:,.0f} env steps/s)")


if __name__ == "__main__":
    main()
