"""Generalised advantage estimation with termination and truncation kept apart (DESIGN decision 3)."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

__all__ = ["compute_gae"]


@partial(jax.jit, static_argnames=("gamma", "gae_lambda"))
def compute_gae(rewards, values, next_values, terminated, truncated, gamma: float, gae_lambda: float):
    """Advantages and value targets over a rollout; every input and output is ``[T, E]``.

    ``next_values[t]`` is the value of the observation that followed step t in the same episode: when the
    episode ended at step t it is the value of that episode's final observation (which the caller keeps across
    the autoreset), not of the next episode's first one; at the last rollout step it is the bootstrap value.

        delta_t = r_t + gamma * (1 - terminated_t) * next_values_t - values_t
        A_t     = delta_t + gamma * lambda * (1 - (terminated_t or truncated_t)) * A_{t+1},   A_T = 0

    So a time-limit end (truncated, not terminated) bootstraps from the final observation's value, while the
    recursion never crosses an episode boundary. The released code treated the time limit as terminal
    (REFERENCE 2); to reproduce it pass ``terminated | truncated`` as ``terminated``.

    Returns ``(advantages, returns)`` with ``returns = advantages + values``, in ``rewards``' dtype.
    """
    shapes = [jnp.shape(x) for x in (rewards, values, next_values, terminated, truncated)]
    if len(shapes[0]) != 2 or any(shape != shapes[0] for shape in shapes):
        raise ValueError(f"rewards, values, next_values, terminated and truncated must all be [T, E]; got {shapes}")
    rewards = jnp.asarray(rewards)
    dtype = rewards.dtype
    not_terminated = 1.0 - jnp.asarray(terminated, dtype)
    not_done = 1.0 - (jnp.asarray(terminated, bool) | jnp.asarray(truncated, bool)).astype(dtype)
    deltas = rewards + gamma * not_terminated * jnp.asarray(next_values, dtype) - jnp.asarray(values, dtype)

    def backwards(next_advantage, step):
        delta, carry_on = step
        advantage = delta + gamma * gae_lambda * carry_on * next_advantage
        return advantage, advantage

    _, advantages = jax.lax.scan(backwards, jnp.zeros_like(rewards[0]), (deltas, not_done), reverse=True)
    return advantages, advantages + jnp.asarray(values, dtype)
