"""What `Trainer.iterate` reports, against what the test saw happen: each row's episode count and its timings
(on a clock that moves only where the test says time passes), the agent's and the population's update
diagnostics, the learning rate, the return alone (`nominal_return`), the columns a uniform draw leaves out, an
iteration in which no episode ends, a frozen agent with one adversary, and the reward scaler's running returns
when episodes restart.

These close the gaps the mutation pass over `src/rap/train/loop.py` found (docs/MUTATION.md)."""

import math
import types

import numpy as np
import pytest

import rap.train.loop as loop
from rap.envs.dynamics import FixedDynamics
from rap.train.config import make_config
from rap.train.loop import Trainer

STEP_SECONDS = 0.0123457  # what one physics step costs on the test's clock: not a multiple of a millisecond
AGENT_UPDATE_SECONDS = 0.3141593


class StepClock:
    """A `time.perf_counter` that stands still except where the test advances it."""

    def __init__(self):
        self.now = 1000.0

    def perf_counter(self) -> float:
        return self.now


@pytest.fixture(scope="module")
def observed():
    """Two iterations of RAP-2 with half the episodes alone, everything the loop did recorded on the side; the
    agent's rate annealed over the run (the paper's schedule, not the fast preset's KL-adaptive one), whose
    value at each row the schedule fixes."""
    config = make_config("hopper", num_adversaries=2, num_envs=8, rollout_len=60, physics_threads=1,
                         max_episode_steps=20, nominal_share=0.5,
                         settings={"agent.lr_target_kl": None, "agent.anneal_lr": True})
    trainer = Trainer(config)
    clock = StepClock()
    seen = {"ended": [], "agent_stats": [], "adversary_stats": []}  # per iteration (each update runs once in one)
    step, agent_update, adversary_update = trainer.sim.step, trainer.agent.update, trainer.adversaries.update

    def timed_step(agent_action, adversary_action):
        members = trainer.adversary_of_env.copy()  # who ran each env's episode, before the loop redraws it
        result = step(agent_action, adversary_action)
        clock.now += STEP_SECONDS
        seen["ended"][-1].append((members[result.done], result.episode_return[result.done]))
        return result

    def recorded(update, key, seconds):
        def run(batch):
            stats = update(batch)
            clock.now += seconds
            seen[key].append(stats)
            return stats
        return run

    trainer.sim.step = timed_step
    trainer.agent.update = recorded(agent_update, "agent_stats", AGENT_UPDATE_SECONDS)
    trainer.adversaries.update = recorded(adversary_update, "adversary_stats", 0.0)
    rows = []
    with pytest.MonkeyPatch.context() as patch:  # the loop's clock only, not every module's time.perf_counter
        patch.setattr(loop, "time", types.SimpleNamespace(perf_counter=clock.perf_counter))
        try:
            for _ in range(2):
                seen["ended"].append([])
                rows.append(trainer.iterate())
        finally:
            trainer.close()
    return config, trainer, rows, seen


def ended_of(seen, iteration):
    """The members and returns ``[n]`` of the episodes that ended in an iteration, in the order they ended."""
    pairs = seen["ended"][iteration]
    return np.concatenate([m for m, _ in pairs]), np.concatenate([r for _, r in pairs])


def test_each_row_counts_the_episodes_that_ended_in_its_own_iteration(observed):
    config, trainer, rows, seen = observed
    counts = [len(ended_of(seen, i)[0]) for i in range(2)]
    assert all(count > 0 for count in counts), "20-step episodes end within 60 steps"
    assert [row["episodes"] for row in rows] == counts
    assert trainer.episodes_finished == sum(counts)  # the total a checkpoint carries (rap.train.run)
    assert [row["env_steps"] for row in rows] == [config.samples_per_iteration * i for i in (1, 2)]
    assert [row["iteration"] for row in rows] == [1, 2]


def test_each_rows_timings_in_milliseconds_on_the_tests_clock(observed):
    config, _, rows, _ = observed
    physics = config.rollout_len * STEP_SECONDS  # the clock moves only in the steps and the agent's update
    for number, row in enumerate(rows, start=1):
        assert row["physics_seconds"] == round(physics, 3)
        assert row["rollout_seconds"] == round(physics, 3)
        assert row["update_seconds"] == round(AGENT_UPDATE_SECONDS, 3)
        assert row["wall_seconds"] == round(number * (physics + AGENT_UPDATE_SECONDS), 3)
        assert row["steps_per_second"] == round(config.samples_per_iteration / (physics + AGENT_UPDATE_SECONDS), 1)


def test_the_agents_and_the_populations_diagnostics_are_their_own_updates(observed):
    _, _, rows, seen = observed
    for row, agent, adversaries in zip(rows, seen["agent_stats"], seen["adversary_stats"]):
        for name in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction"):
            assert row[f"agent_{name}"] == float(agent[name][0])
        for name in ("policy_loss", "value_loss", "approx_kl"):
            expected = np.nanmean(np.asarray(adversaries[name], np.float64))
            assert row[f"adversary_{name}"] == pytest.approx(expected, rel=1e-12)
        assert row["agent_policy_loss"] != row["adversary_policy_loss"]
    # the agent's std is one column; the population's has one per member too
    assert {"agent_std", "adversary_std", "adversary_0_std", "adversary_1_std"} <= set(rows[0])
    assert not any(name.startswith("agent_0_") for name in rows[0])


def test_each_rows_learning_rate_is_the_schedules_at_the_start_of_its_iteration(observed):
    config, _, rows, _ = observed
    assert config.agent.anneal_lr and config.agent.lr_target_kl is None  # annealed over the run (the fixture's)
    for done, row in enumerate(rows):
        assert row["learning_rate"] == pytest.approx(
            config.agent.learning_rate * (1 - done / config.num_iterations), rel=1e-12)


def test_a_uniform_draw_logs_no_sampler_columns_and_meets_the_nominal_robot(observed):
    config, trainer, rows, _ = observed
    assert config.sampling == "uniform" and not config.domain_randomization
    assert not any(name.endswith(("_share", "_return_estimate")) for row in rows for name in row)
    assert all(setting == FixedDynamics().setting for setting in trainer.sim.settings)  # no randomization


def test_the_return_alone_is_the_mean_over_the_episodes_without_an_adversary(observed):
    config, _, rows, seen = observed
    for iteration, row in enumerate(rows):
        members, returns = ended_of(seen, iteration)
        alone = members == config.num_adversaries
        assert alone.any() and (~alone).any()
        assert row["nominal_return"] == pytest.approx(returns[alone].mean(), rel=1e-12)
        for member in range(config.num_adversaries):
            own = members == member
            expected = returns[own].mean() if own.any() else float("nan")
            assert row[f"adversary_{member}_return"] == pytest.approx(expected, rel=1e-12, nan_ok=True)


# one adversary, 4 envs, 4 steps: the two tests below share their compiled calls
SHORT = dict(num_adversaries=1, num_envs=4, rollout_len=4, physics_threads=1)


def test_an_iteration_in_which_no_episode_ends():
    trainer = Trainer(make_config("hopper", **SHORT))
    try:
        row = trainer.iterate()  # 4 steps from a healthy start: no fall, no time limit
    finally:
        trainer.close()
    assert row["episodes"] == 0 and trainer.ended_members.shape == (0,) and trainer.ended_returns.shape == (0,)
    assert math.isnan(row["adversary_0_return"])


def test_a_frozen_agent_meets_a_single_adversary_and_the_adversarys_health_is_logged():
    trainer = Trainer(make_config("hopper", **SHORT), frozen_agent=lambda obs: np.zeros((len(obs), 3)))
    try:
        row = trainer.iterate()
    finally:
        trainer.close()
    assert math.isnan(row["agent_policy_loss"])  # the agent does not learn
    assert np.isfinite(row["adversary_std"]) and np.isfinite(row["adversary_0_std"])
    assert np.isfinite(row["adversary_policy_loss"])


@pytest.mark.parametrize("normalize_rewards", [True, False])
def test_restarted_episodes_start_their_discounted_returns_at_zero(normalize_rewards):
    trainer = Trainer(make_config("hopper", num_envs=4, rollout_len=16, physics_threads=1,
                                  settings={"normalize_rewards": normalize_rewards}))
    try:
        if normalize_rewards:
            trainer.reward_scaler.discounted[:] = [1.0, -2.0, 3.0, 0.5]  # episodes under way
        trainer.restart_episodes(seed=5)  # what a resume does (rap.train.run)
    finally:
        trainer.close()
    if normalize_rewards:
        np.testing.assert_array_equal(trainer.reward_scaler.discounted, 0.0)
    else:
        assert trainer.reward_scaler is None
