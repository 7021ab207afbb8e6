"""Adaptive KL-penalty coefficient, one per population member."""

from __future__ import annotations

import torch


def update_kl_coef(kl_coef: torch.Tensor, kl: torch.Tensor, kl_target: float) -> torch.Tensor:
    """RLlib 0.8's rule, applied per member (REFERENCE 2: adaptive KL coeff / target): ``[P]``, ``[P]`` -> ``[P]``.

    ``kl`` is each member's mean KL(old || new) over the last update (``ppo_update``'s ``"kl"``). If
    kl > 2 * target the coefficient grows by 1.5, if kl < 0.5 * target it halves, otherwise it stays. A NaN kl
    (a member that had no samples) fails both tests and so leaves that member's coefficient unchanged.
    """
    if kl_coef.shape != kl.shape:
        raise ValueError(
            f"kl_coef and kl must have the same shape [P], got {tuple(kl_coef.shape)} and {tuple(kl.shape)}"
        )
    grown = torch.where(kl > 2.0 * kl_target, kl_coef * 1.5, kl_coef)
    return torch.where(kl < 0.5 * kl_target, kl_coef * 0.5, grown)
