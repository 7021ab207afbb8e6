"""Heatmaps of evaluation results: the validation grid (friction on x, mass on y, as in the paper's figures)
and the swap matrix. Drawn on a bare `matplotlib.figure.Figure`, so no pyplot state or GUI backend is touched."""

from __future__ import annotations

import pandas as pd
from matplotlib.figure import Figure

from rap.util.heatmap import annotated_heatmap

__all__ = ["grid_heatmap", "swap_heatmap"]


def grid_heatmap(result) -> Figure:
    """Mean return per validation-grid cell of a grid `SuiteResult`: friction scale on x, torso-mass scale on y."""
    cells = result.per_case()
    means = cells.pivot(index="mass_scale", columns="friction_scale", values="mean").sort_index().sort_index(axis=1)
    plan = result.plan
    title = (f"{plan.target.label} on {plan.target.robot.name}: mean return per cell\n"
             f"({plan.options.episodes} episodes, {'stochastic' if plan.options.stochastic else 'deterministic'})")
    return annotated_heatmap(means.to_numpy(), x_labels=[f"{f:.2f}" for f in means.columns],
                   y_labels=[f"{m:.2f}" for m in means.index], x_title="friction scale (all geoms)",
                   y_title="torso mass scale", title=title, lower_origin=True)


def swap_heatmap(matrix: pd.DataFrame, title: str) -> Figure:
    """The swap matrix `[agent runs, adversary runs]` of mean returns, first agent run on top."""
    return annotated_heatmap(matrix.to_numpy(dtype=float), x_labels=list(matrix.columns), y_labels=list(matrix.index),
                   x_title="adversaries of run", y_title="agent of run", title=title, lower_origin=False)
