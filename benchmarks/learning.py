"""Final deterministic return on the nominal robot after a budget of steps, several seeds, `fast` preset.

Trains each configuration with `rap train`'s own code (one run directory per seed under --out, resumable:
finished runs are skipped, killed ones resume) and evaluates each final agent.onnx with `rap.eval` on the
nominal robot, 10 episodes, with deterministic actions (the figure the targets use) and again with sampled
actions (a ~ N(mean, std), as training acts). Prints one line per configuration beside the published
1M-step PPO numbers of REFERENCE 6 (CleanRL v4, 3 seeds, training-episode returns; rl-baselines3-zoo, one run),
and writes both figures to each run's `learning_eval.json`.

    python benchmarks/learning.py --configs hopper:0 halfcheetah:0 ant:0 hopper:3 --seeds 0 1 2 3 4
                                  [--out runs/learning] [--physics-threads 2] [--no-previous-action]

`--physics-threads 1` lets two of these share a 2-core machine; the thread count changes speed, not results.
`--no-previous-action` is the ablation of `rap train --no-previous-action` (run directories `..._noprev`).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from rap.eval import SuiteOptions, load_run, run_suite
from rap.train.config import make_config
from rap.train.run import resume_run, start_run
from rap.util.files import atomic_write_text

PUBLISHED = {"hopper": "CleanRL 2383 +- 272, zoo 2410", "halfcheetah": "CleanRL 1443 +- 46, zoo 5819 (tuned)",
             "ant": "zoo 1327"}


def run_and_evaluate(robot: str, num_adversaries: int, seed: int, steps: int, out: Path,
                     physics_threads: int, observe_previous_action: bool = True) -> tuple[float, float]:
    """(deterministic, sampled-action) mean nominal return of the run's final agent, 10 episodes each."""
    run_dir = out / f"{robot}_n{num_adversaries}_s{seed}{'' if observe_previous_action else '_noprev'}"
    if run_dir.exists():
        resume_run(run_dir, progress=False)
    else:
        start_run(make_config(robot, num_adversaries=num_adversaries, total_steps=steps, seed=seed,
                              physics_threads=physics_threads, observe_previous_action=observe_previous_action),
                  run_dir, progress=False)
    target = load_run(str(run_dir))
    scores = tuple(float(run_suite(target, "nominal", SuiteOptions(episodes=10, seed=1000 + seed, stochastic=sampled),
                                   progress=False).episodes["return"].mean())
                   for sampled in (False, True))
    atomic_write_text(run_dir / "learning_eval.json", json.dumps({"nominal_deterministic_return": scores[0],
                                                                  "nominal_stochastic_return": scores[1]}))
    return scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--configs", nargs="+", default=["hopper:0", "halfcheetah:0", "ant:0", "hopper:3"],
                        help="robot:num_adversaries")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--total-steps", type=int, default=1_000_000)
    parser.add_argument("--out", default="runs/learning")
    parser.add_argument("--physics-threads", type=int, default=make_config("hopper").physics_threads)
    parser.add_argument("--no-previous-action", action="store_true",
                        help="the policies do not observe the previous perturbed action (an ablation)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"# learning: fast preset, {args.total_steps:,} steps, seeds {args.seeds}; nominal return over 10 "
          "episodes per seed, with deterministic actions (first line) and sampled ones (second line)")
    for item in args.configs:
        robot, n = item.split(":")
        start = time.perf_counter()
        both = [run_and_evaluate(robot, int(n), seed, args.total_steps, out, args.physics_threads,
                                 observe_previous_action=not args.no_previous_action)
                for seed in args.seeds]
        scores, sampled = [b[0] for b in both], [b[1] for b in both]
        label = "PPO" if n == "0" else f"RAP-{n}" if int(n) > 1 else "1 adversary"
        label += " no-prev" if args.no_previous_action else ""
        print(f"{robot:<12} {label:<12} mean {np.mean(scores):7.0f} +- {np.std(scores):5.0f} over "
              f"{len(scores)} seeds  per seed {[round(s) for s in scores]}  "
              f"({time.perf_counter() - start:.0f} s)  published PPO@1M: {PUBLISHED.get(robot, '-')}",
              flush=True)
        print(f"{'':<12} {'':<12} sampled actions: mean {np.mean(sampled):7.0f} +- {np.std(sampled):5.0f}  "
              f"per seed {[round(s) for s in sampled]}", flush=True)


if __name__ == "__main__":
    main()
