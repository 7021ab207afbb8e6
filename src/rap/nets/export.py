"""Export one population member as a self-contained ONNX policy (the `agent.onnx` contract of issue 3).

Graph: input `obs` float32 `[B, obs_dim]`, the raw observation exactly as the simulator gives it; the member's
running normaliser is inside the graph. Outputs: `action` float32 `[B, A]`, the deterministic mean clipped to
[-bound, bound]; `mean` `[B, A]` unclipped and `log_std` `[B, A]`, so that an evaluator can also sample.
A policy file needs only onnxruntime to run.
"""

from __future__ import annotations

import warnings

import torch
from torch import nn

from rap.nets.normalization import RunningMeanStd
from rap.nets.policies import PopulationGaussianPolicy
from rap.util.files import atomic_write

__all__ = ["export_member_onnx"]


class _MemberPolicy(nn.Module):
    """Member `member` of a population policy with its normaliser frozen in: obs `[B, D]` -> 3 x `[B, A]`."""

    def __init__(self, policy: PopulationGaussianPolicy, normalizer: RunningMeanStd, member: int, bound: float,
                 normalizer_epsilon: float):
        super().__init__()
        mlp = policy.net
        self.weights = [w[member].detach().clone().float() for w in mlp.weights]  # [in, out] each
        self.biases = [b[member, 0].detach().clone().float() for b in mlp.biases]  # [out] each
        self.activation = mlp._activation
        self.mean = normalizer.mean[member].detach().clone().float()
        self.inv_std = (1.0 / torch.sqrt(normalizer.var[member] + normalizer_epsilon)).float()
        self.act_dim = policy.act_dim
        self.log_std_mode = policy.log_std_mode
        self.initial_log_std = float(policy.initial_log_std)
        self.log_std = (policy.log_std[member].detach().clone().float()
                        if policy.log_std_mode == "state_independent" else None)
        self.bound = float(bound)

    def forward(self, obs: torch.Tensor):
        hidden = (obs - self.mean) * self.inv_std
        last = len(self.weights) - 1
        for layer, (weight, bias) in enumerate(zip(self.weights, self.biases)):
            hidden = hidden @ weight + bias
            if layer != last:
                hidden = self.activation(hidden)
        if self.log_std_mode == "network":
            mean, log_std = hidden[:, : self.act_dim], hidden[:, self.act_dim:] + self.initial_log_std
        else:
            mean, log_std = hidden, self.log_std.expand_as(hidden)
        return torch.clamp(mean, -self.bound, self.bound), mean, log_std


def export_member_onnx(policy: PopulationGaussianPolicy, normalizer: RunningMeanStd, member: int, path: str,
                       *, action_bound: float) -> None:
    """Write member `member` of `policy` (with its observation filter) to `path` atomically."""
    module = _MemberPolicy(policy, normalizer, member, action_bound, normalizer.epsilon).eval()
    example = torch.zeros(1, normalizer.dim)

    def write(tmp: str) -> None:
        with warnings.catch_warnings():
            # the TorchScript exporter needs no onnxscript and handles this small static graph exactly
            warnings.simplefilter("ignore")
            torch.onnx.export(module, (example,), tmp, input_names=["obs"],
                              output_names=["action", "mean", "log_std"],
                              dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}, "mean": {0: "batch"},
                                            "log_std": {0: "batch"}}, dynamo=False)
    atomic_write(path, write)
