"""The training loop: one loop, four methods (paper section 4, Algorithm 1).

Per iteration, in named phases:

1. collect: `rollout_len` steps of `num_envs` envs. Each env runs one adversary per episode, drawn uniformly
   from the population at the episode's start (REFERENCE 1); only that adversary acts in it. The agent acts in
   every env. The adversary's reward is minus the agent's (alive bonus and control cost included).
2. advantage: GAE per learner, with termination and truncation kept apart; a time-limit end bootstraps from the
   value of the episode's final observation (DESIGN decision 3) unless the config reproduces the released code.
3. update: the agent on every sample; the adversary population in one update where member k's loss uses only the
   samples of the episodes it ran (DESIGN decision 2).
4. record: observation filters fold in the rollout, a metrics row is written, a checkpoint every few iterations.

Methods are presets of this loop: 0 adversaries is plain PPO, 1 is the single-adversary baseline, n >= 2 is RAP,
and domain randomization draws a validation-grid cell per episode with no adversary (REFERENCE 3).
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from rap.envs.dynamics import DomainRandomization
from rap.envs.robots import get_robot
from rap.ppo import compute_gae
from rap.sim.batched import RobotBatch
from rap.train.config import TrainConfig
from rap.train.learner import Learner

__all__ = ["Rollout", "Trainer"]


@dataclass
class Rollout:
    """One learner's share of a rollout; `[T, E, ...]` tensors (T = rollout_len, E = num_envs)."""

    obs: torch.Tensor  # [T, E, D] normalised, as the policy saw them
    raw_obs: torch.Tensor  # [T, E, D] float64, for the filter update
    actions: torch.Tensor  # [T, E, A]
    log_probs: torch.Tensor  # [T, E]
    values: torch.Tensor  # [T, E]
    next_values: torch.Tensor  # [T, E] value of the observation after step t in the same episode
    mean: torch.Tensor  # [T, E, A]
    log_std: torch.Tensor  # [T, E, A]
    member_index: torch.Tensor  # [T, E] long

    @classmethod
    def empty(cls, steps: int, num_envs: int, obs_dim: int, action_dim: int) -> Rollout:
        z = torch.zeros
        return cls(z(steps, num_envs, obs_dim), z(steps, num_envs, obs_dim, dtype=torch.float64),
                   z(steps, num_envs, action_dim), z(steps, num_envs), z(steps, num_envs), z(steps, num_envs),
                   z(steps, num_envs, action_dim), z(steps, num_envs, action_dim),
                   torch.zeros(steps, num_envs, dtype=torch.long))

    def flat_batch(self, advantages: torch.Tensor, returns: torch.Tensor) -> dict[str, torch.Tensor]:
        """Flatten `[T, E]` into N = T * E samples, the layout `ppo_update` takes."""
        def flat(x):
            return x.reshape(-1, *x.shape[2:])
        return {"obs": flat(self.obs), "actions": flat(self.actions), "log_probs": flat(self.log_probs),
                "advantages": flat(advantages), "returns": flat(returns), "values": flat(self.values),
                "member_index": flat(self.member_index), "mean": flat(self.mean), "log_std": flat(self.log_std)}


class RewardScaler:
    """Divides rewards by the running std of the discounted return (CleanRL/SB3 `NormalizeReward`).

    Only what the learners see is scaled; logged returns are raw. The adversaries' reward is the exact
    negative of the agent's, so one scale serves both.
    """

    def __init__(self, num_envs: int, gamma: float):
        self.gamma = gamma
        self.discounted = np.zeros(num_envs)
        self.count, self.mean, self.m2 = 0, 0.0, 0.0

    def scale(self, rewards: np.ndarray, dones: np.ndarray) -> np.ndarray:
        """rewards, dones `[T, E]` -> scaled rewards `[T, E]`; statistics fold in this rollout first."""
        returns = np.empty_like(rewards)
        for t in range(rewards.shape[0]):
            self.discounted = self.discounted * self.gamma + rewards[t]
            returns[t] = self.discounted
            self.discounted = np.where(dones[t], 0.0, self.discounted)
        n = returns.size
        batch_mean, batch_var = returns.mean(), returns.var()
        delta, total = batch_mean - self.mean, self.count + n
        self.mean += delta * n / total
        self.m2 += batch_var * n + delta**2 * self.count * n / total
        self.count = total
        return rewards / np.sqrt(self.m2 / self.count + 1e-8)

    def state_dict(self) -> dict:
        return {"discounted": torch.from_numpy(self.discounted.copy()), "count": int(self.count),
                "mean": float(self.mean), "m2": float(self.m2)}

    def load_state_dict(self, state: dict) -> None:
        self.discounted = state["discounted"].numpy().copy()
        self.count, self.mean, self.m2 = int(state["count"]), float(state["mean"]), float(state["m2"])


class Trainer:
    """Runs the loop for one `TrainConfig`; `iterate()` does one iteration and returns its metrics row."""

    def __init__(self, config: TrainConfig, frozen_agent: Callable[[np.ndarray], np.ndarray] | None = None):
        """`frozen_agent`, when given, replaces the learning agent by a fixed policy (raw observations `[E, D]`
        -> actions `[E, A]`, e.g. an exported `agent.onnx`); only the adversaries learn. This is the
        fresh-adversary attack on a trained agent (paper hypothesis H1: how exploitable is it?)."""
        if frozen_agent is not None and config.num_adversaries < 1:
            raise ValueError("a frozen agent is attacked by adversaries: give num_adversaries >= 1")
        self.config = config
        self.frozen_agent = frozen_agent
        torch.set_num_threads(config.torch_threads)
        robot = get_robot(config.robot)
        dynamics = (DomainRandomization.for_robot(robot, config.friction_range)
                    if config.domain_randomization else None)
        self.sim = RobotBatch(robot, config.num_envs, dynamics=dynamics,
                              adversary_strength=config.resolved_adversary_strength,
                              observe_previous_action=config.observe_previous_action,
                              max_episode_steps=config.max_episode_steps, num_threads=config.physics_threads,
                              seed=config.seed)
        self.obs_dim, self.action_dim = self.sim.obs_dim, self.sim.action_dim
        self.agent = Learner(1, self.obs_dim, self.action_dim, config.agent, seed=config.seed)
        self.adversaries = (Learner(config.num_adversaries, self.obs_dim, self.action_dim, config.adversary,
                                    seed=config.seed + 1000) if config.num_adversaries else None)
        self.reward_scaler = RewardScaler(config.num_envs, config.agent.gamma) if config.normalize_rewards else None
        self.rng = np.random.default_rng(config.seed + 2000)
        self.iteration = 0
        self.env_steps = 0
        self.wall_seconds = 0.0
        self.episodes_finished = 0
        self.recent_returns: collections.deque = collections.deque(maxlen=config.return_window)
        self.recent_lengths: collections.deque = collections.deque(maxlen=config.return_window)
        self.restart_episodes(seed=config.seed)

    def restart_episodes(self, seed: int) -> None:
        """Reset every env (seeded) and draw each env's adversary for its new episode."""
        self.obs = torch.from_numpy(self.sim.reset(seed=seed))
        self.adversary_of_env = self._draw_adversaries(self.config.num_envs)
        if self.reward_scaler is not None:
            self.reward_scaler.discounted[:] = 0.0

    def _draw_adversaries(self, count: int) -> np.ndarray:
        return self.rng.integers(max(self.config.num_adversaries, 1), size=count)

    # -------------------------------------------------------------------------------------------- collect
    def collect(self) -> tuple[Rollout, Rollout | None, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Phase 1: step the batch `rollout_len` times. Returns the agent's and adversaries' rollouts and the
        raw rewards, terminated and truncated flags `[T, E]`, plus timing."""
        c = self.config
        steps, num_envs = c.rollout_len, c.num_envs
        agent = Rollout.empty(steps, num_envs, self.obs_dim, self.action_dim)
        adversary = Rollout.empty(steps, num_envs, self.obs_dim, self.action_dim) if self.adversaries else None
        rewards = np.zeros((steps, num_envs))
        terminated = np.zeros((steps, num_envs), dtype=bool)
        truncated = np.zeros((steps, num_envs), dtype=bool)
        agent_members = torch.zeros(num_envs, dtype=torch.long)
        final_values: list = []
        adversary_final_values: list = []
        physics_seconds = 0.0
        for t in range(steps):
            members = torch.from_numpy(self.adversary_of_env)
            if self.frozen_agent is None:
                agent_step = self.agent.act(self.obs, agent_members)
                _store(agent, t, agent_step, self.obs, agent_members)
                agent_action = agent_step.actions.double().numpy()
            else:
                agent_action = np.asarray(self.frozen_agent(self.obs.numpy()), dtype=np.float64)
            adversary_action = None
            if self.adversaries is not None:
                # each adversary sees exactly the agent's observation (REFERENCE 1), through its own filter
                adversary_step = self.adversaries.act(self.obs, members)
                _store(adversary, t, adversary_step, self.obs, members)
                adversary_action = adversary_step.actions.double().numpy()
            tick = time.perf_counter()
            result = self.sim.step(agent_action, adversary_action)
            physics_seconds += time.perf_counter() - tick
            rewards[t], terminated[t], truncated[t] = result.reward, result.terminated, result.truncated
            next_obs = torch.from_numpy(result.obs)
            done = result.done
            if done.any():
                # where the episode ended, the value after step t is that of its final observation (for the
                # truncation bootstrap); elsewhere it is the next step's value, filled in below
                finished = np.flatnonzero(done)
                final_obs = torch.from_numpy(result.final_obs[finished])
                finished_t = torch.from_numpy(finished)
                if self.frozen_agent is None:
                    final_values.append((t, finished_t, self.agent.value_of(final_obs,
                                                                            agent_members[finished_t])))
                if self.adversaries is not None:
                    adversary_final_values.append((t, finished_t, self.adversaries.value_of(final_obs,
                                                                                        members[finished_t])))
                self.recent_returns.extend(result.episode_return[finished].tolist())
                self.recent_lengths.extend(result.episode_length[finished].tolist())
                self.episodes_finished += len(finished)
                self.adversary_of_env[finished] = self._draw_adversaries(len(finished))
            self.obs = next_obs
        if self.frozen_agent is None:
            _fill_next_values(agent, self.agent.value_of(self.obs, agent_members), final_values)
        if adversary is not None:
            last_values = self.adversaries.value_of(self.obs, torch.from_numpy(self.adversary_of_env))
            _fill_next_values(adversary, last_values, adversary_final_values)
        return agent, adversary, rewards, terminated, truncated, {"physics_seconds": physics_seconds}

    # ------------------------------------------------------------------------------------------ iteration
    def iterate(self) -> dict:
        """Collect, compute advantages, update, and return this iteration's metrics row."""
        c = self.config
        start = time.perf_counter()
        fraction_done = self.iteration / c.num_iterations
        agent_lr = self.agent.set_learning_rate(fraction_done)
        if self.adversaries is not None:
            self.adversaries.set_learning_rate(fraction_done)

        episodes_before = self.episodes_finished
        agent, adversary, rewards, terminated, truncated, timing = self.collect()
        rollout_seconds = time.perf_counter() - start

        # phase 2: advantages
        dones = terminated | truncated
        learn_rewards = self.reward_scaler.scale(rewards, dones) if self.reward_scaler else rewards
        cut = terminated if c.bootstrap_truncation else dones  # released code: the time limit was terminal
        learning_agent = self.frozen_agent is None
        agent_batch = self._advantages(agent, learn_rewards, cut, truncated, c.agent) if learning_agent else None
        adversary_batch = (self._advantages(adversary, -learn_rewards, cut, truncated, c.adversary)
                           if adversary is not None else None)

        # phase 3: update
        tick = time.perf_counter()
        # one after the other: the updates' many small ops each take the GIL, so updating the two learners on
        # two threads was measured slower than in turn (0.70 s against 0.54 s for both updates of a RAP-3
        # Hopper iteration, timed in-process when the threaded version was replaced; BENCHMARKS.md)
        agent_stats = self.agent.update(agent_batch) if learning_agent else None
        adversary_stats = self.adversaries.update(adversary_batch) if adversary_batch is not None else None
        update_seconds = time.perf_counter() - tick

        # phase 4: filters and bookkeeping
        if learning_agent:
            self.agent.update_filter(agent.raw_obs.reshape(-1, self.obs_dim), agent.member_index.reshape(-1))
        if adversary is not None:
            self.adversaries.update_filter(adversary.raw_obs.reshape(-1, self.obs_dim),
                                           adversary.member_index.reshape(-1))
        self.iteration += 1
        self.env_steps += c.samples_per_iteration
        elapsed = time.perf_counter() - start
        self.wall_seconds += elapsed
        row = {
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "wall_seconds": round(self.wall_seconds, 3),
            "steps_per_second": round(c.samples_per_iteration / elapsed, 1),
            "episode_return_mean": _mean(self.recent_returns),
            "episode_length_mean": _mean(self.recent_lengths),
            "episodes": self.episodes_finished - episodes_before,
            "learning_rate": agent_lr,
            **{f"agent_{name}": float(agent_stats[name][0]) if agent_stats is not None else float("nan")
               for name in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")},
            "rollout_seconds": round(rollout_seconds, 3),
            "physics_seconds": round(timing["physics_seconds"], 3),
            "update_seconds": round(update_seconds, 3),
        }
        if adversary_stats is not None:
            row["adversary_policy_loss"] = float(np.nanmean(adversary_stats["policy_loss"].numpy()))
            row["adversary_value_loss"] = float(np.nanmean(adversary_stats["value_loss"].numpy()))
            row["adversary_approx_kl"] = float(np.nanmean(adversary_stats["approx_kl"].numpy()))
        return row

    def _advantages(self, rollout: Rollout, rewards: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                    ppo) -> dict[str, torch.Tensor]:
        advantages, returns = compute_gae(torch.from_numpy(rewards).float(), rollout.values, rollout.next_values,
                                          torch.from_numpy(terminated), torch.from_numpy(truncated),
                                          ppo.gamma, ppo.gae_lambda)
        return rollout.flat_batch(advantages, returns)


def _store(rollout: Rollout, t: int, step, raw_obs: torch.Tensor, members: torch.Tensor) -> None:
    rollout.obs[t] = step.obs
    rollout.raw_obs[t] = raw_obs
    rollout.actions[t] = step.actions
    rollout.log_probs[t] = step.log_probs
    rollout.values[t] = step.values
    rollout.mean[t] = step.mean
    rollout.log_std[t] = step.log_std
    rollout.member_index[t] = members


def _fill_next_values(rollout: Rollout, last_values: torch.Tensor, final_values: list) -> None:
    """next_values[t] = values[t + 1] within an episode, the value after the rollout's last step at T - 1, and
    the final observation's value where an episode ended at t (`final_values`: (t, env ids, values))."""
    rollout.next_values[:-1] = rollout.values[1:]
    rollout.next_values[-1] = last_values
    for t, envs, values in final_values:
        rollout.next_values[t, envs] = values


def _mean(values) -> float:
    return float(np.mean(values)) if len(values) else float("nan")
