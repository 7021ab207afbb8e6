"""The `attack` suite: a fresh adversary trained with PPO against the frozen agent (paper hypothesis H1).

RAP's claim is that an agent trained against a population is harder to exploit. The direct measurement is to
freeze the trained agent, train a new adversary of the same strength eps against it (reward = minus the
agent's, REFERENCE 1) for a given number of steps with several seeds, and report the agent's return under each
trained attacker beside its nominal return. The attacker trains with the same loop as `rap train` (its
frozen-agent mode, `fast` preset), attacking the agent as it is evaluated: sampled actions unless
`--deterministic`.

`--attack-adversary force` trains fresh force adversaries instead (RARL's kind, `rap.envs.adversaries`): with
the target's own bodies and bound when it was trained against force adversaries, else the robot's defaults.
Its results are files of their own (`eval/attack_force.*`), so that a study can attack every agent with both
kinds and compare agents on equal footing.
"""

from __future__ import annotations

import jax
import numpy as np

from rap.envs.adversaries import ADVERSARY_KINDS, ForceAdversary, force_adversary_for
from rap.envs.dynamics import DynamicsSetting
from rap.nets import member_distribution
from rap.eval.policy import ActionSource
from rap.eval.suites import Suite, SuiteCase, SuiteOptions, register_suite
from rap.eval.targets import EvalTarget
from rap.train.config import make_config
from rap.train.learner import Learner
from rap.train.loop import Trainer
from rap.util.errors import UserError
from rap.util.progress import progress_bar

__all__ = ["LearnerAdversary", "train_attacker"]


# one compiled forward per policy shape, shared by every attacker (each seed's attacker has the same spec)
_member_distribution = jax.jit(member_distribution, static_argnums=0)


class LearnerAdversary:
    """Member `member` of a trained adversary population as an `ActionSource` (actions clipped to `bound`: eps,
    or 1 for a force adversary, whose `force_adversary` says what its outputs push)."""

    can_sample = True

    def __init__(self, learner: Learner, member: int, bound: float, name: str,
                 force_adversary: ForceAdversary | None = None):
        self.member, self.bound, self.name = member, bound, name
        self.force_adversary = force_adversary
        self.obs_dim = learner.normalizer.dim
        self.action_dim = learner.spec.act_dim
        self.spec = learner.spec
        params = jax.device_get(learner.state.params["policy"])
        self.params = jax.tree_util.tree_map(lambda leaf: leaf[member], params)  # this member's weights
        mean, inv_std = learner.normalizer.affine()
        self.obs_mean, self.obs_inv_std = mean[member], inv_std[member]

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """Actions `[B, A]`: the clipped mean, or with `noise` (standard normal `[B, A]`) the Gaussian sample
        mean + std * noise (the simulator clips it to eps)."""
        normalized = (np.asarray(obs, dtype=np.float32) - self.obs_mean) * self.obs_inv_std
        mean, log_std = (np.asarray(x, dtype=np.float64)
                         for x in _member_distribution(self.spec, self.params, normalized))
        if noise is None:
            return np.clip(mean, -self.bound, self.bound)
        return mean + np.exp(log_std) * noise


def attack_force(target: EvalTarget) -> ForceAdversary:
    """A force attacker's bodies and bound: the target's own force adversaries', else the robot's defaults."""
    return target.force_adversary if target.force_adversary is not None else force_adversary_for(target.robot)


def train_attacker(target: EvalTarget, steps: int, seed: int, stochastic: bool = True,
                   progress: bool = True, physics_threads: int | None = None,
                   kind: str = "action") -> LearnerAdversary:
    """Train one fresh adversary of `kind` ("action" or "force") against `target`'s frozen agent for `steps`
    env steps (`physics_threads` MuJoCo threads; None: the preset's)."""
    if steps <= 0:
        raise UserError(f"attack steps must be > 0, got {steps}")
    if kind not in ADVERSARY_KINDS:
        raise UserError(f"unknown attack adversary {kind!r}; choose {' or '.join(ADVERSARY_KINDS)}")
    threads = {} if physics_threads is None else {"physics_threads": physics_threads}
    force = attack_force(target) if kind == "force" else None
    if force is not None:
        threads.update(adversary_kind="force", force_bodies=force.bodies, force_bound=force.bound)
    config = make_config(target.robot.key, num_adversaries=1, total_steps=steps, seed=seed, preset="fast",
                         adversary_strength=target.adversary_strength,
                         observe_previous_action=target.observe_previous_action,
                         clamp_perturbed_action=target.clamp_perturbed_action, **threads)
    rng = np.random.default_rng(seed)
    agent = target.agent

    def frozen_agent(obs: np.ndarray) -> np.ndarray:
        return agent.act(obs, rng.standard_normal((len(obs), agent.action_dim)) if stochastic else None)

    trainer = Trainer(config, frozen_agent=frozen_agent)
    with progress_bar(total=config.num_iterations * config.samples_per_iteration, unit="step", unit_scale=True,
                      desc=f"attack seed {seed}", disable=not progress, leave=False) as bar:
        while trainer.iteration < config.num_iterations:
            trainer.iterate()
            bar.update(config.samples_per_iteration)
    trainer.close()
    if force is not None:
        return LearnerAdversary(trainer.adversaries, 0, 1.0, f"attack_force_seed{seed}", force)
    return LearnerAdversary(trainer.adversaries, 0, target.adversary_strength, f"attack_seed{seed}")


def _attack_cases(target: EvalTarget, options: SuiteOptions) -> list[SuiteCase]:
    if options.attack_seeds < 1:
        raise UserError(f"the attack suite needs at least one attacker seed, got {options.attack_seeds}")
    cases = [SuiteCase(DynamicsSetting())]  # the agent's own nominal return, beside the attacked ones
    for k in range(options.attack_seeds):
        attacker: ActionSource = train_attacker(target, options.attack_steps, seed=options.seed + k,
                                                stochastic=options.stochastic, progress=options.progress,
                                                physics_threads=options.physics_threads,
                                                kind=options.attack_adversary)
        cases.append(SuiteCase(DynamicsSetting(), attacker, attacker.name))
    return cases


def _attack_file_stem(robot, options: SuiteOptions) -> str:
    return "attack" if options.attack_adversary == "action" else f"attack_{options.attack_adversary}"


register_suite(Suite("attack", "fresh adversaries trained against the frozen agent (paper hypothesis H1)",
                     _attack_cases, in_all=False, file_stem=_attack_file_stem))
