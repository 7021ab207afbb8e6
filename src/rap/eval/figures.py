"""Heatmaps of evaluation results: the validation grid (friction on x, mass on y, as in the paper's figures)
and the swap matrix. Drawn on a bare `matplotlib.figure.Figure`, so no pyplot state or GUI backend is touched."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

__all__ = ["grid_heatmap", "heatmap", "swap_heatmap"]


def heatmap(values: np.ndarray, *, x_labels: list[str], y_labels: list[str], x_title: str, y_title: str,
            title: str, lower_origin: bool) -> Figure:
    """An annotated heatmap of `values` `[rows, columns]`; row 0 at the bottom when `lower_origin`."""
    rows, columns = values.shape
    fig = Figure(figsize=(max(5.0, 1.6 + 0.62 * columns), max(3.5, 1.2 + 0.5 * rows)), layout="constrained")
    ax = fig.add_subplot()
    image = ax.imshow(values, origin="lower" if lower_origin else "upper", cmap="viridis", aspect="auto")
    fig.colorbar(image, ax=ax, label="mean return")
    ax.set_xticks(range(columns), x_labels, rotation=45 if columns > 6 else 0, ha="right" if columns > 6 else "center")
    ax.set_yticks(range(rows), y_labels)
    ax.set_xlabel(x_title)
    ax.set_ylabel(y_title)
    ax.set_title(title, fontsize=10)
    finite = values[np.isfinite(values)]
    low, high = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
    for r in range(rows):
        for c in range(columns):
            # dark text on the bright end of viridis, light text on the dark end
            bright = high > low and (values[r, c] - low) / (high - low) > 0.6
            ax.text(c, r, f"{values[r, c]:.0f}", ha="center", va="center", fontsize=7 if columns > 6 else 9,
                    color="black" if bright else "white")
    return fig


def grid_heatmap(result) -> Figure:
    """Mean return per validation-grid cell of a grid `SuiteResult`: friction scale on x, torso-mass scale on y."""
    cells = result.per_case()
    means = cells.pivot(index="mass_scale", columns="friction_scale", values="mean").sort_index().sort_index(axis=1)
    plan = result.plan
    title = (f"{plan.target.label} on {plan.target.robot.name}: mean return per cell\n"
             f"({plan.options.episodes} episodes, {'stochastic' if plan.options.stochastic else 'deterministic'})")
    return heatmap(means.to_numpy(), x_labels=[f"{f:.2f}" for f in means.columns],
                   y_labels=[f"{m:.2f}" for m in means.index], x_title="friction scale (all geoms)",
                   y_title="torso mass scale", title=title, lower_origin=True)


def swap_heatmap(matrix: pd.DataFrame, title: str) -> Figure:
    """The swap matrix `[agent runs, adversary runs]` of mean returns, first agent run on top."""
    return heatmap(matrix.to_numpy(dtype=float), x_labels=list(matrix.columns), y_labels=list(matrix.index),
                   x_title="adversaries of run", y_title="agent of run", title=title, lower_origin=False)
