"""How a ladder's own iterates move with budget: their validation return and training return, per million steps.

Every validating run's metrics.csv (`validation_every`, DESIGN decision 12) holds the validation return of the
iterate at each validation (`validation_return`: its mean over the validation sub-grid's episodes, the same
episodes at every validation), whether or not it was kept. Averaged over the validations within each million
env steps, it shows whether the learner's agents become more or less robust as training goes on, which the
delivered agent (the best of them) cannot show. Beside it, the training return (`episode_return_mean`, against
the run's adversaries where it has them) over the same iterations.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from rap.train.run import read_metrics
from rap.util.errors import UserError

__all__ = ["per_million", "validation_curve"]


def per_million(run_dir: Path) -> tuple[list[float], list[float]]:
    """(validation return, training return) of a run's iterates, each the mean over one million env steps."""
    rows = read_metrics(run_dir)
    if not rows or "validation_return" not in rows[0]:
        raise UserError(f"{run_dir}/metrics.csv has no validation_return column: its run did not validate "
                        "(validation_every = 0)")
    # a budget is rounded up to whole iterations (5,001,216 steps for 5M): the overshoot joins the last million
    millions = max(1, round(rows[-1]["env_steps"] / 1e6))
    which = [min(millions - 1, int((row["env_steps"] - 1) // 1e6)) for row in rows]
    validation, training = [], []
    for million in range(millions):
        inside = [row for row, index in zip(rows, which) if index == million]
        validation.append(float(np.nanmean([row["validation_return"] for row in inside])))
        training.append(float(np.nanmean([row["episode_return_mean"] for row in inside])))  # NaN: no episode ended
    return validation, training


def validation_curve(folder: Path, seeds: tuple[int, ...] | None, log: Callable[[str], None]) -> None:
    """Print, per million, the mean over seeds of both returns, then the last million's paired change from the
    first (mean, standard error, the seeds that rose)."""
    runs = {int(p.parent.name[4:]): p for p in sorted(Path(folder).glob("seed*/run"))
            if p.parent.name[4:].isdigit() and (p / "metrics.csv").is_file()}
    if seeds is not None:
        runs = {seed: run for seed, run in runs.items() if seed in seeds}
    if not runs:
        raise UserError(f"{folder} has no seed<k>/run/metrics.csv (of the seeds asked for): not a one-run ladder")
    curves = {seed: per_million(run) for seed, run in sorted(runs.items())}
    length = min(len(validation) for validation, _ in curves.values())
    validation = np.array([v[:length] for v, _ in curves.values()])  # [seeds, millions]
    training = np.array([t[:length] for _, t in curves.values()])
    log(f"{Path(folder).name}, seeds {sorted(curves)}")
    for million in range(length):
        log(f"  million {million + 1}: validation return {validation[:, million].mean():.0f}, training return "
            f"{training[:, million].mean():.0f}")
    for name, values in (("validation", validation), ("training", training)):
        change = values[:, -1] - values[:, 0]
        se = change.std(ddof=1) / np.sqrt(len(change)) if len(change) > 1 else float("nan")
        log(f"  {name} return, million {length} - million 1: {change.mean():+.0f} (se {se:.0f}), rose on "
            f"{int((change > 0).sum())} of {len(change)} seeds")
