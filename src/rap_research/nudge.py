"""How much of a validation's noise no seed removes: the agent's actions nudged by a relative 1e-7.

A run's validation (`rap.train.validation`, DESIGN decision 12) plays the same initial states and action noise
at every validation. That pairs two agents' episodes only if an episode does not hang on the last bits of its
actions. `nudge` evaluates one agent file on the run's validation episodes (onnxruntime, `rap.eval`) with its
actions multiplied by 1 + k * 1e-7 for k = 0 .. NUDGES-1, and prints each mean and their standard deviation: a
trained Hopper's 1000-step episodes are chaotic, and a nudge far below any rounding that matters gives another
draw of nearly every episode.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rap.eval.runner import evaluate_cases
from rap.eval.suites import SuiteCase
from rap.train.run import read_config
from rap.train.validation import validation_cells, validation_seed
from rap.util.errors import UserError

from rap_research.evaluate import run_target

__all__ = ["NudgedPolicy", "validation_noise"]

RELATIVE_NUDGE = 1e-7  # about float32's resolution (1.2e-7): a change of the action's last bit


class NudgedPolicy:
    """An `ActionSource` (rap.eval.policy) whose actions are another's times 1 + `nudge`."""

    force_adversary = None

    def __init__(self, inner, nudge: float):
        self.inner, self.nudge = inner, nudge
        self.name, self.obs_dim, self.action_dim, self.can_sample = (inner.name, inner.obs_dim, inner.action_dim,
                                                                     inner.can_sample)

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        return self.inner.act(obs, noise) * (1 + self.nudge)


def validation_noise(run_dir: Path, agent: str, nudges: int, log: Callable[[str], None]) -> list[float]:
    """The agent file's mean return on the run's validation episodes under each nudge `[nudges]`, printed with
    their standard deviation and how many episodes each nudge changed."""
    if nudges < 2:
        raise UserError(f"--nudges must be 2 or more (the unnudged agent and at least one nudge), got {nudges}")
    config = read_config(Path(run_dir))
    if not (Path(run_dir) / agent).is_file():
        raise UserError(f"{Path(run_dir) / agent} does not exist; give --agent the name of an agent file of the run")
    cases = [SuiteCase(cell) for cell in validation_cells(config)]
    base = run_target(Path(run_dir) / agent, config)
    returns = []
    for k in range(nudges):
        target = dataclasses.replace(base, agent=NudgedPolicy(base.agent, k * RELATIVE_NUDGE))
        table = evaluate_cases(target, cases, config.validation_episodes, seed=validation_seed(config),
                               num_threads=1, progress=False)
        returns.append(table["return"].to_numpy())
    means = [float(r.mean()) for r in returns]
    changed = [int((np.abs(r - returns[0]) > 1e-4 * np.abs(returns[0])).sum()) for r in returns[1:]]
    log(f"{Path(run_dir) / agent}: {len(returns[0])} validation episodes; means {', '.join(f'{m:.0f}' for m in means)}"
        f"; std {np.std(means, ddof=1):.1f}; episodes changed by each nudge {', '.join(map(str, changed))}")
    return means
