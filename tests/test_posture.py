"""The posture suite: the torso's orientation on both physics backends, the upright share of an episode, the
suite through the CLI, the counts' statistics against hand-worked values, and the report's posture section."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from eval_helpers import make_run_dir
from rap.cli.main import cli
from rap.envs import DynamicsSetting
from rap.eval import SuiteCase, evaluate_cases, load_run
from rap.report import build_report
from rap.report.statistics import fisher_exact, wilson_interval
from rap.sim import RobotBatch


def _random_steps(batch, steps=150, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        batch.step(rng.uniform(-1, 1, (batch.num_envs, batch.action_dim)))


@pytest.mark.parametrize("backend", ["batch", "threads"])
def test_a_planar_robots_torso_up_is_the_cosine_of_its_pitch(backend):
    # HalfCheetah's root is slide x, slide z, hinge y (qpos[2], the pitch): its z axis's world-z part is cos(pitch)
    batch = RobotBatch("halfcheetah", 6, num_threads=1, seed=3, backend=backend)
    batch.reset()
    _random_steps(batch)
    np.testing.assert_allclose(batch.torso_up(), np.cos(batch.physics.qpos[:, 2]), atol=1e-12)
    batch.close()


def test_a_free_robots_torso_up_comes_from_its_quaternion():
    batch = RobotBatch("ant", 4, num_threads=1, seed=1)
    batch.reset()
    _random_steps(batch, steps=60)
    w, x, y, z = batch.physics.qpos[:, 3:7].T  # the free joint's quaternion (w, x, y, z)
    np.testing.assert_allclose(batch.torso_up(), 1 - 2 * (x * x + y * y), atol=1e-12)
    batch.close()


@pytest.mark.parametrize("backend", ["batch", "threads"])
def test_reading_the_posture_leaves_the_trajectory_bit_for_bit(backend):
    watched, plain = (RobotBatch("halfcheetah", 3, num_threads=1, seed=5, backend=backend) for _ in range(2))
    for batch in (watched, plain):
        batch.reset()
    rng = np.random.default_rng(2)
    for _ in range(80):
        action = rng.uniform(-1, 1, (3, watched.action_dim))
        watched.step(action)
        watched.torso_up()
        plain.step(action)
    np.testing.assert_array_equal(watched.physics.qpos, plain.physics.qpos)
    np.testing.assert_array_equal(watched.physics.qvel, plain.physics.qvel)


class SquareWave:
    """An agent that flips HalfCheetah over: front and back legs driven against each other, sign switching every
    10 steps; it keeps every observation it was given (obs[:, 1] is the pitch, qpos[2])."""

    name, can_sample, action_dim = "square wave", False, 6

    def __init__(self):
        self.seen, self.calls = [], 0

    def act(self, obs, noise=None):
        self.seen.append(np.array(obs))
        sign = 1.0 if (self.calls // 10) % 2 == 0 else -1.0
        self.calls += 1
        return np.tile([sign, sign, sign, -sign, -sign, -sign], (len(obs), 1))


def test_the_upright_share_counts_the_steps_after_which_the_torso_points_up(tmp_path):
    target = load_run(make_run_dir(tmp_path, robot="halfcheetah", adversary_constants=()))
    agent = SquareWave()
    target = dataclasses.replace(target, agent=agent)
    table = evaluate_cases(target, [SuiteCase(DynamicsSetting())], 2, stochastic=False, num_threads=1,
                           progress=False, record_upright=True)
    steps = table["length"].to_numpy()
    assert (steps == 1000).all()  # HalfCheetah's episodes never end early
    pitch = np.stack([seen[:, 1] for seen in agent.seen])  # [steps, envs]: the state before each step
    # the agent sees the state after step t as it acts at step t + 1; the last step's state it never sees
    upright_seen = (np.cos(pitch[1:]) > 0).sum(axis=0)
    counted_upright = np.rint(table["upright_share"].to_numpy() * steps).astype(int)
    assert set(counted_upright - upright_seen) <= {0, 1}
    assert ((0.01 < table["upright_share"]) & (table["upright_share"] < 0.99)).all()  # upright, then flipped


def test_the_posture_suite_replays_the_nominal_episodes_and_writes_the_share(tmp_path):
    run = make_run_dir(tmp_path, robot="halfcheetah", adversary_constants=())
    runner = CliRunner()
    for suite in ("nominal", "posture"):
        result = runner.invoke(cli, ["eval", run, "--suite", suite, "--episodes", "3", "--quiet"])
        assert result.exit_code == 0, result.output
    upright = int((pd.read_csv(Path(run) / "eval" / "posture.csv")["upright_share"] > 0.5).sum())
    assert f"posture: {upright} of 3 episodes upright" in result.output
    nominal = pd.read_csv(Path(run) / "eval" / "nominal.csv")
    posture = pd.read_csv(Path(run) / "eval" / "posture.csv")
    np.testing.assert_array_equal(posture["return"], nominal["return"])  # the same episodes, to the last bit
    assert list(posture.columns) == [*nominal.columns, "upright_share"]
    assert posture["upright_share"].between(0, 1).all()
    summary = json.loads((Path(run) / "eval" / "posture.json").read_text())
    assert summary["upright_episodes"] == int((posture["upright_share"] > 0.5).sum())
    assert summary["upright_share_mean"] == pytest.approx(posture["upright_share"].mean())
    assert "upright" not in (Path(run) / "eval" / "nominal.json").read_text()


# --------------------------------------------------------------------------------- the counts' statistics
def test_the_wilson_interval_matches_hand_worked_values():
    # 5 of 10, z = 1.959964: centre (0.5 + z^2/20) / (1 + z^2/10) = 0.5, half-width
    # z / (1 + z^2/10) * sqrt(0.25/10 + z^2/400) = 1.416010 * 0.186020 = 0.263407
    low, high = wilson_interval(5, 10)
    assert low == pytest.approx(0.236593, abs=1e-6) and high == pytest.approx(0.763407, abs=1e-6)
    # 0 of 10: centre (z^2/20) / (1 + z^2/10) = 0.138766 and half-width 1.416010 * sqrt(z^2/400) = 0.138767,
    # so [0, 0.277533]
    low, high = wilson_interval(0, 10)
    assert low == pytest.approx(0.0, abs=1e-12) and high == pytest.approx(0.277533, abs=1e-6)
    assert wilson_interval(10, 10)[1] == 1.0 and np.isnan(wilson_interval(0, 0)).all()
    # 1 of 1: centre (1 + z^2/2) / (1 + z^2) = 0.603275, half-width z / (1 + z^2) * sqrt(z^2/4) = 0.396725
    low, high = wilson_interval(1, 1)
    assert low == pytest.approx(0.206549, abs=1e-6) and high == 1.0
    # 9 of 9: the upper bound's rounding reaches 1.0000000000000002, clipped to a share
    assert wilson_interval(9, 9)[1] == 1.0


def test_fishers_exact_test_matches_hand_worked_tables():
    # 3 of 4 against 1 of 4: tables with x's count k = 0..4 weigh C(4,k) C(4,4-k) = 1, 16, 36, 16, 1 (of 70);
    # the observed (k = 3) weighs 16, so k in {0, 1, 3, 4} count: 34 / 70
    assert fisher_exact(3, 4, 1, 4) == pytest.approx(34 / 70)
    # 4 of 4 against 1 of 4 (5 successes): k = 1..4 weigh 4, 24, 24, 4 (of C(8,5) = 56); observed k = 4: 8 / 56
    assert fisher_exact(4, 4, 1, 4) == pytest.approx(8 / 56)
    assert fisher_exact(10, 10, 0, 10) == pytest.approx(2 / 184756)  # C(20, 10) = 184,756
    assert fisher_exact(6, 10, 5, 10) == pytest.approx(1.0)
    # 2 of 3 against 2 of 7 (4 successes): k = 0..3 weigh C(3,k) C(7,4-k) = 35, 105, 63, 7 (of 210); the observed
    # k = 2 weighs 63, so k in {0, 2, 3}: 105 / 210 (the 105 table, less than twice as likely, is not counted)
    assert fisher_exact(2, 3, 2, 7) == 0.5
    # every table counts: the sum's rounding reaches 1.0000000000000002, clipped to a probability
    assert fisher_exact(3, 5, 4, 7) == 1.0
    assert fisher_exact(1, 4, 3, 4) == fisher_exact(3, 4, 1, 4)  # two-sided


# ----------------------------------------------------------------------------------------- the report
METHODS = {"ppo": 0, "adversary": 1, "rap3": 3, "rap5": 5}
# per method, each seed's (upright share, return) on the nominal robot
SEEDS = {"ppo": [(0.9, 4000.0), (0.1, 1900.0), (0.05, 1800.0), (0.02, 1700.0)],
         "adversary": [(0.95, 5000.0), (0.8, 3000.0), (0.9, 4500.0), (0.2, 1850.0)],
         "rap3": [(1.0, 5200.0), (0.97, 5100.0), (0.7, 3500.0), (0.6, 3300.0)],
         "rap5": [(0.9, 4800.0), (0.1, 1750.0)]}


def make_posture_study(root: Path, seeds=SEEDS) -> Path:
    for method_dir, per_seed in seeds.items():
        for seed, (share, level) in enumerate(per_seed):
            run = root / "runs" / "halfcheetah" / method_dir / f"seed{seed}"
            (run / "eval").mkdir(parents=True)
            (run / "config.json").write_text(json.dumps({
                "robot": "halfcheetah", "num_adversaries": METHODS[method_dir], "domain_randomization": False,
                "friction_range": None, "seed": seed}))
            (run / "done.json").write_text(json.dumps({"iterations": 1, "env_steps": 1000}))
            # two episodes whose shares and returns average to the seed's
            pd.DataFrame({"suite": "posture", "setting": "nominal", "mass_scale": 1.0, "friction_scale": 1.0,
                          "adversary": "", "episode": [0, 1], "return": [level - 50, level + 50],
                          "length": 1000, "upright_share": [share - 0.01, share + 0.01]}).to_csv(
                run / "eval" / "posture.csv", index=False)
            (run / "eval" / "posture.json").write_text(json.dumps({"stochastic": True, "episodes_per_setting": 2}))
    return root


def _section(report: str) -> str:
    return report.split("### Posture on the nominal robot", 1)[1].split("\n### ", 1)[0]


def test_the_report_counts_each_methods_upright_seeds_with_their_intervals(tmp_path):
    root = make_posture_study(tmp_path)
    report = build_report(root).read_text()
    section = _section(report)
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.strip().strip("|").split("|")[1:]]
            for line in section.splitlines() if line.startswith("| ") and "---" not in line}
    assert rows["ppo"][0] == "1 of 4 (5%-70%)"  # Wilson, 1 of 4: [0.0456, 0.6994]
    assert rows["adversary"][0] == "3 of 4 (30%-95%)"  # [0.3006, 0.9544]
    assert rows["rap-3"][0] == "4 of 4 (51%-100%)"  # [0.5101, 1]
    assert rows["ppo"][1:3] == ["4000", "1800"]  # the means of its upright seed and of its other three
    assert rows["rap-3"][2] == "no such seed"
    # p against PPO and against the one adversary: 3 of 4 vs 1 of 4 is 34/70, 4 of 4 vs 1 of 4 is 8/56, and
    # 4 of 4 vs 3 of 4 is 1 (with 7 successes, k = 3 and k = 4 each weigh C(4,3) = 4 of C(8,7) = 8)
    assert rows["ppo"][3:] == ["", f"{34 / 70:.3f}"]
    assert rows["adversary"][3:] == [f"{34 / 70:.3f}", ""]
    assert rows["rap-3"][3:] == [f"{8 / 56:.3f}", "1.000"]
    assert rows["rap-5"][0] == "1 of 2 (9%-91%)"  # Wilson, 1 of 2: [0.0945, 0.9055]
    # the populations pooled: RAP-3's 4 of 4 and RAP-5's 1 of 2, 5 of 6; against PPO's 1 of 4 (6 successes of
    # 10: k = 2..6 of 6 weigh C(6,k) C(4,6-k) = 15, 80, 90, 24, 1 of C(10,6) = 210, the observed k = 5 weighs 24,
    # so k in {2, 5, 6}: 40 / 210) and the one adversary's 3 of 4 (8 of 10: k = 4..6 weigh 15, 24, 6 of 45; the
    # observed k = 5 weighs 24, so all three: 1)
    pooled = rows["populations pooled: rap-3 + rap-5"]
    assert pooled[0] == "5 of 6 (44%-97%)" and pooled[3:] == [f"{40 / 210:.3f}", "1.000"]
    assert "the last row pools the seeds of every method with a population of adversaries" in section
    assert "scores at most 1900, every upright seed at least 3000" in section
    assert "midpoint is 2450" in section
    assert (root / "figures" / "halfcheetah_posture.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    seeds = pd.read_csv(root / "tables" / "halfcheetah_posture_seeds.csv")
    assert seeds["upright"].sum() == 9 and len(seeds) == 14


def test_the_report_says_when_no_return_threshold_sorts_the_postures(tmp_path):
    overlapping = {"ppo": [(0.9, 2000.0), (0.1, 2500.0)], "adversary": [(0.9, 4000.0), (0.1, 1500.0)]}
    section = _section(build_report(make_posture_study(tmp_path, overlapping)).read_text())
    assert "overlap" in section and "scores up to 2500" in section and "as little as 2000" in section


def test_each_seeds_posture_keeps_the_studys_order_and_reads_the_majority():
    from rap.report.tables import posture_seeds

    # ppo before dr, seed 1 before seed 0, as the study's files list them: the table keeps that order
    episodes = pd.DataFrame({"environment": "halfcheetah", "method": ["ppo", "ppo", "ppo", "dr", "dr"],
                             "seed": [1, 1, 0, 0, 1], "upright_share": [0.9, 0.3, 0.2, 0.51, 0.5],
                             "return": [4000.0, 2000.0, 1000.0, 1500.0, 1400.0]})
    seeds = posture_seeds(episodes)
    assert seeds[["method", "seed"]].values.tolist() == [["ppo", 1], ["ppo", 0], ["dr", 0], ["dr", 1]]
    assert seeds["upright_share"].tolist() == pytest.approx([0.6, 0.2, 0.51, 0.5])
    assert seeds["return"].tolist() == [3000.0, 1000.0, 1500.0, 1400.0]
    # upright is above one half: a seed up for exactly half of its steps is not
    assert seeds["upright"].tolist() == [True, False, True, False]


def test_the_upright_counts_are_set_against_ppo_and_the_first_one_adversary_only():
    from rap.report.tables import posture_baselines

    methods = ["ppo", "adversary-nominal-20", "adversary", "rap-3-nominal-20", "dr"]
    assert posture_baselines(methods) == ["ppo", "adversary-nominal-20"]
    assert posture_baselines(["rap-3", "adversary"]) == ["adversary"] and posture_baselines(["dr"]) == []


def test_the_posture_table_counts_and_shares_the_upright_seeds():
    from rap.report.tables import posture_table

    seeds = pd.DataFrame({"method": ["ppo"] * 3 + ["dr"] * 2, "seed": [0, 1, 2, 0, 1],
                          "upright": [True, False, False, True, True],
                          "return": [4000.0, 1000.0, 2000.0, 3000.0, 3500.0]})
    table = posture_table("halfcheetah", ["ppo", "dr"], seeds).set_index("method")
    assert table.loc["ppo", ["seeds", "upright"]].tolist() == [3, 1] and table.loc["ppo", "share"] == 1 / 3
    assert table.loc["ppo", "upright_return"] == 4000.0 and table.loc["ppo", "other_return"] == 1500.0
    assert table.loc["dr", "share"] == 1.0 and np.isnan(table.loc["dr", "other_return"])
    assert (table.loc["ppo", "share_low"], table.loc["ppo", "share_high"]) == pytest.approx(wilson_interval(1, 3))
