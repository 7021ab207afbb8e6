"""Does an agent expect weaker actuators than the robot has? Its nominal return with its actions scaled down.

For each run, evaluates the agent on the nominal robot with its clipped action multiplied by a gain g (0.7, 0.8,
0.9 and 1.0, the agent as it is), sampled actions as the studies evaluate, and reports how often it commands
its bound (|a| > 0.99 in any dimension of a step's action rows). With `--adversaries`, also each of the run's
adversaries on the nominal robot: the return against it and its clipped push's mean and std per dimension.

An agent that scores far better at g < 1 than at g = 1 has learned for an actuator weaker than the nominal one
(REFERENCE 14: MuJoCo's ctrlrange clamp makes a push of random sign a mean weakening of a saturated agent).

    python benchmarks/gain_probe.py RUN_DIR [RUN_DIR ...] [--episodes 10] [--adversaries]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from rap.envs.dynamics import DynamicsSetting
from rap.eval import load_run
from rap.eval.runner import evaluate_cases
from rap.eval.suites import SuiteCase

GAINS = (0.7, 0.8, 0.9, 1.0)


class ScaledAgent:
    """An `ActionSource` whose action is `gain` times the wrapped agent's clipped one; keeps every action row."""

    def __init__(self, source, gain: float, bound: float):
        self.source, self.gain, self.bound, self.rows = source, gain, bound, []
        self.name, self.obs_dim, self.action_dim = source.name, source.obs_dim, source.action_dim
        self.can_sample = source.can_sample

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        action = np.clip(self.source.act(obs, noise), -self.bound, self.bound)
        self.rows.append(action)
        return self.gain * action


class RecordedAdversary:
    """An adversary `ActionSource` that keeps its clipped pushes `[B, A]`."""

    def __init__(self, source, eps: float):
        self.source, self.eps, self.rows = source, eps, []
        self.name, self.obs_dim, self.action_dim = source.name, source.obs_dim, source.action_dim
        self.can_sample, self.force_adversary = source.can_sample, getattr(source, "force_adversary", None)

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        action = self.source.act(obs, noise)
        self.rows.append(np.clip(action, -self.eps, self.eps))
        return action


def probe(run_dir: str, episodes: int, adversaries: bool) -> None:
    target = load_run(run_dir)
    bound = target.robot.action_bound
    cells = []
    for gain in GAINS:
        agent = ScaledAgent(target.agent, gain, bound)
        table = evaluate_cases(dataclasses.replace(target, agent=agent), [SuiteCase(DynamicsSetting())], episodes,
                               progress=False)
        saturated = float((np.abs(np.concatenate(agent.rows)) > 0.99 * bound).mean())
        cells.append(f"x{gain:g}: {table['return'].mean():.0f} (at the bound {saturated:.2f})")
    print(f"{run_dir}\n  nominal, agent's action scaled: " + " | ".join(cells), flush=True)
    if not adversaries:
        return
    for k, source in enumerate(target.adversaries):
        recorded = RecordedAdversary(source, target.adversary_strength)
        table = evaluate_cases(target, [SuiteCase(DynamicsSetting(), recorded, str(k))], episodes, progress=False)
        pushes = np.concatenate(recorded.rows)
        print(f"  adversary {k}: return {table['return'].mean():.0f}, push mean {np.round(pushes.mean(0), 3)}, "
              f"std {np.round(pushes.std(0), 3)}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run directories")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--adversaries", action="store_true", help="also each adversary's return and pushes")
    args = parser.parse_args()
    for run_dir in args.runs:
        probe(run_dir, args.episodes, args.adversaries)


if __name__ == "__main__":
    main()
