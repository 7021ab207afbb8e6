"""How much of a validation's noise no seed removes: the agent's actions nudged by a relative 1e-7.

A run's validation (`rap.train.validation`, docs/DESIGN.md decision 12) plays the same initial states and action
noise at every validation. That pairs two agents' episodes only if an episode does not hang on the last bits of
its actions. This evaluates one agent file on the run's validation episodes (onnxruntime, `rap.eval`) with its
actions multiplied by 1 + k * 1e-7 for k = 0 .. NUDGES-1, and prints each mean and their standard deviation: a
trained Hopper's 1000-step episodes are chaotic, and a nudge far below any rounding that matters gives another
draw of nearly every episode.

    python benchmarks/validation_noise.py results/budget-ladder/rap3-validated-kept/seed1/run [--agent agent_last.onnx]
                                          [--nudges 8]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from rap.eval.runner import evaluate_cases
from rap.eval.suites import SuiteCase
from rap.train.run import read_config
from rap.train.validation import validation_cells, validation_seed

from choose_validated import run_target  # a lone agent file with its run's clamp, as `rap eval` takes the run

RELATIVE_NUDGE = 1e-7  # about float32's resolution (1.2e-7): a change of the action's last bit


class NudgedPolicy:
    """An `ActionSource` whose actions are another's times 1 + `nudge`."""

    force_adversary = None

    def __init__(self, inner, nudge: float):
        self.inner, self.nudge = inner, nudge
        self.name, self.obs_dim, self.action_dim, self.can_sample = (inner.name, inner.obs_dim, inner.action_dim,
                                                                     inner.can_sample)

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        return self.inner.act(obs, noise) * (1 + self.nudge)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a run directory (its config gives the validation episodes)")
    parser.add_argument("--agent", default="agent_last.onnx", help="the agent file in the run directory")
    parser.add_argument("--nudges", type=int, default=8)
    args = parser.parse_args()
    config = read_config(args.run)
    cases = [SuiteCase(cell) for cell in validation_cells(config)]
    base = run_target(args.run / args.agent, config)
    returns = []
    for k in range(args.nudges):
        target = dataclasses.replace(base, agent=NudgedPolicy(base.agent, k * RELATIVE_NUDGE))
        table = evaluate_cases(target, cases, config.validation_episodes, seed=validation_seed(config),
                               num_threads=1, progress=False)
        returns.append(table["return"].to_numpy())
    means = [float(r.mean()) for r in returns]
    changed = [int((np.abs(r - returns[0]) > 1e-4 * np.abs(returns[0])).sum()) for r in returns[1:]]
    print(f"{args.run / args.agent}: {len(returns[0])} validation episodes; means "
          f"{', '.join(f'{m:.0f}' for m in means)}; std {np.std(means, ddof=1):.1f}; episodes changed by each "
          f"nudge {', '.join(map(str, changed))}")


if __name__ == "__main__":
    main()
