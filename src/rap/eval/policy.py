"""Policies as evaluation sees them: ONNX files that honour the `agent.onnx` contract (docs/RUN_DIR.md).

Contract: input `obs` float32 `[B, obs_dim]`, the raw observation as the simulator gives it; output `action`
float32 `[B, A]` (the deterministic action); optionally `mean` and `log_std` `[B, A]`, needed to sample
a ~ N(mean, exp(log_std)) as the paper's evaluation rollouts did (REFERENCE 5: stochastic rollouts).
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

__all__ = ["ActionSource", "OnnxPolicy", "observe_previous_action_for", "require_sampling", "robot_sizes"]


@runtime_checkable
class ActionSource(Protocol):
    """Anything that maps observations `[B, obs_dim]` to actions `[B, action_dim]`.

    `act(obs, rng)` returns the deterministic action when `rng` is None, else a sample drawn with `rng`
    (only asked of a source whose `can_sample` is True). An adversary may carry `force_adversary` (a
    `rap.envs.adversaries.ForceAdversary`): its actions are then forces in [-1, 1] units on those bodies.
    """

    name: str
    obs_dim: int
    action_dim: int
    can_sample: bool

    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray: ...


class OnnxPolicy:
    """One ONNX policy file run with onnxruntime on the CPU (`force_adversary`: set by `load_run` for a force
    adversary's file, else None).

    Args:
        path: the `.onnx` file.
        name: a label for tables and messages (default: the file name).

    Raises FileNotFoundError for a missing file and ValueError for a graph that breaks the contract.
    """

    force_adversary = None

    def __init__(self, path: str | os.PathLike, name: str | None = None):
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"policy file {path} does not exist")
        self.path = path
        self.name = name if name is not None else os.path.basename(path)
        options = ort.SessionOptions()
        # a 64x64 MLP over a few thousand rows is far below what a second thread pays for, and the physics
        # thread pool needs the cores (REFERENCE 6: threads compete)
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.log_severity_level = 3
        try:
            self._session = ort.InferenceSession(path, sess_options=options, providers=["CPUExecutionProvider"])
        except Exception as error:  # onnxruntime raises its own exception types for unreadable graphs
            raise UserError(f"{path} is not a readable ONNX model ({type(error).__name__}: "
                            f"{str(error).splitlines()[0]})") from error
        inputs = {i.name: i for i in self._session.get_inputs()}
        outputs = {o.name: o for o in self._session.get_outputs()}
        if list(inputs) != ["obs"] or "action" not in outputs:
            raise UserError(f"{path} does not follow the policy contract: it needs one input 'obs' and an output "
                            f"'action', but has inputs {list(inputs)} and outputs {list(outputs)}")
        obs_shape, action_shape = inputs["obs"].shape, outputs["action"].shape
        if inputs["obs"].type != "tensor(float)" or len(obs_shape) != 2 or not isinstance(obs_shape[1], int):
            raise UserError(f"{path}: input 'obs' must be float32 [B, obs_dim] with a fixed obs_dim, got "
                            f"{inputs['obs'].type} {obs_shape}")
        if len(action_shape) != 2 or not isinstance(action_shape[1], int):
            raise UserError(f"{path}: output 'action' must be [B, A] with a fixed A, got {action_shape}")
        self.obs_dim = int(obs_shape[1])
        self.action_dim = int(action_shape[1])
        self.can_sample = {"mean", "log_std"} <= set(outputs)

    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions `[B, A]` float64 for observations `[B, obs_dim]`: the `action` output, or with `rng` a sample
        mean + exp(log_std) * N(0, 1) per entry."""
        feed = {"obs": np.ascontiguousarray(obs, dtype=np.float32)}
        if rng is None:
            (action,) = self._session.run(["action"], feed)
            return action.astype(np.float64)
        mean, log_std = self._session.run(["mean", "log_std"], feed)
        return mean + np.exp(log_std.astype(np.float64)) * rng.standard_normal(mean.shape)


def require_sampling(source: ActionSource) -> None:
    """ValueError unless `source` can sample (an ONNX policy needs the `mean` and `log_std` outputs)."""
    if not source.can_sample:
        raise UserError(f"{source.name} has no 'mean' and 'log_std' outputs, which --stochastic samples from; "
                        "evaluate it deterministically (leave out --stochastic) or re-export it with them")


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
        raise UserError(f"{policy.name} outputs {policy.action_dim} actions, but {robot.name} takes {action_dim}")
    return policy.obs_dim == with_action
