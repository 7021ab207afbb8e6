"""The `uncertainty` suite: a policy over every point of an uncertainty set, judged by its worst point (issue 13).

`--set` picks a built-in set of the robot or a TOML file (rap.envs.uncertainty; default `paper`), `--points`
or `--sample` changes its coverage. Besides the per-point table that every suite writes, the JSON has the set
itself and its summary: the worst point, the mean over points, and, with `--threshold R`, the fraction of
points whose mean return is at least R. A 2-D set draws a heatmap, a 1-D set a curve. Its files are
`uncertainty_<set>.csv|json|png`, one trio per set.
"""

from __future__ import annotations

import re

import numpy as np
from matplotlib.figure import Figure

from rap.envs.robots import RobotSpec
from rap.envs.uncertainty import UncertaintySet, load_set
from rap.eval.suites import Suite, SuiteCase, SuiteOptions, register_suite
from rap.eval.targets import EvalTarget
from rap.util.heatmap import annotated_heatmap

__all__ = ["resolve_set", "set_summary"]

DEFAULT_EPISODES = 5  # per point: a 2-D set at 10 points per axis is 100 points


def resolve_set(robot: str, options: SuiteOptions) -> UncertaintySet:
    """The set the options name, with their coverage (`points`, `sample`) applied."""
    return load_set(options.uncertainty_set, robot).with_coverage(options.points, options.sample)


def _cases(target: EvalTarget, options: SuiteOptions) -> list[SuiteCase]:
    return [SuiteCase(setting) for setting in resolve_set(target.robot.name, options).settings()]


def set_summary(result) -> dict:
    """The set and its summary for `<suite>.json`: worst point, mean over points, fraction above the
    threshold; each setting's coordinates by axis label."""
    plan = result.plan
    uncertainty_set = resolve_set(plan.target.robot.name, plan.options)
    cases = result.per_case()
    coordinates = uncertainty_set.coordinates()
    means = cases["mean"].to_numpy()
    worst = int(np.argmin(means))
    threshold = plan.options.threshold
    summary = {
        "points": int(len(means)),
        "mean_over_points": float(means.mean()),
        "worst_point": {axis.label: float(v) for axis, v in zip(uncertainty_set.axes, coordinates[worst])},
        "worst_point_setting": str(cases["setting"].iloc[worst]),
        "worst_point_mean": float(means[worst]),
        "threshold": threshold,
        "fraction_at_or_above_threshold": None if threshold is None else float(np.mean(means >= threshold)),
    }
    points = [{axis.label: float(v) for axis, v in zip(uncertainty_set.axes, point)} for point in coordinates]
    return {"uncertainty_set": uncertainty_set.describe(), "set_summary": summary, "point_coordinates": points}


def set_figure(result) -> Figure | None:
    """Mean return per point: a heatmap for a 2-D grid (first axis on y), a curve for 1-D; None otherwise."""
    plan = result.plan
    uncertainty_set = resolve_set(plan.target.robot.name, plan.options)
    means = result.per_case()["mean"].to_numpy()
    axes = uncertainty_set.axes
    title = (f"{plan.target.label} on {plan.target.robot.name}: set {uncertainty_set.name}\n"
             f"mean return per point ({plan.options.figure_note})")

    def axis_title(axis):
        return f"{axis.label} ({'absolute' if axis.absolute else 'scale'})"

    if uncertainty_set.sample is not None:
        return None
    values = [np.linspace(a.low, a.high, uncertainty_set.points) for a in axes]
    if len(axes) == 2:
        grid = means.reshape(len(values[0]), len(values[1]))
        return annotated_heatmap(grid, x_labels=[f"{v:.3g}" for v in values[1]],
                                 y_labels=[f"{v:.3g}" for v in values[0]], x_title=axis_title(axes[1]),
                                 y_title=axis_title(axes[0]), title=title, lower_origin=True)
    if len(axes) == 1:
        fig = Figure(figsize=(6.4, 4.0), layout="constrained")
        ax = fig.add_subplot()
        ax.plot(values[0], means, marker="o")
        ax.set_xlabel(axis_title(axes[0]))
        ax.set_ylabel("mean return")
        ax.set_title(title, fontsize=10)
        return fig
    return None


def set_file_stem(robot: RobotSpec, options: SuiteOptions) -> str:
    """`uncertainty_<set name>`: each set's results in their own files, so several sets sit side by side."""
    name = load_set(options.uncertainty_set, robot.name).name
    return "uncertainty_" + re.sub(r"[^A-Za-z0-9._-]+", "-", name)


register_suite(Suite("uncertainty", "every point of an uncertainty set (--set; default: the paper's grid as a set)",
                     _cases, default_episodes=DEFAULT_EPISODES, in_all=False, draw=set_figure,
                     summarize=set_summary, file_stem=set_file_stem))
