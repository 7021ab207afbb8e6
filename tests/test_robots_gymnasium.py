"""A policy `rap train` exports for a robot beyond the paper's three runs in Gymnasium's own env (issue 11):
a tiny RAP-3 Walker2d run's agent.onnx, fed Gymnasium Walker2d-v5's observation followed by its previous
action, scores what rap's batched evaluation says, within sampling error."""

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner

from eval_helpers import gymnasium_returns, standard_error
from rap.cli.main import cli
from rap.eval import OnnxPolicy, SuiteOptions, load_run, run_suite


@pytest.mark.slow  # trains a tiny RAP-3 run (one compile) and plays 2 x 30 episodes
def test_a_walker2d_rap3_agent_runs_in_gymnasiums_walker2d(tmp_path):
    run_dir = tmp_path / "walker"
    result = CliRunner().invoke(cli, ["train", "--env", "walker2d", "--num-adversaries", "3", "--total-steps", "256",
                                      "--num-envs", "8", "--rollout-len", "16", "--out", str(run_dir), "--quiet"])
    assert result.exit_code == 0, result.output
    # agent.onnx: the best validated agent (the last iteration validates, docs/DESIGN.md decision 12)
    assert sorted(p.name for p in run_dir.glob("*.onnx")) == ["adversary_0.onnx", "adversary_1.onnx",
                                                               "adversary_2.onnx", "agent.onnx", "agent_last.onnx"]
    episodes = 30
    # the mean action, which gymnasium_returns takes too
    ours = run_suite(load_run(str(run_dir)), "nominal", SuiteOptions(episodes=episodes, stochastic=False),
                     progress=False)
    ours = ours.episodes["return"].to_numpy()

    policy = OnnxPolicy(str(run_dir / "agent.onnx"))
    env = gym.make("Walker2d-v5")
    theirs = gymnasium_returns(policy, env, episodes, first_seed=20_000)
    env.close()
    assert policy.obs_dim == 17 + 6
    tolerance = 3 * np.hypot(standard_error(ours), standard_error(theirs)) + 1e-9
    assert abs(ours.mean() - np.mean(theirs)) < tolerance, (ours.mean(), np.mean(theirs))
