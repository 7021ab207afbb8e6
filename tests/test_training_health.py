"""Issue "learning that keeps improving with budget": the KL-adaptive learning rate (REFERENCE 12) and the
training-health columns of metrics.csv, each checked against values computed outside the compiled code."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rap.ppo import ADAPTIVE_LR_BOUNDS, adapt_learning_rate, init_ppo_state, ppo_update_with_orders
from rap.train.config import make_config
from rap.train.learner import Learner
from rap.train.loop import Trainer, explained_variance
from rap.util.errors import UserError
from rap.ppo import ppo_update
from rap.train.sampling import AdversarySampler
from test_ppo import (MAIN_HP, MAIN_KL_COEF, SPEC, independence_batch, leaves, make_batch, member_major_orders,
                      member_samples)

ADAPTIVE = {"agent.anneal_lr": False, "agent.lr_target_kl": 0.01, "adversary.anneal_lr": False,
            "adversary.lr_target_kl": 0.01}


# ------------------------------------------------------------------------------------ the rule, by hand
def test_adaptive_learning_rate_by_hand():
    # target 0.01: above 0.02 divide by 1.5, below 0.005 multiply by 1.5, in between keep; NaN keeps
    rates = np.array([3e-4, 3e-4, 3e-4, 3e-4, 3e-4, 1.2e-5, 8e-3])
    kls = np.array([0.03, 0.02, 0.01, 0.005, 0.001, 0.5, 0.0001])
    # 0.02 and 0.005 sit on the thresholds: kept; 1.2e-5 / 1.5 and 8e-3 * 1.5 are clipped to the bounds
    expected = [2e-4, 3e-4, 3e-4, 3e-4, 4.5e-4, 1e-5, 1e-2]
    np.testing.assert_allclose(adapt_learning_rate(rates, kls, 0.01), expected, rtol=1e-12)
    np.testing.assert_array_equal(adapt_learning_rate(np.array([3e-4]), np.array([np.nan]), 0.01), [3e-4])
    assert ADAPTIVE_LR_BOUNDS == (1e-5, 1e-2)  # REFERENCE 12: rsl_rl's
    with pytest.raises(ValueError, match="same shape"):
        adapt_learning_rate(np.ones(3), np.ones(2), 0.01)


def test_each_member_steps_at_its_own_rate():
    # a population updated with rates [P] moves member k exactly as a population updated at member k's rate alone
    params, batch = independence_batch((20, 17), 100)
    orders = member_major_orders(np.asarray(batch.member_index), 3, MAIN_HP.epochs, seed=9)
    state = init_ppo_state(params, MAIN_HP)._replace(kl_coef=jnp.asarray(MAIN_KL_COEF))
    rates = np.array([1e-2, 3e-3, 5e-4], np.float32)
    mixed, _ = ppo_update_with_orders(state, batch, orders, jnp.asarray(rates), spec=SPEC, hp=MAIN_HP)
    for member, rate in enumerate(rates):
        alone, _ = ppo_update_with_orders(state, batch, orders, float(rate), spec=SPEC, hp=MAIN_HP)
        for got, want in zip(leaves(mixed), leaves(alone)):
            np.testing.assert_array_equal(got[member], want[member])
    # and the rates matter: member 0 at another rate moves elsewhere
    slower, _ = ppo_update_with_orders(state, batch, orders, jnp.asarray(rates[::-1].copy()), spec=SPEC, hp=MAIN_HP)
    assert not np.array_equal(leaves(slower.params)[0][0], leaves(mixed.params)[0][0])


def test_the_learner_adapts_each_members_rate_from_its_update_kl():
    config = make_config("hopper", num_adversaries=3, settings={**ADAPTIVE, "adversary.hidden_sizes": (8, 8)})
    learner = Learner(3, SPEC.obs_dim, SPEC.act_dim, config.adversary, seed=0)
    assert learner.spec == SPEC
    learner.learning_rate = np.array([3e-4, 1e-3, 2e-5])
    learner.set_learning_rate(0.5)  # adaptive: the annealing fraction does not touch the rates
    np.testing.assert_array_equal(learner.learning_rate, [3e-4, 1e-3, 2e-5])
    params, batch = independence_batch((20, 17), 100)  # samples drawn from these weights
    learner.state = init_ppo_state(params, learner.hyperparams)
    diagnostics = learner.update(batch)
    np.testing.assert_allclose(learner.learning_rate,
                               adapt_learning_rate([3e-4, 1e-3, 2e-5], diagnostics["kl"], 0.01), rtol=1e-12)
    assert not np.array_equal(learner.learning_rate, [3e-4, 1e-3, 2e-5])
    state = learner.state_arrays()
    np.testing.assert_array_equal(state["learning_rate"], learner.learning_rate)  # checkpointed


@pytest.mark.parametrize("settings, message", [
    ({"agent.anneal_lr": True}, "lr_target_kl (the KL-adaptive rate) and anneal_lr are two schedules"),
    ({"agent.anneal_lr": False, "agent.lr_target_kl": 0.0}, "agent.lr_target_kl must be > 0 or none"),
    ({"adversary.anneal_lr": False, "adversary.lr_target_kl": -1.0}, "adversary.lr_target_kl must be > 0"),
])
def test_bad_adaptive_rates_are_refused(settings, message):
    with pytest.raises(UserError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make_config("hopper", num_adversaries=2, settings=settings)


# ------------------------------------------------------------------------------------------ diagnostics
def test_explained_variance_by_hand():
    returns = np.array([1.0, 2.0, 3.0, 4.0])
    assert explained_variance(returns, returns) == 1.0
    assert explained_variance(np.full(4, 2.5), returns) == 0.0  # a constant at the mean explains nothing
    # residuals [1, -1, 1, -1]: variance 1 against the returns' 1.25
    assert explained_variance(returns - np.array([1.0, -1.0, 1.0, -1.0]), returns) == pytest.approx(1 - 1 / 1.25)
    assert np.isnan(explained_variance(np.zeros(3), np.ones(3)))


def test_health_columns_equal_values_computed_outside_the_compiled_code():
    config = make_config("hopper", num_adversaries=2, num_envs=6, rollout_len=80, physics_threads=1,
                         max_episode_steps=30, settings=ADAPTIVE)
    trainer = Trainer(config)
    trainer.iterate()  # so that the std and the filters are not the initial ones
    seen = {"batches": [], "ended": []}
    step, advantages = trainer.sim.step, trainer._advantages

    def recording_step(agent_action, adversary_action):
        members = trainer.adversary_of_env.copy()  # who ran each env's episode, before the loop redraws it
        result = step(agent_action, adversary_action)
        seen["ended"].append((members[result.done], result.episode_return[result.done]))
        return result

    def recording_advantages(*args):
        batch = advantages(*args)
        seen["batches"].append(batch)
        return batch

    trainer.sim.step, trainer._advantages = recording_step, recording_advantages
    # the policies' stds as the parameters give them (state-independent log-std, plus the agent's floor:
    # std + min_std), before the update
    assert config.agent.min_std == 0.1 and config.adversary.min_std == 0.0
    agent_std = float((np.exp(np.asarray(trainer.agent.state.params["policy"]["log_std"][0])) + 0.1).mean())
    member_std = np.exp(np.asarray(trainer.adversaries.state.params["policy"]["log_std"])).mean(axis=1)
    rates, agent_rate = trainer.adversaries.learning_rate.copy(), float(trainer.agent.learning_rate[0])
    row = trainer.iterate()
    trainer.close()

    assert row["agent_std"] == pytest.approx(agent_std, rel=1e-6)
    for member in range(2):
        assert row[f"adversary_{member}_std"] == pytest.approx(member_std[member], rel=1e-6)
    for name, batch, members in zip(("agent", "adversary"), seen["batches"], (1, 2)):
        # the samples some member produced: not the adversaries' rows of episodes without one (nominal_share)
        acted = np.asarray(batch.member_index) < members
        assert acted.all() == (name == "agent"), "the preset's share of episodes ran without an adversary"
        values, returns = np.asarray(batch.values, np.float64)[acted], np.asarray(batch.returns, np.float64)[acted]
        by_hand = 1.0 - np.mean((returns - values - np.mean(returns - values)) ** 2) / np.var(returns)
        assert row[f"{name}_explained_variance"] == pytest.approx(by_hand, rel=1e-9)
    members = np.concatenate([m for m, _ in seen["ended"]])
    returns = np.concatenate([r for _, r in seen["ended"]])
    assert set(members.tolist()) == {0, 1, 2}, "both members, and no member (2), ended episodes (30-step limit)"
    for member in range(2):
        assert row[f"adversary_{member}_return"] == pytest.approx(returns[members == member].mean(), rel=1e-12)
    # the rates this update used (the KL-adapted ones the last update left), not those it leaves
    assert row["adversary_learning_rate"] == pytest.approx(rates.mean()) and row["learning_rate"] == agent_rate


def test_a_run_whose_agent_std_is_below_the_warning_level_says_so_once(tmp_path):
    from click.testing import CliRunner

    from rap.cli.main import cli
    from rap.train.run import LOW_STD_WARNING

    def train(out, *settings):
        args = ["train", "--env", "hopper", "--total-steps", 192, "--out", out, "--quiet", "--set", "num_envs=4",
                "--set", "rollout_len=16", "--set", "physics_threads=1", *settings]
        result = CliRunner().invoke(cli, [str(a) for a in args])
        assert result.exit_code == 0, (result.output, result.exception)
        return [line for line in result.stderr.splitlines() if line.startswith("rap: warning")]

    # exp(-3.5) = 0.030 per dimension from the start: below the level at every one of the 3 iterations
    assert np.exp(-3.5) < LOW_STD_WARNING
    lines = train(tmp_path / "narrow", "--set", "agent.initial_log_std=-3.5", "--set", "agent.min_std=0")
    assert len(lines) == 1 and "policy std is 0.030 at iteration 1" in lines[0], lines
    assert train(tmp_path / "wide") == []  # the default's std of 1
    # the fast preset's floor (std + 0.1) keeps the same narrow policy above the level: no warning
    assert train(tmp_path / "floored", "--set", "agent.initial_log_std=-3.5") == []


def test_a_run_resumed_by_a_rap_that_logs_new_columns_keeps_metrics_csv_aligned(tmp_path):
    import csv
    import json

    from rap.train.run import CHECKPOINT, load_checkpoint, read_metrics, resume_run, start_run

    run = start_run(make_config("hopper", total_steps=128, num_envs=4, rollout_len=16, physics_threads=1,
                                checkpoint_every=2), tmp_path / "run", progress=False)
    # the checkpoint as an older rap wrote it: its metrics rows without the health columns
    state = load_checkpoint(run)
    meta = state.pop("meta")
    meta["metrics"] = [{k: v for k, v in row.items() if k not in ("agent_std", "agent_explained_variance")}
                       for row in meta["metrics"]]
    np.savez_compressed(run / CHECKPOINT, **state, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8))
    resume_run(run, progress=False, total_steps=256)
    with open(run / "metrics.csv", newline="") as handle:
        lines = list(csv.reader(handle))
    assert lines[0].count("agent_std") == 1 and {len(line) for line in lines} == {len(lines[0])}
    rows = read_metrics(run)
    assert [row["iteration"] for row in rows] == [1.0, 2.0, 3.0, 4.0]
    assert np.isnan(rows[1]["agent_std"]) and np.isfinite(rows[2]["agent_std"])  # old rows empty, new ones logged
    assert rows[3]["agent_std"] == pytest.approx(np.exp(0.0), abs=0.1)


# ------------------------------------------------------------------------- episodes without an adversary
def test_samples_of_no_member_change_no_members_update():
    # a batch with samples of index P (episodes without an adversary) updates every member exactly as the batch
    # without them: their count, loss and statistics leave them out
    params, batch = independence_batch((20, 17), 100)
    alone = member_samples(params, 2, 25, seed=5)
    alone["member_index"][:] = 3  # = P: no member
    parts = [{name: np.asarray(getattr(batch, name)) for name in batch._fields}, alone]
    with_none = make_batch(parts, interleave_seed=11)
    state = init_ppo_state(params, MAIN_HP)._replace(kl_coef=jnp.asarray(MAIN_KL_COEF))
    want, want_diagnostics = ppo_update(state, batch, jax.random.PRNGKey(7), 1e-2, spec=SPEC, hp=MAIN_HP)
    got, got_diagnostics = ppo_update(state, with_none, jax.random.PRNGKey(7), 1e-2, spec=SPEC, hp=MAIN_HP)
    for got_leaf, want_leaf in zip(leaves(got), leaves(want)):
        np.testing.assert_array_equal(got_leaf, want_leaf)
    for name in want_diagnostics:
        np.testing.assert_array_equal(got_diagnostics[name], want_diagnostics[name])


def test_the_sampler_leaves_the_nominal_share_of_episodes_without_an_adversary():
    rng = np.random.default_rng(0)
    members = AdversarySampler(3, nominal_share=0.25).draw(rng, 20_000)
    alone = members == 3
    assert abs(alone.mean() - 0.25) < 0.01  # binomial std 0.003
    assert set(np.unique(members[~alone])) == {0, 1, 2}
    # without the share the draws are those of before (the paper preset's runs repeat)
    np.testing.assert_array_equal(AdversarySampler(3).draw(np.random.default_rng(0), 100),
                                  np.random.default_rng(0).integers(3, size=100))


def test_an_episode_without_an_adversary_meets_the_agents_action_alone_and_is_logged():
    config = make_config("hopper", num_adversaries=2, num_envs=8, rollout_len=60, physics_threads=1,
                         max_episode_steps=20, nominal_share=0.5)
    trainer = Trainer(config)
    seen = []
    step = trainer.sim.step

    def recording_step(agent_action, adversary_action):
        seen.append((trainer.adversary_of_env.copy(), agent_action.copy(), adversary_action.copy()))
        return step(agent_action, adversary_action)

    trainer.sim.step = recording_step
    rows = [trainer.iterate() for _ in range(2)]
    trainer.close()
    members = np.stack([m for m, _, _ in seen])
    adversary_actions = np.stack([b for _, _, b in seen])
    assert (members == 2).any() and (members < 2).any()
    np.testing.assert_array_equal(adversary_actions[members == 2], 0.0)  # no push in those episodes
    assert np.abs(adversary_actions[members < 2]).max() > 0.0
    assert all(np.isfinite(row["nominal_return"]) for row in rows)
    assert all(np.isfinite(row[f"adversary_{k}_std"]) and np.isfinite(row["adversary_explained_variance"])
               for row in rows for k in range(2))


@pytest.mark.parametrize("settings, message", [
    ({"nominal_share": 1.0}, "nominal_share is the share of episodes without an adversary, in [0, 1)"),
    ({"nominal_share": -0.1}, "nominal_share is the share of episodes without an adversary"),
])
def test_bad_nominal_shares_are_refused(settings, message):
    with pytest.raises(UserError, match=re.escape(message)):
        make_config("hopper", num_adversaries=2, settings=settings)
    with pytest.raises(UserError, match="give --num-adversaries >= 1"):
        make_config("hopper", settings={"nominal_share": 0.2})


def test_a_share_of_episodes_without_an_adversary_is_a_study_method_of_its_own():
    from rap.experiments.spec import parse_method
    from rap.report.data import method_label
    from rap.util.names import method_sort_key

    method = parse_method("rap-3-nominal-20")
    assert (method.num_adversaries, method.schedule, method.dir_name) == (3, {"nominal_share": 0.2}, "rap3nominal20")
    both = parse_method("rap-5-worst-2-nominal-10")
    assert both.schedule == {"sampling": "worst-k", "worst_k": 2, "nominal_share": 0.1}
    # the paper's RAP keeps its name and its uniform draw, with every episode against an adversary, whatever
    # the preset's default share: the fast preset's is 0.2, so that `rap train --num-adversaries 3` is rap-3-nominal-20
    paper_rap = parse_method("rap-3")
    assert paper_rap.schedule == {"nominal_share": 0.0}
    config = make_config("hopper", num_adversaries=3, **method.schedule)
    assert method_label(config.to_dict()) == "rap-3-nominal-20" and method_label(
        make_config("hopper", num_adversaries=3, **paper_rap.schedule).to_dict()) == "rap-3"
    assert method_label(make_config("hopper", num_adversaries=3).to_dict()) == "rap-3-nominal-20"
    assert make_config("hopper", num_adversaries=3, preset="paper").nominal_share == 0.0
    assert sorted(["rap-3-nominal-20", "rap-5", "rap-3", "ppo"], key=method_sort_key) == [
        "ppo", "rap-3", "rap-3-nominal-20", "rap-5"]
    for bad, message in [("ppo-nominal-20", "needs adversaries"), ("rap-3-nominal-0", "1 <= P <= 99"),
                         ("rap-3-nominal-100", "1 <= P <= 99")]:
        with pytest.raises(UserError, match=re.escape(message)):
            parse_method(bad)


def test_train_takes_the_nominal_share_as_an_option(tmp_path):
    import json

    from click.testing import CliRunner

    from rap.cli.main import cli

    args = ["train", "--env", "hopper", "--num-adversaries", "2", "--nominal-share", "0.3", "--total-steps", "64",
            "--set", "num_envs=4", "--set", "rollout_len=16", "--set", "physics_threads=1", "--quiet"]
    result = CliRunner().invoke(cli, args + ["--out", str(tmp_path / "run")])
    assert result.exit_code == 0, (result.output, result.exception)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["nominal_share"] == 0.3
    refused = CliRunner().invoke(cli, [a if a != "0.3" else "1.5" for a in args] + ["--out", str(tmp_path / "bad")])
    assert refused.exit_code == 2 and "nominal_share is the share of episodes without an adversary" in refused.stderr
    assert not (tmp_path / "bad").exists()
