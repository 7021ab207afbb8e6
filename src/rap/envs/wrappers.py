"""The same dynamics and adversary options for any Gymnasium MuJoCo environment, at Gymnasium's speed.

`RobustnessWrapper` is the generic path for robots rap does not describe (Walker2d-v5, a user's own): it
changes the wrapped env's model on every reset (relative to the nominal values read at construction, so
changes never compound), adds a clipped adversary action to the agent's, and can append the previous perturbed
action to the observation, exactly as the batched simulator does for its own robots (REFERENCE 1).

    >>> import gymnasium as gym
    >>> from rap.envs import DynamicsSetting
    >>> env = RobustnessWrapper(gym.make("Walker2d-v5"), dynamics=DynamicsSetting.scaled(friction=0.8))
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["setting"]
    ((23,), 'm1.00_f0.80')
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from rap.envs.dynamics import DynamicsSampler, DynamicsSetting, apply_setting, as_sampler
from rap.util.errors import UserError

__all__ = ["RobustnessWrapper"]


class RobustnessWrapper(gym.Wrapper):
    """Dynamics changes, an additive bounded adversary and the previous-action observation for a MuJoCo env.

    Args:
        env: a Gymnasium env whose `unwrapped` has `model` (an `MjModel`), e.g. any `MujocoEnv`.
        dynamics: a `DynamicsSetting` or a sampler drawn from at every reset (None: nominal).
        adversary: a callable from the observation `[obs_dim]` to an adversary action `[A]`, or None.
        adversary_strength: eps, the adversary's bound; required when `adversary` is given.
        observe_previous_action: append the previous perturbed action to the observation.
        seed: seeds the dynamics sampler.
    """

    def __init__(self, env: gym.Env, *, dynamics: DynamicsSetting | DynamicsSampler | None = None,
                 adversary: Callable[[np.ndarray], np.ndarray] | None = None,
                 adversary_strength: float | None = None, observe_previous_action: bool = True,
                 seed: int | None = None):
        super().__init__(env)
        model = getattr(env.unwrapped, "model", None)
        if model is None or not hasattr(model, "geom_friction"):
            raise UserError(f"{env.spec.id if env.spec else env} has no MuJoCo model (env.unwrapped.model); "
                            "RobustnessWrapper needs a MuJoCo environment")
        if not isinstance(env.action_space, gym.spaces.Box):
            raise UserError("RobustnessWrapper needs a continuous (Box) action space")
        if adversary is not None and adversary_strength is None:
            raise UserError("give adversary_strength (the bound eps on the adversary's action) with an adversary")
        if adversary_strength is not None and (not np.isfinite(adversary_strength) or adversary_strength < 0):
            raise UserError(f"adversary_strength must be >= 0, got {adversary_strength!r}")
        self._nominal = copy.copy(model)
        self._sampler = as_sampler(dynamics)
        for setting in self._sampler.sample(np.random.default_rng(0), 1):
            setting.model_fields(self._nominal)  # unknown elements fail here, not at the first reset
        self._rng = np.random.default_rng(seed)
        self.adversary = adversary
        self.adversary_strength = 0.0 if adversary_strength is None else float(adversary_strength)
        self.observe_previous_action = observe_previous_action
        self.setting: DynamicsSetting | None = None
        self._action_dim = env.action_space.shape[0]
        self._prev_action = np.zeros(self._action_dim)
        self._obs: np.ndarray | None = None
        if observe_previous_action:
            low = np.concatenate([env.observation_space.low, np.full(self._action_dim, -np.inf)])
            high = np.concatenate([env.observation_space.high, np.full(self._action_dim, np.inf)])
            self.observation_space = gym.spaces.Box(low, high, dtype=np.float64)

    def _observation(self, obs: np.ndarray) -> np.ndarray:
        if not self.observe_previous_action:
            return obs
        return np.concatenate([obs, self._prev_action])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.setting = self._sampler.sample(self._rng, 1)[0]
        apply_setting(self.env.unwrapped.model, self._nominal, self.setting)
        obs, info = self.env.reset(seed=seed, options=options)
        self._prev_action = np.zeros(self._action_dim)
        self._obs = self._observation(obs)
        return self._obs, {**info, "setting": self.setting.name}

    def step(self, action):
        space = self.env.action_space
        perturbed = np.clip(np.asarray(action, dtype=np.float64), space.low, space.high)
        if self.adversary is not None:
            eps = self.adversary_strength
            perturbed = perturbed + np.clip(np.asarray(self.adversary(self._obs), dtype=np.float64), -eps, eps)
        obs, reward, terminated, truncated, info = self.env.step(perturbed)
        self._prev_action = perturbed
        self._obs = self._observation(obs)
        return self._obs, reward, terminated, truncated, info
