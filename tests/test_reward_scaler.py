"""`rap.train.loop.RewardScaler` against the quantity it stands for, computed by brute force.

The scaler divides each reward by the std of every discounted return seen so far (CleanRL/SB3
`NormalizeReward`, REFERENCE 2's `fast` preset): the return restarts after an episode's last step, the
statistics are those of all returns of all envs up to and including this rollout, pooled. Here the returns
are built one env and one step at a time, and their variance taken with `np.var` of all of them at once,
so neither the recursion nor the parallel-variance merge of the scaler is reused.
"""

import numpy as np
import pytest

from rap.train.loop import RewardScaler


def brute_force_scales(rollouts: list[tuple[np.ndarray, np.ndarray]], gamma: float) -> list[np.ndarray]:
    """For each rollout (rewards, dones ``[T, E]``), the rewards divided by sqrt(var(all returns so far) + 1e-8)."""
    num_envs = rollouts[0][0].shape[1]
    running = [0.0] * num_envs
    seen: list[float] = []
    out = []
    for rewards, dones in rollouts:
        for t in range(rewards.shape[0]):
            for env in range(num_envs):
                running[env] = running[env] * gamma + rewards[t, env]
                seen.append(running[env])
                if dones[t, env]:
                    running[env] = 0.0
        out.append(rewards / np.sqrt(np.var(np.array(seen)) + 1e-8))
    return out


def random_rollouts(rng, count: int, steps: int, envs: int, done_rate: float):
    return [(rng.normal(1.0, 2.0, size=(steps, envs)), rng.random((steps, envs)) < done_rate) for _ in range(count)]


@pytest.mark.parametrize("gamma", [0.99, 0.5])
def test_scaled_rewards_equal_the_rewards_over_the_std_of_every_discounted_return_so_far(gamma):
    rng = np.random.default_rng(3)
    rollouts = random_rollouts(rng, count=4, steps=7, envs=3, done_rate=0.2)
    scaler = RewardScaler(num_envs=3, gamma=gamma)
    for got, expected in zip([scaler.scale(r, d) for r, d in rollouts], brute_force_scales(rollouts, gamma),
                             strict=True):
        np.testing.assert_allclose(got, expected, rtol=1e-10)
    assert scaler.count == 4 * 7 * 3


def test_a_worked_example_of_two_steps():
    # one env, gamma 0.5, rewards 2 then 4, no episode end: returns 2 and 0.5 * 2 + 4 = 5, var 2.25, std 1.5
    scaler = RewardScaler(num_envs=1, gamma=0.5)
    scaled = scaler.scale(np.array([[2.0], [4.0]]), np.zeros((2, 1), bool))
    np.testing.assert_allclose(scaled, [[2.0 / np.sqrt(2.25 + 1e-8)], [4.0 / np.sqrt(2.25 + 1e-8)]], rtol=1e-12)
    assert (scaler.count, scaler.mean, scaler.m2) == (2, 3.5, 4.5)
    np.testing.assert_allclose(scaler.discounted, [5.0])


def test_an_episode_end_restarts_the_return_after_its_last_step():
    # the done step's own return still counts the episode's past; the step after it starts from zero
    scaler = RewardScaler(num_envs=1, gamma=0.5)
    scaler.scale(np.array([[2.0], [4.0], [6.0]]), np.array([[False], [True], [False]]))
    # returns 2, 5, 6 (not 0.5 * 5 + 6 = 8.5)
    assert scaler.mean == pytest.approx(13 / 3)
    assert scaler.m2 / scaler.count == pytest.approx(np.var([2.0, 5.0, 6.0]))
    np.testing.assert_allclose(scaler.discounted, [6.0])


def test_envs_keep_their_own_returns():
    scaler = RewardScaler(num_envs=2, gamma=0.5)
    scaler.scale(np.array([[1.0, 10.0], [1.0, 10.0]]), np.array([[True, False], [False, False]]))
    np.testing.assert_allclose(scaler.discounted, [1.0, 15.0])


def test_the_state_round_trip_continues_as_the_original_would():
    rng = np.random.default_rng(0)
    rollouts = random_rollouts(rng, count=3, steps=5, envs=2, done_rate=0.3)
    original, copy = RewardScaler(2, 0.9), RewardScaler(2, 0.9)
    original.scale(*rollouts[0])
    copy.load_state_arrays(original.state_arrays())
    np.testing.assert_array_equal(original.scale(*rollouts[1]), copy.scale(*rollouts[1]))
    state = original.state_arrays()
    state["discounted"][:] = 99.0  # a copy: changing it leaves the scaler alone
    assert not np.any(original.discounted == 99.0)


def test_a_state_for_another_number_of_envs_is_refused():
    with pytest.raises(ValueError, match=r"for \(3,\) envs, expected \(2,\)"):
        RewardScaler(2, 0.9).load_state_arrays(RewardScaler(3, 0.9).state_arrays())
