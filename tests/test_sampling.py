"""Population schedules (rap.train.sampling): the paper's uniform draw and worst-k with a uniform floor."""

import subprocess
import sys

import numpy as np
import pytest

from rap.train.config import make_config
from rap.train.run import load_checkpoint, read_metrics, start_run
from rap.train.sampling import ALPHA, AdversarySampler
from rap.util.errors import UserError

TINY = dict(num_envs=4, rollout_len=16, physics_threads=1, checkpoint_every=2, max_episode_steps=20)


def test_uniform_draws_are_the_generators_own():
    """The paper's schedule draws exactly rng.integers(P): runs from before the sampler existed repeat."""
    sampler = AdversarySampler(5)
    np.testing.assert_array_equal(sampler.draw(np.random.default_rng(3), 100),
                                  np.random.default_rng(3).integers(5, size=100))


def test_worst_k_meets_the_hardest_members_and_keeps_a_floor_for_every_member():
    sampler = AdversarySampler(5, "worst-k", worst_k=2, floor=0.2)
    sampler.observe(np.arange(5), np.array([300.0, 100.0, 500.0, 50.0, 400.0]))  # members 3 and 1 are hardest
    assert list(sampler.ranked_worst()) == [3, 1]
    draws = sampler.draw(np.random.default_rng(0), 20_000)
    shares = np.bincount(draws, minlength=5) / len(draws)
    # worst two: 0.8 / 2 + 0.2 / 5 = 0.44 each; the others the floor's 0.2 / 5 = 0.04 (sampling error ~0.004)
    np.testing.assert_allclose(shares, [0.04, 0.44, 0.04, 0.44, 0.04], atol=0.015)
    row = sampler.metrics()
    assert row["adversary_3_share"] == pytest.approx(shares[3], abs=1e-4)
    assert row["adversary_2_return_estimate"] == 500.0


def test_members_without_an_estimate_rank_worst_and_estimates_are_moving_averages():
    sampler = AdversarySampler(3, "worst-k", worst_k=1)
    sampler.observe(np.array([0, 1]), np.array([10.0, 20.0]))
    assert list(sampler.ranked_worst()) == [2], "an untried member is tried first"
    sampler.observe(np.array([0]), np.array([30.0]))
    assert sampler.estimates[0] == pytest.approx((1 - ALPHA) * 10.0 + ALPHA * 30.0)


@pytest.mark.parametrize("overrides,message", [
    (dict(num_adversaries=3, sampling="worst-k", worst_k=4), "--worst-k must be an integer from 1 to"),
    (dict(num_adversaries=3, sampling="worst-k", worst_k=0), "--worst-k must be an integer from 1 to"),
    (dict(num_adversaries=0, sampling="worst-k", worst_k=1), "worst-k sampling ranks adversaries"),
    (dict(num_adversaries=3, worst_k=2), "--worst-k goes with --sampling worst-k"),
    (dict(num_adversaries=3, sampling="hardest"), "unknown sampling 'hardest'"),
    (dict(num_adversaries=3, sampling="worst-k", worst_k=2, sampling_floor=0.0), "every member keeps learning"),
])
def test_bad_schedules_are_refused(overrides, message):
    with pytest.raises(UserError, match=message):
        make_config("hopper", **TINY, **overrides)


def test_a_worst_k_run_logs_shares_and_estimates_and_resumes_them(tmp_path):
    config = make_config("hopper", num_adversaries=5, sampling="worst-k", worst_k=2, total_steps=4 * 16 * 4,
                         **TINY)
    start_run(config, tmp_path / "run", progress=False)
    rows = read_metrics(tmp_path / "run")
    shares = np.array([[row[f"adversary_{k}_share"] for k in range(5)] for row in rows])
    np.testing.assert_allclose(shares.sum(1), 1.0, atol=1e-3)
    assert np.isfinite([rows[-1][f"adversary_{k}_return_estimate"] for k in range(5)]).sum() >= 2
    state = load_checkpoint(tmp_path / "run")
    assert state["sampler/estimates"].shape == (5,)


def test_worst_k_from_the_command_line(tmp_path):
    args = ["train", "--env", "hopper", "--num-adversaries", "3", "--sampling", "worst-k", "--worst-k", "5",
            "--out", tmp_path / "run", "--quiet"]
    result = subprocess.run([sys.executable, "-m", "rap.cli.main", *map(str, args)], capture_output=True, text=True)
    assert result.returncode == 2 and "--worst-k must be an integer from 1 to the number of adversaries (3)" in \
        result.stderr
    assert not (tmp_path / "run").exists()


def test_a_study_names_a_worst_k_method_and_its_runs_carry_the_schedule():
    from rap.experiments import parse_method, plan_runs
    from rap.experiments.spec import StudySpec
    from rap.report.data import method_label
    from rap.util.names import method_sort_key

    method = parse_method("rap-5-worst-2")
    assert (method.name, method.num_adversaries, method.worst_k, method.dir_name) == ("rap-5-worst-2", 5, 2,
                                                                                      "rap5worst2")
    study = StudySpec(name="schedules", environments=("hopper",), methods=("rap-5", "rap-5-worst-2"), seeds=(0,),
                      total_steps=64, suites=("nominal",), swap_methods=(), train_overrides=TINY)
    runs = {run.method: run for run in plan_runs(study)}
    assert runs["rap-5-worst-2"].config.sampling == "worst-k" and runs["rap-5-worst-2"].config.worst_k == 2
    assert runs["rap-5"].config.sampling == "uniform" and runs["rap-5"].config.worst_k is None
    assert method_label(runs["rap-5-worst-2"].config.to_dict()) == "rap-5-worst-2"
    assert method_label(runs["rap-5"].config.to_dict()) == "rap-5"
    assert sorted(["rap-5-worst-2", "rap-5", "ppo", "rap-3"], key=method_sort_key) == ["ppo", "rap-3", "rap-5",
                                                                                          "rap-5-worst-2"]


@pytest.mark.parametrize("name", ["rap-3-worst-4", "rap-3-worst-0", "ppo-worst-1", "adversary-worst-1"])
def test_impossible_worst_k_methods_are_refused(name):
    from rap.experiments import parse_method

    with pytest.raises(UserError, match="worst"):
        parse_method(name)
