"""The swap matrix (REFERENCE 5): the agent of each run against the adversaries of every run.

Cell (i, j) is the mean return of run i's agent over all of run j's adversaries, each in turn, and over the
episodes: every adversary gets the same number of episodes, so this is also the mean of the per-adversary means.
The paper's matrix compares the diagonal (an agent against its own adversaries) with the rest.
Rows and columns are both in the sorted order of the run names.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import pandas as pd

from rap.envs.dynamics import DynamicsSetting
from rap.eval.runner import check_episodes, check_sampling, evaluate_cases
from rap.eval.suites import DEFAULT_EPISODES, SuiteCase
from rap.eval.tables import write_csv, write_figure
from rap.eval.targets import EvalTarget, load_run
from rap.util.errors import UserError
from rap.util.files import atomic_write
from rap.util.heatmap import swap_matrix_heatmap
from rap.util.text import action_mode, counted

__all__ = ["SwapResult", "load_swap_runs", "swap_matrix", "write_swap_result"]

CORNER = "agent_run \\ adversary_run"  # the matrix's header cell says which axis is which


def load_swap_runs(run_dirs: list[str]) -> list[EvalTarget]:
    """The runs, checked to share a robot, an observation and eps, each with adversaries; sorted by name."""
    if not run_dirs:
        raise UserError("rap swap needs at least one run directory")
    targets = [load_run(d) for d in run_dirs]
    labels = [t.label for t in targets]
    if len(set(labels)) != len(labels):
        # the same directory name under different parents: the full paths tell them apart
        targets = [replace(t, label=os.path.normpath(t.source)) for t in targets]
        labels = [t.label for t in targets]
        if len(set(labels)) != len(labels):
            raise UserError(f"a run directory is listed twice among {run_dirs}; list each run once")
    first = targets[0]
    for target in targets:
        if not target.adversaries:
            raise UserError(f"run {target.label} has no adversaries; every run of a swap matrix brings its "
                            "adversaries (train it with adversaries, or leave it out)")
        facts = (target.robot.name, target.agent.obs_dim, target.adversary_strength, target.force_adversary)
        expected = (first.robot.name, first.agent.obs_dim, first.adversary_strength, first.force_adversary)
        if facts != expected:
            raise UserError(f"runs {first.label} and {target.label} differ in (robot, observation size, "
                            f"adversary strength, force adversary): {expected} against {facts}; swap runs of "
                            "one configuration")
    return sorted(targets, key=lambda t: t.label)


@dataclass(frozen=True)
class SwapResult:
    """`long`: one row per episode (agent_run, adversary_run, adversary, episode, return, length);
    `matrix` `[runs, runs]`: mean return, rows = agent run, columns = adversary run, both sorted."""

    long: pd.DataFrame
    matrix: pd.DataFrame
    episodes_per_adversary: int
    stochastic: bool
    seed: int


def swap_matrix(run_dirs: list[str], *, episodes: int | None = None, stochastic: bool = True, seed: int = 0,
                num_threads: int | None = None, progress: bool = True) -> SwapResult:
    """Evaluate every run's agent against every run's adversaries on the nominal robot.

    One batch per agent: all adversaries of all runs x `episodes` episodes each (default 20), each env with one
    adversary.
    """
    episodes = DEFAULT_EPISODES if episodes is None else check_episodes(episodes)
    runs = load_swap_runs(run_dirs)
    cases = [SuiteCase(DynamicsSetting(), adversary, f"{run.label}:{k}")
             for run in runs for k, adversary in enumerate(run.adversaries)]
    adversary_run = [run.label for run in runs for _ in run.adversaries]
    adversary_index = [k for run in runs for k in range(len(run.adversaries))]
    if stochastic:  # checked for every run before the first batch runs
        for run in runs:
            check_sampling(run, cases)
    tables = []
    for agent_run in runs:
        table = evaluate_cases(agent_run, cases, episodes, stochastic=stochastic, seed=seed,
                               num_threads=num_threads, progress=progress, desc=f"swap {agent_run.label}")
        tables.append(pd.DataFrame({
            "agent_run": agent_run.label,
            "adversary_run": [adversary_run[c] for c in table["case"]],
            "adversary": [adversary_index[c] for c in table["case"]],
            "episode": table["episode"], "return": table["return"], "length": table["length"],
        }))
    long = pd.concat(tables, ignore_index=True)
    labels = [run.label for run in runs]
    matrix = (long.groupby(["agent_run", "adversary_run"])["return"].mean().unstack("adversary_run")
              .reindex(index=labels, columns=labels))
    matrix.index.name = CORNER
    matrix.columns.name = None
    return SwapResult(long, matrix, episodes, stochastic, seed)


def write_swap_result(result: SwapResult, out_dir: str) -> list[str]:
    """Write swap.csv (the matrix), swap_long.csv (tidy), swap.png and a README.md saying how to read them."""
    paths = [os.path.join(out_dir, name) for name in ("swap.csv", "swap_long.csv", "swap.png", "README.md")]
    write_csv(result.matrix, paths[0], index=True)
    write_csv(result.long, paths[1])
    mode = action_mode(result.stochastic)
    write_figure(swap_matrix_heatmap(result.matrix, f"swap matrix: mean return\n("
                                             f"{counted(result.episodes_per_adversary, 'episode')} per adversary, "
                                             f"{mode})"), paths[2])
    readme = (
        "# Swap matrix\n\n"
        "swap.csv: rows = agent run, columns = adversary run, both in sorted order of the run directory names "
        f"({', '.join(result.matrix.index)}). Cell = mean return of the row's agent over all adversaries of the "
        f"column's run, each in turn, {counted(result.episodes_per_adversary, 'episode')} each, nominal dynamics, "
        f"{mode}, seed {result.seed}.\n"
        "swap_long.csv: one row per episode (agent_run, adversary_run, adversary index, episode, return, "
        "length).\n"
    )

    def write_readme(tmp: str) -> None:
        with open(tmp, "w") as file:
            file.write(readme)

    atomic_write(paths[3], write_readme)
    return paths
