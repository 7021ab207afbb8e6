"""`clamp_perturbed_action` (REFERENCE 14): whether MuJoCo's ctrlrange clamp cuts the adversary's push where the
agent saturates. Checked against Gymnasium's own Hopper stepped alone, with its ctrlrange widened by hand; the
agent alone must be unaffected; a run records the choice and its evaluation under adversaries follows it."""

import json

import gymnasium as gym
import numpy as np
import pytest

from rap.eval import load_run
from rap.sim import RobotBatch, make_batch
from rap.sim.batched import widen_ctrlrange
from rap.train.config import make_config
from rap.util.errors import UserError
from test_robot_files import IDP

EPS = 0.25  # Hopper's adversary strength (REFERENCE 1)


def _hopper_alone(widen_by: float):
    env = gym.make("Hopper-v5").unwrapped
    env.reset(seed=0)
    if widen_by:
        env.model.actuator_ctrlrange[:, 0] -= widen_by
        env.model.actuator_ctrlrange[:, 1] += widen_by
    return env


@pytest.mark.parametrize("backend", ["batch", "threads"])
@pytest.mark.parametrize("clamp", [True, False])
def test_the_batch_steps_as_gymnasium_does_with_the_same_ctrlrange(backend, clamp):
    """A saturated agent and pushes of both signs: the batch's copy follows Gymnasium's Hopper given the same sum,
    whose ctrlrange is the nominal [-1, 1] (clamp) or [-1.25, 1.25] (no clamp)."""
    sim = RobotBatch("hopper", 2, seed=3, num_threads=1, backend=backend, clamp_perturbed_action=clamp)
    sim.reset()
    alone = _hopper_alone(0.0 if clamp else EPS)
    alone.set_state(sim.physics.qpos[1].copy(), sim.physics.qvel[1].copy())
    rng = np.random.default_rng(0)
    for _ in range(30):
        agent = rng.choice([-2.0, 2.0, 0.3], size=(2, 3))  # mostly beyond the bound: clipped to +-1
        adversary = rng.choice([-EPS, EPS], size=(2, 3))
        sent = np.clip(agent, -1, 1) + adversary
        step = sim.step(agent, adversary)
        expected, reward, terminated, _, _ = alone.step(sent[1])
        np.testing.assert_allclose(step.final_obs[1, :11], expected, rtol=0, atol=1e-9)
        assert step.reward[1] == pytest.approx(reward, abs=1e-9)
        if terminated:
            break
    alone.close()
    sim.close()


def test_a_clamped_push_toward_the_bound_does_nothing_and_an_unclamped_one_acts():
    """The mechanism of REFERENCE 14: at the bound, a push outward is cut off by the clamp (the physics is the
    agent's alone), and reaches the robot without it."""
    qvel = {}
    for clamp, push in ((True, 0.0), (True, EPS), (False, 0.0), (False, EPS)):
        sim = RobotBatch("hopper", 1, seed=0, num_threads=1, clamp_perturbed_action=clamp)
        sim.reset()
        step = sim.step(np.ones((1, 3)), np.full((1, 3), push))
        qvel[clamp, push] = step.obs[0, 5:11]
        sim.close()
    np.testing.assert_array_equal(qvel[True, EPS], qvel[True, 0.0])
    np.testing.assert_array_equal(qvel[False, 0.0], qvel[True, 0.0])
    assert np.abs(qvel[False, EPS] - qvel[True, 0.0]).max() > 1e-3


@pytest.mark.parametrize("robot", ["hopper", "humanoid", IDP])
def test_the_agent_alone_is_the_same_either_way(robot):
    """The agent's action is clipped to its bound, which is the nominal ctrlrange: widening it changes nothing
    for an episode without an adversary, step for step (Humanoid: bound 0.4; a robot file: the generic batch)."""
    sims = [make_batch(robot, 3, seed=1, num_threads=1, clamp_perturbed_action=clamp) for clamp in (True, False)]
    first = [sim.reset() for sim in sims]
    np.testing.assert_array_equal(first[0], first[1])
    rng = np.random.default_rng(2)
    for _ in range(25):
        agent = rng.uniform(-3, 3, size=(3, sims[0].action_dim))
        steps = [sim.step(agent) for sim in sims]
        np.testing.assert_array_equal(steps[0].obs, steps[1].obs)
        np.testing.assert_array_equal(steps[0].reward, steps[1].reward)
    for sim in sims:
        sim.close()


def test_widen_ctrlrange_leaves_unlimited_actuators_alone():
    model = RobotBatch("hopper", 1, num_threads=1).nominal.__copy__()
    model.actuator_ctrllimited[1] = 0
    before = model.actuator_ctrlrange.copy()
    widen_ctrlrange(model, 0.1)
    np.testing.assert_allclose(model.actuator_ctrlrange[[0, 2]], before[[0, 2]] + [-0.1, 0.1])
    np.testing.assert_array_equal(model.actuator_ctrlrange[1], before[1])


def test_the_generic_batch_widens_each_copy():
    sim = make_batch(IDP, 2, seed=0, clamp_perturbed_action=False)
    strength = sim.adversary_strength
    for env in sim.envs:
        np.testing.assert_allclose(env.model.actuator_ctrlrange, [[-1 - strength, 1 + strength]])
    np.testing.assert_allclose(sim.nominal.actuator_ctrlrange, [[-1, 1]])
    sim.close()


def test_the_setting_is_refused_unless_boolean():
    with pytest.raises(UserError, match="clamp_perturbed_action"):
        make_config("hopper", num_adversaries=1, settings={"clamp_perturbed_action": "sometimes"})
    assert make_config("hopper", num_adversaries=1).clamp_perturbed_action is False  # the fast preset's choice
    assert make_config("hopper", num_adversaries=1, preset="paper").clamp_perturbed_action is True


def test_a_run_records_it_and_its_evaluation_under_adversaries_follows_it(tmp_path, monkeypatch):
    import rap.eval.runner as runner
    from rap.eval import SuiteOptions, run_suite
    from rap.train.run import start_run
    from test_train import tiny_config

    run_dir = tmp_path / "run"
    start_run(tiny_config(total_steps=64, num_adversaries=1, clamp_perturbed_action=False), run_dir, progress=False)
    assert json.loads((run_dir / "policy.json").read_text())["clamp_perturbed_action"] is False
    target = load_run(str(run_dir))
    assert target.clamp_perturbed_action is False
    built = []
    make = runner.make_batch
    monkeypatch.setattr(runner, "make_batch", lambda *a, **k: built.append(make(*a, **k)) or built[-1])
    run_suite(target, "adversaries", SuiteOptions(episodes=1), progress=False)
    episodes_batch = built[0]  # the batch the episodes run in (the later one only draws their initial states)
    np.testing.assert_allclose(episodes_batch.physics.model.actuator_ctrlrange, [[-1 - EPS, 1 + EPS]] * 3)
    meta = json.loads((run_dir / "policy.json").read_text())
    del meta["clamp_perturbed_action"]  # a run written before the option: the paper's clamp
    (run_dir / "policy.json").write_text(json.dumps(meta))
    assert load_run(str(run_dir)).clamp_perturbed_action is True


def test_the_attack_trains_its_adversary_with_the_runs_composition(tmp_path, monkeypatch):
    import dataclasses

    import onnx
    from onnx import TensorProto, helper

    import rap.eval.attack as attack
    from rap.eval.targets import target_from_onnx

    # a lone Hopper agent (observation 11 + 3 previous action -> 3 actions), all zeros: only its config matters
    graph = helper.make_graph([helper.make_node("MatMul", ["obs", "w"], ["action"])], "zero",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [None, 14])],
                              [helper.make_tensor_value_info("action", TensorProto.FLOAT, [None, 3])],
                              [helper.make_tensor("w", TensorProto.FLOAT, [14, 3], [0.0] * 42)])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), tmp_path / "agent.onnx")
    target = dataclasses.replace(target_from_onnx(tmp_path / "agent.onnx", "hopper"), clamp_perturbed_action=False)
    seen = []

    class Built(Exception):
        pass

    def trainer(config, **kwargs):
        seen.append(config)
        raise Built

    monkeypatch.setattr(attack, "Trainer", trainer)
    with pytest.raises(Built):
        attack.train_attacker(target, steps=1000, seed=0, progress=False)
    assert seen[0].clamp_perturbed_action is False
