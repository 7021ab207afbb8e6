"""The report's figures, drawn on bare `matplotlib.figure.Figure`s (no pyplot state, no GUI backend)."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from rap.util.names import ENV_STEPS

__all__ = ["attack_figure", "friction_profile_figure", "learning_curve_figure", "noise_figure",
           "performance_profile_figure", "posture_figure", "spread_bars", "sweep_figure"]


def spread_bars(std) -> np.ndarray | None:
    """Error bars from a std across seeds: None (no bars at all) where every value is NaN, as for one seed, and
    NaN (no bar) for each point without a spread, never a zero-length bar that would read as an exact number."""
    values = np.asarray(pd.Series(std, dtype=float))
    return None if not np.isfinite(values).any() else values


def sweep_figure(sweep: pd.DataFrame, title: str) -> Figure:
    """Grid and holdout mean return (+- std across seeds where there are two or more) against the number of
    adversaries, with the paper's published points as open markers."""
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.add_subplot()
    for suite, color in (("grid", "tab:blue"), ("holdout", "tab:orange")):
        ours = sweep[np.isfinite(sweep[f"{suite}_mean"])]
        if len(ours):
            ax.errorbar(ours["num_adversaries"], ours[f"{suite}_mean"], yerr=spread_bars(ours[f"{suite}_std"]),
                        marker="o", color=color, capsize=3, label=f"{suite} (ours)")
        paper = sweep[np.isfinite(sweep[f"{suite}_published"])]
        if len(paper):
            ax.plot(paper["num_adversaries"], paper[f"{suite}_published"], linestyle="--", marker="o",
                    markerfacecolor="none", color=color, label=f"{suite} (paper)")
    ax.set_xlabel("number of adversaries (0 = PPO)")
    ax.set_ylabel("mean return")
    ax.set_xticks(sorted(sweep["num_adversaries"].unique()))
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return fig


def learning_curve_figure(curves: pd.DataFrame, methods: list[str], title: str,
                          std_curves: pd.DataFrame | None = None,
                          validation_curves: pd.DataFrame | None = None,
                          adversary_std_curves: pd.DataFrame | None = None) -> Figure:
    """Training episode return against env steps, one line per method (mean over seeds, with a band of +- their
    std where there are two or more); with `std_curves`, a panel of the agent policy's std (training health: a
    std that collapses towards 0 stops exploring, REFERENCE 11); with `adversary_std_curves`, one of the
    adversaries' action std (how far they have settled on a push); with `validation_curves`, one of the agents'
    mean validation return (the run's choice of its delivered agent, docs/DESIGN.md decision 12)."""
    panels = [(curves, "training episode return", False)]
    if std_curves is not None and len(std_curves):
        panels.append((std_curves, "agent policy std (mean over action dims)", True))
    if adversary_std_curves is not None and len(adversary_std_curves):
        panels.append((adversary_std_curves, "adversaries' action std (mean over them)", True))
    if validation_curves is not None and len(validation_curves):
        panels.append((validation_curves, "validation return (sub-grid, sampled)", False))
    # a curve of few points gets a marker on each: validation comes every 100 iterations, or once in a short run,
    # and a line through a single point draws nothing at all (issue 39)
    few_points = 30
    fig = Figure(figsize=(6.4, 4.0 * len(panels)), layout="constrained")
    axes = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    for ax, (table, label, log_scale) in zip(axes, panels):
        for index, method in enumerate(methods):
            curve = table[table["method"] == method]
            if not len(curve):
                continue
            steps, mean, std = curve[ENV_STEPS], curve["mean"], curve["std"].fillna(0.0)
            # a method keeps its colour in every panel, also in one that shows only some of the methods
            (line,) = ax.plot(steps, mean, marker="o" if len(curve) <= few_points else None, markersize=4,
                              label=method, color=f"C{index % 10}")
            if curve["seeds"].max() > 1 and len(curve) == 1:  # a band over one x has no width: an error bar
                ax.errorbar(steps, mean, yerr=std, color=line.get_color(), capsize=3, linestyle="none")
            elif curve["seeds"].max() > 1:  # one seed has no spread to draw
                ax.fill_between(steps, mean - std, mean + std, color=line.get_color(), alpha=0.2)
        ax.set_xlabel("env steps")
        ax.set_ylabel(label)
        if log_scale:
            ax.set_yscale("log")
        ax.legend(fontsize=8)
    axes[0].set_title(title, fontsize=10)
    return fig


def attack_figure(attacks: pd.DataFrame, title: str) -> Figure:
    """Per method, the agents' nominal return beside their return under fresh adversaries (the mean over
    attackers, and the most damaging attacker), each a bar of the mean over seeds with the std as error bar
    (none for one seed)."""
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.add_subplot()
    positions = np.arange(len(attacks))
    width = 0.27
    for offset, (name, label, color) in enumerate((("nominal", "no adversary", "tab:blue"),
                                                   ("attacked", "fresh adversaries (mean)", "tab:orange"),
                                                   ("worst", "most damaging fresh adversary", "tab:red"))):
        ax.bar(positions + (offset - 1) * width, attacks[f"{name}_mean"], width,
               yerr=spread_bars(attacks[f"{name}_std"]), capsize=3, color=color, label=label)
    ax.set_xticks(positions, attacks["method"])
    ax.set_ylabel("mean return")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return fig


def noise_figure(table: pd.DataFrame, methods: list[str], title: str) -> Figure:
    """Mean return (+- std across seeds where there are two or more) against the Gaussian noise scale, on
    observations (left) and actions (right), one line per method; `table` is `rap.report.tables.noise_table`'s."""
    fig = Figure(figsize=(9.0, 3.8), layout="constrained")
    panels = fig.subplots(1, 2, sharey=True)
    for ax, target in zip(panels, ("observation", "action")):
        for method in methods:
            rows = table[(table["method"] == method) & table["setting"].str.startswith(f"{target} gaussian ")]
            nominal = table[(table["method"] == method) & (table["setting"] == "nominal")]
            scales = [0.0] + [float(s.split()[2]) for s in rows["setting"]]
            means = list(nominal["mean"]) + list(rows["mean"])
            stds = list(nominal["std"]) + list(rows["std"])
            if len(scales) == len(means):
                ax.errorbar(scales, means, yerr=spread_bars(stds), marker="o", capsize=3, label=method)
        ax.set_xlabel(f"{target} noise std (per dimension)")
        ax.set_title(target, fontsize=10)
    panels[0].set_ylabel("mean return")
    panels[1].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    return fig


def friction_profile_figure(profile: pd.DataFrame, methods: list[str], title: str) -> Figure:
    """One panel per method, one line per seed: the grid return at each friction scale, averaged over the
    masses (`rap.report.tables.friction_profile`). Seeds are drawn apart, not averaged, so that one whose gait
    needs friction is seen as itself."""
    shown = [method for method in methods if (profile["method"] == method).any()]
    fig = Figure(figsize=(3.2 * max(1, len(shown)) + 0.8, 3.6), layout="constrained")
    axes = fig.subplots(1, max(1, len(shown)), sharey=True, squeeze=False)[0]
    for ax, method in zip(axes, shown):
        rows = profile[profile["method"] == method]
        for seed, line in rows.groupby("seed", sort=True):
            ax.plot(line["friction_scale"], line["return"], marker="o", markersize=3, label=f"seed {seed}")
        ax.set_title(method, fontsize=10)
        ax.set_xlabel("friction scale")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("mean return over the masses")
    fig.suptitle(title, fontsize=10)
    return fig


def performance_profile_figure(profiles: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                               thresholds: np.ndarray, title: str, measure: str) -> Figure:
    """Fraction of (seed, setting) scores above each return threshold, one line per method with its 95% band
    from resampling whole seeds (rap.report.statistics.performance_profile; `profiles` maps a method to its
    (fraction, lower, upper), each [thresholds]): a line that lies above another everywhere is better at every
    threshold (Agarwal et al. 2021, docs/STATISTICS.md)."""
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.add_subplot()
    for method, (fraction, low, high) in profiles.items():
        (line,) = ax.plot(thresholds, fraction, label=method)
        ax.fill_between(thresholds, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    ax.set_xlabel(f"{measure} return threshold")
    ax.set_ylabel("fraction of (seed, test) scores above it")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return fig


def posture_figure(seeds: pd.DataFrame, methods: list[str], title: str) -> Figure:
    """Each seed's nominal return, one column of points per method (`rap.report.tables.posture_seeds`): filled
    where the seed runs upright, a cross where its torso is down most of the time. Points of a column are spread
    sideways by seed, so that equal returns stay apart."""
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.add_subplot()
    kinds = ((True, "o", "C0", "upright"), (False, "x", "C3", "torso down most of the time"))
    labelled = set()
    for column, method in enumerate(methods):
        chosen = seeds[seeds["method"] == method].sort_values("seed")
        offsets = np.linspace(-0.25, 0.25, len(chosen)) if len(chosen) > 1 else np.zeros(len(chosen))
        x, y, upright = column + offsets, chosen["return"].to_numpy(), chosen["upright"].to_numpy(dtype=bool)
        for kind, marker, color, label in kinds:
            picked = upright == kind
            if picked.any():
                ax.scatter(x[picked], y[picked], marker=marker, color=color,
                           label=None if label in labelled else label)
                labelled.add(label)
    ax.set_xticks(range(len(methods)), methods, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("nominal return (mean over the seed's episodes)")
    ax.set_title(title, fontsize=10)
    if labelled:
        ax.legend(fontsize=8)
    return fig
