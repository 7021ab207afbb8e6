"""Would choosing each run's agent on the validation grid beat its last iterate? An offline check on ladders.

For each seed of a budget ladder (`benchmarks/budget_ladder.py`), the agents kept at its rungs
(`seed<k>/agent_<budget>.onnx`) are scored on the whole validation grid, one sampled-action episode a cell, on
an evaluation seed apart from the ladder's own (`--seed`, default 1; the ladder evaluates on seed 0). At each
budget the agent with the best such score among the rungs up to it is "chosen", and the ladder's own figures of
that rung (nominal, grid, holdouts, 10 episodes at seed 0) are averaged over the seeds, beside the last
iterate's. This is what docs/DESIGN.md decision 12 builds into training, at the ladder's coarse rungs instead
of every 100 iterations.

    python benchmarks/choose_rungs.py results/budget-ladder/ppo-minstd0.1 [--seed 1] [--threads 1]

Prints one line per budget; the scores are cached in the ladder folder's `rung_scores_seed<seed>.json`.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from rap.envs.dynamics import validation_grid
from rap.eval.runner import evaluate_cases
from rap.eval.suites import SuiteCase
from rap.eval.targets import target_from_onnx
from rap.util.files import atomic_write_text

MEASURES = ("nominal", "grid", "holdout")


def rung_scores(folder: Path, seed: int, robot: str, threads: int) -> dict[str, float]:
    """Mean return of every rung agent of the folder over the grid's cells, one episode each (cached)."""
    cache = folder / f"rung_scores_seed{seed}.json"
    scores = json.loads(cache.read_text()) if cache.exists() else {}
    cases = [SuiteCase(setting) for setting in validation_grid(robot)]
    for path in sorted(folder.glob("seed*/agent_*.onnx")):
        key = str(path.relative_to(folder))
        if key not in scores:
            episodes = evaluate_cases(target_from_onnx(path, robot), cases, 1, seed=seed, num_threads=threads,
                                      progress=False)
            scores[key] = float(episodes["return"].mean())
            print(f"  {key}: {scores[key]:.0f}", flush=True)
            atomic_write_text(cache, json.dumps(scores, indent=1))
    return scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", type=Path, help="one configuration's ladder folder")
    parser.add_argument("--seed", type=int, default=1, help="the choosing evaluation's seed (the ladder's is 0)")
    parser.add_argument("--robot", default="hopper")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    scores = rung_scores(args.folder, args.seed, args.robot, args.threads)
    ladders = {int(re.fullmatch(r"seed(\d+)", p.parent.name).group(1)): json.loads(p.read_text())
               for p in sorted(args.folder.glob("seed*/ladder.json"))}
    budgets = sorted({int(b) for ladder in ladders.values() for b in ladder})
    for budget in budgets:
        chosen, last = {m: [] for m in MEASURES}, {m: [] for m in MEASURES}
        seeds = [s for s, ladder in ladders.items() if str(budget) in ladder]
        for s in seeds:
            rungs = [b for b in ladders[s] if int(b) <= budget and f"seed{s}/agent_{b}.onnx" in scores]
            best = max(rungs, key=lambda b: scores[f"seed{s}/agent_{b}.onnx"])
            for m in MEASURES:
                chosen[m].append(ladders[s][best][m])
                last[m].append(ladders[s][str(budget)][m])
        print(f"{budget:>10,} ({len(seeds)} seeds): last iterate " +
              " / ".join(f"{np.mean(last[m]):.0f}" for m in MEASURES) + "; chosen on the grid " +
              " / ".join(f"{np.mean(chosen[m]):.0f}" for m in MEASURES) + " (nominal / grid / holdouts)", flush=True)


if __name__ == "__main__":
    main()
