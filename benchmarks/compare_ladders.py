"""Two budget ladders side by side at one budget, paired seed by seed: a candidate against a baseline.

Reads `<out>/<name>/seed<k>/ladder.json` of both ladders (written by `budget_ladder.py`) and prints, for each
measure, both means with their per-seed values and the candidate's change, mean and standard error over the seeds
both have at that budget (or over `--seeds`):

    python benchmarks/compare_ladders.py ant-ppo-minstd0.05 ant-ppo-default --budget 1000000 \\
        [--seeds 0 1 2 3 4] [--out results/budget-ladder]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from budget_ladder import paired_change, read_ladders

MEASURES = ("nominal", "grid", "holdout", "nominal_deterministic")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("candidate")
    parser.add_argument("baseline")
    parser.add_argument("--budget", required=True, help="the rung, in env steps (a key of ladder.json)")
    parser.add_argument("--seeds", nargs="+", type=int, help="default: every seed both ladders have at the budget")
    parser.add_argument("--out", default="results/budget-ladder")
    args = parser.parse_args()
    ladders = [{seed: ladder[args.budget] for seed, ladder in read_ladders(Path(args.out) / name).items()
                if args.budget in ladder} for name in (args.candidate, args.baseline)]
    seeds = args.seeds or sorted(set(ladders[0]) & set(ladders[1]))
    missing = [(name, seed) for name, ladder in zip((args.candidate, args.baseline), ladders) for seed in seeds
               if seed not in ladder]
    if len(seeds) < 2 or missing:
        raise SystemExit(f"compare_ladders: need >= 2 seeds that both ladders have at {args.budget}; missing "
                         f"{missing or 'seeds'}")
    print(f"{args.candidate} against {args.baseline} at {int(args.budget):,}, seeds {seeds}")
    for key in MEASURES:
        values = [[ladder[seed][key] for seed in seeds] for ladder in ladders]
        mean, se = paired_change(*values)
        shown = [f"{sum(v) / len(v):.0f} ({', '.join(f'{x:.0f}' for x in v)})" for v in values]
        print(f"{key}: {shown[0]} against {shown[1]}: paired {mean:+.0f} (se {se:.0f})")
    print("agent std: " + " against ".join(f"{sum(l[s]['agent_std'] for s in seeds) / len(seeds):.3f}"
                                           for l in ladders))


if __name__ == "__main__":
    main()
