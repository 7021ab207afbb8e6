"""A PPO learner over a population of P members: policy, value function, observation filter, optimizer.

The agent is a learner with P = 1; the adversary population is one learner with P = n whose weights are stacked
(DESIGN decision 2), so one forward serves every env with its current adversary and one update trains all
members, each on its own samples.
"""

from __future__ import annotations

import torch

from rap.nets import PopulationGaussianPolicy, PopulationValue, RunningMeanStd, gaussian_log_prob
from rap.nets.export import export_member_onnx
from rap.ppo import PopulationParameters, ppo_update, update_kl_coef
from rap.train.config import PPOConfig

__all__ = ["ActResult", "Learner"]


class ActResult:
    """One batched action draw; every tensor has the env axis first: `[E, ...]`."""

    __slots__ = ("obs", "actions", "log_probs", "values", "mean", "log_std")

    def __init__(self, obs, actions, log_probs, values, mean, log_std):
        self.obs, self.actions, self.log_probs = obs, actions, log_probs
        self.values, self.mean, self.log_std = values, mean, log_std


class Learner:
    """P policies with their value functions and running observation filters (REFERENCE 1: each its own)."""

    def __init__(self, num_members: int, obs_dim: int, action_dim: int, config: PPOConfig, seed: int):
        self.num_members = num_members
        self.config = config
        torch.manual_seed(seed)  # the initial weights follow the run's seed
        self.policy = PopulationGaussianPolicy(num_members, obs_dim, action_dim, config.hidden_sizes,
                                               init=config.init, log_std_mode=config.log_std_mode,
                                               initial_log_std=config.initial_log_std)
        self.value = PopulationValue(num_members, obs_dim, config.hidden_sizes, init=config.init)
        self.normalizer = RunningMeanStd(num_members, obs_dim)
        # every weight becomes a view of one [P, S] matrix; Adam steps its P member rows, each with its own state
        self.parameters = PopulationParameters([*self.policy.parameters(), *self.value.parameters()], num_members)
        self.optimizer = torch.optim.Adam(self.parameters.members, lr=config.learning_rate, eps=config.adam_eps,
                                          fused=True)
        self.kl_coef = (torch.full((num_members,), float(config.kl_coef)) if config.kl_coef is not None else None)
        self.generator = torch.Generator().manual_seed(seed + 1)

    def _normalized_all_members(self, raw_obs: torch.Tensor) -> torch.Tensor:
        """Raw observations `[E, D]` through every member's filter: `[P, E, D]` float32."""
        rms = self.normalizer
        return ((raw_obs[None] - rms.mean[:, None]) / torch.sqrt(rms.var[:, None] + rms.epsilon)).float()

    @torch.no_grad()
    def act(self, raw_obs: torch.Tensor, member_index: torch.Tensor) -> ActResult:
        """Sample actions for raw observations `[E, D]` (float64), env e through member `member_index[e]`.

        Every member runs on every env in one stacked forward (`[P, E, ...]`) and each env keeps its own
        member's row: for the population sizes of the paper (P <= 11) this is cheaper than gathering weights
        per env, and it is exactly the per-member computation.
        """
        envs = torch.arange(raw_obs.shape[0])
        obs_all = self._normalized_all_members(raw_obs)
        mean_all, log_std_all = self.policy.distribution_params(obs_all)
        values = self.value(obs_all)[member_index, envs]
        obs, mean, log_std = obs_all[member_index, envs], mean_all[member_index, envs], log_std_all[member_index, envs]
        noise = torch.randn(mean.shape, generator=self.generator)
        actions = mean + noise * log_std.exp()
        log_probs = gaussian_log_prob(mean, log_std, actions)
        return ActResult(obs, actions, log_probs, values, mean, log_std)

    @torch.no_grad()
    def value_of(self, raw_obs: torch.Tensor, member_index: torch.Tensor) -> torch.Tensor:
        """Values `[n]` of raw observations `[n, D]` under members `member_index` `[n]` (frozen filters)."""
        return self.value(self._normalized_all_members(raw_obs))[member_index, torch.arange(raw_obs.shape[0])]

    def set_learning_rate(self, fraction_done: float) -> float:
        """Linear annealing to 0 over the run when the preset asks for it; returns the rate in use."""
        rate = self.config.learning_rate * (1.0 - fraction_done if self.config.anneal_lr else 1.0)
        for group in self.optimizer.param_groups:
            group["lr"] = rate
        return rate

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One PPO update on flat samples (see `rap.ppo.ppo_update`); adapts the KL coefficient afterwards."""
        c = self.config
        diagnostics = ppo_update(self.policy, self.value, self.parameters, self.optimizer, batch, num_members=self.num_members,
                                 epochs=c.epochs, minibatch_size=c.minibatch_size, clip_coef=c.clip_coef,
                                 vf_clip=c.vf_clip, vf_coef=c.vf_coef, ent_coef=c.ent_coef, kl_coef=self.kl_coef,
                                 max_grad_norm=c.max_grad_norm, generator=self.generator)
        if self.kl_coef is not None:
            self.kl_coef = update_kl_coef(self.kl_coef, diagnostics["kl"], c.kl_target)
        return diagnostics

    def update_filter(self, raw_obs: torch.Tensor, member_index: torch.Tensor) -> None:
        """Fold a rollout's raw observations `[N, D]` into each member's running filter (RLlib syncs filters
        between iterations, so actions within one rollout all use the same statistics)."""
        self.normalizer.update(raw_obs, member_index)

    def state_dict(self) -> dict:
        return {"policy": self.policy.state_dict(), "value": self.value.state_dict(),
                "normalizer": self.normalizer.state_dict(), "optimizer": self.optimizer.state_dict(),
                "kl_coef": self.kl_coef, "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.policy.load_state_dict(state["policy"])
        self.value.load_state_dict(state["value"])
        self.normalizer.load_state_dict(state["normalizer"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.kl_coef = state["kl_coef"]
        self.generator.set_state(state["generator"])

    def export(self, member: int, path: str, action_bound: float) -> None:
        export_member_onnx(self.policy, self.normalizer, member, path, action_bound=action_bound)
