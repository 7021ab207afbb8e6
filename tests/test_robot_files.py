"""Robot files (rap.envs.robot_file) and the generic backend (rap.sim.generic): a user's MuJoCo env declared in
TOML, stepped as N copies of itself, against the env stepped alone; the refusals of bad files; and the tool end
to end on the examples in examples/robots/ (train, eval on the declared grid and holdouts, a tiny study)."""

import json
import os
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner

from rap.cli.main import cli
from rap.envs.dynamics import holdout_settings, validation_grid
from rap.envs.robots import get_robot
from rap.sim import GenericBatch, make_batch
from rap.util.errors import UserError

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "robots"
IDP = str(EXAMPLES / "inverted-double-pendulum.toml")
SLED = str(EXAMPLES / "my_robot" / "sled.toml")


def test_a_robot_file_declares_ranges_and_holdouts_by_name():
    robot = get_robot(IDP)
    assert robot.generic and robot.key == IDP and robot.name == "inverted-double-pendulum"
    assert robot.holdouts == (("A", (2,)), ("B", (3,)), ("C", (4,)), ("D", (2, 3)))  # cart, cpole, cpole2 by index
    assert get_robot("inverted-double-pendulum") is robot  # found by its name once read
    sled = get_robot(SLED)
    assert sled.friction_geoms == (0, 1) and sled.max_episode_steps == 500
    cell = validation_grid(sled)[0]  # mass 0.5, friction 0.3 on the floor and the runner only
    friction, mass = cell.resolve(sled)
    assert np.allclose(friction[:2], 0.3) and np.allclose(friction[2:], 1.0)
    assert mass[1] == 0.5  # body 1 is the sled, the torso_body
    tests = holdout_settings(sled)
    assert [t.name for t in tests] == ["A", "B"]
    friction, _ = tests[0].resolve(sled)  # A: the runner at the maximum, the floor at the minimum
    assert friction[1] == 1.7 and friction[0] == 0.3 and friction[2] == 1.0


def test_the_generic_batch_is_the_env_itself_step_for_step():
    """Each copy, given the same start and actions as a Gymnasium env made alone, follows it exactly; the
    adversary's action is added to the agent's (clipped) and the previous perturbed action is observed."""
    batch = make_batch(IDP, 3, seed=5, max_episode_steps=1000)
    assert isinstance(batch, GenericBatch) and batch.obs_dim == 9 + 1 and batch.adversary_dim == 1
    obs = batch.reset()
    alone = gym.make("InvertedDoublePendulum-v5").unwrapped
    alone.reset(seed=0)
    alone.set_state(batch.envs[1].data.qpos.copy(), batch.envs[1].data.qvel.copy())
    assert np.array_equal(obs[1, :9], alone._get_obs())
    rng = np.random.default_rng(0)
    for _ in range(40):
        agent = rng.uniform(-1.5, 1.5, size=(3, 1))
        adversary = rng.uniform(-0.3, 0.3, size=(3, 1))
        sent = np.clip(agent, -1, 1) + np.clip(adversary, -0.1, 0.1)
        step = batch.step(agent, adversary)
        expected, reward, terminated, _, _ = alone.step(sent[1])
        assert np.array_equal(step.final_obs[1, :9], expected)
        assert step.reward[1] == reward and bool(step.terminated[1]) == terminated
        assert np.array_equal(step.final_obs[1, 9:], sent[1])
        if terminated:
            break
    np.testing.assert_array_equal(batch.torso_up(), 1.0)  # the root is the cart, on a slider: it never tilts
    alone.close()
    batch.close()


def test_the_generic_batch_applies_each_copys_dynamics_from_nominal():
    grid = validation_grid(SLED)
    batch = make_batch(SLED, 2, dynamics=[grid[0], grid[-1]], seed=0)
    batch.reset()
    nominal = batch.nominal
    assert np.allclose(batch.envs[0].model.geom_friction[:2], nominal.geom_friction[:2] * 0.3)
    assert np.allclose(batch.envs[1].model.geom_friction[:2], nominal.geom_friction[:2] * 1.7)
    assert np.allclose(batch.envs[1].model.body_mass[1], nominal.body_mass[1] * 1.5)
    assert np.array_equal(batch.envs[0].model.geom_friction[2:], nominal.geom_friction[2:])
    batch.close()


def _write(tmp_path, text, name="robot.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


GOOD = """
[robot]
env = "InvertedDoublePendulum-v5"
name = "NAME"
[rap]
adversary_strength = 0.1
torso_body = "pole"
mass_range = [0.7, 1.3]
friction_range = [0.7, 1.3]
"""


@pytest.mark.parametrize("change,message", [
    (lambda t: t.replace('torso_body = "pole"\n', ""), "the field rap.torso_body is missing"),
    (lambda t: t.replace('"pole"', '"wing"'), "rap.torso_body 'wing' is not a body"),
    (lambda t: t.replace("mass_range = [0.7, 1.3]", "mass_range = [1.3, 0.7]"),
     "rap.mass_range = [1.3, 0.7] is empty or inverted"),
    (lambda t: t.replace("friction_range = [0.7, 1.3]", "friction_range = [0.7]"),
     "rap.friction_range must be [low, high]"),
    (lambda t: t + '[rap.holdouts]\nA = ["cart", "cart"]\n', "names a geom twice"),
    (lambda t: t + '[rap.holdouts]\nA = ["hull"]\n', "names 'hull', which is not a geom"),
    (lambda t: t.replace('"InvertedDoublePendulum-v5"', '"CartPole-v1"'), "is not a MuJoCo env"),
    (lambda t: t.replace('"InvertedDoublePendulum-v5"', '"NoSuchEnv-v0"'), "could not be made"),
    (lambda t: t.replace("adversary_strength = 0.1", "adversary_strength = -1"), "rap.adversary_strength must be"),
    (lambda t: t + "[rap.force]\nbound = 0\n", "force bound must be a finite number > 0"),
    (lambda t: t.replace("[rap]", "[rap]\nspeed = 3"), "unknown field rap.speed"),
    (lambda t: t.replace("[robot]", "[robot"), "is not valid TOML"),
])
def test_bad_robot_files_are_refused_in_one_line(tmp_path, change, message):
    text = change(GOOD.replace("NAME", f"bad-{abs(hash(message)) % 10**6}"))
    path = _write(tmp_path, text)
    with pytest.raises(UserError, match=message.replace("[", r"\[").replace("]", r"\]")):
        get_robot(path)


def test_a_missing_robot_file_and_a_described_robots_name_are_refused(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        get_robot(str(tmp_path / "nothing.toml"))
    with pytest.raises(UserError, match="is a described robot's name"):
        get_robot(_write(tmp_path, GOOD.replace("NAME", "hopper")))


def _cli(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.mark.parametrize("robot_file", [IDP, SLED])
def test_every_example_trains_evaluates_on_its_grid_and_holdouts_from_the_cli(tmp_path, robot_file):
    out = tmp_path / "run"
    result = _cli("train", "--env", robot_file, "--num-adversaries", "2", "--total-steps", "512", "--num-envs", "4",
                  "--rollout-len", "64", "--quiet", "--out", out)
    assert result.exit_code == 0, result.output
    policy = json.loads((out / "policy.json").read_text())
    assert policy["robot"] == robot_file
    for suite in ("grid", "holdout", "adversaries"):
        result = _cli("eval", out, "--suite", suite, "--episodes", "1", "--quiet")
        assert result.exit_code == 0, result.output
    grid = json.loads((out / "eval" / "grid.json").read_text())
    assert len(grid["settings"]) == 121
    holdout = json.loads((out / "eval" / "holdout.json").read_text())
    assert [s["setting"] for s in holdout["settings"]] == [name for name, _ in get_robot(robot_file).holdouts]


def test_a_bad_robot_file_on_the_command_line_is_one_line_and_writes_nothing(tmp_path):
    path = _write(tmp_path, GOOD.replace("NAME", "cli-bad").replace('"pole"', '"wing"'))
    out = tmp_path / "run"
    result = _cli("train", "--env", path, "--out", out, "--quiet")
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1, result.output
    assert "rap.torso_body 'wing'" in result.output and not out.exists()
    result = _cli("train", "--env", "walrus", "--out", out)
    assert result.exit_code == 2 and "neither a robot" in result.output


@pytest.mark.slow
def test_both_example_robot_files_take_part_in_a_tiny_study_and_its_report(tmp_path):
    folder = tmp_path / "my_robot"
    shutil.copytree(EXAMPLES / "my_robot", folder)
    study = {"name": "tiny-robots", "environments": [str(folder / "sled.toml"), IDP], "methods": ["ppo", "rap-2"],
             "seeds": [0], "total_steps": 512, "episodes": 1, "suites": ["nominal", "grid", "holdout"],
             "attack_methods": ["ppo"], "attack_steps": 256, "attack_seeds": 1, "swap_methods": ["rap-2"],
             "train_overrides": {"physics_threads": 1, "num_envs": 4, "rollout_len": 64}}
    study_file = tmp_path / "study.json"
    study_file.write_text(json.dumps(study))
    out = tmp_path / "study"
    result = _cli("experiment", study_file, "--out", out, "--workers", "1", "--quiet")
    assert result.exit_code == 0, result.output
    for label in ("sled", "inverted-double-pendulum"):
        assert (out / "runs" / label / "rap2" / "seed0" / "eval" / "holdout.json").is_file()
        assert (out / "swap" / label / "rap2" / "swap.csv").is_file()
    report = (out / "report.md").read_text()
    assert "## sled" in report and "## inverted-double-pendulum" in report
    # re-running finds every run finished
    result = _cli("experiment", study_file, "--out", out, "--workers", "1", "--quiet")
    assert result.exit_code == 0, result.output
    assert os.path.isfile(out / "report.md")
