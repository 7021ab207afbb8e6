"""The generic backend: N copies of a robot file's own Gymnasium env behind `RobotBatch`'s interface.

A robot read from a TOML file (`rap.envs.robot_file`) has no description for the batched simulator, so its
batch is its env itself, N times: each copy is stepped with `env.step` in turn, in this thread. It is exact to
the user's env because it is that env (reward, termination and observation are the env's own), and slower than
the described robots' batch (BENCHMARKS.md compares it with Gymnasium's `SyncVectorEnv` and `AsyncVectorEnv`).

What the batch adds to each copy, as `RobotBatch` does for the described robots (REFERENCE 1):

- the action sent is clip(agent, low, high) + clip(adversary, -eps, eps), not clipped again (MuJoCo clamps ctrl
  to ctrlrange); the env's reward sees that sum, as the paper's perturbed control cost does;
- or, with a force adversary, the agent's clipped action alone, and the adversary's outputs as forces in the
  copy's `data.xfrc_applied` for that step, zeroed after it;
- per-copy dynamics, written into the copy's own `model` from the nominal values at each reset that draws a new
  setting (`rap.envs.dynamics.apply_setting`, no `mj_setConst`);
- the previous perturbed action appended to the observation, the time limit (`max_episode_steps`, counted here:
  the copies are the unwrapped envs), and same-step autoreset that keeps the final observation.

Reset noise is the env's own: `env.reset(seed=...)` with a seed per episode drawn from the batch's generator.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from rap.envs.adversaries import ForceAdversary
from rap.envs.dynamics import (DynamicsSampler, DynamicsSetting, FixedDynamics, apply_setting, per_env_samplers)
from rap.envs.robot_file import make_user_env
from rap.envs.robots import RobotSpec, get_robot
from rap.sim.batched import (ROOT_BODY, BatchStep, RobotBatch, checked_batch_sizes, finish_step,
                             widen_ctrlrange)
from rap.util.errors import UserError

__all__ = ["GenericBatch", "make_batch"]


class _States:
    """The copies' `qpos` `[N, nq]` and `qvel` `[N, nv]`, read fresh (the `physics` that evaluation reads)."""

    def __init__(self, envs: list):
        self._envs = envs

    @property
    def qpos(self) -> np.ndarray:
        return np.stack([env.data.qpos.copy() for env in self._envs])

    @property
    def qvel(self) -> np.ndarray:
        return np.stack([env.data.qvel.copy() for env in self._envs])


class GenericBatch:
    """N copies of a robot file's env with `RobotBatch`'s constructor arguments and methods (those a robot file
    can honour: `backend`, `force_bodies` and `num_threads` are accepted and unused, as the env steps itself)."""

    def __init__(self, robot: str | RobotSpec, num_envs: int, *,
                 dynamics: DynamicsSetting | DynamicsSampler | Sequence | None = None,
                 adversary_strength: float | None = None, observe_previous_action: bool = True,
                 max_episode_steps: int | None = None, num_threads: int | None = None, seed: int | None = None,
                 autoreset: bool = True, backend: str = "auto", force_bodies: Sequence[str] = (),
                 force_adversary: ForceAdversary | None = None, clamp_perturbed_action: bool = True):
        self.robot = get_robot(robot)
        if not self.robot.generic:
            raise ValueError(f"{self.robot.name} is a described robot; use RobotBatch")
        self.num_envs, self.adversary_strength, self.max_episode_steps = checked_batch_sizes(
            self.robot, num_envs, adversary_strength, max_episode_steps)
        if len(force_bodies):
            raise UserError("a robot file's batch takes a force_adversary, not force_bodies")
        self.observe_previous_action = bool(observe_previous_action)
        self.autoreset = autoreset
        folder = Path(self.robot.robot_file).parent
        self.envs = [make_user_env(self.robot.gymnasium_id, dict(self.robot.env_kwargs), folder)
                     for _ in range(self.num_envs)]
        self.physics = _States(self.envs)
        first = self.envs[0]
        self.nominal = copy.copy(first.model)
        self.clamp_perturbed_action = bool(clamp_perturbed_action)
        if not self.clamp_perturbed_action:  # RobotBatch's option of the same name
            for env in self.envs:
                widen_ctrlrange(env.model, self.adversary_strength)
        self.nq, self.nv, self.action_dim = first.model.nq, first.model.nv, first.action_space.shape[0]
        self._low = np.asarray(first.action_space.low, dtype=np.float64)
        self._high = np.asarray(first.action_space.high, dtype=np.float64)
        first.reset(seed=0)
        self.gym_obs_dim = int(np.asarray(first._get_obs()).size)
        self.obs_dim = self.gym_obs_dim + (self.action_dim if self.observe_previous_action else 0)
        self.force_adversary = force_adversary
        self._force_ids = (np.array([first.model.body(name).id for name in force_adversary.bodies])
                           if force_adversary is not None else None)
        self._samplers = per_env_samplers(dynamics, self.num_envs)
        for sampler in self._samplers:  # unknown geoms or bodies fail now
            if isinstance(sampler, FixedDynamics):
                sampler.setting.model_fields(self.nominal)
        self.settings: list[DynamicsSetting] = [FixedDynamics().setting] * self.num_envs
        self._rng = np.random.default_rng(seed)
        self._obs = np.zeros((self.num_envs, self.gym_obs_dim))
        self._prev_action = np.zeros((self.num_envs, self.action_dim))
        self._episode_return = np.zeros(self.num_envs)
        self._episode_length = np.zeros(self.num_envs, dtype=np.int64)
        self._episode_running = np.zeros(self.num_envs, dtype=bool)

    @property
    def adversary_dim(self) -> int:
        return self.action_dim if self.force_adversary is None else self.force_adversary.output_dim

    # ------------------------------------------------------------------------------------------------ reset
    def _reset_envs(self, ids: np.ndarray, first: bool = False) -> None:
        for i in ids:
            sampler = self._samplers[i]
            if first or not isinstance(sampler, FixedDynamics):
                (setting,) = sampler.sample(self._rng, 1)
                apply_setting(self.envs[i].model, self.nominal, setting)
                self.settings[i] = setting
            obs, _ = self.envs[i].reset(seed=int(self._rng.integers(2**31)))
            self._obs[i] = obs
        self._prev_action[ids] = 0.0
        self._episode_return[ids] = 0.0
        self._episode_length[ids] = 0

    # the same on both batches: they keep the same episode state (`_rng`, `_reset_envs`, `_episode_running`)
    reset = RobotBatch.reset
    _active_mask = RobotBatch._active_mask

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Every copy's `set_state(qpos[i], qvel[i])` (`[N, nq]`, `[N, nv]`); the observation follows."""
        qpos, qvel = np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64)
        if qpos.shape != (self.num_envs, self.nq) or qvel.shape != (self.num_envs, self.nv):
            raise ValueError(f"set_state needs qpos [{self.num_envs}, {self.nq}] and qvel "
                             f"[{self.num_envs}, {self.nv}], got {qpos.shape} and {qvel.shape}")
        for i, env in enumerate(self.envs):
            env.set_state(qpos[i], qvel[i])
            self._obs[i] = env._get_obs()

    def torso_up(self) -> np.ndarray:
        """`[N]` each copy's root body's up component in its current state, as `RobotBatch.torso_up` (the copy's
        own `mj_kinematics`: after `env.step` its xmat is a substep behind)."""
        up = np.empty(self.num_envs)
        for i, env in enumerate(self.envs):
            mujoco.mj_kinematics(env.unwrapped.model, env.unwrapped.data)
            up[i] = env.unwrapped.data.xmat[ROOT_BODY, 8]
        return up

    def observe(self) -> np.ndarray:
        """`[N, obs_dim]`: each copy's own observation, then the previous perturbed action."""
        if self.observe_previous_action:
            return np.concatenate([self._obs, self._prev_action], axis=1)
        return self._obs.copy()

    # ------------------------------------------------------------------------------------------------- step
    def step(self, agent_action: np.ndarray, adversary_action: np.ndarray | None = None,
             active: np.ndarray | None = None, forces: np.ndarray | None = None) -> BatchStep:
        """One agent step of the `active` copies (default all), as `RobotBatch.step`."""
        if forces is not None:
            raise ValueError("a robot file's batch takes forces from a force adversary's adversary_action")
        agent_action = np.asarray(agent_action, dtype=np.float64)
        if agent_action.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"agent actions must be [{self.num_envs}, {self.action_dim}], got {agent_action.shape}")
        stepped = self._active_mask(active)
        action = np.clip(agent_action, self._low, self._high)
        push = None
        if adversary_action is not None:
            adversary_action = np.asarray(adversary_action, dtype=np.float64)
            if adversary_action.shape != (self.num_envs, self.adversary_dim):
                raise ValueError(f"adversary actions must be [{self.num_envs}, {self.adversary_dim}], "
                                 f"got {adversary_action.shape}")
            if self.force_adversary is None:
                eps = self.adversary_strength
                action = action + np.clip(adversary_action, -eps, eps)
            else:
                push = self.force_adversary.forces(adversary_action)
        reward = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        for i in np.flatnonzero(stepped):
            env = self.envs[i]
            if push is not None:
                env.data.xfrc_applied[self._force_ids] = push[i]
            try:
                obs, reward[i], terminated[i], _, _ = env.step(action[i])
            finally:
                if push is not None:
                    env.data.xfrc_applied[self._force_ids] = 0.0
            self._obs[i] = obs
        return finish_step(self, action, reward, terminated, stepped)

    def close(self) -> None:
        for env in self.envs:
            env.close()


def make_batch(robot: str | RobotSpec, num_envs: int, **options) -> RobotBatch | GenericBatch:
    """The batch of `robot`: the batched simulator for a described robot, the generic backend for a robot
    file's; `options` are `RobotBatch`'s keyword arguments."""
    spec = get_robot(robot)
    return (GenericBatch if spec.generic else RobotBatch)(spec, num_envs, **options)
