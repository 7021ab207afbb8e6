"""Diagonal Gaussian action distributions as pure functions of (mean, log_std).

All functions broadcast over any leading shape ``[...]`` and reduce over the trailing action axis ``A``; they
take JAX or numpy arrays.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

__all__ = ["gaussian_entropy", "gaussian_kl", "gaussian_log_prob"]

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def gaussian_log_prob(mean, log_std, actions):
    """Log-density of actions ``[..., A]`` under N(mean, exp(log_std)^2), summed over action dims -> ``[...]``."""
    z = (actions - mean) * jnp.exp(-log_std)
    return (-0.5 * z**2 - log_std - LOG_SQRT_2PI).sum(-1)


def gaussian_entropy(log_std):
    """Differential entropy, summed over action dims: log_std ``[..., A]`` -> ``[...]``."""
    return (log_std + 0.5 + LOG_SQRT_2PI).sum(-1)


def gaussian_kl(mean_p, log_std_p, mean_q, log_std_q):
    """Analytic KL(p || q) of diagonal Gaussians ``[..., A]``, summed over action dims -> ``[...]``.

    PPO's KL penalty uses p = the old (behaviour) distribution, q = the new one, as RLlib 0.8's
    ``prev_dist.kl(curr_dist)`` (REFERENCE 2: adaptive KL penalty).
    """
    var_ratio = jnp.exp(2.0 * (log_std_p - log_std_q))
    mean_term = (mean_p - mean_q) ** 2 * jnp.exp(-2.0 * log_std_q)
    return (log_std_q - log_std_p + 0.5 * (var_ratio + mean_term - 1.0)).sum(-1)
