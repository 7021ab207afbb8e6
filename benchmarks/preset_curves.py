"""Learning curves of two studies on one figure: the training return against env steps, per method and study.

Draws each run's `episode_return_mean` from its metrics.csv (a rolling mean over 20 iterations, so that the two
presets' very different iteration sizes draw comparably smooth lines) against its env steps on a log axis, one
colour per method and one line style per study, and writes the figure (PNG) and a CSV of every point drawn.
Made for `results/hopper-paper` (the `paper` preset, 70M steps) beside `results/hopper-5m` (`fast`, 5M):

    python benchmarks/preset_curves.py results/hopper-paper results/hopper-5m --robot hopper \\
        --methods ppo rap3 --out results/hopper-paper/presets/preset_curves
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from rap.train.run import read_metrics  # noqa: E402

SMOOTHING_ITERATIONS = 20
STYLES = ("-", "--", ":", "-.")


def study_label(study_dir: Path) -> str:
    """The study's name and preset, from its study.json."""
    study = json.loads((study_dir / "study.json").read_text())["study"]  # docs/STUDY_DIR.md
    return f"{study.get('name', study_dir.name)} ({study.get('preset', 'fast')})"


def curves(study_dirs: list[Path], robot: str, methods: list[str]) -> pd.DataFrame:
    """One row per (study, method, seed, iteration): env_steps and the smoothed training return."""
    frames = []
    for study_dir in study_dirs:
        label = study_label(study_dir)
        for method in methods:
            for run_dir in sorted((study_dir / "runs" / robot / method).glob("seed*")):
                rows = read_metrics(run_dir)
                if not rows:
                    continue
                table = pd.DataFrame(rows)[["iteration", "env_steps", "episode_return_mean"]].astype(float)
                table["return_smoothed"] = table["episode_return_mean"].rolling(SMOOTHING_ITERATIONS,
                                                                                min_periods=1).mean()
                table["study"], table["method"], table["seed"] = label, method, run_dir.name
                frames.append(table)
    if not frames:
        raise SystemExit(f"no runs of {', '.join(methods)} on {robot} in {', '.join(map(str, study_dirs))}")
    return pd.concat(frames, ignore_index=True)


def draw(table: pd.DataFrame, out: Path) -> None:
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("studies", nargs="+", type=Path, help="study directories")
    parser.add_argument("--robot", default="hopper")
    parser.add_argument("--methods", nargs="+", default=["ppo", "rap3"], help="method folders under runs/ROBOT")
    parser.add_argument("--out", type=Path, required=True, help="path without suffix: writes OUT.png and OUT.csv")
    args = parser.parse_args()
    table = curves(args.studies, args.robot, args.methods)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out.with_suffix(".csv"), index=False)
    draw(table, args.out)
    final = table.sort_values("env_steps").groupby(["study", "method", "seed"]).tail(1)
    print(final[["study", "method", "seed", "env_steps", "return_smoothed"]].to_string(index=False))
    print(f"wrote {args.out.with_suffix('.png')} and {args.out.with_suffix('.csv')}")


if __name__ == "__main__":
    main()
