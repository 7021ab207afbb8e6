"""The Gymnasium face of the batched simulator (DESIGN decision 1).

`gymnasium.make("rap/Hopper-v5")` gives `RapEnv`, a single `gymnasium.Env`; and
`gymnasium.make_vec("rap/Hopper-v5", num_envs=N, vectorization_mode="vector_entry_point")` gives `RapVectorEnv`,
the batched simulator as a `gymnasium.vector.VectorEnv` that resets finished envs in the same step
(`AutoresetMode.SAME_STEP`: `info["final_obs"]` holds the finished episodes' last observations).

Keyword options of both: `dynamics` (a `DynamicsSetting`, a sampler, or one per env), `adversary` (a callable
from observations `[N, obs_dim]` to adversary actions `[N, A]`, such as an exported adversary policy; it sees
exactly the agent's observation, REFERENCE 1), `adversary_strength`, `observe_previous_action`,
`max_episode_steps`, `num_threads`, `backend`.

    >>> import gymnasium as gym, numpy as np, rap
    >>> envs = gym.make_vec("rap/Hopper-v5", num_envs=4, vectorization_mode="vector_entry_point")
    >>> obs, info = envs.reset(seed=0)
    >>> obs.shape
    (4, 14)
    >>> obs, reward, terminated, truncated, info = envs.step(np.zeros((4, 3)))
    >>> reward.shape, terminated.dtype
    ((4,), dtype('bool'))
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rap.sim.batched import BatchStep, RobotBatch
from rap.util.errors import UserError

__all__ = ["RapEnv", "RapVectorEnv", "register_envs"]

Adversary = Callable[[np.ndarray], np.ndarray]


def _spaces(sim: RobotBatch) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    observation = gym.spaces.Box(-np.inf, np.inf, shape=(sim.obs_dim,), dtype=np.float64)
    bound = sim.robot.action_bound  # Gymnasium's own action space: the actuators' ctrlrange
    action = gym.spaces.Box(-bound, bound, shape=(sim.action_dim,), dtype=np.float32)
    return observation, action


class RapVectorEnv(VectorEnv):
    """N envs of one robot as a Gymnasium `VectorEnv`, backed by `RobotBatch`."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, robot: str, num_envs: int, *, adversary: Adversary | None = None,
                 render_mode: str | None = None, **batch_options):
        if render_mode is not None:
            raise UserError("rap's batched envs do not render; use Gymnasium's own env with RobustnessWrapper")
        self.sim = RobotBatch(robot, num_envs, **batch_options)
        self.adversary = adversary
        self.num_envs = self.sim.num_envs
        self.single_observation_space, self.single_action_space = _spaces(self.sim)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._obs = self.sim.reset(seed=seed)
        return self._obs.copy(), {}

    def step(self, actions):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        adversary_action = None if self.adversary is None else self.adversary(self._obs)
        result = self.sim.step(actions, adversary_action)
        self._obs = result.obs
        return result.obs.copy(), result.reward, result.terminated, result.truncated, _step_info(result)

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Set every env's state from `qpos` `[N, nq]` and `qvel` `[N, nv]`, like `MujocoEnv.set_state`."""
        self.sim.set_state(qpos, qvel)
        self._obs = self.sim.observe()

    def close_extras(self, **kwargs) -> None:
        self.sim.close()


def _step_info(result: BatchStep) -> dict:
    done = result.done
    if not done.any():
        return {}
    return {"final_obs": result.final_obs, "_final_obs": done,
            "episode": {"r": result.episode_return, "l": result.episode_length, "_r": done, "_l": done},
            "_episode": done}


class RapEnv(gym.Env):
    """One env of a robot as a Gymnasium `Env`: a batch of one, without autoreset."""

    metadata = {"render_modes": []}

    def __init__(self, robot: str, *, adversary: Adversary | None = None, render_mode: str | None = None,
                 **batch_options):
        if render_mode is not None:
            raise UserError("rap's envs do not render; use Gymnasium's own env with RobustnessWrapper")
        batch_options.setdefault("num_threads", 1)
        self.sim = RobotBatch(robot, 1, autoreset=False, **batch_options)
        self.adversary = adversary
        self.observation_space, self.action_space = _spaces(self.sim)
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None and self._obs is None:
            seed = int(self.np_random.integers(2**31))
        self._obs = self.sim.reset(seed=seed)
        return self._obs[0].copy(), {}

    def step(self, action):
        adversary_action = None if self.adversary is None else self.adversary(self._obs)
        result = self.sim.step(np.asarray(action, dtype=np.float64)[None], adversary_action)
        self._obs = result.obs
        info = {"setting": self.sim.settings[0].name}
        return (result.obs[0].copy(), float(result.reward[0]), bool(result.terminated[0]),
                bool(result.truncated[0]), info)

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        self.sim.set_state(np.asarray(qpos)[None], np.asarray(qvel)[None])
        self._obs = self.sim.observe()

    def close(self) -> None:
        self.sim.close()


def register_envs() -> None:
    """Register `rap/Hopper-v5`, `rap/HalfCheetah-v5` and `rap/Ant-v5` (idempotent; `import rap` does it)."""
    import rap

    rap.register_envs()
