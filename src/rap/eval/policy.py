"""Policies as evaluation sees them: ONNX files that map an observation to an action (docs/RUN_DIR.md).

rap's own files (`agent.onnx`): input `obs` float32 `[B, obs_dim]`, the raw observation as the simulator gives
it; output `action` float32 `[B, A]` (the deterministic action), and `mean` and `log_std` `[B, A]`, which
sampling a ~ N(mean, exp(log_std)) needs, as the paper's evaluation rollouts did (REFERENCE 5: stochastic
rollouts; rap samples by default).

Anyone else's file, whatever its tensors are named: one input, the observation (float32 `[B, obs_dim]`; torch's
exporter names it `input`), and the action as the output named `action`, else the one `action_output` names
(`rap eval --policy-output NAME`), else the first output (torch's `output`; Stable-Baselines3's documented PPO
export has `actions`, then `values` and `log_prob`). A fixed batch size (SB3's export fixes it at 1) is
opened up to any batch where the graph allows it. Without `mean` and `log_std` such a policy is evaluated on
its action output (`--deterministic`).

Any source of actions with the same `act` method can stand in for an ONNX policy (`ActionSource`).
"""

from __future__ import annotations

import os
from typing import Protocol, runtime_checkable

import numpy as np
import onnxruntime as ort

from rap.envs.robots import RobotSpec
from rap.sim.generic import make_batch
from rap.util.errors import UserError
from rap.util.text import counted

__all__ = ["ActionSource", "OnnxPolicy", "observe_previous_action_for", "require_sampling", "robot_sizes"]


@runtime_checkable
class ActionSource(Protocol):
    """Anything that maps observations `[B, obs_dim]` to actions `[B, action_dim]`.

    `act(obs, noise)` returns the deterministic action when `noise` is None, else the sample that the standard
    normal draws `noise` `[B, action_dim]` make (mean + std * noise; only asked of a source whose `can_sample`
    is True). The evaluation runner draws the noise, one row per episode and step, so that an episode's actions
    do not depend on which other episodes share its batch. An adversary may carry `force_adversary` (a
    `rap.envs.adversaries.ForceAdversary`): its actions are then forces in [-1, 1] units on those bodies.
    """

    name: str
    obs_dim: int
    action_dim: int
    can_sample: bool

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray: ...


class OnnxPolicy:
    """One ONNX policy file run with onnxruntime on the CPU (`force_adversary`: set by `load_run` for a force
    adversary's file, else None).

    Args:
        path: the `.onnx` file.
        name: a label for tables and messages (default: the file name).
        action_output: the output that is the action, for a file with several outputs and none named `action`
            (default: `action` if there is one, else the first output; the module docstring).

    Raises FileNotFoundError for a missing file and ValueError for a graph that is not a policy.
    """

    force_adversary = None

    def __init__(self, path: str | os.PathLike, name: str | None = None, *, action_output: str | None = None):
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"policy file {path} does not exist")
        self.path = path
        self.name = name if name is not None else os.path.basename(path)
        self._session = _open_session(path)
        inputs, outputs = self._session.get_inputs(), self._session.get_outputs()
        output_names = [o.name for o in outputs]
        if len(inputs) != 1 or not outputs:
            raise UserError(f"{path} is not a policy: it needs one input (the observation) and an output (the "
                            f"action), but has inputs {[i.name for i in inputs]} and outputs {output_names}")
        if action_output is not None and action_output not in output_names:
            raise UserError(f"{path} has no output {action_output!r} (--policy-output); its outputs are "
                            f"{output_names}")
        chosen = action_output or ("action" if "action" in output_names else output_names[0])
        obs, action = inputs[0], outputs[output_names.index(chosen)]
        if obs.type != "tensor(float)" or len(obs.shape) != 2 or not isinstance(obs.shape[1], int):
            raise UserError(f"{path}: input {obs.name!r} must be float32 [B, obs_dim] with a fixed obs_dim, got "
                            f"{obs.type} {obs.shape}")
        if len(action.shape) != 2 or not isinstance(action.shape[1], int):
            raise UserError(f"{path}: output {chosen!r} (the action) must be [B, A] with a fixed A, got "
                            f"{action.shape}" + ("" if action_output else
                                                 f"; name the action among {output_names} with --policy-output"))
        self.input_name, self.action_output = obs.name, chosen
        self.obs_dim = int(obs.shape[1])
        self.action_dim = int(action.shape[1])
        self.can_sample = {"mean", "log_std"} <= set(output_names)

    def act(self, obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """Actions `[B, A]` float64 for observations `[B, obs_dim]`: the action output, or with `noise` (standard
        normal `[B, A]`) the sample mean + exp(log_std) * noise."""
        feed = {self.input_name: np.ascontiguousarray(obs, dtype=np.float32)}
        if noise is None:
            (action,) = self._session.run([self.action_output], feed)
            return action.astype(np.float64)
        mean, log_std = self._session.run(["mean", "log_std"], feed)
        return mean + np.exp(log_std.astype(np.float64)) * noise


def _session_options() -> ort.SessionOptions:
    options = ort.SessionOptions()
    # a 64x64 MLP over a few thousand rows is far below what a second thread pays for, and the physics
    # thread pool needs the cores (REFERENCE 6: threads compete)
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    return options


def _open_session(path: str) -> ort.InferenceSession:
    """The file's onnxruntime session; one whose input has a fixed batch size (torch's exporter without
    `dynamic_axes`, as SB3 documents it) gets a symbolic batch axis, checked on a batch of two."""
    try:
        session = ort.InferenceSession(path, sess_options=_session_options(), providers=["CPUExecutionProvider"])
    except Exception as error:  # onnxruntime raises its own exception types for unreadable graphs
        raise UserError(f"{path} is not a readable ONNX model ({type(error).__name__}: "
                        f"{str(error).splitlines()[0]})") from error
    inputs = session.get_inputs()
    if len(inputs) != 1 or len(inputs[0].shape) != 2 or not isinstance(inputs[0].shape[0], int):
        return session
    import onnx  # only for such a file

    model = onnx.load(path)
    for value in [*model.graph.input, *model.graph.output]:
        dims = value.type.tensor_type.shape.dim
        if len(dims):
            dims[0].dim_param = "batch"  # replaces the fixed dim_value
    del model.graph.value_info[:]  # shapes inferred for the fixed batch; onnxruntime infers them again
    try:
        opened = ort.InferenceSession(model.SerializeToString(), sess_options=_session_options(),
                                      providers=["CPUExecutionProvider"])
        obs = opened.get_inputs()[0]
        if obs.type == "tensor(float)" and isinstance(obs.shape[1], int):
            opened.run(None, {obs.name: np.zeros((2, obs.shape[1]), dtype=np.float32)})
    except Exception as error:  # the graph itself fixes the batch (a Reshape to [1, ...], say)
        raise UserError(f"{path} takes a fixed batch of {inputs[0].shape[0]} and its graph does not run on a larger "
                        "one; export it with a dynamic batch axis (torch.onnx.export(..., dynamic_axes={name: "
                        "{0: 'batch'}} for the input and outputs))") from error
    return opened


def require_sampling(source: ActionSource) -> None:
    """ValueError unless `source` can sample (an ONNX policy needs the `mean` and `log_std` outputs)."""
    if not source.can_sample:
        raise UserError(f"{source.name} has no 'mean' and 'log_std' outputs to sample actions from (rap samples "
                        "them by default, as the paper's rollouts did); give --deterministic to use its action "
                        "output (stochastic=False in Python), or re-export it with them")


def robot_sizes(robot: RobotSpec) -> tuple[int, int, int]:
    """(observation size without the previous action, with it, action size) as the simulator builds them."""
    sim = make_batch(robot, 1, observe_previous_action=True, num_threads=1)
    sizes = sim.gym_obs_dim, sim.obs_dim, sim.action_dim
    sim.close()
    return sizes


def observe_previous_action_for(robot: RobotSpec, policy: ActionSource) -> bool:
    """Whether `policy` expects the previous perturbed action in its observation, read from its input size.

    Raises ValueError naming both sizes the robot offers when the policy's fits neither, or when its action
    size is not the robot's.
    """
    without_action, with_action, action_dim = robot_sizes(robot)
    if policy.obs_dim not in (without_action, with_action):
        raise UserError(f"{policy.name} takes observations of size {policy.obs_dim}, but {robot.name} gives "
                        f"{without_action} ({robot.gymnasium_id}'s observation) or {with_action} (with the "
                        f"previous action); use a policy exported for {robot.name} or the robot it was trained on")
    if policy.action_dim != action_dim:
        raise UserError(f"{policy.name} outputs {counted(policy.action_dim, 'action')}, but {robot.name} takes "
                        f"{action_dim}")
    return policy.obs_dim == with_action
