"""`RobotBatch.step(..., active=mask)`, which batched evaluation leans on (issue 4): stepping a subset leaves
the other envs bit-identical, hidden solver state included, and the stepped envs match a full step."""

import numpy as np
import pytest

from rap.envs import validation_grid
from rap.sim import RobotBatch

# (robot, backend): the batch stepper (`mujoco.batch.Batch.step(ids=...)`) and the thread pool's subset loop
CASES = [("hopper", "batch"), ("hopper", "threads"), ("ant", "threads")]


def make_batch(robot, backend, num_envs=6):
    # a different dynamics setting per env, so that a mixed-up env index would show
    settings = validation_grid(robot)[::20][:num_envs]
    return RobotBatch(robot, num_envs, dynamics=settings, seed=4, backend=backend, num_threads=2)


def state(sim):
    return sim.physics.qpos.copy(), sim.physics.qvel.copy(), sim.observe()


@pytest.mark.parametrize("robot,backend", CASES)
def test_subset_step_leaves_others_bit_identical_and_matches_full_step(robot, backend):
    full, masked, untouched = (make_batch(robot, backend) for _ in range(3))
    for sim in (full, masked, untouched):
        sim.reset()
    # small actions keep every episode running over these 40 steps: a reset would draw from the batch's random
    # stream in a different order in the three batches, which is not what this test is about
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, size=(40, full.num_envs, full.action_dim))
    adversary = rng.uniform(-0.05, 0.05, size=(40, full.num_envs, full.action_dim))
    for t in range(10):  # a common history, so that the solver's warm start is not trivial
        for sim in (full, masked, untouched):
            sim.step(actions[t], adversary[t])

    active = np.array([True, False, True, True, False, False])
    before = state(masked)
    for t in range(10, 30):
        reference = full.step(actions[t], adversary[t])
        result = masked.step(actions[t], adversary[t], active=active)
        assert not reference.done.any()
        # the stepped envs agree with a full step of the same batch, bit for bit
        np.testing.assert_array_equal(result.obs[active], reference.obs[active])
        np.testing.assert_array_equal(result.reward[active], reference.reward[active])
        np.testing.assert_array_equal(result.terminated[active], reference.terminated[active])
        # the others did not move and report nothing
        for now, then in zip(state(masked), before):
            np.testing.assert_array_equal(now[~active], then[~active])
        np.testing.assert_array_equal(result.obs[~active], before[2][~active])
        assert not result.reward[~active].any()
        assert not (result.terminated[~active] | result.truncated[~active]).any()

    # the paused envs resume exactly where a batch that was never stepped meanwhile is: the warm start and the
    # episode totals were left alone too
    resume = ~active
    for t in range(30, 40):
        result = masked.step(actions[t], adversary[t], active=resume)
        reference = untouched.step(actions[t], adversary[t])
        assert not reference.done.any()
        np.testing.assert_array_equal(result.obs[resume], reference.obs[resume])
        np.testing.assert_array_equal(result.reward[resume], reference.reward[resume])
        np.testing.assert_array_equal(result.episode_length[resume], reference.episode_length[resume])


def test_without_autoreset_finished_envs_wait_while_the_others_run():
    sim = RobotBatch("hopper", 3, seed=0, autoreset=False, max_episode_steps=1000)
    sim.reset()
    # full torque topples a hopper within a few hundred steps; stop stepping each env at its episode's end
    active = np.ones(3, dtype=bool)
    lengths = np.zeros(3, dtype=int)
    while active.any():
        result = sim.step(np.ones((3, 3)), active=active)
        lengths[result.done] = result.episode_length[result.done]
        active &= ~result.done
    assert (lengths > 0).all() and (lengths < 1000).all()
    with pytest.raises(RuntimeError, match="no episode running"):
        sim.step(np.ones((3, 3)))


def test_active_mask_must_be_a_bool_vector_of_the_batch_size():
    sim = RobotBatch("hopper", 3, seed=0)
    sim.reset()
    with pytest.raises(ValueError, match=r"bool mask of shape \[3\]"):
        sim.step(np.zeros((3, 3)), active=np.array([1, 0, 1]))
    with pytest.raises(ValueError, match=r"bool mask of shape \[3\]"):
        sim.step(np.zeros((3, 3)), active=np.ones(2, dtype=bool))


def test_an_inactive_env_is_never_terminated_even_in_a_fallen_state():
    sim = RobotBatch("hopper", 3, seed=0, autoreset=False)
    sim.reset()
    qpos, qvel = sim.physics.qpos.copy(), sim.physics.qvel.copy()
    qpos[1, 1] = 0.5  # env 1 lies below Hopper's healthy height (0.7)
    sim.set_state(qpos, qvel)
    result = sim.step(np.zeros((3, 3)), active=np.array([True, False, True]))
    assert result.terminated.tolist() == [False, False, False] and result.reward[1] == 0.0
    result = sim.step(np.zeros((3, 3)))  # once it steps, it is
    assert result.terminated.tolist() == [False, True, False]


def test_a_masked_step_truncates_at_the_time_limit_and_counts_only_stepped_envs():
    sim = RobotBatch("hopper", 2, seed=0, max_episode_steps=3, autoreset=False)
    sim.reset()
    only_first = np.array([True, False])
    for _ in range(3):
        result = sim.step(np.zeros((2, 3)), active=only_first)
    assert result.truncated.tolist() == [True, False] and result.episode_length.tolist() == [3, 0]
    for _ in range(2):
        result = sim.step(np.zeros((2, 3)), active=~only_first)
    assert not result.truncated.any()
    result = sim.step(np.zeros((2, 3)), active=~only_first)
    assert result.truncated.tolist() == [False, True] and result.episode_length.tolist() == [0, 3]
