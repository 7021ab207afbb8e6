"""`rap.train.loop.member_returns`: the agent's mean return against each member over an iteration's ended
episodes, by hand."""

import math

import numpy as np

from rap.train.loop import member_returns


def test_each_members_mean_over_its_own_episodes_and_nan_where_it_ran_none():
    returns = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    members = np.array([0, 2, 0, 3, 2])  # member 3 of 3: an episode without an adversary, nobody's
    row = member_returns(returns, members, num_members=3)
    assert list(row) == ["adversary_0_return", "adversary_1_return", "adversary_2_return"]
    assert row["adversary_0_return"] == 20.0 and row["adversary_2_return"] == 35.0
    assert math.isnan(row["adversary_1_return"])


def test_no_ended_episode_gives_nan_for_every_member():
    row = member_returns(np.zeros(0), np.zeros(0, np.int32), num_members=2)
    assert len(row) == 2 and all(math.isnan(value) for value in row.values())
