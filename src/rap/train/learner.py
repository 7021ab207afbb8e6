"""A PPO learner over a population of P members: policies, value functions, observation filters, optimizer state.

The agent is a learner with P = 1; the adversary population is one learner with P = n whose weights are stacked
(DESIGN decision 2), so one compiled forward serves every env with its current adversary and one compiled update
trains all members, each on its own samples (`rap.ppo.ppo_update`).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rap.nets import (PolicySpec, RunningMeanStd, gaussian_log_prob, init_population_policy, init_population_value,
                      member_value, population_distribution)
from rap.nets.export import export_member_onnx, member_policy_onnx
from rap.ppo import PPOBatch, PPOState, adapt_learning_rate, init_ppo_state, ppo_update
from rap.train.config import PPOConfig

__all__ = ["ActStep", "Learner", "act_members", "member_values", "pack_steps", "packed_width", "unpack_steps"]


class ActStep(NamedTuple):
    """One learner's batched action draw; every array has the env axis first: ``[E, ...]``."""

    obs: jax.Array  # [E, D] normalised by each env's member's filter, as the policy saw it
    actions: jax.Array  # [E, A]
    log_probs: jax.Array  # [E]
    mean: jax.Array  # [E, A]
    log_std: jax.Array  # [E, A]


def _normalised(obs_mean, obs_inv_std, obs):
    """``[B, D]`` raw observations -> ``[P, B, D]``, through every member's filter ``[P, D]``."""
    return (obs[None] - obs_mean[:, None]) * obs_inv_std[:, None]


def act_members(spec: PolicySpec, params: dict, obs_mean, obs_inv_std, obs, members, noise) -> ActStep:
    """Sample actions for raw observations ``obs`` ``[E, D]``, env e through member ``members[e]``, from standard
    normal ``noise`` ``[E, A]`` (action = mean + std * noise).

    Every member runs on every env (``[P, E, ...]``) and each env keeps its member's row, exactly the per-member
    computation. At the paper's P = 3 this is cheaper than gathering each env's weights (32 envs: 79 against 189
    us a step); at P = 11 gathering is now the cheaper (99 against 140 us; benchmarks/act_step.py, BENCHMARKS.md
    "One rollout step"). ``obs_mean``, ``obs_inv_std`` ``[P, D]`` are the members' filters. Only the policy
    runs here: the values of a rollout's observations are taken after it, all at once (`member_values`).
    """
    envs = jnp.arange(obs.shape[0])
    obs_all = _normalised(obs_mean, obs_inv_std, obs)
    mean_all, log_std_all = population_distribution(spec, params["policy"], obs_all)
    mean, log_std = mean_all[members, envs], log_std_all[members, envs]
    actions = mean + jnp.exp(log_std) * noise
    return ActStep(obs_all[members, envs], actions, gaussian_log_prob(mean, log_std, actions), mean, log_std)


@partial(jax.jit, static_argnames=("spec",))
def member_values(spec: PolicySpec, params: dict, obs_mean, obs_inv_std, obs, member):
    """Values ``[B]`` of raw observations ``obs`` ``[B, D]`` float32 under member ``member`` (an int32 scalar, so
    one compiled function serves every member), normalised by that member's filter as the policy's input was."""
    def row(x):
        return jax.tree_util.tree_map(lambda leaf: leaf[member], x)
    normalised = (obs - obs_mean[member]) * obs_inv_std[member]
    return member_value(spec, row(params["value"]), normalised)


def pack_steps(steps: tuple[ActStep, ...]):
    """Every field of every step as columns of one ``[E, K]`` array: one transfer to the host, not one per field
    (each transfer costs as much as a small kernel)."""
    return jnp.concatenate([field.reshape(field.shape[0], -1) for step in steps for field in step], axis=1)


SCALAR_FIELDS = (2,)  # the ActStep fields of shape [E]: log_probs


def packed_width(obs_dim: int, action_dims: tuple[int, ...]) -> int:
    """K, the columns of `pack_steps`' output for learners with action sizes ``action_dims``: per learner obs,
    actions, log-prob, mean and log-std."""
    return sum(obs_dim + 3 * action_dim + 1 for action_dim in action_dims)


def unpack_steps(packed: np.ndarray, obs_dim: int, action_dims: tuple[int, ...]) -> list[ActStep]:
    """Inverse of `pack_steps` for the steps of learners with action sizes ``action_dims`` (one per learner: a
    force adversary's differs from the agent's) and observation size ``obs_dim`` (views into ``packed``).

    ``packed`` is ``[E, K]`` (one step) or ``[..., E, K]`` (steps stacked in front, as a rollout keeps them);
    every field keeps the leading axes."""
    expected = packed_width(obs_dim, action_dims)
    if expected != packed.shape[-1]:
        raise ValueError(f"packed steps have {packed.shape[-1]} columns, the sizes give {expected}")
    steps, start = [], 0
    for action_dim in action_dims:
        widths = [obs_dim, action_dim, 1, action_dim, action_dim]
        bounds = start + np.cumsum([0] + widths)
        fields = [packed[..., lo:hi] for lo, hi in zip(bounds[:-1], bounds[1:])]
        # log_probs is [E]; the others keep their column axis (an action of size 1 too)
        steps.append(ActStep(*(f[..., 0] if k in SCALAR_FIELDS else f for k, f in enumerate(fields))))
        start = bounds[-1]
    return steps


# rows per compiled value call: one shape for every rollout size, so no iteration recompiles
VALUE_CHUNK = 1024


class Learner:
    """P policies with their value functions and running observation filters (REFERENCE 1: each its own)."""

    def __init__(self, num_members: int, obs_dim: int, action_dim: int, config: PPOConfig, seed: int):
        self.num_members = num_members
        self.config = config
        self.spec = PolicySpec(obs_dim, action_dim, config.hidden_sizes, "tanh", config.log_std_mode,
                               config.initial_log_std, config.min_std)
        self.hyperparams = config.hyperparams
        rng = np.random.default_rng(seed)  # the initial weights follow the run's seed
        params = {"policy": init_population_policy(self.spec, num_members, rng, init=config.init),
                  "value": init_population_value(self.spec, num_members, rng, init=config.init)}
        self.state: PPOState = init_ppo_state(params, self.hyperparams, config.kl_coef or 0.0)
        self.normalizer = RunningMeanStd(num_members, obs_dim)
        self.key = jax.random.PRNGKey(seed + 1)  # the update's shuffles
        # each member's rate [P]: annealed from the config's, or KL-adapted after each update (REFERENCE 12)
        self.learning_rate = np.full(num_members, config.learning_rate)
        self.num_rows: int | None = None  # the update's members per step (None: rap.ppo.rows_per_step)

    def set_learning_rate(self, fraction_done: float) -> float:
        """The rates of this iteration's update: linear annealing to 0 over the run when the preset asks for it,
        the KL-adapted rates as the last update left them with `lr_target_kl`, else the config's; returns member
        0's (the agent's)."""
        if self.config.lr_target_kl is None:
            scale = 1.0 - fraction_done if self.config.anneal_lr else 1.0
            self.learning_rate = np.full(self.num_members, self.config.learning_rate * scale)
        return float(self.learning_rate[0])

    def act_inputs(self) -> tuple:
        """What `act_members` needs of this learner: (params, obs_mean, obs_inv_std), as device arrays."""
        mean, inv_std = self.normalizer.affine()
        return self.state.params, jnp.asarray(mean), jnp.asarray(inv_std)

    def values(self, raw_obs: np.ndarray, members: np.ndarray) -> np.ndarray:
        """Values ``[M]`` float32 of raw observations ``[M, D]`` under the members ``[M]`` that ran them, with the
        current filters (those the rollout acted with).

        A rollout's values are taken here after its last step rather than at each step: products of 1024 rows
        instead of T products of E, and a per-step call with only the policy in it
        (docs/research/speed-history.md, "Host-drawn action noise, values after the rollout"). Each member's
        rows go through its own network alone, in compiled calls of `VALUE_CHUNK` rows (one shape for every
        rollout: no iteration recompiles)."""
        params, mean, inv_std = self.act_inputs()
        members = np.asarray(members)
        if members.shape != (len(raw_obs),):
            raise ValueError(f"values of {len(raw_obs)} observations need one member each, got members of shape "
                             f"{members.shape}")
        out = np.zeros(len(raw_obs), np.float32)  # rows of no member (an episode without an adversary) stay 0
        # sorted for one learner too: a single adversary's rows of episodes without it (member 1, nominal_share)
        # interleave with its own
        order = np.argsort(members, kind="stable")
        bounds = np.concatenate([[0], np.cumsum(np.bincount(members, minlength=self.num_members + 1))])
        chunk = np.zeros((VALUE_CHUNK, raw_obs.shape[1]), np.float32)
        for member in range(self.num_members):
            rows = order[bounds[member]:bounds[member + 1]]
            for lo in range(0, len(rows), VALUE_CHUNK):
                block = rows[lo:lo + VALUE_CHUNK]
                chunk[:len(block)] = raw_obs[block]
                values = member_values(self.spec, params, mean, inv_std, chunk, np.int32(member))
                out[block] = np.asarray(values)[:len(block)]
        return out

    def update(self, batch: PPOBatch) -> dict[str, np.ndarray]:
        """One compiled PPO update on flat samples (`rap.ppo.ppo_update`); per-member diagnostics ``[P]``."""
        self.key, key = jax.random.split(self.key)
        self.state, diagnostics = ppo_update(self.state, batch, key, self.learning_rate.astype(np.float32),
                                             spec=self.spec, hp=self.hyperparams, num_rows=self.num_rows)
        diagnostics = jax.device_get(diagnostics)
        if self.config.lr_target_kl is not None:
            self.learning_rate = adapt_learning_rate(self.learning_rate, diagnostics["kl"], self.config.lr_target_kl)
        return diagnostics

    def update_filter(self, raw_obs: np.ndarray, member_index: np.ndarray) -> None:
        """Fold a rollout's raw observations ``[N, D]`` into each member's running filter (RLlib syncs filters
        between iterations, so actions within one rollout all use the same statistics)."""
        self.normalizer.update(raw_obs, member_index)

    # ------------------------------------------------------------------------------------------ state
    def state_arrays(self) -> dict[str, np.ndarray]:
        """Everything needed to continue, as named numpy arrays (for a pickle-free checkpoint)."""
        arrays = {f"state{jax.tree_util.keystr(path)}": np.asarray(leaf)
                  for path, leaf in jax.tree_util.tree_flatten_with_path(self.state)[0]}
        arrays.update({f"normalizer.{name}": value for name, value in self.normalizer.state_dict().items()})
        arrays["key"] = np.asarray(self.key)
        arrays["learning_rate"] = self.learning_rate.copy()
        return arrays

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Inverse of `state_arrays`; raises ValueError when a name is missing or a shape differs."""
        paths, treedef = jax.tree_util.tree_flatten_with_path(self.state)
        leaves = []
        for path, leaf in paths:
            name = f"state{jax.tree_util.keystr(path)}"
            if name not in arrays:
                raise ValueError(f"the checkpoint has no {name}")
            value = np.asarray(arrays[name])
            if value.shape != np.shape(leaf):
                raise ValueError(f"the checkpoint's {name} has shape {value.shape}, expected {np.shape(leaf)}")
            leaves.append(jnp.asarray(value, dtype=jnp.asarray(leaf).dtype))
        self.state = jax.tree_util.tree_unflatten(treedef, leaves)
        self.normalizer.load_state_dict({name: arrays[f"normalizer.{name}"] for name in ("mean", "var", "count")})
        self.key = jnp.asarray(arrays["key"], dtype=jnp.uint32)
        if "learning_rate" in arrays:  # a checkpoint of before the rates were state has annealed or fixed ones
            rates = np.asarray(arrays["learning_rate"], dtype=np.float64)
            if rates.shape != self.learning_rate.shape:
                raise ValueError(f"the checkpoint's learning_rate has shape {rates.shape}, expected "
                                 f"{self.learning_rate.shape}")
            self.learning_rate = rates.copy()

    def export(self, member: int, path: str, action_bound: float) -> None:
        mean, inv_std = self.normalizer.affine()
        export_member_onnx(self.spec, jax.device_get(self.state.params["policy"]), member, mean[member],
                           inv_std[member], path, action_bound=action_bound)

    def policy_onnx(self, member: int, action_bound: float) -> bytes:
        """Member `member`'s policy with its filter as the ONNX file `export` writes, in memory."""
        mean, inv_std = self.normalizer.affine()
        return member_policy_onnx(self.spec, jax.device_get(self.state.params["policy"]), member, mean[member],
                                  inv_std[member], action_bound).SerializeToString()
