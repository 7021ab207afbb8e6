"""MLPs stacked over a population axis (DESIGN decision 2: the population is a tensor axis).

P members share one set of kernels: every layer's weights are one ``[P, in, out]`` tensor, so one batched
matrix multiply serves the whole population (RAP with 11 adversaries should cost about what 1 costs).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import nn

ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {"tanh": torch.tanh, "relu": torch.relu}
# d activation / d input from the activation's output, as autograd computes them: grad * (1 - out^2) for tanh,
# grad * (out > 0) for relu.
_ACTIVATION_BACKWARDS: dict[str, Callable[[torch.Tensor, torch.Tensor], torch.Tensor]] = {
    "tanh": torch.ops.aten.tanh_backward,
    "relu": lambda grad, out: torch.ops.aten.threshold_backward(grad, out, 0),
}
INITS = ("orthogonal", "xavier")


class PopulationMLP(nn.Module):
    """P independent MLPs whose layers are stacked along a leading population axis.

    Layer ``l`` holds ``weights[l]`` ``[P, in_l, out_l]`` and ``biases[l]`` ``[P, 1, out_l]``. The activation
    follows every layer except the last.

    Initialisation, each member drawn independently, biases zero:

    - ``"orthogonal"`` (fast preset, CleanRL/SB3 style): orthogonal matrices with gain sqrt(2) on hidden layers
      and ``out_gain`` on the last layer (e.g. 0.01 for a policy mean, 1.0 for a value).
    - ``"xavier"`` (paper preset, Algorithm 1): Glorot-uniform with gain 1 on hidden layers and ``out_gain`` on
      the last layer.
    """

    def __init__(
        self,
        num_members: int,
        in_dim: int,
        out_dim: int,
        hidden_sizes: Sequence[int] = (64, 64),
        *,
        activation: str = "tanh",
        init: str = "orthogonal",
        out_gain: float = 1.0,
    ) -> None:
        super().__init__()
        if num_members < 1:
            raise ValueError(f"num_members must be at least 1, got {num_members}")
        if in_dim < 1 or out_dim < 1 or any(size < 1 for size in hidden_sizes):
            raise ValueError(
                f"layer sizes must be positive, got in_dim={in_dim}, hidden_sizes={tuple(hidden_sizes)}, "
                f"out_dim={out_dim}"
            )
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        if init not in INITS:
            raise ValueError(f"init must be one of {INITS}, got {init!r}")
        self.num_members = num_members
        self.in_dim = in_dim
        self.out_dim = out_dim
        self.activation = activation
        self._activation = ACTIVATIONS[activation]
        layer_sizes = (in_dim, *hidden_sizes, out_dim)
        self.weights = nn.ParameterList(
            nn.Parameter(torch.empty(num_members, fan_in, fan_out))
            for fan_in, fan_out in zip(layer_sizes[:-1], layer_sizes[1:])
        )
        self.biases = nn.ParameterList(
            nn.Parameter(torch.zeros(num_members, 1, fan_out)) for fan_out in layer_sizes[1:]
        )
        self._initialise(init, out_gain)

    @torch.no_grad()
    def _initialise(self, init: str, out_gain: float) -> None:
        init_fn = nn.init.orthogonal_ if init == "orthogonal" else nn.init.xavier_uniform_
        hidden_gain = math.sqrt(2.0) if init == "orthogonal" else 1.0
        last_layer = len(self.weights) - 1
        for layer, weight in enumerate(self.weights):
            gain = out_gain if layer == last_layer else hidden_gain
            _, fan_in, fan_out = weight.shape
            for member in range(self.num_members):
                # nn.init expects nn.Linear's [out, in] layout; a member's slice is its transpose.
                member_weight = torch.empty(fan_out, fan_in)
                init_fn(member_weight, gain=gain)
                weight[member].copy_(member_weight.T)

    def _layers(self) -> list[tuple[nn.Parameter, nn.Parameter]]:
        """``(weights[l], biases[l])`` for every layer l, first to last.

        Read from the ParameterLists' registries, where they register every item in order: their own iterators
        cost ~25 us a forward on a slow CPU, which the PPO update's small minibatch steps feel.
        """
        return list(zip(self.weights._parameters.values(), self.biases._parameters.values()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Run member p on row block p: x ``[P, B, in_dim]`` -> ``[P, B, out_dim]``."""
        if x.dim() != 3 or x.shape[0] != self.num_members or x.shape[2] != self.in_dim:
            raise ValueError(
                f"expected x of shape [P={self.num_members}, B, in_dim={self.in_dim}], got {tuple(x.shape)}"
            )
        *hidden_layers, (last_weight, last_bias) = self._layers()
        hidden = x
        for weight, bias in hidden_layers:
            hidden = self._activation(torch.baddbmm(bias, hidden, weight))
        return torch.baddbmm(last_bias, hidden, last_weight)

    def forward_cached(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """``forward(x)`` ``[P, B, out_dim]`` and what ``backward_into_grads`` needs: every layer's input,
        x ``[P, B, in_dim]`` then each hidden activation ``[P, B, hidden_l]``."""
        *hidden_layers, (last_weight, last_bias) = self._layers()
        layer_inputs = [x]
        for weight, bias in hidden_layers:
            layer_inputs.append(self._activation(torch.baddbmm(bias, layer_inputs[-1], weight)))
        return torch.baddbmm(last_bias, layer_inputs[-1], last_weight), layer_inputs

    def backward_into_grads(self, layer_inputs: list[torch.Tensor], grad_out: torch.Tensor) -> None:
        """Write d loss / d (weights, biases) into every parameter's ``.grad``, replacing what was there.

        ``layer_inputs`` from ``forward_cached``; ``grad_out`` ``[P, B, out_dim]`` is d loss / d output. Member
        p's gradients come from row block p only (bmm never mixes the leading axis). Hand-derived rather than
        autograd for the PPO update's small minibatches (64 samples), where autograd's per-node bookkeeping
        costs more than the arithmetic; ``tests/test_nets.py`` pins it to autograd. Existing ``.grad`` tensors
        are written in place (``out=``), so gradients bound to a flat buffer stay bound.
        """
        layers = self._layers()
        activation_backward = _ACTIVATION_BACKWARDS[self.activation]
        grad = grad_out  # d loss / d this layer's pre-activation output
        for layer in range(len(layers) - 1, -1, -1):
            weight, bias = layers[layer]
            layer_input = layer_inputs[layer]
            _write_grad(weight, torch.bmm, layer_input.transpose(1, 2), grad)
            _write_grad(bias, torch.sum, grad, dim=1, keepdim=True)
            if layer > 0:  # the network's input needs no gradient
                grad = activation_backward(torch.bmm(grad, weight.transpose(1, 2)), layer_input)

    def forward_members(self, x: torch.Tensor, member_index: torch.Tensor) -> torch.Tensor:
        """Run each row through its own member: x ``[B, in_dim]``, member_index ``[B]`` long -> ``[B, out_dim]``.

        For rollouts, where env b acts with its current adversary ``member_index[b]``: the member weights are
        gathered per row (``[B, in, out]``) and applied with one batched multiply.
        """
        if x.dim() != 2 or x.shape[1] != self.in_dim:
            raise ValueError(f"expected x of shape [B, in_dim={self.in_dim}], got {tuple(x.shape)}")
        if member_index.shape != x.shape[:1]:
            raise ValueError(
                f"member_index must have shape [B={x.shape[0]}], got {tuple(member_index.shape)}"
            )
        *hidden_layers, (last_weight, last_bias) = self._layers()
        hidden = x.unsqueeze(1)
        for weight, bias in hidden_layers:
            hidden = self._activation(torch.baddbmm(bias[member_index], hidden, weight[member_index]))
        return torch.baddbmm(last_bias[member_index], hidden, last_weight[member_index]).squeeze(1)


def _write_grad(param: torch.Tensor, op: Callable[..., torch.Tensor], *args, **kwargs) -> None:
    """``param.grad = op(*args, **kwargs)``, written into the existing ``.grad`` tensor when there is one.

    A contiguous ``.grad`` takes the result directly (``out=``); a strided one (a view of a member-major buffer,
    ``rap.ppo.PopulationParameters``) by copy, which is 2-3x faster here than ``out=`` on a strided tensor.
    """
    if param.grad is None:
        param.grad = op(*args, **kwargs)
    elif param.grad.is_contiguous():
        op(*args, **kwargs, out=param.grad)
    else:
        param.grad.copy_(op(*args, **kwargs))
