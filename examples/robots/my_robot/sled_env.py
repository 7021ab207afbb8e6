"""A small Gymnasium MuJoCo env for rap's robot-file example (`sled.toml`): run forward while keeping the pole up.

Reward per step: forward velocity of the sled + 0.1 while the pole is within 0.8 rad of upright
- 0.01 * |action|^2. The runner's friction with the floor resists the push, so friction changes matter.
The episode ends (terminated) once the pole leans further. Observation: qpos without x (lift, swing), then qvel.
"""

import os

import numpy as np
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.spaces import Box


class SledEnv(MujocoEnv):
    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 50}

    def __init__(self, frame_skip: int = 2, reset_noise_scale: float = 0.01, **kwargs):
        self._reset_noise_scale = reset_noise_scale
        observation_space = Box(-np.inf, np.inf, shape=(5,), dtype=np.float64)
        super().__init__(os.path.join(os.path.dirname(__file__), "sled.xml"), frame_skip,
                         observation_space=observation_space, **kwargs)
        self.metadata["render_fps"] = int(np.round(1.0 / self.dt))

    def _get_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos[1:], self.data.qvel]).astype(np.float64)

    def step(self, action):
        x_before = self.data.qpos[0]
        self.do_simulation(action, self.frame_skip)
        velocity = (self.data.qpos[0] - x_before) / self.dt
        upright = abs(self.data.qpos[2]) < 0.8
        reward = velocity + 0.1 * float(upright) - 0.01 * float(np.sum(np.square(action)))
        return self._get_obs(), reward, not upright, False, {"x_velocity": velocity}

    def reset_model(self) -> np.ndarray:
        noise = self._reset_noise_scale
        qpos = self.init_qpos + self.np_random.uniform(-noise, noise, size=self.model.nq)
        qvel = self.init_qvel + self.np_random.uniform(-noise, noise, size=self.model.nv)
        self.set_state(qpos, qvel)
        return self._get_obs()
