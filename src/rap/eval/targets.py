"""What a suite evaluates: a robot, an agent policy and the adversaries that came with it.

Read from a run directory (`policy.json` + `agent.onnx` + `adversary_<k>.onnx`, docs/RUN_DIR.md) or from a
lone ONNX policy and a robot name. Everything is checked before any episode runs, so that bad input fails with
a one-line message and nothing written.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field

from rap.envs.adversaries import ForceAdversary
from rap.envs.robots import RobotSpec, get_robot
from rap.eval.policy import ActionSource, OnnxPolicy, observe_previous_action_for
from rap.util.errors import UserError
from rap.util.names import POLICY_FORMAT
from rap.util.text import counted

__all__ = ["POLICY_FORMAT", "EvalTarget", "load_run", "policy_digests", "target_from_onnx"]


@dataclass(frozen=True)
class EvalTarget:
    """An agent to evaluate on one robot.

    Attributes:
        label: a name for tables (the run directory's name, or the policy file's).
        source: the run directory or policy file it came from.
        robot: the robot it acts on.
        agent: the agent policy, obs `[B, obs_dim]` -> action `[B, A]`.
        adversaries: the run's trained adversaries (empty for a lone policy), each seeing the agent's observation
            (REFERENCE 1).
        observe_previous_action: whether the observation ends with the previous perturbed action.
        adversary_strength: eps, the bound the simulator clips adversary actions to (REFERENCE 1).
        force_adversary: what the run's adversaries push when they are force adversaries (`--adversary force`);
            None for action adversaries. Each of them carries it too (`ActionSource.force_adversary`).
        clamp_perturbed_action: whether MuJoCo clamps agent + adversary to the actuators' ctrlrange, as the run
            trained (`rap.sim.batched.RobotBatch`; REFERENCE 14); it matters only where an adversary acts.
        policies: which policy files were evaluated, `{file name: sha256 of its bytes}` (agent first), and the
            agent's training iteration as `policy.json`'s selection names it; a suite's JSON records them, so
            that an evaluation made before the run was resumed or re-exported no longer reads as current.
    """

    label: str
    source: str
    robot: RobotSpec
    agent: ActionSource
    adversaries: tuple[ActionSource, ...]
    observe_previous_action: bool
    adversary_strength: float
    force_adversary: ForceAdversary | None = None
    clamp_perturbed_action: bool = True
    policies: dict = field(default_factory=dict)


def policy_digests(run_dir: str | os.PathLike) -> dict:
    """`{"files": {name: sha256}, "agent_iteration": int or None}` of the policies `policy.json` lists (agent,
    then adversaries), as `load_run` records them; UserError where policy.json or a file is missing."""
    run_dir = os.fspath(run_dir)
    meta = _read_policy_json(run_dir)
    files = {}
    for name in (meta["agent"], *meta.get("adversaries", [])):
        try:
            with open(os.path.join(run_dir, name), "rb") as handle:
                files[name] = hashlib.sha256(handle.read()).hexdigest()
        except OSError as error:
            raise UserError(f"{run_dir}/{name} cannot be read ({error.strerror}); re-export the run") from None
    selection = meta.get("selection") or {}
    iteration = selection.get("best_iteration")
    return {"files": files, "agent_iteration": None if iteration is None else int(iteration)}


def _read_policy_json(run_dir: str) -> dict:
    if not os.path.isdir(run_dir):
        raise FileNotFoundError(f"run directory {run_dir} does not exist")
    path = os.path.join(run_dir, "policy.json")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{run_dir} has no policy.json; a run writes it with its exported policies "
                                "(docs/RUN_DIR.md), or evaluate a lone file with --policy FILE.onnx --env ROBOT")
    try:
        with open(path) as file:
            meta = json.load(file)
    except json.JSONDecodeError as error:
        raise UserError(f"{path} is not valid JSON ({error}); rewrite it or re-export the run") from error
    if not isinstance(meta, dict) or meta.get("format") != POLICY_FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise UserError(f"{path} has format {found!r}; rap reads {POLICY_FORMAT!r} (docs/RUN_DIR.md)")
    for key in ("robot", "agent"):
        if key not in meta:
            raise UserError(f"{path} lacks the key {key!r} (docs/RUN_DIR.md lists the contract)")
    return meta


def load_run(run_dir: str | os.PathLike) -> EvalTarget:
    """The agent and adversaries of a run directory, checked against its robot and its policy.json."""
    run_dir = os.fspath(run_dir)  # a str in the target (its `source` goes into JSON result files)
    meta = _read_policy_json(run_dir)
    robot = get_robot(meta["robot"])
    agent = OnnxPolicy(os.path.join(run_dir, meta["agent"]), name=f"{run_dir}/{meta['agent']}")
    observe_previous_action = observe_previous_action_for(robot, agent)
    declared = meta.get("observe_previous_action")
    if declared is not None and bool(declared) != observe_previous_action:
        raise UserError(f"{run_dir}/policy.json says observe_previous_action={declared}, but the agent's input "
                        f"size {agent.obs_dim} says {observe_previous_action}; re-export the run")
    kind = meta.get("adversary_kind", "action")  # policy.json before force adversaries: action
    if kind not in ("action", "force"):
        raise UserError(f"{run_dir}/policy.json has adversary_kind {kind!r}; rap reads action or force")
    force = None
    if kind == "force":
        if not isinstance(meta.get("force_adversary"), dict):
            raise UserError(f"{run_dir}/policy.json has force adversaries but no force_adversary entry (bodies, "
                            "axes, bound); re-export the run")
        force = ForceAdversary.from_dict(meta["force_adversary"])
    adversary_dim = agent.action_dim if force is None else force.output_dim
    adversaries = []
    for file_name in meta.get("adversaries", []):
        adversary = OnnxPolicy(os.path.join(run_dir, file_name), name=f"{run_dir}/{file_name}")
        if (adversary.obs_dim, adversary.action_dim) != (agent.obs_dim, adversary_dim):
            what = ("acts in its action space (REFERENCE 1)" if force is None else
                    f"outputs {counted(adversary_dim, 'force entry', 'force entries')} ("
                    f"{counted(len(force.bodies), 'body', 'bodies')} x {counted(len(force.axes), 'axis', 'axes')})")
            raise UserError(f"{adversary.name} maps {adversary.obs_dim} -> {adversary.action_dim}, but the agent "
                            f"maps {agent.obs_dim} -> {agent.action_dim}; an adversary sees the agent's "
                            f"observation and {what}")
        adversary.force_adversary = force
        adversaries.append(adversary)
    strength = float(meta.get("adversary_strength", robot.adversary_strength))
    label = os.path.basename(os.path.normpath(run_dir))
    return EvalTarget(label=label, source=run_dir, robot=robot, agent=agent, adversaries=tuple(adversaries),
                      observe_previous_action=observe_previous_action, adversary_strength=strength,
                      force_adversary=force,
                      clamp_perturbed_action=bool(meta.get("clamp_perturbed_action", True)),
                      policies=policy_digests(run_dir))


def target_from_onnx(policy_path: str | os.PathLike, robot: str | RobotSpec, *,
                     action_output: str | None = None) -> EvalTarget:
    """A lone ONNX policy on `robot`, as rap or another library (torch, Stable-Baselines3) exported it: one
    input, the observation, whatever its name; the action is the output `action_output` names, else `action`,
    else the first output (rap.eval.policy). Whether it observes the previous action is read from its input
    size."""
    policy_path = os.fspath(policy_path)
    robot = get_robot(robot)
    agent = OnnxPolicy(policy_path, action_output=action_output)
    observe_previous_action = observe_previous_action_for(robot, agent)
    return EvalTarget(label=os.path.splitext(os.path.basename(policy_path))[0], source=policy_path, robot=robot,
                      agent=agent, adversaries=(), observe_previous_action=observe_previous_action,
                      adversary_strength=robot.adversary_strength)
