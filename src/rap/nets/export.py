"""Export one population member as a self-contained ONNX policy (the `agent.onnx` contract, docs/RUN_DIR.md).

Graph: input `obs` float32 `[B, obs_dim]`, the raw observation exactly as the simulator gives it; the member's
running normaliser is inside the graph. Outputs: `action` float32 `[B, A]`, the deterministic mean clipped to
[-bound, bound]; `mean` `[B, A]` unclipped and `log_std` `[B, A]`, so that an evaluator can also sample
(with the spec's `min_std` floor applied, as `member_distribution` applies it).
A policy file needs only onnxruntime to run.

The graph is a small MLP, so it is built node by node with `onnx.helper` from the member's numpy weights:
no tracing framework is involved, and what the file computes is exactly the list of nodes below.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from rap.nets.policies import PolicySpec
from rap.util.files import atomic_write_bytes

__all__ = ["OPSET", "member_policy_onnx", "export_member_onnx"]

OPSET = 17
# onnxruntime accepts models up to the IR version it was built with; 8 (ONNX 1.10+) is read by every
# onnxruntime >= 1.10, and opset 17 holds every operator used here
IR_VERSION = 8


def member_policy_onnx(spec: PolicySpec, policy_params: dict, member: int, obs_mean: np.ndarray,
                       obs_inv_std: np.ndarray, action_bound: float) -> onnx.ModelProto:
    """The ONNX model of member ``member`` of a stacked population policy (leaves ``[P, ...]``).

    ``obs_mean`` and ``obs_inv_std`` ``[obs_dim]`` are that member's filter, normalised = (obs - mean) * inv_std.
    """
    weights = [np.asarray(w[member], dtype=np.float32) for w in policy_params["net"]["weights"]]  # [in, out]
    biases = [np.asarray(b[member], dtype=np.float32) for b in policy_params["net"]["biases"]]  # [out]
    initializers = [numpy_helper.from_array(np.asarray(obs_mean, np.float32).reshape(1, -1), "obs_mean"),
                    numpy_helper.from_array(np.asarray(obs_inv_std, np.float32).reshape(1, -1), "obs_inv_std")]
    nodes = [helper.make_node("Sub", ["obs", "obs_mean"], ["centred"]),
             helper.make_node("Mul", ["centred", "obs_inv_std"], ["h0"])]
    hidden = "h0"
    activation = {"tanh": "Tanh", "relu": "Relu"}[spec.activation]
    for layer, (weight, bias) in enumerate(zip(weights, biases)):
        initializers += [numpy_helper.from_array(weight, f"W{layer}"), numpy_helper.from_array(bias, f"b{layer}")]
        nodes += [helper.make_node("MatMul", [hidden, f"W{layer}"], [f"z{layer}"]),
                  helper.make_node("Add", [f"z{layer}", f"b{layer}"], [f"a{layer}"])]
        hidden = f"a{layer}"
        if layer != len(weights) - 1:
            nodes.append(helper.make_node(activation, [hidden], [f"h{layer + 1}"]))
            hidden = f"h{layer + 1}"
    act_dim = spec.act_dim
    # with a std floor the raw log-std is floored below before it becomes the `log_std` output
    raw = "unfloored_log_std" if spec.min_std > 0 else "log_std"
    if spec.log_std_mode == "network":
        initializers += [numpy_helper.from_array(np.array([0], np.int64), "mean_start"),
                         numpy_helper.from_array(np.array([act_dim], np.int64), "mean_end"),
                         numpy_helper.from_array(np.array([2 * act_dim], np.int64), "log_std_end"),
                         numpy_helper.from_array(np.array([1], np.int64), "last_axis"),
                         numpy_helper.from_array(np.array(spec.initial_log_std, np.float32), "log_std_offset")]
        nodes += [helper.make_node("Slice", [hidden, "mean_start", "mean_end", "last_axis"], ["mean"]),
                  helper.make_node("Slice", [hidden, "mean_end", "log_std_end", "last_axis"], ["raw_log_std"]),
                  helper.make_node("Add", ["raw_log_std", "log_std_offset"], [raw])]
    else:
        log_std = np.asarray(policy_params["log_std"][member], np.float32).reshape(1, act_dim)
        initializers.append(numpy_helper.from_array(log_std, "log_std_row"))
        nodes += [helper.make_node("Identity", [hidden], ["mean"]),
                  helper.make_node("Shape", ["mean"], ["mean_shape"]),
                  helper.make_node("Expand", ["log_std_row", "mean_shape"], [raw])]
    if spec.min_std > 0:  # the std floor, as member_distribution applies it: logaddexp(log_std, log(min_std))
        # = max + softplus(-|log_std - log(min_std)|), stable for any log_std
        initializers.append(numpy_helper.from_array(np.array(np.log(spec.min_std), np.float32), "log_min_std"))
        nodes += [helper.make_node("Max", ["unfloored_log_std", "log_min_std"], ["floor_max"]),
                  helper.make_node("Sub", ["unfloored_log_std", "log_min_std"], ["floor_delta"]),
                  helper.make_node("Abs", ["floor_delta"], ["floor_abs"]),
                  helper.make_node("Neg", ["floor_abs"], ["floor_neg"]),
                  helper.make_node("Softplus", ["floor_neg"], ["floor_softplus"]),
                  helper.make_node("Add", ["floor_max", "floor_softplus"], ["log_std"])]
    initializers += [numpy_helper.from_array(np.array(-action_bound, np.float32), "low"),
                     numpy_helper.from_array(np.array(action_bound, np.float32), "high")]
    nodes.append(helper.make_node("Clip", ["mean", "low", "high"], ["action"]))

    def tensor(name: str, width: int):
        return helper.make_tensor_value_info(name, TensorProto.FLOAT, ["batch", width])

    graph = helper.make_graph(nodes, "rap_member_policy", [tensor("obs", spec.obs_dim)],
                              [tensor("action", act_dim), tensor("mean", act_dim), tensor("log_std", act_dim)],
                              initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="rap")
    model.ir_version = IR_VERSION
    onnx.checker.check_model(model)
    return model


def export_member_onnx(spec: PolicySpec, policy_params: dict, member: int, obs_mean: np.ndarray,
                       obs_inv_std: np.ndarray, path: str, *, action_bound: float) -> None:
    """Write member ``member``'s policy (with its observation filter) to ``path`` atomically."""
    model = member_policy_onnx(spec, policy_params, member, obs_mean, obs_inv_std, action_bound)
    atomic_write_bytes(path, model.SerializeToString())
