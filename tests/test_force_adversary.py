"""Force adversaries as a kind of adversary (`--adversary force`, RARL; rap.envs.adversaries): what their outputs
mean, the simulator's adversary path against Gymnasium's own Hopper-v5 pushed through `MjData.xfrc_applied`,
the training loop, export, evaluation, attack, swap and study names, and the refusals."""

import json

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner

from rap.cli.main import cli
from rap.envs.adversaries import ForceAdversary, force_adversary_for
from rap.eval.attack import train_attacker
from rap.eval.policy import OnnxPolicy
from rap.eval.runner import batch_force_adversary
from rap.eval.suites import SuiteCase, split_suite_spec
from rap.eval.targets import load_run
from rap.envs.dynamics import DynamicsSetting
from rap.experiments.spec import StudySpec, parse_method, plan_runs
from rap.sim import RobotBatch
from rap.train.config import make_config
from rap.train.learner import pack_steps, unpack_steps, ActStep
from rap.train.loop import Trainer
from rap.util.errors import UserError
from rap.util.names import method_sort_key

from eval_helpers import gymnasium_returns

HOPPER_FORCE = ForceAdversary(("torso",), ("fx", "fz"), 5.0)


def test_outputs_are_scaled_to_the_bound_in_the_named_columns_only():
    spec = ForceAdversary(("torso", "foot"), ("fx", "tz"), 4.0)
    rows = spec.forces(np.array([[0.5, -2.0, 1.0, 0.25]]))  # body-major: torso (fx, tz), foot (fx, tz)
    expected = np.zeros((1, 2, 6))
    expected[0, 0, 0], expected[0, 0, 5] = 2.0, -4.0  # -2 is clipped to -1 before scaling
    expected[0, 1, 0], expected[0, 1, 5] = 4.0, 1.0
    assert np.array_equal(rows, expected)
    assert spec.output_dim == 4
    with pytest.raises(ValueError, match=r"\[N, 4\]"):
        spec.forces(np.zeros((1, 3)))


@pytest.mark.parametrize("bound", [0.0, -1.0, float("nan"), float("inf")])
def test_a_non_positive_or_non_finite_bound_is_refused(bound):
    with pytest.raises(UserError, match="force bound must be a finite number > 0"):
        ForceAdversary(("torso",), ("fx",), bound)


def test_bad_bodies_and_axes_are_refused():
    with pytest.raises(UserError, match="unknown force body 'tail' for hopper; its bodies are torso, thigh"):
        force_adversary_for("hopper", bodies=("tail",))
    with pytest.raises(UserError, match="names a body twice"):
        ForceAdversary(("torso", "torso"), ("fx",), 1.0)
    with pytest.raises(UserError, match="force axes must be distinct names"):
        ForceAdversary(("torso",), ("fw",), 1.0)


def test_every_robot_has_a_default_that_names_its_own_bodies():
    from rap.envs.robots import ROBOTS

    for name in ROBOTS:
        spec = force_adversary_for(name)
        assert spec.bound > 0 and spec.output_dim >= 2
    ant = force_adversary_for("ant")  # RRLS's RARL set (REFERENCE 10)
    assert ant == ForceAdversary(("torso", "front_left_leg", "front_right_leg"), ("fx", "fy"), 3.0)
    assert force_adversary_for("hopper") == HOPPER_FORCE  # RARL's HopperAdv: torso, x and z, 5 N


def _hopper_pair(force):
    pushed = RobotBatch("hopper", 2, seed=4, force_adversary=force, num_threads=1)
    plain = RobotBatch("hopper", 2, seed=4, num_threads=1)
    return pushed, plain


def test_zero_force_outputs_are_bit_identical_to_no_adversary_and_non_zero_ones_change_the_trajectory():
    pushed, plain = _hopper_pair(HOPPER_FORCE)
    assert pushed.adversary_dim == 2 and plain.adversary_dim == 3
    assert np.array_equal(pushed.reset(), plain.reset())
    rng = np.random.default_rng(0)
    for _ in range(60):
        action = rng.uniform(-1, 1, size=(2, 3))
        a, b = pushed.step(action, np.zeros((2, 2))), plain.step(action)
        assert np.array_equal(a.obs, b.obs) and np.array_equal(a.reward, b.reward)
    # the observation's previous action is the agent's alone: a force adversary does not perturb the action
    assert np.array_equal(pushed.observe()[:, -3:], np.clip(action, -1, 1))
    moved = pushed.step(action, np.array([[1.0, 1.0], [0.0, 0.0]]))
    still = plain.step(action)
    assert not np.allclose(moved.obs[0], still.obs[0])  # the push acts on the step it is given
    assert np.array_equal(moved.obs[1], still.obs[1])  # and on its own env only
    pushed.close()
    plain.close()


def test_the_adversary_path_matches_gymnasium_hopper_pushed_through_xfrc_applied():
    """Gymnasium's own Hopper-v5 with the same force written into data.xfrc_applied before each step (and
    cleared by its reset) follows the batch to 1e-6, over episode ends."""
    force = ForceAdversary(("torso", "foot"), ("fx", "fz"), 20.0)
    sim = RobotBatch("hopper", 1, force_adversary=force, num_threads=1, observe_previous_action=False,
                     max_episode_steps=1000)
    env = gym.make("Hopper-v5").unwrapped
    rng = np.random.default_rng(2)
    torso, foot = (env.model.body(name).id for name in ("torso", "foot"))
    episodes = 0
    for episode in range(3):
        obs, _ = env.reset(seed=episode)
        sim.reset()
        sim.set_state(env.data.qpos[None].copy(), env.data.qvel[None].copy())
        assert np.allclose(sim.observe()[0], obs, atol=1e-12)
        for _ in range(300):
            action = rng.uniform(-1, 1, size=(1, 3))
            outputs = rng.uniform(-1.5, 1.5, size=(1, 4))
            rows = force.forces(outputs)[0]
            env.data.xfrc_applied[:] = 0.0
            env.data.xfrc_applied[torso], env.data.xfrc_applied[foot] = rows[0], rows[1]
            obs, reward, terminated, _, _ = env.step(action[0])
            step = sim.step(action, outputs)
            assert np.allclose(step.final_obs[0], obs, atol=1e-6)
            assert abs(step.reward[0] - reward) < 1e-6
            assert bool(step.terminated[0]) == terminated
            if terminated:
                episodes += 1
                break
    assert episodes >= 1  # 20 N pushes end episodes: the comparison covered terminations
    env.close()
    sim.close()


def test_a_batch_refuses_both_forces_and_a_force_adversary():
    with pytest.raises(ValueError, match="not both"):
        RobotBatch("hopper", 1, force_bodies=("torso",), force_adversary=HOPPER_FORCE)
    sim = RobotBatch("hopper", 1, force_adversary=HOPPER_FORCE, num_threads=1)
    sim.reset()
    with pytest.raises(ValueError, match="give no forces"):
        sim.step(np.zeros((1, 3)), np.zeros((1, 2)), forces=np.zeros((1, 1, 6)))
    with pytest.raises(ValueError, match=r"\[N, 2\]"):
        sim.step(np.zeros((1, 3)), np.zeros((1, 3)))
    sim.close()


def test_unpack_steps_reads_learners_of_different_action_sizes():
    rng = np.random.default_rng(0)

    def step(action_dim):
        return ActStep(*(rng.normal(size=shape).astype(np.float32) for shape in
                         [(4, 5), (4, action_dim), (4,), (4, action_dim), (4, action_dim)]))

    steps = (step(3), step(2))
    unpacked = unpack_steps(np.asarray(pack_steps(steps)), 5, (3, 2))
    for original, back in zip(steps, unpacked):
        for a, b in zip(original, back):
            assert np.array_equal(np.asarray(a), b)
    with pytest.raises(ValueError, match="columns"):
        unpack_steps(np.asarray(pack_steps(steps)), 5, (3, 3))


def test_unpack_steps_of_a_stacked_rollout_equals_unpacking_each_step():
    # the rollout keeps every call's packed outputs [T, E, K] and unpacks them once (rap.train.loop)
    rng = np.random.default_rng(1)
    stacked = rng.normal(size=(6, 4, (5 + 3 * 3 + 1) + (5 + 3 * 2 + 1))).astype(np.float32)
    whole = unpack_steps(stacked, 5, (3, 2))
    for t in range(stacked.shape[0]):
        for learner, step in enumerate(unpack_steps(stacked[t], 5, (3, 2))):
            for name, field in zip(step._fields, step):
                assert np.array_equal(getattr(whole[learner], name)[t], field), (t, learner, name)
    assert whole[0].log_probs.shape == (6, 4) and whole[1].mean.shape == (6, 4, 2)


def test_config_refusals_are_one_line_user_errors():
    with pytest.raises(UserError, match="give --num-adversaries >= 1"):
        make_config("hopper", num_adversaries=0, adversary_kind="force")
    with pytest.raises(UserError, match="force bound must be a finite number > 0"):
        make_config("hopper", num_adversaries=1, adversary_kind="force", force_bound=0.0)
    with pytest.raises(UserError, match="unknown force body 'wing'"):
        make_config("hopper", num_adversaries=1, adversary_kind="force", force_bodies=("wing",))
    with pytest.raises(UserError, match="go with --adversary force"):
        make_config("hopper", num_adversaries=1, force_bound=3.0)
    with pytest.raises(UserError, match="unknown adversary kind"):
        make_config("hopper", num_adversaries=1, adversary_kind="wind")
    config = make_config("hopper", num_adversaries=2, adversary_kind="force", force_bodies=["foot"])
    assert config.force_adversary == ForceAdversary(("foot",), ("fx", "fz"), 5.0)
    assert config.to_dict()["force_adversary"] == {"bodies": ["foot"], "axes": ["fx", "fz"], "bound": 5.0}


def test_the_trainer_sizes_the_population_by_the_force_outputs():
    config = make_config("ant", num_adversaries=2, adversary_kind="force", total_steps=128, num_envs=4,
                         rollout_len=16, physics_threads=1)
    trainer = Trainer(config)
    assert trainer.adversaries.spec.act_dim == 6 and trainer.agent.spec.act_dim == 8
    row = trainer.iterate()
    assert np.isfinite(row["adversary_policy_loss"])
    trainer.close()


def test_method_names_and_study_planning():
    assert parse_method("rarl").num_adversaries == 1 and parse_method("rarl").adversary_kind == "force"
    assert parse_method("rap-force-3").schedule == {"adversary_kind": "force", "nominal_share": 0.0}
    assert parse_method("rap-force-5-worst-2").schedule == {"sampling": "worst-k", "worst_k": 2,
                                                            "adversary_kind": "force", "nominal_share": 0.0}
    with pytest.raises(UserError, match="one force adversary is `rarl`"):
        parse_method("rap-force-1")
    order = sorted(["rap-force-3", "rarl", "rap-5-worst-2", "rap-3", "adversary", "ppo"], key=method_sort_key)
    assert order == ["ppo", "adversary", "rap-3", "rap-5-worst-2", "rarl", "rap-force-3"]
    study = StudySpec(name="t", environments=("hopper",), methods=("ppo", "rarl"), seeds=(0,), total_steps=256,
                      attack_methods=("ppo", "rarl"), attack_adversaries=("action", "force"))
    runs = plan_runs(study)
    assert [run.relative_dir for run in runs] == ["runs/hopper/ppo/seed0", "runs/hopper/rarl/seed0"]
    assert runs[1].config.adversary_kind == "force"
    assert runs[0].suites[-2:] == ("attack", "attack:force")
    assert split_suite_spec("attack:force") == ("attack", "force")
    with pytest.raises(UserError, match="action and/or force"):
        StudySpec(name="t", environments=("hopper",), methods=("ppo",), seeds=(0,), attack_adversaries=("wind",))
    with pytest.raises(UserError, match="action or force"):
        split_suite_spec("attack:wind")


def test_one_batch_takes_one_adversary_kind():
    class Source:
        def __init__(self, force):
            self.force_adversary = force

    same = [SuiteCase(DynamicsSetting(), Source(HOPPER_FORCE)), SuiteCase(DynamicsSetting(), Source(HOPPER_FORCE))]
    assert batch_force_adversary(same) == HOPPER_FORCE
    with pytest.raises(UserError, match="mix adversary kinds"):
        batch_force_adversary([same[0], SuiteCase(DynamicsSetting(), Source(None))])


def _train(tmp_path, name, *extra):
    out = tmp_path / name
    result = CliRunner().invoke(cli, ["train", "--env", "hopper", "--total-steps", "1024", "--num-envs", "8",
                                      "--rollout-len", "64", "--physics-threads", "1", "--quiet", "--out",
                                      str(out), *extra])
    assert result.exit_code == 0, result.output
    return out


def test_train_export_evaluate_attack_and_swap_force_adversaries_through_the_cli(tmp_path):
    first = _train(tmp_path, "a", "--num-adversaries", "2", "--adversary", "force", "--force-bound", "30")
    second = _train(tmp_path, "b", "--num-adversaries", "1", "--adversary", "force", "--force-bound", "30",
                    "--seed", "1")
    policy = json.loads((first / "policy.json").read_text())
    assert policy["adversary_kind"] == "force"
    assert policy["force_adversary"] == {"bodies": ["torso"], "axes": ["fx", "fz"], "bound": 30.0}
    adversary = OnnxPolicy(first / "adversary_0.onnx")
    assert adversary.action_dim == 2
    assert np.all(np.abs(adversary.act(np.random.default_rng(0).normal(size=(64, 14)) * 10)) <= 1.0)
    target = load_run(first)
    assert target.force_adversary == ForceAdversary(("torso",), ("fx", "fz"), 30.0)
    assert all(a.force_adversary == target.force_adversary for a in target.adversaries)

    runner = CliRunner()
    result = runner.invoke(cli, ["eval", str(first), "--suite", "adversaries", "--episodes", "2", "--quiet"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(cli, ["eval", str(first), "--suite", "attack", "--attack-adversary", "force",
                                 "--attack-steps", "512", "--attack-seeds", "1", "--episodes", "2", "--quiet"])
    assert result.exit_code == 0, result.output
    summary = json.loads((first / "eval" / "attack_force.json").read_text())
    assert summary["attack_adversary"] == "force" and summary["attack_force_adversary"]["bound"] == 30.0
    assert not (first / "eval" / "attack.json").exists()
    result = runner.invoke(cli, ["swap", str(first), str(second), "--out", str(tmp_path / "swap"), "--episodes",
                                 "1", "--quiet"])
    assert result.exit_code == 0, result.output
    # a force run and an action run are different configurations: no swap matrix mixes them
    action_run = _train(tmp_path, "c", "--num-adversaries", "1")
    result = runner.invoke(cli, ["swap", str(first), str(action_run), "--out", str(tmp_path / "mixed")])
    assert result.exit_code != 0 and "force adversary" in result.output
    assert not (tmp_path / "mixed").exists()

    # the agent runs in Gymnasium's own Hopper-v5 (its observation plus its own previous action)
    env = gym.make("Hopper-v5")
    returns = gymnasium_returns(OnnxPolicy(first / "agent.onnx"), env, episodes=2, first_seed=0)
    env.close()
    assert all(np.isfinite(returns)) and min(returns) > 0


def test_cli_refuses_bad_force_input_in_one_line_and_writes_nothing(tmp_path):
    cases = [
        (["--num-adversaries", "1", "--adversary", "force", "--force-bodies", "wing"], "unknown force body"),
        (["--num-adversaries", "1", "--adversary", "force", "--force-bound", "-2"], "force bound must be"),
        (["--num-adversaries", "0", "--adversary", "force"], "--num-adversaries >= 1"),
        (["--num-adversaries", "1", "--force-bound", "3"], "go with --adversary force"),
        (["--num-adversaries", "3", "--sampling", "worst-k", "--worst-k", "4"], "--worst-k must be"),
        (["--num-adversaries", "0", "--sampling", "worst-k", "--worst-k", "1"], "--num-adversaries >= 1"),
    ]
    for k, (extra, message) in enumerate(cases):
        out = tmp_path / f"run{k}"
        result = CliRunner().invoke(cli, ["train", "--env", "hopper", "--out", str(out), "--quiet", *extra])
        assert result.exit_code != 0, extra
        assert message in result.output, (extra, result.output)
        assert len(result.output.strip().splitlines()) == 1, result.output
        assert not out.exists()


def test_a_force_attacker_on_an_agent_without_adversaries_takes_the_robots_defaults(tmp_path):
    plain = _train(tmp_path, "ppo")
    attacker = train_attacker(load_run(plain), steps=512, seed=0, progress=False, physics_threads=1, kind="force")
    assert attacker.force_adversary == HOPPER_FORCE and attacker.action_dim == 2
    assert np.all(np.abs(attacker.act(np.zeros((3, 14)))) <= 1.0)


def test_a_worst_k_run_exports_an_agent_that_runs_in_gymnasiums_hopper(tmp_path):
    run = _train(tmp_path, "worst", "--num-adversaries", "5", "--sampling", "worst-k", "--worst-k", "2")
    policy = json.loads((run / "policy.json").read_text())
    assert policy["num_adversaries"] == 5 and len(policy["adversaries"]) == 5
    env = gym.make("Hopper-v5")
    returns = gymnasium_returns(OnnxPolicy(run / "agent.onnx"), env, episodes=2, first_seed=3)
    env.close()
    assert all(np.isfinite(returns)) and min(returns) > 0
