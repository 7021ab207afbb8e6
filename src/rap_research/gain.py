"""Does an agent expect weaker actuators than the robot has? Its nominal return with its actions scaled down.

For each run, the agent is evaluated on the nominal robot with its clipped action multiplied by a gain g (0.7,
0.8, 0.9 and 1.0, the agent as it is), sampled actions as the studies evaluate, with how often it commands its
bound (|a| > 0.99 in any dimension of a step's action rows). With `adversaries`, also each of the run's
adversaries on the nominal robot: the return against it, its clipped push's mean and std per dimension, the
return against that mean push held constant, and the push's slope on the agent's own clipped action per
dimension (least squares over the steps): an adversary that opposes the agent's command in proportion to it is
a weaker actuator of gain 1 + slope, whatever the sign of its mean push.

An agent that scores far better at g < 1 than at g = 1 has learned for an actuator weaker than the nominal one
(REFERENCE 14: MuJoCo's ctrlrange clamp makes a push of random sign a mean weakening of a saturated agent).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from rap.envs.dynamics import DynamicsSetting
from rap.eval import load_run
from rap.eval.policy import OnnxPolicy
from rap.eval.runner import evaluate_cases
from rap.eval.suites import SuiteCase

__all__ = ["GAINS", "gain_probe"]

GAINS = (0.7, 0.8, 0.9, 1.0)


class _Wrapped:
    """An `ActionSource` that passes `source`'s sizes, name and sampling ability on (rap.eval.policy)."""

    def __init__(self, source):
        self.source, self.rows = source, []
        self.name, self.obs_dim, self.action_dim = source.name, source.obs_dim, source.action_dim
        self.can_sample, self.force_adversary = source.can_sample, getattr(source, "force_adversary", None)


class ScaledAgent(_Wrapped):
    """The wrapped agent's clipped action times `gain`; keeps every clipped action row `[B, A]`."""

    def __init__(self, source, gain: float, bound: float):
        super().__init__(source)
        self.gain, self.bound = gain, bound

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        action = np.clip(self.source.act(obs, noise), -self.bound, self.bound)
        self.rows.append(action)
        return self.gain * action


class RecordedAdversary(_Wrapped):
    """The wrapped adversary, keeping its clipped pushes `[B, A]`."""

    def __init__(self, source, eps: float):
        super().__init__(source)
        self.eps = eps

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        action = self.source.act(obs, noise)
        self.rows.append(np.clip(action, -self.eps, self.eps))
        return action


class ConstantPush(_Wrapped):
    """An adversary that pushes `push` `[A]` at every step, whatever it observes (a stand-in for a member's mean)."""

    def __init__(self, source, push: np.ndarray):
        super().__init__(source)
        self.push = np.asarray(push, dtype=np.float64)

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        return np.broadcast_to(self.push, (len(obs), self.action_dim)).copy()


def gain_probe(run_dir: str, episodes: int, adversaries: bool, log: Callable[[str], None],
               agent_file: str | None = None) -> None:
    """Print the run's agent (or `agent_file`, another agent of the same run: a ladder's agent_<budget>.onnx)
    at each gain, and with `adversaries` what each of the run's adversaries does to it."""
    target = load_run(run_dir)
    if agent_file is not None:
        target = dataclasses.replace(target, agent=OnnxPolicy(agent_file))
    bound = target.robot.action_bound
    cells = []
    for gain in GAINS:
        agent = ScaledAgent(target.agent, gain, bound)
        table = evaluate_cases(dataclasses.replace(target, agent=agent), [SuiteCase(DynamicsSetting())], episodes,
                               progress=False)
        saturated = float((np.abs(np.concatenate(agent.rows)) > 0.99 * bound).mean())
        cells.append(f"x{gain:g}: {table['return'].mean():.0f} (at the bound {saturated:.2f})")
    log(f"{run_dir}\n  nominal, agent's action scaled: " + " | ".join(cells))
    if not adversaries:
        return
    for k, source in enumerate(target.adversaries):
        recorded, agent = RecordedAdversary(source, target.adversary_strength), ScaledAgent(target.agent, 1.0, bound)
        table = evaluate_cases(dataclasses.replace(target, agent=agent),
                               [SuiteCase(DynamicsSetting(), recorded, str(k))], episodes, progress=False)
        pushes, actions = np.concatenate(recorded.rows), np.concatenate(agent.rows)  # [steps x envs, A] each
        mean_push = pushes.mean(0)
        centred = actions - actions.mean(0)
        slope = (centred * (pushes - mean_push)).mean(0) / np.maximum((centred**2).mean(0), 1e-12)
        constant = evaluate_cases(target, [SuiteCase(DynamicsSetting(), ConstantPush(source, mean_push), f"{k}")],
                                  episodes, progress=False)
        log(f"  adversary {k}: return {table['return'].mean():.0f}, push mean {np.round(mean_push, 3)}, std "
            f"{np.round(pushes.std(0), 3)}, slope on the agent's action {np.round(slope, 3)}; its mean push as a "
            f"constant: return {constant['return'].mean():.0f}")
