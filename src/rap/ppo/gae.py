"""Generalised advantage estimation with termination and truncation kept apart (DESIGN decision 3)."""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and value targets over a rollout; every input and output is ``[T, E]``.

    ``next_values[t]`` is the value of the observation that followed step t in the same episode: when the
    episode ended at step t it is the value of that episode's final observation (which the caller keeps across
    the autoreset), not of the next episode's first one; at the last rollout step it is the bootstrap value.

        delta_t = r_t + gamma * (1 - terminated_t) * next_values_t - values_t
        A_t     = delta_t + gamma * lambda * (1 - (terminated_t or truncated_t)) * A_{t+1},   A_T = 0

    So a time-limit end (truncated, not terminated) bootstraps from the final observation's value, while the
    recursion never crosses an episode boundary. The released code treated the time limit as terminal
    (REFERENCE 2); to reproduce it pass ``terminated | truncated`` as ``terminated``.

    Returns ``(advantages, returns)`` with ``returns = advantages + values``.
    """
    shape = rewards.shape
    if rewards.dim() != 2 or any(x.shape != shape for x in (values, next_values, terminated, truncated)):
        raise ValueError(
            "rewards, values, next_values, terminated and truncated must all be [T, E]; got "
            f"{[tuple(x.shape) for x in (rewards, values, next_values, terminated, truncated)]}"
        )
    not_terminated = 1.0 - terminated.to(rewards.dtype)
    not_done = 1.0 - (terminated.bool() | truncated.bool()).to(rewards.dtype)
    deltas = rewards + gamma * not_terminated * next_values - values
    advantages = torch.zeros_like(rewards)
    next_advantage = torch.zeros_like(rewards[0])
    for t in reversed(range(shape[0])):
        next_advantage = deltas[t] + gamma * gae_lambda * not_done[t] * next_advantage
        advantages[t] = next_advantage
    return advantages, advantages + values
