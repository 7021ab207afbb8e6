"""The agent a run delivers, chosen on the validation grid (ours, not the paper's: docs/DESIGN.md decision 12).

The paper selects hyper-parameters on the mass x friction validation grid and tests on the holdouts (paper
section 5, REFERENCE 3); it reports the last iterate of each run. A run of the `fast` preset goes further with
the grid: every `validation_every` iterations, and at the last one, it runs its agent on a sub-grid of the
validation grid (`validation_points` values per axis, the grid's first and last included) for
`validation_episodes` sampled-action episodes a cell, and keeps the agent whose mean return is the highest so
far. That agent is the run's `agent.onnx`; the last iterate is `agent_last.onnx` (docs/RUN_DIR.md).

Why: one run's robustness swings from checkpoint to checkpoint by more than it gains with budget. RAP-3 seed 0
of the default's ladder scores 1757, 1024, 1940 and 1325 on the grid at 1M, 2M, 3M and 5M steps
(results/budget-ladder, docs/research/learning-over-budget.md, "Choosing the delivered agent on the validation
grid"), so the last iterate is one draw from a wide spread, and a longer run only draws later. Keeping the best
validated agent makes a longer run a choice among more agents.

The validation episodes are seeded as `rap eval`'s are (`rap.sim.episodes`), from a seed of their own (the
run's seed and VALIDATION_SEED_OFFSET), the same at every validation: agents of one run are compared on common
initial states and action noise. Evaluating the exported agent with `rap.eval.evaluate_cases` on the same cells
and seed gives the same returns (tests/test_validation.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from rap.envs.dynamics import DynamicsSetting, validation_grid
from rap.envs.robots import get_robot
from rap.nets import PolicySpec
from rap.sim.episodes import action_noise_streams, episode_seeds, initial_states
from rap.sim.generic import make_batch
from rap.train.config import TrainConfig
from rap.train.learner import Learner, act_members

__all__ = ["VALIDATION_SEED_OFFSET", "AgentSelection", "Validator", "validation_cells", "validation_seed"]

# the validation episodes' seed is the run's seed plus this: apart from the studies' evaluation seed (0) for
# every run seed below it
VALIDATION_SEED_OFFSET = 1_000_003


def validation_seed(config: TrainConfig) -> int:
    """The seed of a run's validation episodes (`rap.sim.episodes.episode_seeds` takes it as `rap eval` does)."""
    return config.seed + VALIDATION_SEED_OFFSET


def validation_cells(config: TrainConfig) -> list[DynamicsSetting]:
    """The sub-grid a run validates on: `validation_points` of the grid's 11 values per axis, evenly spaced with
    both ends, mass-major `[points**2]` (all 121 cells at 11 points)."""
    grid = validation_grid(config.robot, config.friction_range)
    side = round(len(grid) ** 0.5)
    picks = np.unique(np.round(np.linspace(0, side - 1, config.validation_points)).astype(int))
    return [grid[mass * side + friction] for mass in picks for friction in picks]


@partial(jax.jit, static_argnames=("spec",))
def _sampled_actions(spec: PolicySpec, params: dict, obs_mean, obs_inv_std, obs, noise):
    """The agent's sampled actions ``[N, A]`` for raw observations ``[N, D]`` and standard normal noise ``[N, A]``:
    the rollout's own computation (`act_members`) through member 0."""
    members = jnp.zeros(obs.shape[0], jnp.int32)
    return act_members(spec, params, obs_mean, obs_inv_std, obs, members, noise).actions


class Validator:
    """Runs a learner's agent on the validation cells: C cells x E episodes, one env each, in one batch.

    The batch is built once and reset for each validation; an env leaves the step's `active` mask when its
    episode ends, as in `rap.eval.evaluate_cases`, and the policy runs on all N = C * E rows every step (one
    compiled shape) with the finished rows' actions unused.
    """

    def __init__(self, config: TrainConfig):
        self.config = config
        self.cells = validation_cells(config)
        self.episodes = config.validation_episodes
        robot = get_robot(config.robot)
        num_envs = len(self.cells) * self.episodes
        self.episode_of_env = np.tile(np.arange(self.episodes), len(self.cells))  # [N]
        self.initial_seed, self.action_seed, _ = episode_seeds(validation_seed(config))
        # no adversary acts; its bound and the clamp still set the agent's own action range, as for the exported
        # agent (rap.eval.targets.load_run reads both from policy.json)
        self.sim = make_batch(robot, num_envs, dynamics=[cell for cell in self.cells for _ in range(self.episodes)],
                              adversary_strength=config.resolved_adversary_strength,
                              clamp_perturbed_action=config.clamp_perturbed_action,
                              observe_previous_action=config.observe_previous_action,
                              max_episode_steps=config.max_episode_steps, num_threads=config.physics_threads,
                              seed=self.initial_seed, autoreset=False)
        self.qpos, self.qvel = initial_states(robot, self.episodes, self.initial_seed)

    def returns(self, agent: Learner) -> np.ndarray:
        """Each validation episode's return ``[C, E]`` under the agent's current policy and filter."""
        params, mean, inv_std = agent.act_inputs()
        sim = self.sim
        sim.reset()
        sim.set_state(self.qpos[self.episode_of_env], self.qvel[self.episode_of_env])
        obs = sim.observe()
        noise_stream, _ = action_noise_streams(self.action_seed)
        num_envs = len(self.episode_of_env)
        returns = np.zeros(num_envs)
        active = np.ones(num_envs, dtype=bool)
        while active.any():
            # one row per episode index and step, drawn whichever envs still run (rap.sim.episodes)
            noise = noise_stream.standard_normal((self.episodes, sim.action_dim))[self.episode_of_env]
            actions = np.asarray(_sampled_actions(agent.spec, params, mean, inv_std, obs.astype(np.float32),
                                                  noise.astype(np.float32)), dtype=np.float64)
            result = sim.step(actions, None, active=active)
            returns[result.done] = result.episode_return[result.done]
            active &= ~result.done
            obs = result.obs
        return returns.reshape(len(self.cells), self.episodes)

    def close(self) -> None:
        self.sim.close()


@dataclass
class AgentSelection:
    """The best validated agent so far: its mean validation return, where it was, and its policy file.

    Attributes:
        best_return: the highest mean validation return so far (-inf before the first validation).
        best_iteration, best_env_steps: where that agent was validated (0 before the first).
        best_policy: its `agent.onnx`, as the bytes export writes (b"" before the first).
    """

    best_return: float = -np.inf
    best_iteration: int = 0
    best_env_steps: int = 0
    best_policy: bytes = b""

    def offer(self, mean_return: float, iteration: int, env_steps: int, policy: bytes) -> bool:
        """Keep this agent if it beats the best so far (a tie keeps the earlier); True if it was kept."""
        if not mean_return > self.best_return:
            return False
        self.best_return, self.best_iteration, self.best_env_steps = float(mean_return), iteration, env_steps
        self.best_policy = policy
        return True

    def to_meta(self) -> dict:
        """What a checkpoint's JSON holds of it (the policy goes in an array of its own)."""
        return {"best_return": self.best_return if np.isfinite(self.best_return) else None,
                "best_iteration": self.best_iteration, "best_env_steps": self.best_env_steps}

    @classmethod
    def from_checkpoint(cls, meta: dict | None, policy: np.ndarray | None) -> AgentSelection:
        """The selection a checkpoint holds (`to_meta` and the policy's bytes as uint8); empty when it has none."""
        if not meta or meta.get("best_return") is None or policy is None:
            return cls()
        return cls(float(meta["best_return"]), int(meta["best_iteration"]), int(meta["best_env_steps"]),
                   np.asarray(policy, dtype=np.uint8).tobytes())
