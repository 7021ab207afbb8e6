"""Per-member gradient norms, clipping and optimizer steps (DESIGN decision 2: members stay independent).

`PopulationParameters` holds a population's weights and gradients member-major, so that each is one op;
`per_member_grad_norm` and `clip_grad_norm_per_member` are the plain per-parameter reference.
"""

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
    """Stacked parameters ``[P, ...]`` moved into one member-major matrix ``[P, S]``, gradients into another.

    Row p of ``values`` holds all of member p's S parameter values (every parameter's slice p, in turn), row p
    of ``grads`` its gradients. After construction every parameter (``requires_grad=True`` ones; others are
    left alone) is a view of ``values`` and its ``.grad`` a view of ``grads``; values are kept. So:

    - ``members`` are P tensors ``[S]``, row views, one per member: an optimizer holding them keeps each
      member's own state and step count, and ``step`` can leave out a member that had no samples, exactly as
      P separate optimizers would (RLlib 0.8 trains each policy on its own batch, REFERENCE 2);
    - per-member gradient norms and clipping are one op each on ``grads``.

    With P > 1 a parameter's member slices are S apart, so the views are not contiguous (a gradient is
    written by copy, not ``out=``; the networks do this). Valid while nothing rebinds a parameter's ``.data``
    or ``.grad`` (``optimizer.zero_grad()`` sets ``.grad`` to None: call ``zero_grad()`` here instead;
    ``load_state_dict`` copies in place and keeps the binding).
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
        self.num_members = num_members
        size = sum(param[0].numel() for param in params)  # S, per member
        self.values = torch.empty(num_members, size, dtype=params[0].dtype, device=params[0].device)
        self.grads = torch.zeros_like(self.values)
        offset = 0
        for param in params:
            width = param[0].numel()
            columns = slice(offset, offset + width)
            self.values[:, columns].copy_(param.detach().reshape(num_members, width))
            param.data = self.values[:, columns].view(param.shape)
            param.grad = self.grads[:, columns].view(param.shape)
            offset += width
        self.members = [torch.nn.Parameter(self.values[member], requires_grad=False)
                        for member in range(num_members)]  # [S] each, aliasing row `member`
        for member, row in enumerate(self.members):
            row.grad = self.grads[member]
        self.params = params
        self._bindings = [(param.data_ptr(), param.grad) for param in params]

    def bound(self) -> bool:
        """Whether every parameter and its ``.grad`` are still their views of ``values`` and ``grads``."""
        return all(param.data_ptr() == data_ptr and param.grad is grad
                   for param, (data_ptr, grad) in zip(self.params, self._bindings))

    def zero_grad(self) -> None:
        """Set every gradient to 0, in place."""
        self.grads.zero_()

    def norms(self) -> torch.Tensor:
        """Each member's global gradient L2 norm over all its slices -> ``[P]``."""
        return torch.linalg.vector_norm(self.grads, dim=1)

    def clip_(self, max_norm: float) -> torch.Tensor:
        """Scale each member's gradients so its global norm is at most ``max_norm``; returns the norms ``[P]`` before.

        The scale is ``clip_grad_norm_per_member``'s: ``max_norm / (norm + 1e-6)``, capped at 1.
        """
        norms = self.norms()
        scales = (max_norm / (norms + 1e-6)).clamp(max=1.0)
        if bool((scales < 1.0).any()):  # else scaling by exactly 1 would change nothing
            self.grads.mul_(scales[:, None])
        return norms

    def step(self, optimizer: torch.optim.Optimizer, active: list[bool] | None = None) -> None:
        """``optimizer.step()`` on ``members``, leaving out members with ``active[p]`` False (state untouched).

        The optimizer skips a tensor whose ``.grad`` is None, as if that member's optimizer were not called.
        """
        if active is None or all(active):
            optimizer.step()
            return
        idle = [member for member, is_active in enumerate(active) if not is_active]
        for member in idle:
            self.members[member].grad = None
        try:
            optimizer.step()
        finally:
            for member in idle:
                self.members[member].grad = self.grads[member]
