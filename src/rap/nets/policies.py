"""Population Gaussian policies and value functions.

Both layouts are served by every method through ``member_index``:

- stacked: ``member_index=None``, obs ``[P, B, obs_dim]``, member p on row block p (PPO update);
- indexed: obs ``[B, obs_dim]`` with ``member_index`` ``[B]`` long, row b through member ``member_index[b]``
  (rollouts, where each env acts with its current adversary).

Outputs follow the layout: ``[P, B, ...]`` or ``[B, ...]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import nn

from rap.nets.distributions import gaussian_entropy, gaussian_log_prob, gaussian_sample
from rap.nets.population_mlp import PopulationMLP

LOG_STD_MODES = ("state_independent", "network")


class PolicySample(NamedTuple):
    """One draw from a policy; every field ``[P, B, ...]`` or ``[B, ...]`` by layout."""

    actions: torch.Tensor  # [..., A]
    log_prob: torch.Tensor  # [...], summed over action dims
    mean: torch.Tensor  # [..., A], kept for the PPO KL term
    log_std: torch.Tensor  # [..., A]


class PopulationGaussianPolicy(nn.Module):
    """P diagonal-Gaussian policies; the mean comes from a PopulationMLP.

    ``log_std_mode``:

    - ``"state_independent"``: log-std is a parameter ``[P, act_dim]`` initialised to ``initial_log_std``
      (fast preset, CleanRL/SB3 style);
    - ``"network"``: the network outputs mean and log-std (its second half, offset by ``initial_log_std``), as
      the paper's RLlib 0.8 models did (REFERENCE 2); ``initial_log_std=0`` reproduces RLlib exactly.
    """

    def __init__(
        self,
        num_members: int,
        obs_dim: int,
        act_dim: int,
        hidden_sizes: Sequence[int] = (64, 64),
        *,
        init: str = "orthogonal",
        log_std_mode: str = "state_independent",
        initial_log_std: float = 0.0,
        activation: str = "tanh",
        out_gain: float = 0.01,
    ) -> None:
        super().__init__()
        if log_std_mode not in LOG_STD_MODES:
            raise ValueError(f"log_std_mode must be one of {LOG_STD_MODES}, got {log_std_mode!r}")
        self.num_members = num_members
        self.obs_dim = obs_dim
        self.act_dim = act_dim
        self.log_std_mode = log_std_mode
        self.initial_log_std = initial_log_std
        net_out_dim = act_dim if log_std_mode == "state_independent" else 2 * act_dim
        self.net = PopulationMLP(
            num_members, obs_dim, net_out_dim, hidden_sizes, activation=activation, init=init, out_gain=out_gain
        )
        if log_std_mode == "state_independent":
            self.log_std = nn.Parameter(torch.full((num_members, act_dim), float(initial_log_std)))

    def distribution_params(
        self, obs: torch.Tensor, member_index: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, log_std), each ``[P, B, act_dim]`` (stacked) or ``[B, act_dim]`` (indexed)."""
        out = self.net(obs) if member_index is None else self.net.forward_members(obs, member_index)
        return self._split(out, member_index)

    def distribution_params_cached(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        """Stacked ``distribution_params(obs)`` (mean, log_std ``[P, B, A]``) and the cache
        ``backward_into_grads`` takes."""
        out, cache = self.net.forward_cached(obs)
        return *self._split(out, None), cache

    def backward_into_grads(self, cache: list[torch.Tensor], grad_mean: torch.Tensor,
                            grad_log_std: torch.Tensor) -> None:
        """Write d loss / d parameters into every parameter's ``.grad`` (replacing it), from d loss / d mean and
        d loss / d log_std, each ``[P, B, A]``, of a ``distribution_params_cached`` call (stacked layout)."""
        if self.log_std_mode == "network":
            self.net.backward_into_grads(cache, torch.cat([grad_mean, grad_log_std], dim=-1))
            return
        self.net.backward_into_grads(cache, grad_mean)
        # log_std [P, A] was broadcast over the B samples: its gradient sums over them
        if self.log_std.grad is None:
            self.log_std.grad = grad_log_std.sum(1)
        else:
            self.log_std.grad.copy_(grad_log_std.sum(1))

    def _split(self, out: torch.Tensor, member_index: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """The network output ``[P, B, out]`` (stacked) or ``[B, out]`` (indexed) as (mean, log_std)."""
        if self.log_std_mode == "network":
            mean, raw_log_std = out.split(self.act_dim, dim=-1)
            return mean, raw_log_std + self.initial_log_std
        log_std = self.log_std.unsqueeze(1) if member_index is None else self.log_std[member_index]
        return out, log_std.expand_as(out)

    def sample(
        self,
        obs: torch.Tensor,
        member_index: torch.Tensor | None = None,
        *,
        generator: torch.Generator | None = None,
    ) -> PolicySample:
        """Draw actions and keep what PPO stores: actions ``[..., A]``, log_prob ``[...]``, mean, log_std."""
        mean, log_std = self.distribution_params(obs, member_index)
        actions = gaussian_sample(mean, log_std, generator)
        return PolicySample(actions, gaussian_log_prob(mean, log_std, actions), mean, log_std)

    def log_prob(
        self, obs: torch.Tensor, actions: torch.Tensor, member_index: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Log-probability of actions ``[..., A]`` summed over action dims -> ``[P, B]`` or ``[B]``."""
        mean, log_std = self.distribution_params(obs, member_index)
        return gaussian_log_prob(mean, log_std, actions)

    def entropy(self, obs: torch.Tensor, member_index: torch.Tensor | None = None) -> torch.Tensor:
        """Entropy summed over action dims -> ``[P, B]`` or ``[B]``."""
        _, log_std = self.distribution_params(obs, member_index)
        return gaussian_entropy(log_std)


class PopulationValue(nn.Module):
    """P state-value functions, a separate network from the policy (REFERENCE 2: separate value net)."""

    def __init__(
        self,
        num_members: int,
        obs_dim: int,
        hidden_sizes: Sequence[int] = (64, 64),
        *,
        init: str = "orthogonal",
        activation: str = "tanh",
        out_gain: float = 1.0,
    ) -> None:
        super().__init__()
        self.num_members = num_members
        self.obs_dim = obs_dim
        self.net = PopulationMLP(
            num_members, obs_dim, 1, hidden_sizes, activation=activation, init=init, out_gain=out_gain
        )

    def forward(self, obs: torch.Tensor, member_index: torch.Tensor | None = None) -> torch.Tensor:
        """Values: obs ``[P, B, obs_dim]`` -> ``[P, B]``, or obs ``[B, obs_dim]`` + member_index -> ``[B]``."""
        out = self.net(obs) if member_index is None else self.net.forward_members(obs, member_index)
        return out.squeeze(-1)

    def forward_cached(self, obs: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Stacked values ``[P, B]`` of obs ``[P, B, obs_dim]`` and the cache ``backward_into_grads`` takes."""
        out, cache = self.net.forward_cached(obs)
        return out.squeeze(-1), cache

    def backward_into_grads(self, cache: list[torch.Tensor], grad_values: torch.Tensor) -> None:
        """Write d loss / d parameters into every ``.grad`` (replacing it) from d loss / d values ``[P, B]``."""
        self.net.backward_into_grads(cache, grad_values.unsqueeze(-1))
