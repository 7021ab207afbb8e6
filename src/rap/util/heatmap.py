"""One annotated heatmap for every figure of that kind (validation grids, swap matrices), drawn on a bare
`matplotlib.figure.Figure`, so no pyplot state or GUI backend is touched."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

__all__ = ["annotated_heatmap", "grid_cells_heatmap", "swap_matrix_heatmap"]


def annotated_heatmap(values: np.ndarray, *, x_labels: list[str], y_labels: list[str], x_title: str,
                      y_title: str, title: str, lower_origin: bool) -> Figure:
    """An annotated heatmap of `values` `[rows, columns]`; row 0 at the bottom when `lower_origin`."""
    rows, columns = values.shape
    # wide enough for a two-line title even for a 2 x 2 swap matrix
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


def swap_matrix_heatmap(matrix: pd.DataFrame, title: str) -> Figure:
    """A swap matrix `[agent runs, adversary runs]` of mean returns, first agent run on top."""
    return annotated_heatmap(matrix.to_numpy(dtype=float), x_labels=list(matrix.columns), y_labels=list(matrix.index),
                             x_title="adversaries of run", y_title="agent of run", title=title, lower_origin=False)


def grid_cells_heatmap(cells: pd.DataFrame, title: str) -> Figure:
    """Mean return per validation-grid cell, from rows with `mass_scale`, `friction_scale` and `mean`: friction
    scale on x, torso-mass scale on y, as in the paper's figures."""
    means = cells.pivot(index="mass_scale", columns="friction_scale", values="mean").sort_index().sort_index(axis=1)
    return annotated_heatmap(means.to_numpy(dtype=float), x_labels=[f"{f:.2f}" for f in means.columns],
                             y_labels=[f"{m:.2f}" for m in means.index], x_title="friction scale (all geoms)",
                             y_title="torso mass scale", title=title, lower_origin=True)
