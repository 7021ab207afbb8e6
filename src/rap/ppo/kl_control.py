"""Adaptive KL-penalty coefficient, one per population member."""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["update_kl_coef"]


def update_kl_coef(kl_coef, kl, kl_target: float):
    """RLlib 0.8's rule, applied per member (REFERENCE 2: adaptive KL coeff / target): ``[P]``, ``[P]`` -> ``[P]``.

    ``kl`` is each member's mean KL(old || new) over the last update. If kl > 2 * target the coefficient grows
    by 1.5, if kl < 0.5 * target it halves, otherwise it stays. A NaN kl (a member that had no samples) fails
    both tests and so leaves that member's coefficient unchanged.
    """
    if jnp.shape(kl_coef) != jnp.shape(kl):
        raise ValueError(f"kl_coef and kl must have the same shape [P], got {jnp.shape(kl_coef)} and {jnp.shape(kl)}")
    grown = jnp.where(kl > 2.0 * kl_target, kl_coef * 1.5, kl_coef)
    return jnp.where(kl < 0.5 * kl_target, kl_coef * 0.5, grown)
