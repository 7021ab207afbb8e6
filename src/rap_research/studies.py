"""Two looks at finished studies (docs/STUDY_DIR.md), read from their files only: training curves of several
studies on one figure, and each seed's holdout means against the paper's bands."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from rap.report.data import PAPER_HOLDOUT_ROWS_EXCHANGED, load_published, published_for
from rap.train.run import read_metrics
from rap.util.errors import UserError
from rap.util.names import method_dir_name

__all__ = ["draw_curves", "holdout_bands", "study_curves", "write_holdout_bands", "write_study_curves"]

SMOOTHING_ITERATIONS = 20
STYLES = ("-", "--", ":", "-.")


# ----------------------------------------------------------------------------------------- training curves
def study_label(study_dir: Path) -> str:
    """The study's name and preset, from its study.json."""
    try:
        study = json.loads((study_dir / "study.json").read_text())["study"]
    except (OSError, json.JSONDecodeError, KeyError) as error:
        raise UserError(f"{study_dir} has no readable study.json: not a study directory") from error
    return f"{study.get('name', study_dir.name)} ({study.get('preset', 'fast')})"


def study_curves(study_dirs: list[Path], robot: str, methods: list[str]) -> pd.DataFrame:
    """One row per (study, method, seed, iteration): env_steps and the training return, smoothed over
    SMOOTHING_ITERATIONS iterations so that presets of very different iteration sizes draw comparably."""
    frames = []
    for study_dir in study_dirs:
        label = study_label(study_dir)
        for method in methods:
            for run_dir in sorted((study_dir / "runs" / robot / method).glob("seed*")):
                rows = read_metrics(run_dir) if (run_dir / "metrics.csv").is_file() else []
                if not rows:
                    continue
                table = pd.DataFrame(rows)[["iteration", "env_steps", "episode_return_mean"]].astype(float)
                table["return_smoothed"] = table["episode_return_mean"].rolling(SMOOTHING_ITERATIONS,
                                                                                min_periods=1).mean()
                table["study"], table["method"], table["seed"] = label, method, run_dir.name
                frames.append(table)
    if not frames:
        raise UserError(f"no runs of {', '.join(methods)} on {robot} in {', '.join(map(str, study_dirs))} "
                        "(runs/<robot>/<method>/seed<k>/metrics.csv)")
    return pd.concat(frames, ignore_index=True)


def draw_curves(table: pd.DataFrame, out: Path) -> None:
    """`out`.png: one line per run against env steps on a log axis, a colour per method, a style per study."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(8, 4.5))
    colours = dict(zip(table["method"].unique(), plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    styles = dict(zip(table["study"].unique(), STYLES))
    for (study, method, seed), run in table.groupby(["study", "method", "seed"], sort=False):
        axis.plot(run["env_steps"], run["return_smoothed"], color=colours[method], linestyle=styles[study],
                  linewidth=1.2, label=f"{method}, {study}, {seed}")
    axis.set_xscale("log")
    axis.set_xlabel("env steps")
    axis.set_ylabel(f"training return (mean of the last {SMOOTHING_ITERATIONS} iterations)")
    axis.set_title("Training return against budget: one line per run")
    axis.grid(True, alpha=0.3)
    axis.legend(fontsize=7, ncol=2)
    figure.tight_layout()
    figure.savefig(out.with_suffix(".png"), dpi=130)
    plt.close(figure)


def write_study_curves(study_dirs: list[Path], robot: str, methods: list[str], out: Path,
                       log: Callable[[str], None]) -> None:
    """`out`.csv (every point drawn) and `out`.png, and each run's last smoothed return printed."""
    if len(set(study_dirs)) > len(STYLES):
        raise UserError(f"at most {len(STYLES)} studies fit one figure (one line style each)")
    table = study_curves(study_dirs, robot, methods)
    out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(out.with_suffix(".csv"), index=False)
    draw_curves(table, out)
    final = table.sort_values("env_steps").groupby(["study", "method", "seed"]).tail(1)
    log(final[["study", "method", "seed", "env_steps", "return_smoothed"]].to_string(index=False))
    log(f"wrote {out.with_suffix('.png')} and {out.with_suffix('.csv')}")


# ------------------------------------------------------------------------------------------ holdout bands
def holdout_bands(study_dir: Path) -> pd.DataFrame:
    """One row per (robot, method, seed, test): the seed's mean over its episodes (eval/holdout.csv), the paper's
    mean and "+-" for that test (src/rap/report/published.json; the paper's "+-" is its own spread, not a std
    across seeds: REFERENCE 5), and whether the seed's mean lies inside mean +- spread. On Hopper and Ant also
    under the paper's rows G and H exchanged (REFERENCE 3, "What the Hopper holdouts measure" and "What the Ant
    holdouts measure": by the physics, the paper's printed "H" row is test G; PAPER_HOLDOUT_ROWS_EXCHANGED)."""
    if not (study_dir / "runs").is_dir():
        raise UserError(f"{study_dir} has no runs/ folder: not a study directory (docs/STUDY_DIR.md)")
    rows, published = [], load_published()
    for robot_dir in sorted(p for p in (study_dir / "runs").iterdir() if p.is_dir()):
        # the robot's default friction range: a run directory is named by its robot alone
        paper = published_for(published, robot_dir.name, None).get("holdout_tests", {})
        by_dir = {method_dir_name(method): method for method in paper}
        for method_dir in sorted(p for p in robot_dir.iterdir() if p.is_dir() and p.name in by_dir):
            tests = paper[by_dir[method_dir.name]]
            for seed_dir in sorted(method_dir.glob("seed*")):
                table = seed_dir / "eval" / "holdout.csv"
                if not table.is_file():
                    continue
                ours = pd.read_csv(table).groupby("setting")["return"].mean()
                for test, value in ours.items():
                    printed = tests[test]
                    row = dict(robot=robot_dir.name, method=by_dir[method_dir.name], seed=int(seed_dir.name[4:]),
                               test=test, ours=round(float(value), 1), paper_mean=printed["mean"],
                               paper_pm=printed["plus_minus"],
                               inside=abs(value - printed["mean"]) <= printed["plus_minus"])
                    if robot_dir.name in PAPER_HOLDOUT_ROWS_EXCHANGED:
                        first, second = PAPER_HOLDOUT_ROWS_EXCHANGED[robot_dir.name]
                        row_label = {first: second, second: first}.get(test, test)
                        other = tests[row_label]
                        row.update(exchanged_row=row_label, exchanged_mean=other["mean"],
                                   exchanged_pm=other["plus_minus"],
                                   inside_exchanged=abs(value - other["mean"]) <= other["plus_minus"])
                    rows.append(row)
    if not rows:
        raise UserError(f"no run of {study_dir} has eval/holdout.csv with a method the paper published")
    return pd.DataFrame(rows)


def write_holdout_bands(study_dir: Path, out: Path | None, log: Callable[[str], None]) -> None:
    """The table as CSV (default `<study>/holdout_bands.csv`) and one line per seed."""
    table = holdout_bands(study_dir)
    out = out or study_dir / "holdout_bands.csv"
    table.to_csv(out, index=False)
    for (robot, method, seed), group in table.groupby(["robot", "method", "seed"]):
        cells = ", ".join(f"{r.test} {r.ours:.0f} ({r.paper_mean} +- {r.paper_pm})" for r in group.itertuples())
        line = f"{robot} {method} seed {seed}: {cells}; inside {int(group['inside'].sum())} of {len(group)}"
        if "inside_exchanged" in group:
            line += f", with the paper's G and H exchanged {int(group['inside_exchanged'].sum())} of {len(group)}"
        log(line)
    log(f"wrote {out}")
