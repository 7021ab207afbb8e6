"""External forces on bodies (RARL's force adversaries, REFERENCE 10): `RobotBatch(force_bodies=...)` and
`step(..., forces=[N, K, 6])`, on both physics backends, against plain MuJoCo."""

import mujoco
import numpy as np
import pytest

from rap.envs.robots import get_robot, nominal_model
from rap.sim import RobotBatch
from rap.util.errors import UserError

# (robot, backend): hopper runs on mujoco.batch, ant (contact forces) on the threaded per-env MjData backend
BACKENDS = [("hopper", "batch"), ("ant", "threads")]


def _fields(step):
    return (step.obs, step.reward, step.terminated, step.truncated, step.final_obs, step.episode_return,
            step.episode_length)


def _assert_steps_equal(a, b):
    for x, y in zip(_fields(a), _fields(b)):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("robot,backend", BACKENDS)
def test_zero_forces_are_bit_identical_to_no_forces(robot, backend):
    n, steps = 3, 200
    plain = RobotBatch(robot, n, seed=1, backend=backend, max_episode_steps=40, num_threads=2)
    pushed = RobotBatch(robot, n, seed=1, backend=backend, max_episode_steps=40, num_threads=2,
                        force_bodies=("torso",))
    assert np.array_equal(plain.reset(), pushed.reset())
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(steps):
        action = rng.uniform(-1, 1, size=(n, plain.action_dim))
        a = plain.step(action)
        b = pushed.step(action, forces=np.zeros((n, 1, 6)))
        _assert_steps_equal(a, b)
        dones += a.done.sum()
    assert dones >= n * steps // 40  # resets happened (time limit at least)
    plain.close()
    pushed.close()


def _same_start(sim):
    """Reset, then give every env env 0's state."""
    sim.reset()
    qpos, qvel = sim.physics.qpos.copy(), sim.physics.qvel.copy()
    sim.set_state(np.repeat(qpos[:1], sim.num_envs, 0), np.repeat(qvel[:1], sim.num_envs, 0))


@pytest.mark.parametrize("robot,backend", BACKENDS)
def test_a_force_acts_on_the_step_it_is_given_and_only_on_its_env(robot, backend):
    pushed = RobotBatch(robot, 2, seed=3, backend=backend, force_bodies=("torso",), num_threads=2)
    plain = RobotBatch(robot, 2, seed=3, backend=backend, num_threads=2)
    _same_start(pushed)
    _same_start(plain)
    action = np.tile(np.linspace(-0.5, 0.5, pushed.action_dim), (2, 1))
    forces = np.zeros((2, 1, 6))
    forces[0, 0] = [3.0, 0.0, 3.0, 0.0, 1.0, 0.0]
    a = pushed.step(action, forces=forces)
    b = plain.step(action)
    assert not np.array_equal(pushed.physics.qvel[0], pushed.physics.qvel[1])  # env 0 was pushed at once
    assert np.array_equal(pushed.physics.qpos[1], plain.physics.qpos[1])  # env 1 was not
    assert np.array_equal(pushed.physics.qvel[1], plain.physics.qvel[1])
    assert np.array_equal(a.obs[1], b.obs[1]) and a.reward[1] == b.reward[1]
    assert np.array_equal(plain.physics.qvel[0], plain.physics.qvel[1])
    # an inactive env ignores its force row and keeps its state
    before = pushed.physics.qpos.copy(), pushed.physics.qvel.copy()
    pushed.step(action, forces=np.full((2, 1, 6), 3.0), active=np.array([False, True]))
    assert np.array_equal(pushed.physics.qpos[0], before[0][0]) and np.array_equal(pushed.physics.qvel[0],
                                                                                   before[1][0])
    pushed.close()
    plain.close()


@pytest.mark.parametrize("robot,backend", [("halfcheetah", "batch"), ("ant", "threads")])
def test_forces_agree_with_plain_mujoco_xfrc_applied(robot, backend):
    """100 steps with new forces and torques (+-3, as RRLS bounds them) every step on two bodies, against one MjData
    per env with `xfrc_applied` set and `mj_step` called frame_skip times. An env whose episode ends (Ant falls or
    jumps out of its healthy range) is left out from then on (`active`)."""
    n, steps = 4, 100
    bodies = ("torso", "bthigh") if robot == "halfcheetah" else ("torso", "front_left_leg")
    sim = RobotBatch(robot, n, seed=5, backend=backend, force_bodies=bodies, autoreset=False, num_threads=2)
    sim.reset()
    model = nominal_model(robot)
    body_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) for name in bodies]
    datas = []
    for i in range(n):
        d = mujoco.MjData(model)
        d.qpos[:], d.qvel[:] = sim.physics.qpos[i], sim.physics.qvel[i]
        mujoco.mj_forward(model, d)
        datas.append(d)
    frame_skip = get_robot(robot).frame_skip
    rng = np.random.default_rng(7)
    running = np.ones(n, dtype=bool)
    compared = 0
    for t in range(steps):
        if t == 10:
            qpos_at_10 = sim.physics.qpos.copy()
        action = rng.uniform(-1, 1, size=(n, sim.action_dim))
        forces = rng.uniform(-3, 3, size=(n, len(bodies), 6))
        result = sim.step(action, forces=forces, active=running)
        ctrl = sim.compose_action(action, None)
        for i in np.flatnonzero(running):
            d = datas[i]
            d.ctrl[:] = ctrl[i]
            d.xfrc_applied[body_ids] = forces[i]
            for _ in range(frame_skip):
                mujoco.mj_step(model, d)
            np.testing.assert_allclose(sim.physics.qpos[i], d.qpos, rtol=0, atol=1e-6)
            np.testing.assert_allclose(sim.physics.qvel[i], d.qvel, rtol=0, atol=1e-6)
            compared += 1
        running &= ~result.done
    assert running.any() and compared >= 2 * steps  # an env ran all 100 steps
    # and the pushes mattered: the same actions without them end elsewhere
    plain = RobotBatch(robot, n, seed=5, backend=backend, autoreset=False, num_threads=2)
    plain.reset()
    rng = np.random.default_rng(7)
    for _ in range(10):
        plain.step(rng.uniform(-1, 1, size=(n, sim.action_dim)))
        rng.uniform(-3, 3, size=(n, len(bodies), 6))
    assert (np.abs(plain.physics.qpos - qpos_at_10).max(axis=1) > 1e-3).all()  # every env was pushed
    sim.close()
    plain.close()


@pytest.mark.parametrize("robot,backend", BACKENDS)
def test_a_force_before_a_reset_does_not_reach_the_next_episode(robot, backend):
    """The force is given on an episode's last step (time limit 3, autoreset): that episode's end differs from
    an unpushed run's, the next episode's start and first step do not."""
    n = 2
    sims = [RobotBatch(robot, n, seed=11, backend=backend, max_episode_steps=3, force_bodies=("torso",),
                       num_threads=2) for _ in range(2)]
    for sim in sims:
        sim.reset()
    action = np.full((n, sims[0].action_dim), 0.3)
    for _ in range(2):
        _assert_steps_equal(*(sim.step(action) for sim in sims))
    pushed = sims[0].step(action, forces=np.full((n, 1, 6), 3.0))
    plain = sims[1].step(action, forces=np.zeros((n, 1, 6)))
    assert pushed.truncated.all() and plain.truncated.all()
    assert not np.array_equal(pushed.final_obs, plain.final_obs)
    assert np.array_equal(pushed.obs, plain.obs)  # the next episode's first observation
    for _ in range(2):
        _assert_steps_equal(*(sim.step(action) for sim in sims))
    # an explicit reset after a pushed step starts clean too
    sims[0].step(action, forces=np.full((n, 1, 6), -3.0))
    sims[1].step(action)
    assert np.array_equal(sims[0].reset(seed=2), sims[1].reset(seed=2))
    _assert_steps_equal(*(sim.step(action) for sim in sims))
    for sim in sims:
        sim.close()


def test_bad_force_bodies_and_forces():
    with pytest.raises(UserError) as err:
        RobotBatch("hopper", 2, force_bodies=("torso", "tail"))
    message = str(err.value)
    assert "\n" not in message and "'tail'" in message and "torso, thigh, leg, foot" in message
    with pytest.raises(UserError, match="twice"):
        RobotBatch("hopper", 2, force_bodies=("torso", "torso"))
    with pytest.raises(UserError, match="unknown force body 'world'"):
        RobotBatch("hopper", 2, force_bodies=("world",))
    assert RobotBatch("hopper", 1, force_bodies="foot").force_bodies == ("foot",)

    sim = RobotBatch("hopper", 2, seed=0, force_bodies=("torso", "foot"))
    sim.reset()
    action = np.zeros((2, 3))
    for shape in [(2, 1, 6), (2, 2, 3), (1, 2, 6), (2, 12)]:
        with pytest.raises(ValueError, match=r"forces must be \[2, 2, 6\]") as err:
            sim.step(action, forces=np.zeros(shape))
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="finite"):
        sim.step(action, forces=np.full((2, 2, 6), np.nan))
    no_bodies = RobotBatch("hopper", 2, seed=0)
    no_bodies.reset()
    with pytest.raises(ValueError, match="no force_bodies"):
        no_bodies.step(action, forces=np.zeros((2, 0, 6)))


def test_a_force_adversarys_outputs_push_as_the_forces_they_stand_for():
    from rap.envs.adversaries import force_adversary_for

    spec = force_adversary_for("hopper", bodies=("torso", "foot"), bound=3.0)
    pushed = RobotBatch("hopper", 2, seed=0, force_adversary=spec)
    plain = RobotBatch("hopper", 2, seed=0, force_bodies=spec.bodies)
    pushed.reset(), plain.reset()
    outputs = np.random.default_rng(0).uniform(-1.5, 1.5, size=(4, 2, spec.output_dim))
    action = np.full((2, 3), 0.3)
    for step_outputs in outputs:
        _assert_steps_equal(pushed.step(action, step_outputs), plain.step(action, forces=spec.forces(step_outputs)))
    with pytest.raises(ValueError, match="takes its forces from adversary_action"):
        pushed.step(action, outputs[0], forces=spec.forces(outputs[0]))
    with pytest.raises(ValueError, match="force adversary outputs must be"):
        pushed.step(action, np.zeros((2, spec.output_dim + 1)))
    with pytest.raises(ValueError, match=r"adversary actions must be \[2, 4\], got \(3, 4\)"):
        pushed.step(action, np.zeros((3, spec.output_dim)))
