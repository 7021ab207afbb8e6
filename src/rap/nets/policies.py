"""Gaussian policies and value functions of one member, and their population (stacked) forms.

A policy is described by a hashable `PolicySpec` (what a compiled function is specialised on) and its weights by
a pytree: ``{"net": mlp}`` plus ``"log_std"`` ``[A]`` when the log-std is a free parameter. Stacking every leaf
on a leading P axis gives a population; `population_distribution` and `population_values` run all P members
on a batch at once (`jax.vmap` over the member axis).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from rap.nets.population_mlp import ACTIVATIONS, init_population_mlp, mlp_forward

__all__ = ["LOG_STD_MODES", "PolicySpec", "init_population_policy", "init_population_value", "member_distribution",
           "member_value", "floor_log_std", "is_std_floor", "population_distribution", "population_values"]

LOG_STD_MODES = ("state_independent", "network")


@dataclass(frozen=True)
class PolicySpec:
    """The shape of one member's policy and value networks.

    ``log_std_mode``:

    - ``"state_independent"``: log-std is a parameter ``[A]`` initialised to ``initial_log_std`` (fast preset,
      CleanRL/SB3 style);
    - ``"network"``: the policy network outputs mean and log-std (its second half, offset by
      ``initial_log_std``), as the paper's RLlib 0.8 models did (REFERENCE 2); ``initial_log_std=0`` is RLlib.

    ``min_std`` (>= 0; 0 is off) floors the action std smoothly: the effective log-std is
    logaddexp(log_std, log(min_std)), i.e. std + min_std, wherever (mean, log_std) is computed
    (`member_distribution`: rollouts, the PPO loss, its entropy and KL, the logged std, the ONNX export).
    At long budgets the fast preset's agent std shrinks to 0.04 (5M steps) while the paper preset's stays at
    0.16 after 70M, and the robustness measures fall with it (docs/research/learning-over-budget.md, 'The
    ctrlrange clamp'); Brax floors its std with softplus + 1e-3 (docs/REFERENCE.md 11/12 list other
    implementations' guards).
    """

    obs_dim: int
    act_dim: int
    hidden_sizes: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    log_std_mode: str = "state_independent"
    initial_log_std: float = 0.0
    min_std: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", tuple(int(size) for size in self.hidden_sizes))
        if not is_std_floor(self.min_std):
            raise ValueError(f"min_std must be a finite number >= 0, got {self.min_std!r}")
        object.__setattr__(self, "min_std", float(self.min_std))
        if self.log_std_mode not in LOG_STD_MODES:
            raise ValueError(f"log_std_mode must be one of {LOG_STD_MODES}, got {self.log_std_mode!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {self.activation!r}")
        if self.obs_dim < 1 or self.act_dim < 1:
            raise ValueError(f"obs_dim and act_dim must be positive, got {self.obs_dim} and {self.act_dim}")

    @property
    def policy_out_dim(self) -> int:
        return self.act_dim if self.log_std_mode == "state_independent" else 2 * self.act_dim


def is_std_floor(value) -> bool:
    """Whether `value` is a valid `min_std`: a finite real number >= 0 (not a bool)."""
    return (isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
            and value >= 0)


def floor_log_std(log_std, min_std: float):
    """log(exp(log_std) + min_std), computed stably; `log_std` itself when min_std is 0 (the default path is
    unchanged, bit for bit)."""
    if min_std > 0:  # a Python-level branch: min_std is static (a field of the hashable PolicySpec)
        return jnp.logaddexp(log_std, math.log(min_std))
    return log_std


def init_population_policy(spec: PolicySpec, num_members: int, rng: np.random.Generator, *,
                           init: str = "orthogonal", out_gain: float = 0.01) -> dict:
    """P independent policies, stacked: ``{"net": ..., "log_std": [P, A]}`` (float32 numpy)."""
    params = {"net": init_population_mlp(rng, num_members, spec.obs_dim, spec.policy_out_dim, spec.hidden_sizes,
                                         init=init, out_gain=out_gain)}
    if spec.log_std_mode == "state_independent":
        params["log_std"] = np.full((num_members, spec.act_dim), spec.initial_log_std, dtype=np.float32)
    return params


def init_population_value(spec: PolicySpec, num_members: int, rng: np.random.Generator, *,
                          init: str = "orthogonal", out_gain: float = 1.0) -> dict:
    """P independent value functions (a network separate from the policy, REFERENCE 2), stacked."""
    return {"net": init_population_mlp(rng, num_members, spec.obs_dim, 1, spec.hidden_sizes, init=init,
                                       out_gain=out_gain)}


def member_distribution(spec: PolicySpec, params: dict, obs):
    """One member's (mean, log_std), each ``[B, A]``, for normalised observations ``[B, obs_dim]``."""
    out = mlp_forward(params["net"], obs, spec.activation)
    if spec.log_std_mode == "network":
        return out[..., : spec.act_dim], floor_log_std(out[..., spec.act_dim:] + spec.initial_log_std, spec.min_std)
    return out, floor_log_std(jnp.broadcast_to(params["log_std"], out.shape), spec.min_std)


def member_value(spec: PolicySpec, params: dict, obs):
    """One member's values ``[B]`` of normalised observations ``[B, obs_dim]``."""
    return mlp_forward(params["net"], obs, spec.activation)[..., 0]


def population_distribution(spec: PolicySpec, params: dict, obs):
    """Every member's (mean, log_std) ``[P, B, A]``: obs ``[P, B, obs_dim]``, member p on row block p."""
    return jax.vmap(lambda p, o: member_distribution(spec, p, o))(params, obs)


def population_values(spec: PolicySpec, params: dict, obs):
    """Every member's values ``[P, B]``: obs ``[P, B, obs_dim]``, member p on row block p."""
    return jax.vmap(lambda p, o: member_value(spec, p, o))(params, obs)
