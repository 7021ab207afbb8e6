"""The `noise` suite (issue 13, part 3): observation and action noise, per dimension, on a schedule, seeded."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from eval_helpers import export_policy, make_run_dir
from rap.cli.main import cli
from rap.envs import DynamicsSetting
from rap.eval import SuiteCase, SuiteOptions, evaluate_cases, load_run, run_suite
from rap.eval.noise import NoiseSpec
from rap.sim import RobotBatch


class Recorder:
    """An agent that commands zeros and keeps every observation it was given."""

    can_sample = False

    def __init__(self):
        self.seen = []

    def act(self, obs, rng=None):
        self.seen.append(np.array(obs))
        return np.zeros((len(obs), 3))


def recorded(target, noise, episodes=2, seed=0):
    recorder = Recorder()
    target = dataclasses.replace(target, agent=recorder)
    table = evaluate_cases(target, [SuiteCase(DynamicsSetting(), noise=noise)], episodes, seed=seed, num_threads=1,
                           stochastic=False, progress=False)  # the recorder has no distribution to sample
    return recorder.seen, table


def test_observation_noise_is_per_dimension_on_the_environments_part_and_on_schedule(tmp_path):
    target = load_run(make_run_dir(tmp_path))
    clean, _ = recorded(target, None)
    noisy, _ = recorded(target, NoiseSpec("observation", "uniform", 0.5, start=3, every=4))
    gym_dim = RobotBatch("hopper", 1).gym_obs_dim
    for step, (a, b) in enumerate(zip(clean, noisy)):
        difference = b - a
        # the zero-action agent makes the trajectory independent of what it saw
        np.testing.assert_array_equal(difference[:, gym_dim:], 0.0)
        if step >= 3 and (step - 3) % 4 == 0:
            assert np.all(np.abs(difference[:, :gym_dim]) <= 0.5) and np.all(difference[:, :gym_dim] != 0)
        else:
            np.testing.assert_array_equal(difference, 0.0)


def test_action_noise_reaches_the_simulator_and_the_noise_follows_the_seed(tmp_path):
    target = load_run(make_run_dir(tmp_path))
    spec = NoiseSpec("action", "gaussian", 0.3)
    clean, clean_table = recorded(target, None)
    noisy, noisy_table = recorded(target, spec)
    again, again_table = recorded(target, spec)
    other, other_table = recorded(target, spec, seed=1)
    assert not np.array_equal(clean_table["return"], noisy_table["return"])
    # the previous perturbed action the agent observes is the noisy command
    assert np.abs(noisy[1][:, -3:]).max() > 0 and np.abs(clean[1][:, -3:]).max() == 0
    pd.testing.assert_frame_equal(noisy_table, again_table)
    assert not noisy_table["return"].equals(other_table["return"])


def test_zero_noise_is_the_noiseless_result_and_the_suite_lists_every_case(tmp_path):
    target = load_run(make_run_dir(tmp_path, agent_seed=2))
    result = run_suite(target, "noise", SuiteOptions(episodes=2, noise_scales=(0.0, 0.1)), num_threads=1,
                       progress=False).per_case()
    assert list(result["setting"]) == ["nominal", "observation gaussian 0", "observation gaussian 0.1",
                                       "observation uniform 0", "observation uniform 0.1", "action gaussian 0",
                                       "action gaussian 0.1", "action uniform 0", "action uniform 0.1"]
    means = dict(zip(result["setting"], result["mean"]))
    for zero in ("observation gaussian 0", "observation uniform 0", "action gaussian 0", "action uniform 0"):
        assert means[zero] == means["nominal"]


@pytest.mark.parametrize("spec, message", [
    (dict(target="reward", distribution="gaussian", scale=0.1), "unknown noise target 'reward'"),
    (dict(target="action", distribution="laplace", scale=0.1), "unknown noise distribution 'laplace'"),
    (dict(target="action", distribution="uniform", scale=-1.0), "noise scales must be finite and >= 0"),
    (dict(target="action", distribution="uniform", scale=0.1, every=0), "noise every must be an integer >= 1"),
])
def test_bad_noise_is_refused(spec, message):
    with pytest.raises(ValueError, match=message):
        NoiseSpec(**spec)


def test_cli_noise_suite_for_runs_and_policies_and_bad_input(tmp_path):
    run_dir = make_run_dir(tmp_path)
    runner = CliRunner()
    result = runner.invoke(cli, ["eval", run_dir, "--suite", "noise", "--episodes", "1", "--noise-scales", "0.1",
                                 "--noise-start", "10", "--noise-every", "2", "--quiet"])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(f"{run_dir}/eval/noise.csv")
    assert "action uniform 0.1 from 10 every 2" in set(table["setting"])
    policy = export_policy(tmp_path / "p.onnx")
    lone = runner.invoke(cli, ["eval", "--policy", policy, "--env", "hopper", "--out", str(tmp_path / "lone"),
                               "--suite", "noise", "--episodes", "1", "--noise-scales", "0.05", "--quiet"])
    assert lone.exit_code == 0, lone.output
    for args, message in ((["--noise-scales", "a,b"], "does not parse"),
                          (["--noise-scales", "-0.1"], "noise scales must be finite and >= 0")):
        bad = runner.invoke(cli, ["eval", run_dir, "--suite", "noise", "--out", str(tmp_path / "bad"), *args])
        assert bad.exit_code != 0 and message in bad.output and len(bad.output.strip().splitlines()) == 1
        assert not (tmp_path / "bad").exists()
    misplaced = runner.invoke(cli, ["eval", run_dir, "--suite", "grid", "--noise-scales", "0.1"])
    assert misplaced.exit_code != 0 and "go with --suite noise" in misplaced.output
