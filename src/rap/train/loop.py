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
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from rap.envs.dynamics import DomainRandomization
from rap.envs.robots import get_robot
from rap.nets import PolicySpec
from rap.ppo import PPOBatch, compute_gae
from rap.sim.generic import make_batch
from rap.train.config import TrainConfig
from rap.train.learner import ActStep, Learner, act_members, pack_steps, packed_width, unpack_steps
from rap.train.sampling import AdversarySampler
from rap.train.validation import AgentSelection
from rap.util.errors import UserError
from rap.util.names import MEMBER_RETURN, NOMINAL_RETURN

__all__ = ["Rollout", "Trainer", "explained_variance", "member_returns", "rollout_step", "training_health"]


@dataclass
class Rollout:
    """One learner's share of a rollout; ``[T, E, ...]`` numpy arrays (T = rollout_len, E = num_envs)."""

    obs: np.ndarray  # [T, E, D] float32 normalised, as the policy saw them
    raw_obs: np.ndarray  # [T, E, D] float64, for the filter update
    actions: np.ndarray  # [T, E, A]
    log_probs: np.ndarray  # [T, E]
    values: np.ndarray  # [T, E]
    next_values: np.ndarray  # [T, E] value of the observation after step t in the same episode
    mean: np.ndarray  # [T, E, A]
    log_std: np.ndarray  # [T, E, A]
    member_index: np.ndarray  # [T, E] int32

    @classmethod
    def from_steps(cls, step: ActStep, raw_obs: np.ndarray, members: np.ndarray, values: np.ndarray,
                   next_values: np.ndarray) -> Rollout:
        """A rollout from its learner's `ActStep` fields stacked over the T calls ``[T, E, ...]``, the raw
        observations ``[T, E, D]``, the members that acted ``[T, E]`` and the values ``[T, E]`` of each step's
        observation and of the one after it (`Trainer.collect`)."""
        return cls(obs=step.obs, raw_obs=raw_obs, actions=step.actions, log_probs=step.log_probs, values=values,
                   next_values=next_values, mean=step.mean, log_std=step.log_std, member_index=members)

    def batch(self, advantages, returns) -> PPOBatch:
        """Flatten ``[T, E]`` into N = T * E samples, the layout `rap.ppo.ppo_update` takes."""
        def flat(x):
            return jnp.asarray(x).reshape(-1, *x.shape[2:])
        return PPOBatch(flat(self.obs), flat(self.actions), flat(self.log_probs), flat(advantages), flat(returns),
                        flat(self.values), flat(self.mean), flat(self.log_std), flat(self.member_index))


@partial(jax.jit, static_argnames=("specs",))
def rollout_step(specs: tuple[PolicySpec, ...], learners: tuple, obs, noise):
    """One compiled call per env step for every learning learner (the agent and/or the adversary population).

    ``learners[i]`` is ``(params, obs_mean, obs_inv_std, members [E])`` of learner i, whose network shapes are
    ``specs[i]``; ``obs`` ``[E, D]`` float32 is shared (each adversary sees exactly the agent's observation,
    REFERENCE 1). ``noise`` ``[E, sum of the learners' A]`` float32 is standard normal, learner i's actions
    reading its columns in order. It is drawn on the host (`Trainer.action_noise`): threefry's key split and
    normal draw made up a third of this call's kernels and about a quarter of its time after a physics step
    (docs/research/speed-history.md, "Host-drawn action noise, values after the rollout"). Returns every
    learner's `ActStep`, packed (`rap.train.learner.pack_steps`).
    """
    bounds = np.cumsum([0] + [spec.act_dim for spec in specs])
    steps = tuple(act_members(spec, params, mean, inv_std, obs, members, noise[:, lo:hi])
                  for spec, (params, mean, inv_std, members), lo, hi in zip(specs, learners, bounds[:-1], bounds[1:]))
    return pack_steps(steps)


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
        """rewards, dones ``[T, E]`` -> scaled rewards ``[T, E]``; statistics fold in this rollout first."""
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

    def state_arrays(self) -> dict[str, np.ndarray]:
        return {"discounted": self.discounted.copy(), "count": np.array(self.count, np.int64),
                "mean": np.array(self.mean), "m2": np.array(self.m2)}

    def load_state_arrays(self, state: dict) -> None:
        discounted = np.asarray(state["discounted"], dtype=np.float64)
        if discounted.shape != self.discounted.shape:
            raise ValueError(f"reward scaler state for {discounted.shape} envs, expected {self.discounted.shape}")
        self.discounted = discounted.copy()
        self.count, self.mean, self.m2 = int(state["count"]), float(state["mean"]), float(state["m2"])


class Trainer:
    """Runs the loop for one `TrainConfig`; `iterate()` does one iteration and returns its metrics row."""

    def __init__(self, config: TrainConfig, frozen_agent: Callable[[np.ndarray], np.ndarray] | None = None):
        """`frozen_agent`, when given, replaces the learning agent by a fixed policy (raw observations `[E, D]`
        -> actions `[E, A]`, e.g. an exported `agent.onnx`); only the adversaries learn. This is the
        fresh-adversary attack on a trained agent (paper hypothesis H1: how exploitable is it?)."""
        if frozen_agent is not None and config.num_adversaries < 1:
            raise UserError("a frozen agent is attacked by adversaries: give num_adversaries >= 1")
        self.config = config
        self.frozen_agent = frozen_agent
        robot = get_robot(config.robot)
        dynamics = (DomainRandomization.for_robot(robot, config.training_friction_range)
                    if config.domain_randomization else None)
        self.sim = make_batch(robot, config.num_envs, dynamics=dynamics,
                              adversary_strength=config.resolved_adversary_strength,
                              observe_previous_action=config.observe_previous_action,
                              clamp_perturbed_action=config.clamp_perturbed_action,
                              max_episode_steps=config.max_episode_steps, num_threads=config.physics_threads,
                              seed=config.seed, force_adversary=config.force_adversary)
        # a force adversary outputs its forces, not an action of the robot's size (rap.envs.adversaries)
        self.obs_dim, self.action_dim = self.sim.obs_dim, self.sim.action_dim
        self.adversary_dim = self.sim.adversary_dim
        self.agent = Learner(1, self.obs_dim, self.action_dim, config.agent, seed=config.seed)
        self.adversaries = (Learner(config.num_adversaries, self.obs_dim, self.adversary_dim, config.adversary,
                                    seed=config.seed + 1000) if config.num_adversaries else None)
        self.reward_scaler = RewardScaler(config.num_envs, config.agent.gamma) if config.normalize_rewards else None
        self.rng = np.random.default_rng(config.seed + 2000)
        # which adversary each new episode runs (rap.train.sampling: the paper's uniform draw, or worst-k)
        self.sampler = AdversarySampler(config.num_adversaries, config.sampling, config.worst_k,
                                        config.sampling_floor, config.nominal_share)
        self.noise_rng = np.random.default_rng(config.seed + 3000)  # the rollout's action noise
        # the agent's and the population's updates are compiled calls that release the GIL: they run at once
        self._pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="rap-update")
        self.iteration = 0
        self.env_steps = 0
        self.wall_seconds = 0.0
        self.episodes_finished = 0
        self.recent_returns: collections.deque = collections.deque(maxlen=config.return_window)
        self.recent_lengths: collections.deque = collections.deque(maxlen=config.return_window)
        self.selection = AgentSelection()  # the best validated agent so far (run.py validates; empty without)
        self.restart_episodes(seed=config.seed)

    @property
    def learning(self) -> list[tuple[str, Learner]]:
        """The learners that act through the compiled rollout step and learn: the agent unless it is frozen, and
        the adversaries if any."""
        out = [] if self.frozen_agent is not None else [("agent", self.agent)]
        return out + ([("adversaries", self.adversaries)] if self.adversaries is not None else [])

    def restart_episodes(self, seed: int) -> None:
        """Reset every env (seeded) and draw each env's adversary for its new episode."""
        self.obs = self.sim.reset(seed=seed)
        self.adversary_of_env = self._draw_adversaries(self.config.num_envs)
        if self.reward_scaler is not None:
            self.reward_scaler.discounted[:] = 0.0

    def _draw_adversaries(self, count: int) -> np.ndarray:
        return self.sampler.draw(self.rng, count)

    def action_noise(self, num_envs: int, action_dims: tuple[int, ...]) -> np.ndarray:
        """One rollout step's standard normal noise ``[E, sum(action_dims)]`` float32 for the learners acting
        (their columns in order), from the run's own generator (saved in checkpoints)."""
        return self.noise_rng.standard_normal((num_envs, sum(action_dims)), dtype=np.float32)

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        self.sim.close()

    # -------------------------------------------------------------------------------------------- collect
    def collect(self) -> tuple[Rollout | None, Rollout | None, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Phase 1: step the batch `rollout_len` times, then take the values of the rollout's observations. Returns
        the agent's and adversaries' rollouts (None for a frozen agent or no adversary) and the raw rewards,
        terminated and truncated flags ``[T, E]``, plus timing."""
        c = self.config
        steps, num_envs = c.rollout_len, c.num_envs
        learning = self.learning
        specs = tuple(learner.spec for _, learner in learning)
        inputs = [learner.act_inputs() for _, learner in learning]
        action_dims = tuple(learner.spec.act_dim for _, learner in learning)
        rewards = np.zeros((steps, num_envs))
        terminated = np.zeros((steps, num_envs), dtype=bool)
        truncated = np.zeros((steps, num_envs), dtype=bool)
        ended_at = np.zeros((steps, num_envs), dtype=bool)  # episodes that ended at step t
        # the raw observations at steps 0..T (row T: after the last step, the next rollout's first) and their members
        raw_obs = np.zeros((steps + 1, num_envs, self.obs_dim))
        adversary_of_step = np.zeros((steps + 1, num_envs), dtype=np.int32)
        final_obs, final_adversaries = [], []  # the last observation of each episode that ended, and its member
        ended_returns = []  # the agent's return of each episode that ended, in the order of final_adversaries
        agent_members = np.zeros(num_envs, dtype=np.int32)
        physics_seconds = 0.0
        # every call's packed outputs, kept whole, and each learner's fields as views of them ([T, E, ...]),
        # filled row by row: unpacking the fields at every step cost more than the one copy
        # (docs/research/speed-history.md, "The paper preset's remaining overheads")
        packed_steps = np.zeros((steps, num_envs, packed_width(self.obs_dim, action_dims)), dtype=np.float32)
        stacked = {name: step for (name, _), step in
                   zip(learning, unpack_steps(packed_steps, self.obs_dim, action_dims))}
        # each learner's step inputs, built once: the members arrays are updated in place as episodes end
        members_of = {"agent": agent_members, "adversaries": self.adversary_of_env}
        step_inputs = tuple((*inputs[i], members_of[name]) for i, (name, _) in enumerate(learning))
        for t in range(steps):
            raw_obs[t], adversary_of_step[t] = self.obs, self.adversary_of_env
            if learning:
                # every learning learner acts on self.obs; its outputs go to row t
                packed_steps[t] = rollout_step(specs, step_inputs, self.obs.astype(np.float32),
                                               self.action_noise(num_envs, action_dims))
            if self.frozen_agent is None:
                agent_action = stacked["agent"].actions[t].astype(np.float64)
            else:
                agent_action = np.asarray(self.frozen_agent(self.obs), dtype=np.float64)
            adversary_action = None
            if self.adversaries is not None:
                adversary_action = stacked["adversaries"].actions[t].astype(np.float64)
                # an episode without an adversary (nominal_share): nothing is added to the agent's action
                adversary_action[self.adversary_of_env >= c.num_adversaries] = 0.0
            tick = time.perf_counter()
            result = self.sim.step(agent_action, adversary_action)
            physics_seconds += time.perf_counter() - tick
            rewards[t], terminated[t], truncated[t] = result.reward, result.terminated, result.truncated
            ended = ended_at[t] = result.done
            if ended.any():
                finished = np.flatnonzero(ended)
                final_obs.append(result.final_obs[finished])
                final_adversaries.append(self.adversary_of_env[finished])
                ended_returns.append(result.episode_return[finished])
                self.recent_returns.extend(result.episode_return[finished].tolist())
                self.recent_lengths.extend(result.episode_length[finished].tolist())
                self.episodes_finished += len(finished)
                self.sampler.observe(self.adversary_of_env[finished], result.episode_return[finished])
                self.adversary_of_env[finished] = self._draw_adversaries(len(finished))
            self.obs = result.obs
        raw_obs[steps], adversary_of_step[steps] = self.obs, self.adversary_of_env
        final_obs = np.concatenate(final_obs) if final_obs else np.zeros((0, self.obs_dim))
        final_adversaries = (np.concatenate(final_adversaries) if final_adversaries
                             else np.zeros(0, dtype=np.int32))
        # this rollout's ended episodes, for the metrics: the agent's return and the member that ran each
        self.ended_returns = np.concatenate(ended_returns) if ended_returns else np.zeros(0)
        self.ended_members = final_adversaries
        grid_members = {"agent": np.zeros((steps + 1, num_envs), dtype=np.int32), "adversaries": adversary_of_step}

        def rollout_of(name: str, learner: Learner) -> Rollout:
            """The values of every step's observation and of each ended episode's last one, in calls over the
            whole rollout; a step's next value is the next observation's where its episode goes on, the final
            observation's where it ended (the truncation bootstrap)."""
            members = grid_members[name]
            finals = final_adversaries if name == "adversaries" else np.zeros(len(final_obs), dtype=np.int32)
            values = learner.values(np.concatenate([raw_obs.reshape(-1, self.obs_dim), final_obs]),
                                    np.concatenate([members.reshape(-1), finals]))
            grid = values[:(steps + 1) * num_envs].reshape(steps + 1, num_envs)
            next_values = grid[1:].copy()
            next_values[ended_at] = values[grid.size:]  # row-major over [T, E]: the order the episodes ended in
            return Rollout.from_steps(stacked[name], raw_obs[:steps], members[:steps], grid[:steps], next_values)

        # the two learners' values at once (compiled calls release the GIL)
        futures = {name: self._pool.submit(rollout_of, name, learner) for name, learner in learning}
        rollouts = {name: future.result() for name, future in futures.items()}
        return (rollouts.get("agent"), rollouts.get("adversaries"), rewards, terminated, truncated,
                {"physics_seconds": physics_seconds})

    # ------------------------------------------------------------------------------------------ iteration
    def iterate(self) -> dict:
        """Collect, compute advantages, update, and return this iteration's metrics row."""
        c = self.config
        start = time.perf_counter()
        fraction_done = self.iteration / c.num_iterations
        agent_lr = self.agent.set_learning_rate(fraction_done)
        adversary_lr = float("nan")
        if self.adversaries is not None:
            self.adversaries.set_learning_rate(fraction_done)
            adversary_lr = float(np.mean(self.adversaries.learning_rate))  # the mean rate of this update

        episodes_before = self.episodes_finished
        agent, adversary, rewards, terminated, truncated, timing = self.collect()
        rollout_seconds = time.perf_counter() - start

        # phase 2: advantages
        dones = terminated | truncated
        learn_rewards = self.reward_scaler.scale(rewards, dones) if self.reward_scaler else rewards
        cut = terminated if c.bootstrap_truncation else dones  # released code: the time limit was terminal
        # phase 3: update, the agent and the population at the same time (each is one compiled call); the agent's
        # starts as soon as its batch is ready, the population's advantages and the health figures are taken
        # while it runs
        updates, batches = [], []
        if agent is not None:
            batches.append(self._advantages(agent, learn_rewards, cut, truncated, c.agent))
        tick = time.perf_counter()  # update_seconds: from the first update's start to the last one's end
        if agent is not None:
            updates.append(self._pool.submit(self.agent.update, batches[-1]))
        if adversary is not None:
            # the adversaries' reward is minus the agent's (REFERENCE 1)
            batches.append(self._advantages(adversary, -learn_rewards, cut, truncated, c.adversary))
            updates.append(self._pool.submit(self.adversaries.update, batches[-1]))
        health = {}
        if agent is not None:
            health.update(training_health("agent", agent, batches[0], 1))
        if adversary is not None:
            health.update(training_health("adversary", adversary, batches[-1], c.num_adversaries, per_member=True))
        stats = [future.result() for future in updates]
        update_seconds = time.perf_counter() - tick
        agent_stats = stats[0] if agent is not None else None
        adversary_stats = stats[-1] if adversary is not None else None

        # phase 4: filters and bookkeeping
        for rollout, learner in ((agent, self.agent), (adversary, self.adversaries)):
            if rollout is not None:
                members = rollout.member_index.reshape(-1)
                acted = members < learner.num_members  # not the episodes without an adversary
                learner.update_filter(rollout.raw_obs.reshape(-1, self.obs_dim)[acted], members[acted])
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
            for name in ("policy_loss", "value_loss", "approx_kl"):
                values = np.asarray(adversary_stats[name], dtype=np.float64)
                row[f"adversary_{name}"] = float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
            row["adversary_learning_rate"] = adversary_lr
        row.update(health)
        if c.num_adversaries:  # the agent's mean return against each member, over this iteration's ended episodes
            ended_returns, ended_members = self.ended_returns, self.ended_members
            row.update(member_returns(ended_returns, ended_members, c.num_adversaries))
            if c.nominal_share > 0:  # and alone: the unperturbed robot, as nominal evaluation meets it
                alone = ended_returns[ended_members >= c.num_adversaries]
                row[NOMINAL_RETURN] = float(alone.mean()) if len(alone) else float("nan")
        if c.sampling != "uniform":  # each member's share of this iteration's episodes and its return estimate
            row.update(self.sampler.metrics())
        return row

    def _advantages(self, rollout: Rollout, rewards: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                    ppo) -> PPOBatch:
        advantages, returns = compute_gae(rewards.astype(np.float32), rollout.values, rollout.next_values,
                                          terminated, truncated, gamma=ppo.gamma, gae_lambda=ppo.gae_lambda)
        return rollout.batch(advantages, returns)


def explained_variance(values: np.ndarray, returns: np.ndarray) -> float:
    """1 - Var(returns - values) / Var(returns) over flat samples ``[N]``: 1 is a perfect value function, 0 one
    no better than a constant, below 0 worse; NaN when the returns do not vary (or there are none)."""
    variance = float(np.var(returns)) if len(returns) else 0.0
    return float("nan") if variance == 0.0 else 1.0 - float(np.var(returns - values)) / variance


def training_health(name: str, rollout: Rollout, batch: PPOBatch, num_members: int,
                    per_member: bool = False) -> dict[str, float]:
    """A learner's health in this iteration's rollout, computed on the host from what the policies did:

    - `<name>_std`: the policy's standard deviation, exp(log_std) with any floor applied (std + min_std),
      averaged over the action dimensions and the learner's samples (the behaviour policy of the rollout);
      with `per_member` (a population's), also
      `<name>_<k>_std` over member k's samples (NaN for a member that did not act);
    - `<name>_explained_variance`: of the value function's predictions ``[N]`` for the GAE returns it is
      trained towards (`explained_variance`), before the update.
    """
    members = np.asarray(rollout.member_index).reshape(-1)
    acted = members < num_members  # not the samples of episodes without an adversary (nominal_share)
    std = np.exp(np.asarray(rollout.log_std, dtype=np.float64)).mean(axis=-1).reshape(-1)  # [N]
    row = {f"{name}_std": float(std[acted].mean()) if acted.any() else float("nan"),
           f"{name}_explained_variance": explained_variance(np.asarray(batch.values, dtype=np.float64)[acted],
                                                            np.asarray(batch.returns, dtype=np.float64)[acted])}
    if per_member:
        for member in range(num_members):
            own = std[members == member]
            row[f"{name}_{member}_std"] = float(own.mean()) if len(own) else float("nan")
    return row


def member_returns(returns: np.ndarray, members: np.ndarray, num_members: int) -> dict[str, float]:
    """`adversary_<k>_return`: the agent's mean return over the episodes ``[n]`` that member k ran and that ended
    this iteration (NaN where none did)."""
    return {MEMBER_RETURN.format(member=member): float(returns[members == member].mean()) if (members == member).any()
            else float("nan") for member in range(num_members)}


def _mean(values) -> float:
    return float(np.mean(values)) if len(values) else float("nan")
