"""One annotated heatmap for every figure of that kind (validation grids, swap matrices), drawn on a bare
`matplotlib.figure.Figure`, so no pyplot state or GUI backend is touched."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["annotated_heatmap"]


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
