"""Builders for the evaluation tests: ONNX policies made with rap.nets.export, and a run directory laid out by
hand exactly as `rap train` writes one (docs/RUN_DIR.md), since training is built in parallel."""

import json
import os

import numpy as np

from rap.envs import get_robot
from rap.nets import PolicySpec, init_population_policy
from rap.nets.export import export_member_onnx

HOPPER_OBS_DIM = 11 + 3  # Hopper-v5's observation and the previous perturbed action


def export_policy(path, obs_dim=HOPPER_OBS_DIM, action_dim=3, *, seed=0, gain=1.0, constant=None,
                  action_bound=1.0, log_std=-1.0):
    """A one-member Gaussian policy exported to `path`.

    With `constant` (a number or `[A]`), every weight is zero and the last bias is `constant`, so the action is
    clip(constant, -action_bound, action_bound) whatever the observation. Otherwise Xavier weights with the
    last layer's gain `gain`, drawn from `seed`.
    """
    spec = PolicySpec(obs_dim, action_dim, initial_log_std=log_std)
    params = init_population_policy(spec, 1, np.random.default_rng(seed), init="xavier", out_gain=gain)
    if constant is not None:
        params["net"] = {"weights": tuple(np.zeros_like(w) for w in params["net"]["weights"]),
                         "biases": tuple(np.zeros_like(b) for b in params["net"]["biases"])}
        params["net"]["biases"][-1][0, :] = np.asarray(constant, dtype=np.float32)
    export_member_onnx(spec, params, 0, np.zeros(obs_dim), np.ones(obs_dim), str(path), action_bound=action_bound)
    return str(path)


def make_run_dir(root, name="run", *, robot="hopper", adversary_constants=(0.25, -0.25), agent_constant=None,
                 agent_seed=0, agent_gain=1.0, observe_previous_action=True):
    """A finished run directory: policy.json, agent.onnx and one constant adversary_<k>.onnx per entry of
    `adversary_constants` (action = the constant clipped to eps)."""
    spec = get_robot(robot)
    run_dir = os.path.join(str(root), name)
    os.makedirs(run_dir, exist_ok=True)
    from rap.sim import RobotBatch

    sim = RobotBatch(spec, 1, observe_previous_action=observe_previous_action, num_threads=1)
    obs_dim, action_dim = sim.obs_dim, sim.action_dim
    export_policy(os.path.join(run_dir, "agent.onnx"), obs_dim, action_dim, seed=agent_seed, gain=agent_gain,
                  constant=agent_constant)
    adversaries = []
    for k, constant in enumerate(adversary_constants):
        file_name = f"adversary_{k}.onnx"
        export_policy(os.path.join(run_dir, file_name), obs_dim, action_dim, constant=constant,
                      action_bound=spec.adversary_strength)
        adversaries.append(file_name)
    meta = {
        "format": "rap-policy/1", "robot": spec.name, "gymnasium_id": spec.gymnasium_id, "obs_dim": obs_dim,
        "action_dim": action_dim, "observe_previous_action": observe_previous_action, "action_bound": 1.0,
        "agent": "agent.onnx", "adversary_strength": spec.adversary_strength, "adversaries": adversaries,
        "method": "rap" if adversaries else "ppo", "num_adversaries": len(adversaries),
        "domain_randomization": False, "friction_range": None, "seed": 0, "env_steps": 0,
    }
    with open(os.path.join(run_dir, "policy.json"), "w") as file:
        json.dump(meta, file)
    return run_dir


def standard_error(values):
    values = np.asarray(values, dtype=float)
    return values.std(ddof=1) / np.sqrt(len(values))


def gymnasium_returns(policy, env, episodes: int, first_seed: int, bound: float = 1.0) -> list[float]:
    """Returns of `episodes` episodes of a Gymnasium env (reset seeds first_seed, first_seed + 1, ...) driven by
    an exported policy that observes the env's observation followed by its previous (unperturbed) action."""
    action_dim = env.action_space.shape[0]
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=first_seed + episode)
        previous_action, total, done = np.zeros(action_dim), 0.0, False
        while not done:
            action = np.clip(policy.act(np.concatenate([obs, previous_action])[None])[0], -bound, bound)
            obs, reward, terminated, truncated, _ = env.step(action)
            previous_action, total, done = action, total + reward, terminated or truncated
        returns.append(total)
    return returns
