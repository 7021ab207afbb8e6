"""Running observation normalisers, one per population member.

Every policy (the agent and each adversary) has its own running mean/std observation filter, unclipped
(REFERENCE 1, as RLlib 0.8's MeanStdFilter in the released code).
"""

from __future__ import annotations

import torch
from torch import nn


class RunningMeanStd(nn.Module):
    """Per-member running mean and variance of D-dimensional observations.

    Buffers (saved by ``state_dict``): ``mean`` ``[P, D]``, ``var`` ``[P, D]`` (population variance), ``count``
    ``[P]``; float64 so that statistics over tens of millions of samples keep their precision. Before its first
    update a member normalises with mean 0 and variance 1, i.e. leaves observations unchanged.
    """

    def __init__(self, num_members: int, dim: int, epsilon: float = 1e-8) -> None:
        super().__init__()
        if num_members < 1 or dim < 1:
            raise ValueError(f"num_members and dim must be positive, got {num_members} and {dim}")
        self.num_members = num_members
        self.dim = dim
        self.epsilon = epsilon
        self.register_buffer("mean", torch.zeros(num_members, dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(num_members, dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros(num_members, dtype=torch.float64))

    def _check(self, x: torch.Tensor, member_index: torch.Tensor) -> None:
        if x.dim() != 2 or x.shape[1] != self.dim:
            raise ValueError(f"expected x of shape [B, D={self.dim}], got {tuple(x.shape)}")
        if member_index.shape != x.shape[:1]:
            raise ValueError(f"member_index must have shape [B={x.shape[0]}], got {tuple(member_index.shape)}")

    @torch.no_grad()
    def update(self, x: torch.Tensor, member_index: torch.Tensor) -> None:
        """Merge a batch into the statistics, each member with only its own rows.

        x ``[B, D]``; member_index ``[B]`` long, the member whose filter row b belongs to. Uses the parallel
        merge of Chan et al. (1979): with counts n_a, n_b, means m_a, m_b and sums of squared deviations M_a, M_b,
        ``M = M_a + M_b + (m_b - m_a)^2 n_a n_b / (n_a + n_b)``. Members without rows are left unchanged.
        """
        self._check(x, member_index)
        rows = x.to(torch.float64)
        batch_count = torch.bincount(member_index, minlength=self.num_members).to(torch.float64)  # [P]
        has_rows = batch_count > 0
        safe_batch_count = batch_count.clamp(min=1.0)[:, None]
        zeros = torch.zeros(self.num_members, self.dim, dtype=torch.float64)
        batch_mean = zeros.index_add(0, member_index, rows) / safe_batch_count
        batch_m2 = zeros.index_add(0, member_index, (rows - batch_mean[member_index]) ** 2)

        total_count = self.count + batch_count
        safe_total_count = total_count.clamp(min=1.0)[:, None]
        delta = batch_mean - self.mean
        new_mean = self.mean + delta * batch_count[:, None] / safe_total_count
        new_m2 = (
            self.var * self.count[:, None]
            + batch_m2
            + delta**2 * (self.count * batch_count)[:, None] / safe_total_count
        )
        self.mean.copy_(torch.where(has_rows[:, None], new_mean, self.mean))
        self.var.copy_(torch.where(has_rows[:, None], new_m2 / safe_total_count, self.var))
        self.count.copy_(total_count)

    def normalize(self, x: torch.Tensor, member_index: torch.Tensor, clip: float | None = None) -> torch.Tensor:
        """``(x - mean) / sqrt(var + epsilon)`` with row b using member ``member_index[b]``'s statistics.

        x ``[B, D]``, member_index ``[B]`` long -> ``[B, D]`` in x's dtype. Unclipped unless ``clip`` is given
        (REFERENCE 1: the paper's filters are unclipped), in which case the result is clipped to [-clip, clip].
        """
        self._check(x, member_index)
        normalized = (x.to(torch.float64) - self.mean[member_index]) / torch.sqrt(
            self.var[member_index] + self.epsilon
        )
        if clip is not None:
            normalized = normalized.clamp(-clip, clip)
        return normalized.to(x.dtype)
