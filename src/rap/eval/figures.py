"""The validation-grid heatmap of an evaluation result (friction on x, mass on y, as in the paper's figures);
the drawing itself, shared with the report and the swap matrix, is rap.util.heatmap."""

from __future__ import annotations

from matplotlib.figure import Figure

from rap.util.heatmap import grid_cells_heatmap

__all__ = ["grid_heatmap"]


def grid_heatmap(result) -> Figure:
    """Mean return per validation-grid cell of a grid `SuiteResult`: friction scale on x, torso-mass scale on y."""
    plan = result.plan
    title = (f"{plan.target.label} on {plan.target.robot.name}: mean return per cell\n"
             f"({plan.options.figure_note})")
    return grid_cells_heatmap(result.per_case(), title)
