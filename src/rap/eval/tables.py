"""Result files of evaluation, each written atomically (a temporary file in the same folder, then `os.replace`),
so that a crash never leaves a damaged table (docs/RUN_DIR.md: `eval/<suite>.csv`, `.json`, `.png`)."""

from __future__ import annotations

import json
import math
import os

import pandas as pd
from matplotlib.figure import Figure

from rap.eval.runner import RESULT_COLUMNS, SuiteResult
from rap.util.files import atomic_write

__all__ = ["suite_summary", "write_csv", "write_figure", "write_json", "write_suite_result"]


def write_csv(table: pd.DataFrame, path: str, *, index: bool = False) -> None:
    atomic_write(path, lambda tmp: table.to_csv(tmp, index=index))


def write_json(content: dict, path: str) -> None:
    def write(tmp: str) -> None:
        with open(tmp, "w") as file:
            json.dump(content, file, indent=2, allow_nan=False)
            file.write("\n")

    atomic_write(path, write)


def write_figure(fig: Figure, path: str) -> None:
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))


def _number(value) -> float | None:
    """A JSON number, or null for NaN (the friction scale of a holdout, which scales geoms differently)."""
    value = float(value)
    return None if math.isnan(value) else value


def suite_summary(result: SuiteResult) -> dict:
    """The `<suite>.json` content: what ran, one block per setting (in case order) and an overall block.

    Per setting: episodes, mean, std (sample), worst (lowest episode return), p10 (10th percentile),
    mean_length. Overall: the same over all episodes, plus the setting with the lowest mean (the paper's
    "worst cell", REFERENCE 5).
    """
    plan = result.plan
    target, options = plan.target, plan.options
    cases = result.per_case()
    returns = result.episodes["return"]
    worst = cases.loc[cases["mean"].idxmin()]
    return {
        "suite": plan.suite.name,
        "target": target.label,
        "source": target.source,
        "robot": target.robot.name,
        "observe_previous_action": target.observe_previous_action,
        "adversary_strength": target.adversary_strength,
        "stochastic": options.stochastic,
        "seed": options.seed,
        "episodes_per_setting": options.episodes,
        "friction_range_name": options.friction_range,
        "friction_range": list(target.robot.named_friction_range(options.friction_range)),
        "mass_range": list(target.robot.mass_range),
        "settings": [
            {"setting": row.setting, "mass_scale": _number(row.mass_scale),
             "friction_scale": _number(row.friction_scale), "adversary": row.adversary,
             "episodes": int(row.episodes), "mean": float(row.mean), "std": float(row.std),
             "worst": float(row.worst), "p10": float(row.p10), "mean_length": float(row.mean_length)}
            for row in cases.itertuples(index=False)
        ],
        "overall": {
            "settings": len(cases),
            "episodes": int(len(returns)),
            "mean": float(returns.mean()),
            "std": float(returns.std(ddof=1)) if len(returns) > 1 else 0.0,
            "worst": float(returns.min()),
            "p10": float(returns.quantile(0.10)),
            "worst_setting": worst["setting"],
            "worst_setting_adversary": worst["adversary"],
            "worst_setting_mean": float(worst["mean"]),
        },
    }


def write_suite_result(result: SuiteResult, out_dir: str) -> list[str]:
    """Write `<suite>.csv` (one row per episode), `<suite>.json` and the suite's figure if it draws one;
    returns the paths written."""
    stem = os.path.join(out_dir, result.name)
    paths = [f"{stem}.csv", f"{stem}.json"]
    write_csv(result.episodes[RESULT_COLUMNS], paths[0])
    write_json(suite_summary(result), paths[1])
    if result.plan.suite.draw is not None:
        paths.append(f"{stem}.png")
        write_figure(result.plan.suite.draw(result), paths[2])
    return paths
