"""Two gaps the rest of the suite left open (issue 26): time-limit ends inside a real training iteration, and a
checkpoint that carries every leaf of the trainer's state; plus DR drawing each axis from its own range.

1. Truncation (DESIGN decision 3): a time-limit end bootstraps from the value of the episode's final observation;
   only `bootstrap_truncation=False` (the released code, REFERENCE 2) cuts it like a termination. The loop test
   in test_train.py runs too few steps for the 1000-step time limit, so here the time limit is a few steps and a
   rollout holds many truncated episodes.
2. Checkpoints (docs/RUN_DIR.md: weights, optimizer states, filters, keys, counters, generator states): every
   leaf is compared exactly after `save_checkpoint` and `restore` into a freshly built trainer, both as the
   learners write it (`state_arrays`) and as they hold it (their live attributes), so a restore that loads and
   then re-initialises something fails.
3. Domain randomization (REFERENCE 3): friction scales from the friction range, torso-mass scales from the mass
   range, on robots whose two ranges differ.

Speed: the trainer tests share one config's shapes, so whichever runs first pays the cold compile of the PPO
update with the KL penalty (about 10 s on a 2-core machine, as test_train.py's first trainer test pays for its
own); after it each takes well under a second. The DR tests take milliseconds.
"""

import collections

import jax
import numpy as np
import pytest

from rap.envs import DomainRandomization, get_robot
from rap.envs.dynamics import grid_values
from rap.envs.robots import ROBOTS, nominal_model
from rap.sim import RobotBatch
from rap.train.config import PPOConfig, make_config
from rap.train.loop import Trainer
from rap.train.run import load_checkpoint, restore, save_checkpoint
from rap.util.names import TIMING_COLUMNS
from test_train import numpy_gae  # step by step in float64, independent of rap.ppo.compute_gae
from train_spies import spy_on_iteration

TIMING = TIMING_COLUMNS


def small_config(**overrides):
    """Hopper with 2 adversaries, 4 envs x 48 steps and a 10-step time limit, so every env is truncated several
    times per rollout (an untrained Hopper also falls: terminations too). Adaptive KL on both learners and
    worst-k sampling, so the KL coefficients and the sampler have state; reward scaling on (the fast preset's).
    Every test here uses these shapes, so the compiled calls are built once."""
    ppo = PPOConfig(minibatch_size=64, vf_clip=0.2, kl_coef=0.2)
    base = dict(num_adversaries=2, total_steps=4 * 48 * 4, seed=0, num_envs=4, rollout_len=48,
                max_episode_steps=10, physics_threads=1, agent=ppo, adversary=ppo, sampling="worst-k", worst_k=1,
                checkpoint_every=1)
    base.update(overrides)
    return make_config("hopper", **base)


# -------------------------------------------------------------------------------------- 1. truncation
def spied_iteration(config):
    """One real `Trainer.iterate()` (after a first one, so the values are of trained networks and the reward
    scale has statistics), spying on what the rollout produced, the scaled rewards, every simulator step and the
    batch each learner's update received. Also takes each learner's value of every step's `final_obs` (the next
    observation, or the last one of an episode that ended) before the update changes the networks."""
    trainer = Trainer(config)
    seen = {"steps": []}
    try:
        trainer.iterate()
        simulate = trainer.sim.step

        def spy_step(*args):
            seen["steps"].append(simulate(*args))
            return seen["steps"][-1]

        def final_values(collected):
            agent, adversary = collected[:2]
            final_obs = np.stack([step.final_obs for step in seen["steps"]])  # [T, E, D]
            seen["final_values"] = {
                name: learner.values(final_obs.reshape(-1, final_obs.shape[-1]),
                                     rollout.member_index.reshape(-1)).reshape(rollout.values.shape)
                for name, learner, rollout in (("agent", trainer.agent, agent),
                                               ("adversaries", trainer.adversaries, adversary))}

        trainer.sim.step = spy_step
        spy_on_iteration(trainer, seen, batch_keys=("agent", "adversaries"), after_collect=final_values)
        trainer.iterate()
    finally:
        trainer.close()
    return seen


@pytest.mark.parametrize("bootstrap", [True, False])
def test_time_limit_ends_in_a_real_iteration_bootstrap_unless_configured_as_terminal(bootstrap):
    """DESIGN decision 3 at loop level: the advantages and returns the learners receive are GAE of the scaled
    rewards (minus them for the adversaries) in which a truncated step adds gamma * V(final observation) and a
    terminated one does not; with `bootstrap_truncation=False` truncation is cut like termination (the released
    code). At each truncated, not terminated step the two computations differ by exactly gamma * V(final obs),
    and the test checks that the learners got the one the config asks for and not the other."""
    config = small_config(bootstrap_truncation=bootstrap)
    seen = spied_iteration(config)
    agent, adversary, rewards, terminated, truncated, _ = seen["collected"]
    time_limit_only = truncated & ~terminated
    # preconditions: time-limit ends without termination happened, in several envs, and terminations too
    assert time_limit_only.sum() >= 8 and time_limit_only.any(axis=0).all(), \
        "the test needs truncated (not terminated) episodes in every env"
    assert terminated.any(), "the test needs terminations as well, to tell the two kinds of end apart"

    for name, rollout, sign, ppo in (("agent", agent, 1.0, config.agent),
                                     ("adversaries", adversary, -1.0, config.adversary)):
        # the bootstrap value of a truncated step is the value of the episode's final observation, not of the
        # next episode's first one
        np.testing.assert_allclose(rollout.next_values[time_limit_only], seen["final_values"][name][time_limit_only],
                                   atol=1e-6)
        learner_rewards = sign * seen["scaled"]
        values, next_values = rollout.values.astype(np.float64), rollout.next_values.astype(np.float64)
        bootstrapped = numpy_gae(learner_rewards, values, next_values, terminated, truncated, ppo.gamma,
                                 ppo.gae_lambda)
        cut = numpy_gae(learner_rewards, values, next_values, terminated | truncated, truncated, ppo.gamma,
                        ppo.gae_lambda)
        # the two differ where the time limit ended an episode, by gamma * V(final obs), which is not small
        gap = ppo.gamma * next_values[time_limit_only]
        np.testing.assert_allclose((bootstrapped[1] - cut[1])[time_limit_only], gap, atol=1e-9)
        assert np.abs(gap).max() > 0.1, f"{name}: the final values are too small to tell bootstrap from cut"

        expected, other = (bootstrapped, cut) if bootstrap else (cut, bootstrapped)
        batch = seen[name]
        advantages, returns = np.asarray(batch.advantages), np.asarray(batch.returns)
        assert advantages.shape == (config.samples_per_iteration,)
        np.testing.assert_allclose(advantages, expected[0].reshape(-1), rtol=1e-4, atol=1e-4,
                                   err_msg=f"{name}: advantages (bootstrap_truncation={bootstrap})")
        np.testing.assert_allclose(returns, expected[1].reshape(-1), rtol=1e-4, atol=1e-4,
                                   err_msg=f"{name}: returns (bootstrap_truncation={bootstrap})")
        # and explicitly at the truncated steps: the learner's returns are not the other computation's
        mismatch = np.abs(returns.reshape(truncated.shape) - other[1])[time_limit_only]
        big = np.abs(gap) > 0.05
        assert big.any() and (mismatch[big] > 0.01).all(), \
            f"{name}: the returns at time-limit ends match the {'cut' if bootstrap else 'bootstrapped'} ones"


# -------------------------------------------------------------------------------------- 2. checkpoints
def trainer_state(trainer: Trainer) -> dict:
    """Everything a resume must carry (docs/RUN_DIR.md), as a pytree of copied numpy leaves: each learner's
    `state_arrays()` (what the checkpoint writes) and its live attributes (the PPO state with weights, optimizer
    state and KL coefficients; every attribute of its observation filter; its update key), every attribute of
    the reward scaler and the sampler, the two generators' states and the counters. `wall_seconds` is included:
    the checkpoint keeps it too."""
    learners = {}
    for name, learner in (("agent", trainer.agent), ("adversaries", trainer.adversaries)):
        learners[name] = {
            "state_arrays": learner.state_arrays(),
            "live": {"ppo_state": learner.state._asdict(), "normalizer": dict(vars(learner.normalizer)),
                     "key": learner.key},
        }
    tree = {
        "learners": learners,
        "reward_scaler": dict(vars(trainer.reward_scaler)),
        "reward_scaler_arrays": trainer.reward_scaler.state_arrays(),
        "sampler": dict(vars(trainer.sampler)),
        "sampler_arrays": trainer.sampler.state_arrays(),
        "rng": trainer.rng.bit_generator.state,
        "noise_rng": trainer.noise_rng.bit_generator.state,
        "counters": {"iteration": trainer.iteration, "env_steps": trainer.env_steps,
                     "episodes_finished": trainer.episodes_finished, "wall_seconds": trainer.wall_seconds},
        "recent_returns": list(trainer.recent_returns),
        "recent_lengths": list(trainer.recent_lengths),
    }
    return jax.tree_util.tree_map(lambda leaf: np.array(leaf, copy=True), tree)


def leaves(tree: dict) -> dict[str, np.ndarray]:
    return {jax.tree_util.keystr(path): leaf for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]}


def same(a: np.ndarray, b: np.ndarray) -> bool:
    """Exactly equal, dtype and shape included (NaN equal to NaN: a worst-k member without episodes has none)."""
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    return bool(np.array_equal(a, b, equal_nan=np.issubdtype(a.dtype, np.inexact)))


def assert_same_state(expected: dict, actual: dict, skip: set[str] = frozenset()) -> None:
    want, got = leaves(expected), leaves(actual)
    assert want.keys() == got.keys()
    differ = [name for name in want if not any(s in name for s in skip) and not same(want[name], got[name])]
    assert not differ, f"{len(differ)} of {len(want)} state leaves differ after the round trip, e.g. {differ[:4]}"


def test_a_checkpoint_round_trip_restores_every_leaf_of_the_trainers_state(tmp_path):
    """docs/RUN_DIR.md: a checkpoint holds everything needed to continue. After two iterations (non-zero Adam
    moments, step counts > 0, KL coefficients moved, filters, reward scale and worst-k estimates filled),
    `save_checkpoint` then `restore` into a freshly built trainer gives every leaf back exactly, with 2 adversaries.

    `restore` ends by starting new episodes (which draws adversaries from the rng and zeroes the reward scaler's
    running return), so the full state is taken at that moment, before the restart; the learners' live state is
    compared again after `restore` returns. Finally both trainers (the original started on the same new episodes)
    run one more iteration and must still agree everywhere but in the timings."""
    config = small_config()
    original = Trainer(config)
    fresh = None
    try:
        rows = [original.iterate() for _ in range(2)]
        before = trainer_state(original)
        # preconditions: the state is far from a fresh trainer's, so re-initialising anything shows
        for name in ("agent", "adversaries"):
            live = before["learners"][name]["live"]
            adam = live["ppo_state"]["opt_state"][1]
            assert (adam.count > 0).all(), f"{name}: every member should have taken optimizer steps"
            assert all(np.abs(leaf).max() > 0 for leaf in jax.tree_util.tree_leaves((adam.mu, adam.nu)))
            assert not np.all(live["ppo_state"]["kl_coef"] == 0.2), f"{name}: the KL coefficients never moved"
            assert (live["normalizer"]["count"] > 0).all()
        assert before["reward_scaler"]["count"] > 0 and np.abs(before["reward_scaler"]["discounted"]).max() > 0
        assert np.isfinite(before["sampler"]["estimates"]).all()
        assert len(before["recent_returns"]) > 0

        save_checkpoint(original, tmp_path, rows)
        fresh = Trainer(config)
        fresh_leaves = leaves(trainer_state(fresh))
        differ_when_fresh = [name for name, leaf in leaves(before).items()
                             if name not in fresh_leaves or not same(leaf, fresh_leaves[name])]
        assert any("opt_state" in name for name in differ_when_fresh) and any("rng" in name for name in
                                                                              differ_when_fresh)

        at_restart = {}
        restart = fresh.restart_episodes

        def spy_restart(seed):
            at_restart["state"], at_restart["seed"] = trainer_state(fresh), seed
            restart(seed=seed)

        fresh.restart_episodes = spy_restart
        restored_rows = restore(fresh, load_checkpoint(tmp_path))
        assert restored_rows == rows
        assert_same_state(before, at_restart["state"])
        # the learners' live state once restore has returned (the restart touches none of it)
        assert_same_state(before["learners"], trainer_state(fresh)["learners"])

        original.restart_episodes(seed=at_restart["seed"])
        row_original, row_fresh = original.iterate(), fresh.iterate()
        assert {k: v for k, v in row_original.items() if k not in TIMING} == \
            {k: v for k, v in row_fresh.items() if k not in TIMING}
        assert_same_state(trainer_state(original), trainer_state(fresh), skip={"wall_seconds"})
    finally:
        original.close()
        if fresh is not None:
            fresh.close()


# ------------------------------------------------------------------------------ 3. domain randomization
DISTINCT_RANGES = sorted(name for name, robot in ROBOTS.items() if robot.mass_range != robot.friction_range)


def test_there_are_robots_whose_mass_and_friction_ranges_differ():
    assert {"halfcheetah", "ant"} <= set(DISTINCT_RANGES)


@pytest.mark.parametrize("robot_name", DISTINCT_RANGES)
def test_dr_draws_friction_from_the_friction_range_and_mass_from_the_mass_range(robot_name):
    """REFERENCE 3: DR draws each episode's all-geom friction scale from the friction grid and, independently, its
    torso-mass scale from the mass grid (the validation grid's axes). On a robot whose two ranges differ, a draw
    from the wrong range shows: the draws must be exactly the grid values of their own range, every one of them
    appears in 3000 draws, and some frictions (masses) lie outside the mass (friction) range."""
    robot = get_robot(robot_name)
    friction_grid, mass_grid = grid_values(robot.friction_range), grid_values(robot.mass_range)
    settings = DomainRandomization.for_robot(robot).sample(np.random.default_rng(0), 3000)
    frictions = np.array([s.friction_scale for s in settings])
    masses = np.array([s.mass_scale for s in settings])
    assert all(s.body_mass_scales in ((), ((robot.torso_body, s.mass_scale),)) for s in settings), \
        "DR scales the torso's mass only"
    np.testing.assert_array_equal(np.unique(frictions), friction_grid)
    np.testing.assert_array_equal(np.unique(masses), mass_grid)
    (f_lo, f_hi), (m_lo, m_hi) = robot.friction_range, robot.mass_range
    only_friction = (frictions < m_lo) | (frictions > m_hi)
    only_mass = (masses < f_lo) | (masses > f_hi)
    assert only_friction.any() and only_mass.any(), "the ranges must be distinguishable for this test"
    # independent axes: far more (friction, mass) pairs than the 11 a shared index would give
    assert len(set(zip(frictions.tolist(), masses.tolist()))) > 100


def test_dr_over_a_named_friction_range_draws_from_that_range():
    """HalfCheetah's "good" friction range [0.5, 1.5] replaces the released [0.1, 0.9] for DR; mass is unchanged."""
    robot = get_robot("halfcheetah")
    dr = DomainRandomization.for_robot(robot, "good")
    np.testing.assert_array_equal(dr.friction_values, grid_values(robot.named_friction_range("good")))
    np.testing.assert_array_equal(dr.mass_values, grid_values(robot.mass_range))
    assert robot.named_friction_range("good") != robot.named_friction_range(None)


def test_dr_scales_reach_the_simulated_halfcheetahs_within_their_own_ranges():
    """The same on the simulator's per-env models: after many one-step episodes, every env's geom friction over
    the nominal is one scale from the friction grid and its torso mass over the nominal one from the mass grid."""
    robot = get_robot("halfcheetah")
    nominal = nominal_model("halfcheetah")
    torso = nominal.body(robot.torso_body).id
    sim = RobotBatch("halfcheetah", 8, dynamics=DomainRandomization.for_robot(robot), seed=0, max_episode_steps=1)
    try:
        sim.reset()
        seen = collections.defaultdict(set)
        for _ in range(40):
            sim.step(np.zeros((8, sim.action_dim)))
            friction = sim.physics.dynamics("geom_friction")[:, :, 0] / nominal.geom_friction[:, 0]  # [E, ngeom]
            mass = sim.physics.dynamics("body_mass")[:, torso] / nominal.body_mass[torso]  # [E]
            np.testing.assert_allclose(friction, friction[:, :1] * np.ones_like(friction), rtol=1e-9)
            seen["friction"].update(np.round(friction[:, 0], 9).tolist())
            seen["mass"].update(np.round(mass, 9).tolist())
    finally:
        sim.close()
    friction_grid = np.round(grid_values(robot.friction_range), 9)
    mass_grid = np.round(grid_values(robot.mass_range), 9)
    assert seen["friction"] <= set(friction_grid.tolist()) and len(seen["friction"]) >= 8
    assert seen["mass"] <= set(mass_grid.tolist()) and len(seen["mass"]) >= 8
    assert min(seen["friction"]) < robot.mass_range[0] and max(seen["mass"]) > robot.friction_range[1]
