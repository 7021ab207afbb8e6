"""Result files of evaluation, each written atomically (a temporary file in the same folder, then `os.replace`),
so that a crash never leaves a damaged table (docs/RUN_DIR.md: `eval/<suite>.csv`, `.json`, `.png`)."""

from __future__ import annotations

import io
import json
import math
import os

import pandas as pd
from matplotlib.figure import Figure

from rap.eval.runner import SuiteResult, episode_columns
from rap.util.files import atomic_write_bytes, atomic_write_group

__all__ = ["csv_bytes", "json_bytes", "png_bytes", "suite_summary", "write_csv", "write_figure", "write_json",
           "write_suite_result"]


def csv_bytes(table: pd.DataFrame, *, index: bool = False) -> bytes:
    return table.to_csv(index=index).encode()


def json_bytes(content: dict) -> bytes:
    return (json.dumps(content, indent=2, allow_nan=False) + "\n").encode()


def png_bytes(fig: Figure) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    return buffer.getvalue()


def write_csv(table: pd.DataFrame, path: str | os.PathLike, *, index: bool = False) -> None:
    atomic_write_bytes(path, csv_bytes(table, index=index))


def write_json(content: dict, path: str | os.PathLike) -> None:
    atomic_write_bytes(path, json_bytes(content))


def write_figure(fig: Figure, path: str | os.PathLike) -> None:
    atomic_write_bytes(path, png_bytes(fig))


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
    # what the attackers trained for: a study re-runs an attack whose budget differs from its own
    budget = ({"attack_steps": options.attack_steps, "attack_seeds": options.attack_seeds}
              if plan.suite.name == "attack" else {})
    if budget and options.attack_adversary != "action":  # the action attack's files are as they were before
        attacker = next(case.adversary for case in plan.cases if case.adversary is not None)
        budget.update(attack_adversary=options.attack_adversary,
                      attack_force_adversary=attacker.force_adversary.to_dict())
    extra = plan.suite.summarize(result) if plan.suite.summarize is not None else {}
    return {
        "suite": plan.suite.name,
        "target": target.label,
        "source": target.source,
        "robot": target.robot.name,
        "observe_previous_action": target.observe_previous_action,
        "adversary_strength": target.adversary_strength,
        "stochastic": options.stochastic,
        # how the sampled actions' noise was drawn: one row per episode index and step, the same for that episode
        # in any batch (rap.eval.runner); files written before it lack the key, their noise hung on the batch
        "action_noise": "per-episode" if options.stochastic else None,
        "seed": options.seed,
        "episodes_per_setting": options.episodes,
        "friction_range_name": options.friction_range,
        # which agent (and adversaries) this measured: a study re-evaluates a suite whose policies changed
        **({"policies": target.policies} if target.policies else {}),
        "friction_range": list(target.robot.named_friction_range(options.friction_range)),
        "mass_range": list(target.robot.mass_range),
        **budget,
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
        **extra,
        # what the suite cost (rap.eval.runner.SuiteResult.wall_seconds): a study's measured price against its
        # plan (benchmarks/study_cost.py); files from before 25 Dec 2026 lack it
        **({"timing": {"wall_seconds": round(result.wall_seconds, 3),
                       "episode_env_steps": int(result.episodes["length"].sum())}}
           if result.wall_seconds is not None else {}),
    }


def write_suite_result(result: SuiteResult, out_dir: str | os.PathLike) -> list[str]:
    """Write `<suite>.csv` (one row per episode), `<suite>.json` and the suite's figure if it draws one;
    returns the paths written (csv, json, png).

    All contents are made before any file is touched, and `<suite>.json` (what `rap experiment` checks to
    skip a finished evaluation) is moved into place last, so an error leaves the old files as they were and a
    kill leaves no summary beside a table it does not describe (`rap.util.files.atomic_write_group`).
    """
    stem = os.path.join(os.fspath(out_dir), result.name)
    csv_file, json_file, png_file = f"{stem}.csv", f"{stem}.json", f"{stem}.png"
    files = [(csv_file, csv_bytes(result.episodes[episode_columns(result.plan.suite)]))]
    figure = result.plan.suite.draw(result) if result.plan.suite.draw is not None else None
    if figure is not None:
        files.append((png_file, png_bytes(figure)))
    files.append((json_file, json_bytes(suite_summary(result))))
    atomic_write_group(files)
    return [csv_file, json_file] + ([png_file] if figure is not None else [])
