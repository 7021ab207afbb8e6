"""Small pieces of `rap.train.loop` by hand: `member_returns` (the agent's mean return against each member over
an iteration's ended episodes) and the trainer's refusal of a frozen agent with nothing to attack it."""

import math

import numpy as np
import pytest

from rap.train.config import make_config
from rap.train.loop import Trainer, member_returns
from rap.util.errors import UserError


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


def test_a_frozen_agent_without_adversaries_is_refused_in_one_line():
    with pytest.raises(UserError, match=r"^a frozen agent is attacked by adversaries: give num_adversaries >= 1$"):
        Trainer(make_config("hopper", num_adversaries=0, total_steps=2048), frozen_agent=lambda obs: obs[:, :3] * 0)
