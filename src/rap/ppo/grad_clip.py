"""Gradient-norm clipping per population member (DESIGN decision 2: members stay independent)."""

from __future__ import annotations

from collections.abc import Iterable

import torch


def per_member_grad_norm(params: Iterable[torch.Tensor], num_members: int) -> torch.Tensor:
    """Each member's global gradient L2 norm over all its slices -> ``[P]``.

    Every parameter is stacked with leading axis P (``[P, ...]``); parameters without a gradient are skipped.
    """
    squared_norms = torch.zeros(num_members)
    for param in params:
        if param.grad is None:
            continue
        if param.grad.shape[0] != num_members:
            raise ValueError(
                f"every parameter must be stacked with leading axis P={num_members}, got {tuple(param.shape)}"
            )
        squared_norms = squared_norms + param.grad.detach().reshape(num_members, -1).pow(2).sum(1).to(squared_norms)
    return squared_norms.sqrt()


def clip_grad_norm_per_member(
    params: Iterable[torch.Tensor], max_norm: float, num_members: int
) -> torch.Tensor:
    """Scale each member's gradients so its global norm is at most ``max_norm``; returns the norms ``[P]`` before.

    The per-member analogue of ``torch.nn.utils.clip_grad_norm_`` (same scale ``max_norm / (norm + 1e-6)``,
    capped at 1): a member with a large gradient never shrinks another member's step. Parameters ``[P, ...]``.
    """
    params = [param for param in params if param.grad is not None]
    norms = per_member_grad_norm(params, num_members)
    scales = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for param in params:
        param.grad.mul_(scales.to(param.grad).view(num_members, *([1] * (param.grad.dim() - 1))))
    return norms
