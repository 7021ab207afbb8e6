"""KL control, one per population member: the adaptive KL-penalty coefficient (the paper's RLlib) and the
KL-adaptive learning rate (rsl_rl's and rl_games' schedule, the `fast` preset's; REFERENCE 12)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = ["ADAPTIVE_LR_BOUNDS", "ADAPTIVE_LR_FACTOR", "adapt_learning_rate", "update_kl_coef"]

# REFERENCE 12: rsl_rl's bounds (rl_games' lower bound is 1e-6) and both libraries' step factor
ADAPTIVE_LR_BOUNDS = (1e-5, 1e-2)
ADAPTIVE_LR_FACTOR = 1.5


def adapt_learning_rate(learning_rate, kl, target_kl: float, bounds: tuple[float, float] = ADAPTIVE_LR_BOUNDS):
    """The KL-adaptive learning rate after an update, per member: ``[P]``, ``[P]`` -> ``[P]`` (numpy, host side).

    If a member's mean KL(old || new) over the update exceeded 2 x ``target_kl``, its rate is divided by 1.5; if
    it stayed below half of it, multiplied by 1.5; the result is kept within ``bounds`` (REFERENCE 12). The
    rate so follows the policy's own scale: as the action std shrinks, the same step in weights moves the
    distribution further (KL grows as the mean's change over the std, squared), and the rate comes down with
    it, whatever the run's total budget. A NaN kl (a member without samples) leaves its rate unchanged.
    """
    learning_rate = np.asarray(learning_rate, dtype=np.float64)
    kl = np.asarray(kl, dtype=np.float64)
    if learning_rate.shape != kl.shape:
        raise ValueError(f"learning_rate and kl must have the same shape [P], got {learning_rate.shape} and "
                         f"{kl.shape}")
    lowered = np.where(kl > 2.0 * target_kl, learning_rate / ADAPTIVE_LR_FACTOR, learning_rate)
    raised = np.where(kl < 0.5 * target_kl, learning_rate * ADAPTIVE_LR_FACTOR, lowered)
    return np.clip(raised, *bounds)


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
