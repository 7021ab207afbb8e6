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


class PopulationParameters:
    """Stacked parameters ``[P, ...]`` moved into one flat tensor, and their gradients into another.

    After construction every parameter (``requires_grad=True`` ones; others are left alone) is a view of
    ``flat`` ``[total]`` and its ``.grad`` a view of ``flat.grad``; values are kept. So one optimizer holding
    only ``flat`` steps every parameter at once (fused Adam on one tensor costs a quarter of its per-parameter
    loop at these sizes), and per-member norms and clipping run a few ops per trailing width instead of several
    per parameter. Each view keeps its parameter's own layout. The parameters are grouped by trailing width w,
    so each group is one ``[rows, w]`` matrix whose rows each belong to one member. Norms and clipping equal
    ``per_member_grad_norm`` and ``clip_grad_norm_per_member`` up to summation order.

    Valid while nothing rebinds a parameter's ``.data`` or ``.grad`` (``optimizer.zero_grad()`` sets ``.grad``
    to None: call ``zero_grad()`` here instead; ``load_state_dict`` copies in place and keeps the binding).
    """

    def __init__(self, params: Iterable[torch.Tensor], num_members: int) -> None:
        params = [param for param in params if param.requires_grad]
        if not params:
            raise ValueError("no parameter requires a gradient")
        wrong = [tuple(param.shape) for param in params if param.dim() == 0 or param.shape[0] != num_members]
        if wrong:
            raise ValueError(f"every parameter must be stacked with leading axis P={num_members}, got {wrong}")
        if len({(param.dtype, param.device) for param in params}) > 1:
            raise ValueError("all parameters must share one dtype and device")
        if len({id(param) for param in params}) != len(params):
            raise ValueError("a parameter is listed twice")

        def trailing_width(param: torch.Tensor) -> int:
            return param.shape[-1] if param.dim() > 1 else 1

        params = sorted(params, key=trailing_width)  # stable: parameters of one width become adjacent
        self.num_members = num_members
        total = sum(param.numel() for param in params)
        values = torch.empty(total, dtype=params[0].dtype, device=params[0].device)
        self.flat = torch.nn.Parameter(values, requires_grad=False)  # shares values' storage
        self.flat.grad = torch.zeros_like(values)
        self._groups: list[torch.Tensor] = []  # [rows_g, w_g] views of flat.grad
        row_members = []  # [rows_g] long per group: the member each row belongs to
        offset = 0
        members = torch.arange(num_members, device=values.device)
        for width in sorted({trailing_width(param) for param in params}):
            start = offset
            for param in (param for param in params if trailing_width(param) == width):
                span = slice(offset, offset + param.numel())
                values[span].copy_(param.detach().reshape(-1))
                param.data = values[span].view_as(param)
                param.grad = self.flat.grad[span].view_as(param)
                row_members.append(members.repeat_interleave(param[0].numel() // width))
                offset += param.numel()
            self._groups.append(self.flat.grad[start:offset].view(-1, width))
        self._row_members = torch.cat(row_members)  # [rows] over all groups, in order
        self._group_rows = [group.shape[0] for group in self._groups]
        self.params = params  # in the flat buffers' order
        self._bindings = [(param.data_ptr(), param.grad) for param in params]

    def bound(self) -> bool:
        """Whether every parameter and its ``.grad`` are still their views of ``flat`` and ``flat.grad``."""
        return all(param.data_ptr() == data_ptr and param.grad is grad
                   for param, (data_ptr, grad) in zip(self.params, self._bindings))

    def zero_grad(self) -> None:
        """Set every gradient to 0, in place."""
        self.flat.grad.zero_()

    def norms(self) -> torch.Tensor:
        """Each member's global gradient L2 norm over all its slices -> ``[P]``."""
        if self.num_members == 1:
            return torch.linalg.vector_norm(self.flat.grad).reshape(1)
        row_squares = torch.cat([torch.linalg.vecdot(rows, rows) for rows in self._groups])  # [rows]
        squared_norms = torch.zeros(self.num_members, dtype=self.flat.dtype, device=self.flat.device)
        return squared_norms.index_add_(0, self._row_members, row_squares).sqrt()

    def clip_(self, max_norm: float) -> torch.Tensor:
        """Scale each member's gradients so its global norm is at most ``max_norm``; returns the norms ``[P]`` before.

        The scale is ``clip_grad_norm_per_member``'s: ``max_norm / (norm + 1e-6)``, capped at 1.
        """
        norms = self.norms()
        scales = (max_norm / (norms + 1e-6)).clamp(max=1.0)
        if not bool((scales < 1.0).any()):
            return norms  # every member within the limit: scaling by exactly 1 would change nothing
        if self.num_members == 1:
            self.flat.grad.mul_(scales)
        else:
            row_scales = scales[self._row_members].unsqueeze(1).split(self._group_rows)  # [rows_g, 1] per group
            for rows, row_scale in zip(self._groups, row_scales):
                rows.mul_(row_scale)
        return norms
