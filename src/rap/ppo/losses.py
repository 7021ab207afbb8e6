"""The PPO loss of one population member (DESIGN decision 2); `jax.vmap` maps it over the population.

A member's loss is the mean over its own samples of a minibatch. The update evaluates it on a stacked layout
``[P, M]`` where row p holds member p's minibatch padded to M slots; ``weights`` ``[M]`` holds ``1 / n`` on the
member's n real slots and 0 on padding, so every mean is one weighted sum and padded slots never reach a loss,
a diagnostic or a gradient. `jax.grad` of this function is the whole backward pass.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from rap.nets import PolicySpec, gaussian_entropy, gaussian_kl, gaussian_log_prob, member_distribution, member_value

__all__ = ["DIAGNOSTICS", "LossTerms", "ppo_member_loss"]

# The per-member diagnostics of the loss, in the order they are accumulated.
DIAGNOSTICS = ("loss", "policy_loss", "value_loss", "entropy", "clip_fraction", "approx_kl", "kl")


class LossTerms(NamedTuple):
    """The PPO loss's constants (a pytree of floats, so compiled functions may take them as static fields)."""

    clip_coef: float
    vf_clip: float | None
    vf_coef: float
    ent_coef: float
    kl_penalty: bool


def ppo_member_loss(params: dict, minibatch, weights, kl_coef, *, spec: PolicySpec, terms: LossTerms):
    """One member's PPO loss and diagnostics on its minibatch.

    ``params`` is one member's ``{"policy": ..., "value": ...}``. ``minibatch`` is a `rap.ppo.PPOBatch` of that
    member's M slots: ``obs`` ``[M, obs_dim]`` (normalised as the policy saw them), ``actions``, ``mean`` and
    ``log_std`` ``[M, A]`` (the behaviour distribution), ``log_probs``, ``advantages``, ``returns`` and
    ``values`` ``[M]``. ``weights`` ``[M]`` as in the module docstring; ``kl_coef`` a scalar. With means over
    the member's samples only (RLlib 0.8's PPO loss, REFERENCE 2):

        loss = -mean(min(ratio * A, clip(ratio, 1 - clip_coef, 1 + clip_coef) * A))
               + vf_coef * mean(max((V - R)^2, (V_old + clip(V - V_old, -vf_clip, vf_clip) - R)^2))
               + kl_coef * mean(KL(old || new)) - ent_coef * mean(entropy)

    ``vf_clip=None`` drops the clipped branch (plain squared error); the KL term only with ``kl_penalty``.
    Returns ``(loss, diagnostics)``, the diagnostics a dict of scalars named by `DIAGNOSTICS`:
    ``clip_fraction`` is the share of samples with ``|ratio - 1| > clip_coef``, ``approx_kl`` the
    ``(ratio - 1) - log ratio`` estimator and ``kl`` the mean analytic KL (computed with or without the penalty).
    """
    mean, log_std = member_distribution(spec, params["policy"], minibatch.obs)
    new_values = member_value(spec, params["value"], minibatch.obs)
    real = weights > 0

    def member_mean(x):
        return (x * weights).sum()

    # padded slots get log ratio 0 (ratio 1), so nothing there can overflow into a loss or a gradient
    log_ratio = jnp.where(real, gaussian_log_prob(mean, log_std, minibatch.actions) - minibatch.log_probs, 0.0)
    ratio = jnp.exp(log_ratio)
    advantages = minibatch.advantages
    surrogate = jnp.minimum(ratio * advantages,
                            jnp.clip(ratio, 1.0 - terms.clip_coef, 1.0 + terms.clip_coef) * advantages)
    policy_loss = -member_mean(surrogate)

    value_error = (new_values - minibatch.returns) ** 2
    if terms.vf_clip is not None:
        # RLlib 0.8 clips the prediction around the rollout-time value (vf_clip_param, 100 in REFERENCE 2)
        clipped = minibatch.values + jnp.clip(new_values - minibatch.values, -terms.vf_clip, terms.vf_clip)
        value_error = jnp.maximum(value_error, (clipped - minibatch.returns) ** 2)
    value_loss = member_mean(value_error)

    entropy = member_mean(gaussian_entropy(log_std))
    kl = member_mean(gaussian_kl(minibatch.mean, minibatch.log_std, mean, log_std))
    loss = policy_loss + terms.vf_coef * value_loss - terms.ent_coef * entropy
    if terms.kl_penalty:
        loss = loss + kl_coef * kl
    ratio_change = ratio - 1.0
    diagnostics = {
        "loss": loss, "policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy,
        "clip_fraction": member_mean((jnp.abs(ratio_change) > terms.clip_coef).astype(ratio.dtype)),
        "approx_kl": member_mean(ratio_change - log_ratio), "kl": kl,
    }
    return loss, diagnostics
