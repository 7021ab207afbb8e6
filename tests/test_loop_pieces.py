"""Small pieces of `rap.train.loop` by hand: `member_returns` (the agent's mean return against each member over
an iteration's ended episodes), `training_health` over a rollout with episodes of no member, `explained_variance`
at a unit variance and of no samples, and the trainer's refusal of a frozen agent with nothing to attack it."""

import math
import types
import warnings

import numpy as np
import pytest

from rap.train.config import make_config
from rap.train.loop import Trainer, explained_variance, member_returns, training_health
from rap.util.errors import UserError


def test_each_members_mean_over_its_own_episodes_and_nan_where_it_ran_none():
    returns = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    members = np.array([0, 2, 0, 3, 2])  # member 3 of 3: an episode without an adversary, nobody's
    row = member_returns(returns, members, num_members=3)
    assert list(row) == ["adversary_0_return", "adversary_1_return", "adversary_2_return"]
    assert row["adversary_0_return"] == 20.0 and row["adversary_2_return"] == 35.0
    assert math.isnan(row["adversary_1_return"])


def test_a_member_that_ran_every_ended_episode_gets_their_mean():
    row = member_returns(np.array([10.0, 30.0]), np.array([1, 1]), num_members=2)
    assert row["adversary_1_return"] == 20.0 and math.isnan(row["adversary_0_return"])


def test_health_leaves_out_the_samples_of_episodes_without_an_adversary():
    # 2 members; samples of member 2 are episodes alone, whose log-std (and values) must not count
    members = np.array([[0, 2], [1, 2], [0, 1]])  # [T, E]
    log_std = np.log(np.array([[[0.1, 0.3], [9.0, 9.0]], [[0.2, 0.2], [7.0, 7.0]], [[0.4, 0.6], [0.3, 0.1]]]))
    rollout = types.SimpleNamespace(member_index=members, log_std=log_std)  # [T, E], [T, E, A]
    values = np.array([1.0, 50.0, 2.0, -40.0, 4.0, 3.0])  # flat [N], row-major over [T, E]
    returns = np.array([2.0, 0.0, 2.0, 0.0, 3.0, 5.0])
    batch = types.SimpleNamespace(values=values, returns=returns)
    row = training_health("adversary", rollout, batch, num_members=2, per_member=True)
    acted = [0, 2, 4, 5]
    per_sample = np.array([0.2, 0.2, 0.5, 0.2])  # mean over the two dimensions, samples of members 0, 1, 0, 1
    assert row["adversary_std"] == pytest.approx(per_sample.mean(), rel=1e-12)
    assert row["adversary_0_std"] == pytest.approx(0.35, rel=1e-12)
    assert row["adversary_1_std"] == pytest.approx(0.2, rel=1e-12)
    residual = returns[acted] - values[acted]
    assert row["adversary_explained_variance"] == pytest.approx(1 - residual.var() / returns[acted].var(), rel=1e-12)


def test_explained_variance_of_returns_of_unit_variance():
    returns = np.array([-1.0, 1.0])  # variance exactly 1
    assert explained_variance(np.zeros(2), returns) == 0.0  # a constant prediction explains nothing
    assert explained_variance(np.array([-0.5, 0.5]), returns) == 0.75


def test_explained_variance_of_no_samples_is_nan_without_a_warning():
    # an iteration whose adversaries acted on no sample (every episode alone) logs NaN, quietly
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(explained_variance(np.zeros(0), np.zeros(0)))


def test_no_ended_episode_gives_nan_for_every_member():
    row = member_returns(np.zeros(0), np.zeros(0, np.int32), num_members=2)
    assert len(row) == 2 and all(math.isnan(value) for value in row.values())


def test_a_frozen_agent_without_adversaries_is_refused_in_one_line():
    with pytest.raises(UserError, match=r"^a frozen agent is attacked by adversaries: give num_adversaries >= 1$"):
        Trainer(make_config("hopper", num_adversaries=0, total_steps=2048), frozen_agent=lambda obs: obs[:, :3] * 0)
    # one adversary is enough (a frozen agent with one is accepted: tests/test_loop_bookkeeping.py)
