"""The batched simulator against Gymnasium's own v5 environments, step for step (issue 2, DESIGN decision 1).

From identical states and identical action sequences, observation (without the previous action), reward and
the terminated/truncated flags must agree to 1e-6 for every step, across resets, nominal and with a changed
dynamics setting applied to the Gymnasium env's model the same way. The first observation of every episode
must agree too (Humanoid-v5's includes cinert, cvel, qfrc_actuator and cfrc_ext, which a reset leaves at
their mj_resetData + mj_forward values). Every robot of the table runs with its Gymnasium env's default keyword
arguments, except Ant's 27-d observation (REFERENCE 4).
"""

import gymnasium as gym
import numpy as np
import pytest

from rap.envs import ROBOTS, DynamicsSetting, ParameterChange, apply_dynamics, apply_setting, get_robot
from rap.envs.robots import nominal_model
from rap.sim import RobotBatch

SETTINGS = {
    "nominal": DynamicsSetting(),
    "changed": DynamicsSetting.scaled(friction=0.75, torso_mass=1.25),
    "holdout": DynamicsSetting(name="A", friction_scale=0.6, geom_friction_scales=((1, 1.4), (3, 1.4))),
    # every parameter kind at once (issue 13), on elements every robot has: written into the Gymnasium env's
    # model with apply_setting, the way a user would write the fields
    "parameters": DynamicsSetting(name="parameters", parameters=(
        ParameterChange("mass_inertia", None, 1.2), ParameterChange("mass", 1, 0.8),
        ParameterChange("friction", 0, 0.5, absolute=True), ParameterChange("gravity", None, 0.8),
        ParameterChange("gear", None, 0.7), ParameterChange("damping", None, 1.5))),
}


def gymnasium_env(robot, setting):
    kwargs = {"include_cfrc_ext_in_observation": False} if robot.name == "ant" else {}
    env = gym.make(robot.gymnasium_id, **kwargs)
    if setting.parameters:
        apply_setting(env.unwrapped.model, nominal_model(robot.name), setting)
    else:  # the paper's scales through the older entry point, which stays public
        friction, mass = setting.resolve(robot)
        apply_dynamics(env.unwrapped.model, nominal_model(robot.name), friction, mass)
    return env


def copy_state(sim, i, env):
    env.unwrapped.set_state(sim.physics.qpos[i].copy(), sim.physics.qvel[i].copy())


ROBOTS_AND_BACKENDS = [("hopper", "auto"), ("halfcheetah", "auto"), ("ant", "auto"), ("hopper", "threads"),
                       ("walker2d", "auto"), ("swimmer", "auto"), ("humanoid", "auto")]
NEVER_TERMINATE = ("halfcheetah", "swimmer")


def test_every_robot_is_compared():
    assert {name for name, _ in ROBOTS_AND_BACKENDS} == set(ROBOTS)


@pytest.mark.parametrize("robot_name,backend", ROBOTS_AND_BACKENDS)
@pytest.mark.parametrize("setting_name", list(SETTINGS))
def test_matches_gymnasium_step_for_step(robot_name, backend, setting_name, tmp_path, monkeypatch):
    # Gymnasium's own half_cheetah.xml makes MuJoCo warn (settotalmass) into MUJOCO_LOG.TXT in the working
    # directory: keep that out of the repository
    monkeypatch.chdir(tmp_path)
    robot = get_robot(robot_name)
    setting = SETTINGS[setting_name]
    num_envs, num_steps = 2, 600
    # a short time limit for the robots that never terminate, so that resets are crossed too
    limit = 250 if robot_name in NEVER_TERMINATE else None
    sim = RobotBatch(robot, num_envs, dynamics=setting, seed=3, backend=backend, observe_previous_action=False,
                     max_episode_steps=limit)
    first_obs = sim.reset()
    envs = [gymnasium_env(robot, setting) for _ in range(num_envs)]
    for i, env in enumerate(envs):
        env.reset(seed=i)
        copy_state(sim, i, env)
        np.testing.assert_allclose(first_obs[i], env.unwrapped._get_obs(), atol=1e-6, rtol=0)
    rng = np.random.default_rng(7)
    bound = robot.action_bound
    resets = 0
    steps_since_reset = np.zeros(num_envs, dtype=int)
    for t in range(num_steps):
        # actions outside the action bound check that both sides clip identically
        actions = rng.uniform(-1.2 * bound, 1.2 * bound, size=(num_envs, sim.action_dim))
        result = sim.step(actions)
        for i, env in enumerate(envs):
            obs, reward, terminated, truncated, _ = env.step(np.clip(actions[i], -bound, bound))
            steps_since_reset[i] += 1
            if limit is not None:
                truncated = steps_since_reset[i] >= limit
            np.testing.assert_allclose(result.final_obs[i], obs, atol=1e-6, rtol=0, err_msg=f"step {t} env {i}")
            assert abs(result.reward[i] - reward) < 1e-6, (t, i, result.reward[i], reward)
            assert result.terminated[i] == terminated, (t, i)
            assert result.truncated[i] == truncated, (t, i)
            if terminated or truncated:
                resets += 1
                steps_since_reset[i] = 0
                env.reset()
                copy_state(sim, i, env)
                np.testing.assert_allclose(result.obs[i], env.unwrapped._get_obs(), atol=1e-6, rtol=0,
                                           err_msg=f"first observation after the reset at step {t}, env {i}")
    assert resets >= 2, "the comparison must cross resets"


def test_humanoids_contact_cost_is_clipped_as_gymnasiums():
    """Humanoid-v5 clips its contact cost at 10 (REFERENCE 4): from a state sunk into the floor, where the cost
    reaches the clip, one step's reward equals Gymnasium's."""
    env = gym.make("Humanoid-v5").unwrapped
    env.reset(seed=0)
    qpos, qvel = env.init_qpos.copy(), env.init_qvel.copy()
    qpos[2] = 0.25  # the torso's height: the body pressed into the floor
    env.set_state(qpos, qvel)
    action = np.zeros(env.action_space.shape)
    _, reward, *_, info = env.step(action)
    assert info["reward_contact"] == -10.0  # the case reaches the clip
    sim = RobotBatch("humanoid", 1, seed=0, observe_previous_action=False)
    sim.reset()
    sim.set_state(qpos[None], qvel[None])
    np.testing.assert_allclose(sim.step(action[None]).reward[0], reward, rtol=1e-6, atol=1e-6)
