"""The evaluation layer (issue 4): suite settings, adversaries applied for real, result schemas, ONNX policies,
seeding, the swap matrix, and agreement with Gymnasium's own Hopper-v5."""

import dataclasses
import json
import time

import gymnasium as gym
import numpy as np
import onnx
import pandas as pd
import pytest
from onnx import TensorProto, helper

from rap.envs import DynamicsSetting, apply_dynamics, get_robot
from rap.envs.robots import nominal_model
from rap.eval import (
    RESULT_COLUMNS,
    OnnxPolicy,
    Suite,
    SuiteCase,
    SuiteOptions,
    load_run,
    plan_suite,
    run_plan,
    run_suite,
    suites_for,
    swap_matrix,
    target_from_onnx,
    write_suite_result,
    write_swap_result,
)
from eval_helpers import export_policy, gymnasium_returns, make_run_dir, standard_error


def resolved(case, robot):
    return case.setting.resolve(robot)


def lone_target(tmp_path, **kwargs):
    return target_from_onnx(export_policy(tmp_path / "policy.onnx", **kwargs), "hopper")


# ------------------------------------------------------------------------------------------- suite settings
def test_nominal_suite_is_the_unchanged_robot(tmp_path):
    plan = plan_suite(lone_target(tmp_path), "nominal")
    assert len(plan.cases) == 1 and plan.options.episodes == 20
    friction, mass = resolved(plan.cases[0], "hopper")
    assert (friction == 1).all() and (mass == 1).all() and plan.cases[0].adversary is None


def test_grid_suite_is_the_11_by_11_mass_friction_grid(tmp_path):
    plan = plan_suite(lone_target(tmp_path), "grid")
    assert len(plan.cases) == 121 and plan.options.episodes == 20
    values = np.linspace(0.7, 1.3, 11)  # REFERENCE 3, Hopper
    torso = get_robot("hopper").load_model().body("torso").id
    for index, case in enumerate(plan.cases):
        friction, mass = resolved(case, "hopper")
        mass_value, friction_value = values[index // 11], values[index % 11]  # mass-major
        np.testing.assert_allclose(friction, friction_value)  # every geom, floor (geom 0) included
        expected_mass = np.ones_like(mass)
        expected_mass[torso] = mass_value
        np.testing.assert_allclose(mass, expected_mass)
        assert case.adversary is None


@pytest.mark.parametrize("range_name,expected", [(None, (0.1, 0.9)), ("bad", (0.1, 0.9)), ("good", (0.5, 1.5))])
def test_halfcheetah_grid_and_holdouts_follow_the_chosen_friction_range(tmp_path, range_name, expected):
    policy = export_policy(tmp_path / "cheetah.onnx", obs_dim=17, action_dim=6)
    target = target_from_onnx(policy, "halfcheetah")
    assert target.observe_previous_action is False
    options = SuiteOptions(friction_range=range_name)
    grid = plan_suite(target, "grid", options).cases
    frictions = sorted({round(case.setting.friction_scale, 6) for case in grid})
    np.testing.assert_allclose(frictions, np.linspace(*expected, 11))
    np.testing.assert_allclose(sorted({case.setting.mass_scale for case in grid}), np.linspace(0.5, 1.5, 11))
    holdout = plan_suite(target, "holdout", options).cases
    friction_e, _ = resolved(holdout[4], "halfcheetah")  # test E: torso, bshin, ffoot (REFERENCE 3, by index)
    high = np.zeros(9, dtype=bool)
    high[[1, 4, 8]] = True
    np.testing.assert_allclose(friction_e[high], expected[1])
    np.testing.assert_allclose(friction_e[~high], expected[0])


def test_holdout_suite_is_tests_a_to_h_by_geom_index(tmp_path):
    cases = plan_suite(lone_target(tmp_path), "holdout").cases
    table = {"A": (1, 3), "B": (0, 2), "C": (3, 4), "D": (0, 1, 2), "E": (1, 4), "F": (0, 3, 2), "G": (4, 0),
             "H": (2, 3)}  # REFERENCE 3, Hopper: max 1.3 on the listed geoms, 0.7 elsewhere, floor included
    assert [case.setting.name for case in cases] == list(table)
    for case, geoms in zip(cases, table.values()):
        friction, mass = resolved(case, "hopper")
        expected = np.full(5, 0.7)
        expected[list(geoms)] = 1.3
        np.testing.assert_allclose(friction, expected)
        assert (mass == 1).all()


def test_unknown_friction_range_and_suite_are_refused(tmp_path):
    target = lone_target(tmp_path)
    with pytest.raises(ValueError, match="--friction-range good: hopper has a single friction range"):
        plan_suite(target, "grid", SuiteOptions(friction_range="good"))
    with pytest.raises(ValueError, match="unknown suite 'gird'; choose one of nominal, grid, holdout"):
        plan_suite(target, "gird")
    with pytest.raises(ValueError, match="positive integer"):
        plan_suite(target, "nominal", SuiteOptions(episodes=0))


# -------------------------------------------------------------------------------------------- adversaries
def test_adversaries_suite_applies_each_trained_adversary(tmp_path):
    # a still agent (action 0); adversary 0 does nothing, 1 pushes every joint by +eps, 2 by -eps
    run = make_run_dir(tmp_path, agent_constant=0.0, adversary_constants=(0.0, 0.25, -0.25))
    target = load_run(run)
    assert target.adversary_strength == 0.25 and len(target.adversaries) == 3
    # the mean actions (deterministic): a sampled zero adversary would still push by its exploration noise
    nominal = run_suite(target, "nominal", SuiteOptions(episodes=10, stochastic=False), progress=False).episodes
    attacked = run_suite(target, "adversaries", SuiteOptions(episodes=10, stochastic=False), progress=False)
    per_adversary = attacked.per_case()
    assert per_adversary["adversary"].tolist() == ["0", "1", "2"]
    returns = {k: g["return"].to_numpy() for k, g in attacked.episodes.groupby("adversary")}
    # a zero adversary is no adversary: the same episodes (common initial states), the same returns exactly
    np.testing.assert_array_equal(returns["0"], nominal["return"].to_numpy())
    # strong adversaries really change the outcome, far beyond sampling error: every attacked episode is worse
    # than every unattacked one
    for k in ("1", "2"):
        gap = returns["0"].mean() - returns[k].mean()
        assert gap > 5 * np.hypot(standard_error(returns[k]), standard_error(returns["0"])), (k, gap)
        assert returns[k].max() < returns["0"].min(), k
    assert abs(returns["1"].mean() - returns["2"].mean()) > 10


def test_adversaries_suite_needs_adversaries(tmp_path):
    target = lone_target(tmp_path)
    with pytest.raises(ValueError, match="has no adversaries"):
        plan_suite(target, "adversaries")
    assert [s.name for s in suites_for("all", target)] == ["nominal", "grid", "holdout"]
    with_adversaries = load_run(make_run_dir(tmp_path))
    assert [s.name for s in suites_for("all", with_adversaries)] == ["nominal", "grid", "holdout", "adversaries"]


# ---------------------------------------------------------------------------------------- tables and files
def test_grid_results_csv_json_and_heatmap(tmp_path):
    started = time.perf_counter()
    # an agent at full torque falls within tens of steps: the whole grid runs in a second
    run = make_run_dir(tmp_path, agent_constant=1.0)
    result = run_suite(load_run(run), "grid", SuiteOptions(episodes=2, seed=3, stochastic=False), progress=False)
    paths = write_suite_result(result, tmp_path / "out")
    assert [p.rsplit("/", 1)[-1] for p in map(str, paths)] == ["grid.csv", "grid.json", "grid.png"]

    table = pd.read_csv(tmp_path / "out" / "grid.csv", keep_default_na=False)
    assert table.columns.tolist() == RESULT_COLUMNS
    assert len(table) == 121 * 2 and (table["suite"] == "grid").all() and (table["adversary"] == "").all()
    assert table["episode"].tolist() == [0, 1] * 121
    assert ((table["length"] > 0) & (table["length"] < 1000)).all()
    cell = table[table["setting"] == "m1.30_f0.70"]
    assert cell["mass_scale"].tolist() == [1.3, 1.3] and cell["friction_scale"].tolist() == [0.7, 0.7]

    summary = json.loads((tmp_path / "out" / "grid.json").read_text())
    assert summary["suite"] == "grid" and summary["robot"] == "hopper" and summary["episodes_per_setting"] == 2
    assert summary["friction_range"] == [0.7, 1.3] and summary["stochastic"] is False and summary["seed"] == 3
    assert len(summary["settings"]) == 121
    first = summary["settings"][0]
    assert set(first) == {"setting", "mass_scale", "friction_scale", "adversary", "episodes", "mean", "std",
                          "worst", "p10", "mean_length"}
    returns = table["return"][:2].to_numpy()
    assert first["mean"] == pytest.approx(returns.mean()) and first["worst"] == pytest.approx(returns.min())
    assert first["std"] == pytest.approx(returns.std(ddof=1))
    assert first["p10"] == pytest.approx(np.percentile(returns, 10))
    overall = summary["overall"]
    assert overall["episodes"] == 242 and overall["settings"] == 121
    assert overall["mean"] == pytest.approx(table["return"].mean())
    means = [s["mean"] for s in summary["settings"]]
    assert overall["worst_setting_mean"] == pytest.approx(min(means))
    assert (tmp_path / "out" / "grid.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # what the suite cost: its episodes' env steps and its wall time, at most this test's time so far
    assert summary["timing"]["episode_env_steps"] == table["length"].sum()
    assert 0 < summary["timing"]["wall_seconds"] <= time.perf_counter() - started


def test_a_suites_time_counts_its_planning_and_a_result_made_by_hand_records_none(tmp_path, monkeypatch):
    target = lone_target(tmp_path, constant=1.0)
    plan = plan_suite(target, "nominal", SuiteOptions(episodes=1, stochastic=False))
    assert plan.planning_seconds > 0
    slow = dataclasses.replace(plan, planning_seconds=1000.0)  # the attack suite's attackers train while planning
    assert run_plan(slow, progress=False).wall_seconds > 1000.0
    by_hand = dataclasses.replace(run_plan(plan, progress=False), wall_seconds=None)
    write_suite_result(by_hand, tmp_path / "out")
    assert "timing" not in json.loads((tmp_path / "out" / "nominal.json").read_text())


def test_holdout_rows_have_no_single_friction_scale(tmp_path):
    result = run_suite(lone_target(tmp_path, constant=1.0), "holdout", SuiteOptions(episodes=1), progress=False)
    assert result.episodes["friction_scale"].isna().all()
    write_suite_result(result, tmp_path / "out")
    summary = json.loads((tmp_path / "out" / "holdout.json").read_text())
    assert [s["friction_scale"] for s in summary["settings"]] == [None] * 8
    assert not (tmp_path / "out" / "holdout.png").exists()


# ------------------------------------------------------------------------------------- seeding, sampling
def test_seed_repeats_results_and_reset_noise_separates_episodes(tmp_path):
    target = lone_target(tmp_path, seed=1, gain=0.3)
    run = lambda seed, **kw: run_suite(target, "nominal", SuiteOptions(episodes=6, seed=seed, **kw),
                                       progress=False).episodes["return"].to_numpy()
    first, again, other = run(0, stochastic=False), run(0, stochastic=False), run(1, stochastic=False)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    assert len(np.unique(first)) == 6  # episodes of one setting differ by their reset noise
    sampled, sampled_again = run(0), run(0, stochastic=True)  # sampled actions are the default
    np.testing.assert_array_equal(sampled, sampled_again)
    assert not np.array_equal(sampled, first)


def action_only_onnx(path, obs_dim=14, action_dim=3):
    """A valid policy with only the `action` output (no mean, no log_std): action = 0 * obs[:, :A]."""
    weights = helper.make_tensor("w", TensorProto.FLOAT, [obs_dim, action_dim], [0.0] * (obs_dim * action_dim))
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["obs", "w"], ["action"])], "action_only",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", obs_dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", action_dim])], [weights])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return str(path)


def test_policy_with_only_an_action_output(tmp_path):
    target = target_from_onnx(action_only_onnx(tmp_path / "plain.onnx"), "hopper")
    assert target.observe_previous_action is True and not target.agent.can_sample
    result = run_suite(target, "nominal", SuiteOptions(episodes=2, stochastic=False), progress=False)
    assert len(result.episodes) == 2
    with pytest.raises(ValueError, match="no 'mean' and 'log_std' outputs to sample actions from .* give "
                                         "--deterministic"):
        plan_suite(target, "nominal", SuiteOptions())  # sampled actions, the default


# ----------------------------------------------------------------------------------------- ONNX contract
@pytest.mark.parametrize("obs_dim,observes_previous_action", [(11, False), (14, True)])
def test_observation_layout_is_read_from_the_policy_input_size(tmp_path, obs_dim, observes_previous_action):
    target = target_from_onnx(export_policy(tmp_path / "p.onnx", obs_dim=obs_dim), "hopper")
    assert target.observe_previous_action is observes_previous_action
    result = run_suite(target, "nominal", SuiteOptions(episodes=2), progress=False)
    assert (result.episodes["length"] > 0).all()


def test_policy_that_does_not_fit_the_robot_names_both_sizes(tmp_path):
    with pytest.raises(ValueError, match=r"size 13, but hopper gives 11 .* or 14 \(with the previous action\)"):
        target_from_onnx(export_policy(tmp_path / "p.onnx", obs_dim=13), "hopper")
    with pytest.raises(ValueError, match="outputs 2 actions, but hopper takes 3"):
        target_from_onnx(export_policy(tmp_path / "q.onnx", action_dim=2), "hopper")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        OnnxPolicy(str(tmp_path / "missing.onnx"))


def test_run_dir_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="run directory .* does not exist"):
        load_run(str(tmp_path / "nope"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="has no policy.json"):
        load_run(str(tmp_path / "empty"))
    run = make_run_dir(tmp_path)
    meta = json.loads((tmp_path / "run" / "policy.json").read_text())
    (tmp_path / "run" / "policy.json").write_text(json.dumps({**meta, "observe_previous_action": False}))
    with pytest.raises(ValueError, match="observe_previous_action=False, but the agent's input size 14"):
        load_run(run)


# --------------------------------------------------------------------------------------------- extensions
def test_an_extra_suite_plugs_into_run_suite(tmp_path):
    """What the `attack` suite will do: bring its own adversary (here a constant one) in its cases."""
    adversary = OnnxPolicy(export_policy(tmp_path / "fresh.onnx", constant=-1.0, action_bound=0.25), name="fresh")
    suite = Suite("attack_demo", "a fresh adversary", lambda target, options: [
        SuiteCase(DynamicsSetting()), SuiteCase(DynamicsSetting(), adversary, "fresh")], default_episodes=3)
    result = run_suite(lone_target(tmp_path, constant=0.0), suite, SuiteOptions(stochastic=False), progress=False)
    cases = result.per_case()
    assert cases["adversary"].tolist() == ["", "fresh"] and cases["episodes"].tolist() == [3, 3]
    assert cases["mean"][1] < cases["mean"][0] - 50


# ------------------------------------------------------------------------------------------------- swap
def test_swap_matrix_rows_agents_columns_adversaries(tmp_path):
    runs = [make_run_dir(tmp_path, "seed_b", agent_constant=0.0, adversary_constants=(-0.25,)),
            make_run_dir(tmp_path, "seed_a", agent_seed=1, agent_gain=0.3, adversary_constants=(0.25, 0.0))]
    result = swap_matrix(runs, episodes=4, seed=2, progress=False)
    assert result.matrix.index.tolist() == ["seed_a", "seed_b"] == result.matrix.columns.tolist()
    assert len(result.long) == 2 * 3 * 4  # agents x all adversaries x episodes
    # the diagonal is each run against its own adversaries: the same numbers as its adversaries suite
    for run, label in zip(runs, ["seed_b", "seed_a"]):
        own = run_suite(load_run(run), "adversaries", SuiteOptions(episodes=4, seed=2), progress=False)
        assert result.matrix.loc[label, label] == pytest.approx(own.episodes["return"].mean(), rel=1e-12)
    # a cell averages over the column run's adversaries, each in turn
    cell = result.long.query("agent_run == 'seed_b' and adversary_run == 'seed_a'")
    assert sorted(cell["adversary"].unique()) == [0, 1]
    assert result.matrix.loc["seed_b", "seed_a"] == pytest.approx(cell["return"].mean())

    paths = write_swap_result(result, tmp_path / "swap")
    header = (tmp_path / "swap" / "swap.csv").read_text().splitlines()[0]
    assert header == "agent_run \\ adversary_run,seed_a,seed_b"
    matrix = pd.read_csv(tmp_path / "swap" / "swap.csv", index_col=0)
    np.testing.assert_allclose(matrix.to_numpy(), result.matrix.to_numpy())
    long = pd.read_csv(tmp_path / "swap" / "swap_long.csv")
    assert long.columns.tolist() == ["agent_run", "adversary_run", "adversary", "episode", "return", "length"]
    assert "rows = agent run, columns = adversary run" in (tmp_path / "swap" / "README.md").read_text()
    assert len(paths) == 4


def test_swap_refuses_runs_without_adversaries_or_of_different_robots(tmp_path):
    with pytest.raises(ValueError, match="has no adversaries"):
        swap_matrix([make_run_dir(tmp_path, "a"), make_run_dir(tmp_path, "b", adversary_constants=())],
                    progress=False)
    cheetah = make_run_dir(tmp_path, "c", robot="halfcheetah", adversary_constants=(0.1,))
    with pytest.raises(ValueError, match="differ in"):
        swap_matrix([make_run_dir(tmp_path, "a"), cheetah], progress=False)


# ------------------------------------------------------------------------------ agreement with Gymnasium
def test_returns_agree_with_gymnasium_hopper_under_the_same_dynamics(tmp_path):
    """The same exported policy, 40 episodes in rap's batched evaluation and 40 in Gymnasium's own Hopper-v5
    with the dynamics applied to its model; the reset noise differs, so the means agree within sampling error."""
    path = export_policy(tmp_path / "policy.onnx", seed=1, gain=0.3)
    setting = DynamicsSetting.scaled(friction=1.3, torso_mass=0.7)
    episodes = 40

    def suite_of(dynamics):
        return Suite("check", "one setting", lambda target, options: [SuiteCase(dynamics)])

    target = target_from_onnx(path, "hopper")
    # the mean action, which gymnasium_returns takes too
    options = SuiteOptions(episodes=episodes, stochastic=False)
    changed = run_suite(target, suite_of(setting), options, progress=False)
    nominal = run_suite(target, suite_of(DynamicsSetting()), options, progress=False)
    rap_returns, rap_nominal = changed.episodes["return"].to_numpy(), nominal.episodes["return"].to_numpy()

    env = gym.make("Hopper-v5")
    friction, mass = setting.resolve("hopper")
    apply_dynamics(env.unwrapped.model, nominal_model("hopper"), friction, mass)
    gym_returns = gymnasium_returns(OnnxPolicy(path), env, episodes, first_seed=10_000)
    env.close()

    tolerance = 3 * np.hypot(standard_error(rap_returns), standard_error(gym_returns))
    assert abs(rap_returns.mean() - np.mean(gym_returns)) < tolerance
    # and the comparison can see the dynamics change: nominal returns are far from these
    assert abs(rap_nominal.mean() - rap_returns.mean()) > 3 * tolerance


def test_attack_suite_exploits_a_fragile_policy(tmp_path):
    """A constant zero-action Hopper balances for a while by itself; a fresh adversary of strength 0.25
    trained against it for a few iterations topples it at once (the exploitability of hypothesis H1)."""
    from rap.eval import SuiteOptions, run_suite, target_from_onnx

    target = target_from_onnx(export_policy(tmp_path / "zero.onnx", constant=0.0), "hopper")
    result = run_suite(target, "attack", SuiteOptions(episodes=5, attack_steps=3 * 2048, attack_seeds=1,
                                                      stochastic=False), progress=False)
    cases = result.per_case()
    nominal = cases.loc[cases["adversary"] == "", "mean"].item()
    attacked = cases.loc[cases["adversary"] == "attack_seed0", "mean"].item()
    assert set(result.episodes["suite"]) == {"attack"}
    assert attacked < 0.5 * nominal, (nominal, attacked)
