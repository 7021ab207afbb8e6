"""How a ladder's own iterates move with budget: their validation return and training return, per million steps.

Every validating run's metrics.csv (`validation_every`, docs/DESIGN.md decision 12) holds the validation return
of the iterate at each validation (`validation_return`: its mean over the validation sub-grid's episodes, the
same episodes at every validation), whether or not it was kept. Averaged over the validations within each
million env steps, it shows whether the learner's agents become more or less robust as training goes on,
which the delivered agent (the best of them) cannot show. Beside it, the training return (`episode_return_mean`,
against the run's adversaries where it has them) over the same iterations.

    python benchmarks/validation_curve.py results/budget-ladder/ppo-validated [--seeds 0 1 2 3 4]

Prints, per million, the mean over seeds of both, then the last million's paired change from the first (mean,
standard error, the seeds that rose).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rap.train.run import read_metrics


def per_million(run_dir: Path) -> tuple[list[float], list[float]]:
    """(validation return, training return) of a run's iterates, each the mean over one million env steps."""
    rows = read_metrics(run_dir)
    # a budget is rounded up to whole iterations (5,001,216 steps for 5M): the overshoot joins the last million
    millions = max(1, round(rows[-1]["env_steps"] / 1e6))
    which = [min(millions - 1, int((row["env_steps"] - 1) // 1e6)) for row in rows]
    validation, training = [], []
    for million in range(millions):
        inside = [row for row, index in zip(rows, which) if index == million]
        validation.append(float(np.nanmean([row["validation_return"] for row in inside])))
        training.append(float(np.nanmean([row["episode_return_mean"] for row in inside])))  # NaN: no episode ended
    return validation, training


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", type=Path, help="a ladder folder of validating runs (seed<k>/run/metrics.csv)")
    parser.add_argument("--seeds", nargs="+", type=int, help="default: every seed of the folder")
    args = parser.parse_args()
    runs = {int(p.parent.name[4:]): p for p in sorted(args.folder.glob("seed*/run")) if p.parent.name[4:].isdigit()}
    if args.seeds is not None:
        runs = {seed: run for seed, run in runs.items() if seed in args.seeds}
    curves = {seed: per_million(run) for seed, run in sorted(runs.items())}
    length = min(len(validation) for validation, _ in curves.values())
    validation = np.array([v[:length] for v, _ in curves.values()])  # [seeds, millions]
    training = np.array([t[:length] for _, t in curves.values()])
    print(f"{args.folder.name}, seeds {sorted(curves)}")
    for million in range(length):
        print(f"  million {million + 1}: validation return {validation[:, million].mean():.0f}, training return "
              f"{training[:, million].mean():.0f}")
    for name, values in (("validation", validation), ("training", training)):
        change = values[:, -1] - values[:, 0]
        se = change.std(ddof=1) / np.sqrt(len(change)) if len(change) > 1 else float("nan")
        print(f"  {name} return, million {length} - million 1: {change.mean():+.0f} (se {se:.0f}), rose on "
              f"{int((change > 0).sum())} of {len(change)} seeds")


if __name__ == "__main__":
    main()
