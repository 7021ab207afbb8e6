"""Diagonal Gaussian action distributions as pure functions of (mean, log_std).

All functions broadcast over any leading shape ``[...]`` (``[P, B]`` stacked or ``[B]`` indexed) and reduce over
the trailing action axis ``A``.
"""

from __future__ import annotations

import math

import torch

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def gaussian_sample(
    mean: torch.Tensor, log_std: torch.Tensor, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Draw actions ``[..., A]`` from N(mean, exp(log_std)^2); mean and log_std ``[..., A]``."""
    noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
    return mean + torch.exp(log_std) * noise


def gaussian_log_prob(mean: torch.Tensor, log_std: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Log-density of actions ``[..., A]``, summed over action dims -> ``[...]``."""
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z**2 - log_std - _LOG_SQRT_2PI).sum(-1)


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """Differential entropy, summed over action dims: log_std ``[..., A]`` -> ``[...]``."""
    return (log_std + 0.5 + _LOG_SQRT_2PI).sum(-1)


def gaussian_kl(
    mean_p: torch.Tensor, log_std_p: torch.Tensor, mean_q: torch.Tensor, log_std_q: torch.Tensor
) -> torch.Tensor:
    """Analytic KL(p || q) of diagonal Gaussians ``[..., A]``, summed over action dims -> ``[...]``.

    PPO's KL penalty uses p = the old (behaviour) distribution, q = the new one, as RLlib 0.8's
    ``prev_dist.kl(curr_dist)`` (REFERENCE 2: adaptive KL penalty).
    """
    var_ratio = torch.exp(2.0 * (log_std_p - log_std_q))
    mean_term = (mean_p - mean_q) ** 2 * torch.exp(-2.0 * log_std_q)
    return (log_std_q - log_std_p + 0.5 * (var_ratio + mean_term - 1.0)).sum(-1)
