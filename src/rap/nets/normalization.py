"""Running observation normalisers, one per population member (numpy, float64).

Every policy (the agent and each adversary) has its own running mean/std observation filter, unclipped
(REFERENCE 1, as RLlib 0.8's MeanStdFilter in the released code). The filters change once per iteration, so
they live in numpy; the compiled rollout step and the exported ONNX graph take their float32
``(mean, inv_std)`` (`RunningMeanStd.affine`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["RunningMeanStd"]


class RunningMeanStd:
    """Per-member running mean and variance of D-dimensional observations.

    State: ``mean`` ``[P, D]``, ``var`` ``[P, D]`` (population variance), ``count`` ``[P]``, all float64 so that
    statistics over tens of millions of samples keep their precision. Before its first update a member
    normalises with mean 0 and variance 1, i.e. leaves observations unchanged.
    """

    def __init__(self, num_members: int, dim: int, epsilon: float = 1e-8) -> None:
        if num_members < 1 or dim < 1:
            raise ValueError(f"num_members and dim must be positive, got {num_members} and {dim}")
        self.num_members = num_members
        self.dim = dim
        self.epsilon = epsilon
        self.mean = np.zeros((num_members, dim))
        self.var = np.ones((num_members, dim))
        self.count = np.zeros(num_members)

    def _check(self, x: np.ndarray, member_index: np.ndarray) -> None:
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(f"expected x of shape [B, D={self.dim}], got {tuple(x.shape)}")
        if member_index.shape != x.shape[:1]:
            raise ValueError(f"member_index must have shape [B={x.shape[0]}], got {tuple(member_index.shape)}")

    def update(self, x: np.ndarray, member_index: np.ndarray) -> None:
        """Merge a batch into the statistics, each member with only its own rows.

        x ``[B, D]``; member_index ``[B]`` int, the member whose filter row b belongs to. Uses the parallel
        merge of Chan et al. (1979): with counts n_a, n_b, means m_a, m_b and sums of squared deviations M_a, M_b,
        ``M = M_a + M_b + (m_b - m_a)^2 n_a n_b / (n_a + n_b)``. Members without rows are left unchanged.
        """
        x, member_index = np.asarray(x, dtype=np.float64), np.asarray(member_index)
        self._check(x, member_index)
        batch_count = np.bincount(member_index, minlength=self.num_members).astype(np.float64)  # [P]
        has_rows = batch_count > 0
        batch_mean = np.zeros((self.num_members, self.dim))
        batch_m2 = np.zeros((self.num_members, self.dim))
        for member in np.flatnonzero(has_rows):  # P <= a dozen: one vectorised pass per member
            rows = x[member_index == member]
            batch_mean[member] = rows.mean(0)
            batch_m2[member] = ((rows - batch_mean[member]) ** 2).sum(0)

        total_count = self.count + batch_count
        safe_total_count = np.maximum(total_count, 1.0)[:, None]
        delta = batch_mean - self.mean
        new_mean = self.mean + delta * batch_count[:, None] / safe_total_count
        cross_m2 = delta**2 * (self.count * batch_count)[:, None] / safe_total_count
        new_m2 = self.var * self.count[:, None] + batch_m2 + cross_m2
        self.mean = np.where(has_rows[:, None], new_mean, self.mean)
        self.var = np.where(has_rows[:, None], new_m2 / safe_total_count, self.var)
        self.count = total_count

    def normalize(self, x: np.ndarray, member_index: np.ndarray, clip: float | None = None) -> np.ndarray:
        """``(x - mean) / sqrt(var + epsilon)`` with row b using member ``member_index[b]``'s statistics.

        x ``[B, D]``, member_index ``[B]`` -> ``[B, D]`` float64. Unclipped unless ``clip`` is given (REFERENCE 1:
        the paper's filters are unclipped).
        """
        x, member_index = np.asarray(x, dtype=np.float64), np.asarray(member_index)
        self._check(x, member_index)
        normalized = (x - self.mean[member_index]) / np.sqrt(self.var[member_index] + self.epsilon)
        return normalized if clip is None else np.clip(normalized, -clip, clip)

    def affine(self) -> tuple[np.ndarray, np.ndarray]:
        """``(mean, inv_std)``, each ``[P, D]`` float32: normalised = (x - mean) * inv_std, as the compiled rollout
        step and the ONNX graph compute it."""
        return self.mean.astype(np.float32), (1.0 / np.sqrt(self.var + self.epsilon)).astype(np.float32)

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count.copy()}

    def load_state_dict(self, state: dict) -> None:
        for name in ("mean", "var", "count"):
            value = np.asarray(state[name], dtype=np.float64)
            if value.shape != getattr(self, name).shape:
                raise ValueError(f"normaliser {name} has shape {value.shape}, expected {getattr(self, name).shape}")
            setattr(self, name, value.copy())
