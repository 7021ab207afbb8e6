"""The batched simulator's own rules: action composition, previous action, dynamics, seeding, bad input."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import rap  # noqa: F401  (registers rap/*-v5)
from rap.envs import (DomainRandomization, DynamicsSetting, ParameterChange, get_robot, holdout_settings,
                      validation_grid)
from rap.envs.dynamics import apply_dynamics
from rap.envs.robots import nominal_model
from rap.envs.wrappers import RobustnessWrapper
from rap.sim import RobotBatch


def test_action_composition_clips_each_part_and_sums():
    sim = RobotBatch("hopper", 2, seed=0, adversary_strength=0.25)
    agent = np.array([[2.0, -3.0, 0.5], [0.1, 0.2, -0.3]])
    adversary = np.array([[1.0, 1.0, -0.1], [-5.0, 0.0, 0.2]])
    composed = sim.compose_action(agent, adversary)
    np.testing.assert_allclose(composed, [[1.25, -0.75, 0.4], [-0.15, 0.2, -0.1]])
    # the sum is not clipped again: 1 + 0.25 reaches the physics (MuJoCo clamps ctrl itself)
    assert composed.max() == pytest.approx(1.25)
    np.testing.assert_allclose(sim.compose_action(agent, None), np.clip(agent, -1, 1))


def test_control_cost_is_on_the_unclipped_sum():
    """HalfCheetah's reward is forward velocity - 0.1 |a|^2; with identical physics (ctrl clamps to 1 either
    way) the adversary's extra 0.1 beyond the bound shows up only in the control cost."""
    rewards = {}
    for strength in (0.0, 0.1):
        sim = RobotBatch("halfcheetah", 1, seed=0, adversary_strength=strength)
        sim.reset()
        result = sim.step(np.ones((1, 6)), np.ones((1, 6)))
        rewards[strength] = result.reward[0]
    expected_extra_cost = 0.1 * 6 * (1.1**2 - 1.0**2)
    assert rewards[0.0] - rewards[0.1] == pytest.approx(expected_extra_cost, abs=1e-9)


def test_previous_perturbed_action_is_observed_and_zero_after_reset():
    sim = RobotBatch("hopper", 3, seed=0, adversary_strength=0.25)
    obs = sim.reset()
    assert obs.shape == (3, 11 + 3)
    np.testing.assert_array_equal(obs[:, -3:], 0.0)
    agent, adversary = np.full((3, 3), 0.5), np.full((3, 3), -1.0)
    result = sim.step(agent, adversary)
    alive = ~result.done
    np.testing.assert_allclose(result.obs[alive, -3:], 0.25)
    np.testing.assert_allclose(result.final_obs[:, -3:], 0.25)
    no_prev = RobotBatch("hopper", 3, seed=0, observe_previous_action=False)
    assert no_prev.reset().shape == (3, 11)


def test_adversary_off_equals_zero_adversary():
    a = RobotBatch("hopper", 4, seed=1)
    b = RobotBatch("hopper", 4, seed=1)
    a.reset(), b.reset()
    rng = np.random.default_rng(0)
    for _ in range(50):
        act = rng.uniform(-1, 1, size=(4, 3))
        ra, rb = a.step(act), b.step(act, np.zeros((4, 3)))
        np.testing.assert_array_equal(ra.obs, rb.obs)
        np.testing.assert_array_equal(ra.reward, rb.reward)


def test_adversary_changes_the_trajectory():
    a, b = RobotBatch("hopper", 2, seed=1), RobotBatch("hopper", 2, seed=1)
    a.reset(), b.reset()
    ra = a.step(np.zeros((2, 3)))
    rb = b.step(np.zeros((2, 3)), np.ones((2, 3)))
    assert np.abs(ra.obs - rb.obs).max() > 1e-3


def test_same_step_autoreset_returns_final_observation():
    sim = RobotBatch("hopper", 2, seed=0, max_episode_steps=5)
    sim.reset()
    for t in range(5):
        result = sim.step(np.zeros((2, 3)))
    assert result.truncated.all() and not result.terminated.any()
    assert (result.episode_length == 5).all()
    # the final observation carries the last action; the new episode starts with a zero previous action
    assert not np.allclose(result.final_obs[:, :11], result.obs[:, :11])
    np.testing.assert_array_equal(result.obs[:, -3:], 0.0)


def test_terminated_and_truncated_stay_separate():
    sim = RobotBatch("hopper", 8, seed=0)
    sim.reset()
    seen_terminated = False
    for _ in range(200):
        result = sim.step(np.ones((8, 3)))  # full torque topples the hopper quickly
        assert not result.truncated.any()
        seen_terminated |= result.terminated.any()
    assert seen_terminated


def test_seeding_is_repeatable_and_seed_dependent():
    def trajectory(seed):
        sim = RobotBatch("hopper", 3, seed=seed, dynamics=DomainRandomization.for_robot("hopper"))
        obs = [sim.reset()]
        settings = [list(sim.settings)]
        for _ in range(120):
            obs.append(sim.step(np.full((3, 3), 0.7)).obs)
            settings.append(list(sim.settings))
        return np.stack(obs), settings

    (obs_a, set_a), (obs_b, set_b), (obs_c, _) = trajectory(5), trajectory(5), trajectory(6)
    np.testing.assert_array_equal(obs_a, obs_b)
    assert set_a == set_b
    assert not np.allclose(obs_a, obs_c)


@pytest.mark.parametrize("backend", ["batch", "threads"])
def test_dynamics_never_compound_across_resets(backend):
    robot = get_robot("hopper")
    nominal = nominal_model("hopper")
    setting = DynamicsSetting.scaled(friction=0.7, torso_mass=1.3)
    sim = RobotBatch(robot, 2, dynamics=setting, seed=0, max_episode_steps=2, backend=backend)
    sim.reset()
    for _ in range(7):  # three automatic resets
        sim.step(np.zeros((2, 3)))
    friction, mass = sim.physics.dynamics("geom_friction"), sim.physics.dynamics("body_mass")
    np.testing.assert_allclose(friction, np.broadcast_to(nominal.geom_friction * 0.7, friction.shape))
    expected_mass = nominal.body_mass.copy()
    expected_mass[1] *= 1.3
    np.testing.assert_allclose(mass, np.broadcast_to(expected_mass, mass.shape))


def test_domain_randomization_draws_a_new_setting_per_episode():
    dr = DomainRandomization.for_robot("hopper")
    sim = RobotBatch("hopper", 4, dynamics=dr, seed=0, max_episode_steps=1)
    sim.reset()
    seen = set()
    for _ in range(30):
        sim.step(np.zeros((4, 3)))
        seen.update(sim.settings)
        friction, mass = sim.physics.dynamics("geom_friction"), sim.physics.dynamics("body_mass")
        for i, setting in enumerate(sim.settings):
            f, m = setting.resolve("hopper")
            np.testing.assert_allclose(friction[i, :, 0], nominal_model("hopper").geom_friction[:, 0] * f)
    assert len(seen) > 30  # 121 possible cells, 120 episodes
    assert {round(s.friction_scale, 2) for s in seen} <= set(np.round(np.linspace(0.7, 1.3, 11), 2))


def test_per_env_fixed_settings():
    grid = validation_grid("hopper")[:3]
    sim = RobotBatch("hopper", 3, dynamics=grid, seed=0)
    sim.reset()
    friction = sim.physics.dynamics("geom_friction")
    np.testing.assert_allclose(friction[:, 0, 0], [s.friction_scale * 1.0 for s in grid])


def test_validation_grid_and_holdouts_match_reference_tables():
    grid = validation_grid("hopper")
    assert len(grid) == 121
    assert {s.friction_scale for s in grid} == set(np.linspace(0.7, 1.3, 11))
    assert {s.mass_scale for s in grid} == set(np.linspace(0.7, 1.3, 11))
    good = validation_grid("halfcheetah", "good")
    assert min(s.friction_scale for s in good) == 0.5 and max(s.friction_scale for s in good) == 1.5
    bad = validation_grid("halfcheetah")
    assert min(s.friction_scale for s in bad) == 0.1 and max(s.friction_scale for s in bad) == pytest.approx(0.9)
    tests = {s.name: s for s in holdout_settings("ant")}
    friction, mass = tests["E"].resolve("ant")
    np.testing.assert_allclose(friction, [0.1, 0.1, 0.9, 0.1, 0.1, 0.9, 0.1, 0.1, 0.1, 0.9, 0.1, 0.1, 0.1, 0.1])
    np.testing.assert_array_equal(mass, 1.0)
    cheetah_e, _ = {s.name: s for s in holdout_settings("halfcheetah")}["E"].resolve("halfcheetah")
    assert list(np.flatnonzero(cheetah_e == 0.9)) == [1, 4, 8]


def test_holdout_friction_combines_by_elementwise_max():
    """REFERENCE 3: MuJoCo combines the two geoms' friction by elementwise max, so in test G (foot and floor
    high) the foot-floor contact runs at max(1.0, 2.0) * 1.3, and in test A (torso, leg high) at
    max(1.0, 2.0) * 0.7 (hopper.xml gives the foot a nominal sliding friction of 2.0, the floor 1.0)."""
    for test, expected_sliding in (("G", 2.6), ("A", 1.4)):
        setting = {s.name: s for s in holdout_settings("hopper")}[test]
        model = nominal_model("hopper").__copy__()
        apply_dynamics(model, nominal_model("hopper"), *setting.resolve("hopper"))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        for _ in range(300):  # let the hopper fall onto its foot
            mujoco.mj_step(model, data)
            if data.ncon:
                break
        assert data.ncon > 0
        contact = data.contact[0]
        pair = {int(contact.geom1), int(contact.geom2)}
        assert pair == {0, 4}
        expected = np.maximum(model.geom_friction[0], model.geom_friction[4])
        np.testing.assert_allclose(contact.friction[:3], [expected[0], expected[0], expected[1]])
        assert contact.friction[0] == pytest.approx(expected_sliding)


def _trajectory_on_feet(robot: str, setting: DynamicsSetting, controls: np.ndarray, feet: set[int],
                        physics_steps: int = 1) -> np.ndarray:
    """qpos after each control ``[steps, nq]`` (held for `physics_steps` physics steps) under `setting`, until a
    geom other than the floor (0) and `feet` touches."""
    model = nominal_model(robot).__copy__()
    apply_dynamics(model, nominal_model(robot), *setting.resolve(robot))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    positions = []
    for control in controls:
        data.ctrl[:] = control
        mujoco.mj_step(model, data, nstep=physics_steps)
        if any(not {int(c.geom1), int(c.geom2)} - {0} <= feet for c in data.contact[:data.ncon]):
            break
        positions.append(data.qpos.copy())
    return np.array(positions)


def _hopper_trajectory(setting: DynamicsSetting, controls: np.ndarray) -> np.ndarray:
    """qpos after each physics step, until a geom other than the foot (4) touches the floor."""
    return _trajectory_on_feet("hopper", setting, controls, {4})


def test_hopper_holdouts_are_two_grid_cells():
    """REFERENCE 3, "What the Hopper holdouts measure": only the foot touches the floor while the hopper is up,
    and the foot-floor friction is max(2.0 * foot scale, 1.0 * floor scale), which the floor's scale never
    reaches. So tests C, E and G (foot high) run the grid cell of friction 1.3, and A, B, D, F and H the cell of
    0.7 (nominal mass both), step for step."""
    controls = np.random.default_rng(0).uniform(-0.1, 0.1, (400, 3))
    cells = {scale: _hopper_trajectory(DynamicsSetting.scaled(friction=scale), controls) for scale in (0.7, 1.3)}
    # about 60 steps (0.12 s) on the foot alone at 1.3 before the leg's end touches too; the cells part at ~44
    common = min(len(t) for t in cells.values())
    assert common > 50
    assert np.abs(cells[0.7][:common] - cells[1.3][:common]).max() > 1e-3
    for setting in holdout_settings("hopper"):
        cell = cells[1.3 if setting.name in "CEG" else 0.7]
        trajectory = _hopper_trajectory(setting, controls)
        steps = min(len(trajectory), len(cell))
        assert steps > 50
        np.testing.assert_array_equal(trajectory[:steps], cell[:steps], err_msg=f"holdout {setting.name}")


ANT_FEET = {4, 7, 10, 13}  # left_ankle, right_ankle, third_ankle, fourth_ankle: the geoms that end the legs


def _ant_trajectory(setting: DynamicsSetting, controls: np.ndarray) -> np.ndarray:
    """qpos after each env step (5 physics steps, Ant-v5's frame skip), until a geom other than a foot touches."""
    return _trajectory_on_feet("ant", setting, controls, ANT_FEET, physics_steps=5)


def test_ant_holdouts_are_four_settings():
    """REFERENCE 3, "What the Ant holdouts measure": only Ant-v5's floor collides with the other geoms, and
    while the robot is up only the four feet touch it. Tests B, D, E and H raise no foot's friction, so they
    run the grid cell of friction 0.1 at nominal mass, step for step; C and F raise the same foot (4) and run
    alike; A (foot 7) and G (feet 4 and 7) are settings of their own."""
    controls = np.random.default_rng(0).uniform(-0.3, 0.3, (300, 8))
    cell = _ant_trajectory(DynamicsSetting.scaled(friction=0.1), controls)
    tests = {setting.name: _ant_trajectory(setting, controls) for setting in holdout_settings("ant")}
    assert len(cell) > 100 and all(len(trajectory) > 100 for trajectory in tests.values())
    for name in "BDEH":
        steps = min(len(tests[name]), len(cell))
        np.testing.assert_array_equal(tests[name][:steps], cell[:steps], err_msg=f"holdout {name}")
    steps = min(len(tests["C"]), len(tests["F"]))
    np.testing.assert_array_equal(tests["C"][:steps], tests["F"][:steps])
    for name in "ACG":
        steps = min(len(tests[name]), len(cell))
        assert np.abs(tests[name][:steps] - cell[:steps]).max() > 0.1, f"holdout {name} runs like the cell"
    steps = min(len(tests["A"]), len(tests["G"]), len(tests["C"]))
    assert np.abs(tests["A"][:steps] - tests["G"][:steps]).max() > 0.1
    assert np.abs(tests["A"][:steps] - tests["C"][:steps]).max() > 0.1


def test_halfcheetah_holdouts_are_five_settings():
    """REFERENCE 3, "What the HalfCheetah holdouts measure": B and D raise the floor, and every contact runs at
    max(geom, floor): the grid cell of friction 0.9, step for step whatever touches. While only the feet (5
    bfoot, 8 ffoot) touch the floor, F (both feet) runs that cell too, A and G (neither foot) the cell of 0.1,
    E and H (the front foot) alike; C (the back foot) is a setting of its own. On its back, only B and D are
    still the cell."""
    controls = np.random.default_rng(0).uniform(-0.5, 0.5, (300, 6))
    feet = {5, 8}
    cells = {scale: _trajectory_on_feet("halfcheetah", DynamicsSetting.scaled(friction=scale), controls, feet, 5)
             for scale in (0.1, 0.9)}
    tests = {setting.name: _trajectory_on_feet("halfcheetah", setting, controls, feet, 5)
             for setting in holdout_settings("halfcheetah")}
    assert all(len(trajectory) == len(controls) for trajectory in (*cells.values(), *tests.values()))
    for names, reference in (("BDF", cells[0.9]), ("AG", cells[0.1]), ("H", tests["E"])):
        for name in names:
            np.testing.assert_array_equal(tests[name], reference, err_msg=f"holdout {name}")
    for name in "CE":
        assert min(np.abs(tests[name] - cell).max() for cell in cells.values()) > 0.1
    assert np.abs(tests["C"] - tests["E"]).max() > 0.1
    # on its back (rooty = pi: torso, head and a thigh on the floor, as a flipped seed runs), B and D still are
    # the cell of 0.9, and F no longer is
    flipped = {}
    for name, setting in [("cell", DynamicsSetting.scaled(friction=0.9)),
                          *((s.name, s) for s in holdout_settings("halfcheetah") if s.name in "BDF")]:
        model = nominal_model("halfcheetah").__copy__()
        apply_dynamics(model, nominal_model("halfcheetah"), *setting.resolve("halfcheetah"))
        data = mujoco.MjData(model)
        data.qpos[2] = np.pi
        positions, touched = [], set()
        for control in np.random.default_rng(1).uniform(-1.0, 1.0, (300, 6)):
            data.ctrl[:] = control
            mujoco.mj_step(model, data, nstep=5)
            touched |= {int(g) for c in data.contact[:data.ncon] for g in (c.geom1, c.geom2)}
            positions.append(data.qpos.copy())
        assert touched - {0} - feet, "the flipped cheetah touches the floor with its feet alone"
        flipped[name] = np.array(positions)
    np.testing.assert_array_equal(flipped["B"], flipped["cell"])
    np.testing.assert_array_equal(flipped["D"], flipped["cell"])
    assert np.abs(flipped["F"] - flipped["cell"]).max() > 0.01


@pytest.mark.parametrize("bad,message", [
    (dict(robot="walker"), "unknown robot"),
    (dict(num_envs=0), "num_envs must be a positive integer"),
    (dict(num_envs=-3), "num_envs must be a positive integer"),
    (dict(num_envs=2.5), "num_envs must be a positive integer"),
    (dict(num_envs=True), "num_envs must be a positive integer"),
    (dict(adversary_strength=-0.1), "adversary_strength must be >= 0"),
    (dict(dynamics=DynamicsSetting(geom_friction_scales=(("tail", 2.0),))), "unknown geom 'tail'"),
    (dict(dynamics=DynamicsSetting(body_mass_scales=((99, 2.0),))), "unknown body 99"),
    (dict(robot="ant", backend="batch"), "reads contact forces"),
    (dict(backend="gpu"), "unknown physics backend"),
])
def test_bad_input_gives_clear_errors(bad, message):
    kwargs = dict(robot="hopper", num_envs=2)
    kwargs.update(bad)
    with pytest.raises(ValueError, match=message):
        RobotBatch(kwargs.pop("robot"), kwargs.pop("num_envs"), **kwargs)


def test_unknown_geom_error_names_valid_choices():
    with pytest.raises(ValueError, match="0=floor, 1=torso_geom"):
        DynamicsSetting(geom_friction_scales=(("tail", 2.0),)).resolve("hopper")


@pytest.mark.parametrize("kwargs,message", [
    (dict(friction_scale=0.0), "positive"),
    (dict(friction_scale=-1.0), "positive"),
    (dict(body_mass_scales=(("torso", float("nan")),)), "positive"),
])
def test_bad_scales(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DynamicsSetting(**kwargs)


def test_impossible_ranges():
    from rap.envs.dynamics import grid_values
    with pytest.raises(ValueError, match="impossible"):
        grid_values((1.3, 0.7))
    with pytest.raises(ValueError, match="impossible"):
        grid_values((-0.1, 0.7))
    with pytest.raises(ValueError, match="at least one friction value"):
        DomainRandomization(friction_values=(), mass_values=(1.0,))
    with pytest.raises(ValueError, match="unknown friction range 'ugly'"):
        validation_grid("halfcheetah", "ugly")


def test_set_state_matches_gymnasium_set_state():
    sim = RobotBatch("halfcheetah", 2, seed=0, observe_previous_action=False)
    sim.reset()
    env = gym.make("HalfCheetah-v5")
    env.reset(seed=0)
    qpos = env.unwrapped.init_qpos + 0.05
    qvel = env.unwrapped.init_qvel - 0.3
    env.unwrapped.set_state(qpos, qvel)
    sim.set_state(np.stack([qpos, qpos]), np.stack([qvel, qvel]))
    np.testing.assert_allclose(sim.observe()[0], env.unwrapped._get_obs())
    for bad in [(qpos, qvel), (np.stack([qpos, qpos]), qvel), (qpos, np.stack([qvel, qvel]))]:
        with pytest.raises(ValueError, match="set_state needs qpos"):
            sim.set_state(*bad)


def test_gymnasium_registration_and_vector_env():
    env = gym.make("rap/HalfCheetah-v5", observe_previous_action=False)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (17,)
    envs = gym.make_vec("rap/Hopper-v5", num_envs=3, vectorization_mode="vector_entry_point",
                        adversary=lambda obs: np.ones((len(obs), 3)), adversary_strength=0.1,
                        max_episode_steps=4)
    assert isinstance(envs, gym.vector.VectorEnv)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, _ = envs.reset(seed=0)
    for _ in range(4):
        obs, reward, terminated, truncated, info = envs.step(np.zeros((3, 3)))
    assert truncated.all() and info["_final_obs"].all()
    np.testing.assert_allclose(info["final_obs"][:, -3:], 0.1)
    qpos = np.tile(nominal_model("hopper").qpos0, (3, 1))
    envs.set_state(qpos, np.zeros((3, 6)))
    envs.close()


def test_generic_wrapper_applies_dynamics_and_adversary_to_any_mujoco_env():
    base = gym.make("Walker2d-v5")
    nominal_friction = base.unwrapped.model.geom_friction.copy()
    env = RobustnessWrapper(base, dynamics=DynamicsSetting.scaled(friction=0.5, torso_mass=2.0),
                            adversary=lambda obs: np.ones(6), adversary_strength=0.2)
    for _ in range(3):  # never compounding
        obs, info = env.reset(seed=0)
    np.testing.assert_allclose(env.unwrapped.model.geom_friction, nominal_friction * 0.5)
    assert obs.shape == (17 + 6,)
    obs, *_ = env.step(np.full(6, 0.9))
    np.testing.assert_allclose(obs[-6:], 1.1)
    with pytest.raises(ValueError, match="adversary_strength"):
        RobustnessWrapper(gym.make("Walker2d-v5"), adversary=lambda o: o)
    with pytest.raises(ValueError, match="unknown body 'pelvis'"):
        RobustnessWrapper(gym.make("Walker2d-v5"), dynamics=DynamicsSetting(body_mass_scales=(("pelvis", 2.0),)))


# ---------------------------------------------------------------------------- the robots the paper did not run
@pytest.mark.parametrize("robot_name", ["hopper", "halfcheetah", "ant", "walker2d", "swimmer", "humanoid"])
def test_action_bound_is_the_ctrlrange_and_gymnasium_action_space(robot_name):
    robot = get_robot(robot_name)
    model = nominal_model(robot_name)
    assert model.actuator_ctrllimited.all()
    np.testing.assert_array_equal(model.actuator_ctrlrange, [[-robot.action_bound, robot.action_bound]] * model.nu)
    ours, theirs = gym.make(f"rap/{robot.gymnasium_id}").action_space, gym.make(robot.gymnasium_id).action_space
    assert ours == theirs


def test_humanoid_clips_the_agent_to_its_bound_and_adds_the_adversary():
    sim = RobotBatch("humanoid", 1, seed=0)
    composed = sim.compose_action(np.full((1, 17), 1.0), np.full((1, 17), -1.0))
    np.testing.assert_allclose(composed, 0.4 - sim.robot.adversary_strength)


def test_new_robots_holdouts_are_eight_geom_sets_of_their_model():
    for robot_name in ("walker2d", "swimmer", "humanoid"):
        robot = get_robot(robot_name)
        assert [name for name, _ in robot.holdouts] == list("ABCDEFGH")
        ngeom = nominal_model(robot_name).ngeom
        assert all(0 <= g < ngeom for _, geoms in robot.holdouts for g in geoms)
        assert len({frozenset(geoms) for _, geoms in robot.holdouts}) == 8
    # Walker2d: A-D are Hopper's tests on the same five geoms, E-H Hopper's with the right leg mirrored left
    walker, hopper = get_robot("walker2d"), get_robot("hopper")
    assert walker.holdouts[:4] == hopper.holdouts[:4]
    mirror = {2: 5, 3: 6, 4: 7}
    assert [tuple(mirror.get(g, g) for g in geoms) for _, geoms in hopper.holdouts[4:]] == \
        [geoms for _, geoms in walker.holdouts[4:]]
    friction, _ = {s.name: s for s in holdout_settings("walker2d")}["E"].resolve("walker2d")
    np.testing.assert_allclose(friction, [0.7, 1.3, 0.7, 0.7, 0.7, 0.7, 0.7, 1.3])


def test_swimmer_friction_changes_nothing():
    """REFERENCE 3: no geom of swimmer.xml collides, so its friction axis and holdouts equal the nominal model."""
    trajectories = []
    for setting in (DynamicsSetting(), DynamicsSetting.scaled(friction=0.1), holdout_settings("swimmer")[0]):
        sim = RobotBatch("swimmer", 2, dynamics=setting, seed=0)
        sim.reset()
        rng = np.random.default_rng(0)
        trajectories.append(np.stack([sim.step(rng.uniform(-1, 1, (2, 2))).obs for _ in range(100)]))
    np.testing.assert_array_equal(trajectories[1], trajectories[0])
    np.testing.assert_array_equal(trajectories[2], trajectories[0])
    heavy = RobotBatch("swimmer", 2, dynamics=DynamicsSetting.scaled(torso_mass=1.5), seed=0)
    heavy.reset()
    rng = np.random.default_rng(0)
    assert not np.allclose(np.stack([heavy.step(rng.uniform(-1, 1, (2, 2))).obs for _ in range(100)]),
                           trajectories[0])


@pytest.mark.parametrize("env_id", ["rap/Walker2d-v5", "rap/Swimmer-v5", "rap/Humanoid-v5"])
def test_new_gymnasium_ids_make_and_step(env_id):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    sizes = {"rap/Walker2d-v5": 17 + 6, "rap/Swimmer-v5": 8 + 2, "rap/Humanoid-v5": 348 + 17}
    assert obs.shape == (sizes[env_id],)
    obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert obs.shape == (sizes[env_id],) and np.isfinite(reward)
    env.close()


@pytest.mark.parametrize("robot_name,track", [("hopper", None), ("halfcheetah", "torso")])
def test_batch_reset_by_saved_rows_equals_mujocos_reset(robot_name, track):
    """BatchPhysics.reset copies saved default state rows instead of calling the C reset (and skips the forward
    when no derived field is read); the states, and the tracked body's xpos, must stay bit-identical to
    Batch.reset + state writes + forward, through resets mid-rollout and under changed dynamics."""
    from mujoco.batch import Batch

    from rap.sim.physics import BatchPhysics

    model = nominal_model(robot_name)
    track_id = None if track is None else mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, track)
    ours = BatchPhysics(model, 6, 2, track_body=track_id)
    reference = Batch(model, nsim=6, nthread=2)
    ref_qpos, ref_qvel, ref_ctrl = reference.bind("qpos"), reference.bind("qvel"), reference.bind("ctrl")
    ref_xpos = reference.bind("xpos")
    reference.reset()
    friction = np.tile(model.geom_friction * 0.6, (3, 1, 1))
    ours.set_dynamics(np.array([0, 2, 4]), {"geom_friction": friction})
    reference.expand("geom_friction")[[0, 2, 4]] = friction
    rng = np.random.default_rng(0)
    stepped = 0
    for t in range(40):
        ctrl = rng.uniform(-1, 1, size=(6, model.nu))
        ours.step(ctrl, 4)
        ref_ctrl[:] = ctrl
        reference.step(nstep=4)
        if t % 7 == 3:  # reset a changing subset, as a rollout's finished episodes are
            ids = np.flatnonzero(rng.random(6) < 0.5)
            qpos = model.qpos0 + rng.uniform(-0.1, 0.1, size=(len(ids), model.nq))
            qvel = rng.uniform(-0.1, 0.1, size=(len(ids), model.nv))
            ours.reset(ids, qpos, qvel)
            reference.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
            ref_qpos[ids], ref_qvel[ids] = qpos, qvel
            reference.forward(ids)
            stepped += len(ids)
        np.testing.assert_array_equal(ours._state, reference.state)
        if track_id is not None:
            np.testing.assert_array_equal(ours.body_xpos(), ref_xpos[:, track_id])
    assert stepped > 0


def _health_cases(robot_name: str, init_qpos: np.ndarray, init_qvel: np.ndarray) -> list[tuple[np.ndarray, ...]]:
    """States `(qpos, qvel)` on and either side of each bound of the robot's health rule (Gymnasium v5's
    `is_healthy`), one change at a time from the initial state."""
    cases = [(init_qpos.copy(), init_qvel.copy())]

    def changed(qpos_at=None, qvel_at=None, value=0.0):
        qpos, qvel = init_qpos.copy(), init_qvel.copy()
        if qpos_at is not None:
            qpos[qpos_at] = value
        if qvel_at is not None:
            qvel[qvel_at] = value
        return qpos, qvel

    if robot_name in ("hopper", "walker2d"):
        z_lo, z_hi = (0.7, np.inf) if robot_name == "hopper" else (0.8, 2.0)
        angle = 0.2 if robot_name == "hopper" else 1.0
        for value in (z_lo - 0.01, z_lo, z_lo + 0.01, min(z_hi, 5.0) - 0.01, min(z_hi, 5.0), min(z_hi, 5.0) + 0.01):
            cases.append(changed(qpos_at=1, value=value))
        for value in (-angle - 0.01, -angle, -angle + 0.01, angle - 0.01, angle, angle + 0.01):
            cases.append(changed(qpos_at=2, value=value))
        for k in (3, len(init_qpos) - 1):  # the joint angles count in Hopper's state range
            for value in (-100.5, -100.0, -99.5, 99.5, 100.0, 100.5):
                cases.append(changed(qpos_at=k, value=value))
        for k in (0, 2, len(init_qvel) - 1):  # every velocity counts, the root's too
            for value in (-100.5, -100.0, -99.5, 99.5, 100.0, 100.5):
                cases.append(changed(qvel_at=k, value=value))
    else:  # Ant's and Humanoid's torso height, Ant's finite state
        z_lo, z_hi = (0.2, 1.0) if robot_name == "ant" else (1.0, 2.0)
        for value in (z_lo - 0.01, z_lo, z_lo + 0.01, z_hi - 0.01, z_hi, z_hi + 0.01):
            cases.append(changed(qpos_at=2, value=value))
        cases.append(changed(qvel_at=3, value=np.inf))
        cases.append(changed(qvel_at=len(init_qvel) - 1, value=-np.inf))
    return cases


@pytest.mark.parametrize("robot_name, env_id", [("hopper", "Hopper-v5"), ("walker2d", "Walker2d-v5"),
                                                ("ant", "Ant-v5"), ("humanoid", "Humanoid-v5")])
def test_health_equals_gymnasiums_is_healthy_on_each_side_of_each_bound(robot_name, env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    cases = _health_cases(robot_name, env.init_qpos, env.init_qvel)
    expected = []
    with np.errstate(all="ignore"):
        for qpos, qvel in cases:
            env.set_state(qpos, qvel)
            expected.append(bool(env.is_healthy))
        sim = RobotBatch(robot_name, len(cases), seed=0, backend="threads")
        sim.reset()
        sim.set_state(np.stack([q for q, _ in cases]), np.stack([v for _, v in cases]))
        healthy = sim._healthy()
    assert healthy.tolist() == expected
    assert 3 <= sum(expected) < len(expected) - 2  # the cases reach both sides


@pytest.mark.parametrize("backend", ["batch", "threads"])
def test_a_setting_writes_every_field_it_changes_and_an_env_that_leaves_it_returns_to_nominal(backend):
    nominal = nominal_model("hopper")
    setting = DynamicsSetting(name="changed", parameters=(
        ParameterChange("gravity", None, 0.5), ParameterChange("gear", None, 1.4),
        ParameterChange("damping", None, 2.0), ParameterChange("mass_inertia", "thigh", 1.5)))
    expected, nominal_values = setting.model_fields("hopper"), DynamicsSetting().model_fields(nominal)
    fields = ("body_inertia", "opt.gravity", "actuator_gear", "dof_damping")
    for name in fields:  # each differs from nominal, so the checks below can tell a write from none
        assert not np.array_equal(expected[name], nominal_values[name]), name

    class Alternating:  # the changed setting, then nominal, then changed, ...: one per episode
        def __init__(self):
            self.draws = 0

        def sample(self, rng, n):
            self.draws += 1
            return [setting if self.draws % 2 == 1 else DynamicsSetting()] * n

    sim = RobotBatch("hopper", 2, dynamics=Alternating(), seed=0, max_episode_steps=1, backend=backend)
    sim.reset()
    for name in fields:
        np.testing.assert_allclose(sim.physics.dynamics(name),
                                   np.broadcast_to(expected[name], (2,) + expected[name].shape))
    sim.step(np.zeros((2, 3)))  # each env's episode ends: the next is nominal
    for name in fields:
        np.testing.assert_allclose(sim.physics.dynamics(name),
                                   np.broadcast_to(nominal_values[name], (2,) + nominal_values[name].shape))


def test_a_fixed_env_beside_randomised_ones_keeps_its_setting_and_the_others_still_draw():
    fixed = DynamicsSetting.scaled(friction=0.7, torso_mass=1.3)
    dr = DomainRandomization.for_robot("hopper")
    sim = RobotBatch("hopper", 3, dynamics=[fixed, dr, dr], seed=0, max_episode_steps=1)
    sim.reset()
    drawn = [set(), set()]
    for _ in range(6):  # every env's episode ends at each step
        sim.step(np.zeros((3, 3)))
        assert sim.settings[0] == fixed
        for k in (0, 1):
            drawn[k].add(sim.settings[1 + k])
    assert min(map(len, drawn)) > 3  # a new cell at (almost) every episode, for both randomised envs


@pytest.mark.parametrize("cpus, threads", [(None, 1), (1, 1), (2, 2), (8, 8), (64, 8)])
def test_default_physics_threads_follow_the_cpus_up_to_eight(monkeypatch, cpus, threads):
    from rap.sim import batched

    monkeypatch.setattr(batched.os, "cpu_count", lambda: cpus)
    assert batched.default_num_threads() == threads


@pytest.mark.parametrize("robot_name, distribution", [("hopper", "uniform"), ("halfcheetah", "normal")])
def test_reset_velocities_follow_the_robots_distribution(robot_name, distribution):
    """Gymnasium v5: Hopper draws qvel uniform in [-scale, scale], HalfCheetah scale * N(0, 1) (REFERENCE 4)."""
    scale = get_robot(robot_name).reset_noise.scale
    sim = RobotBatch(robot_name, 400, seed=0)
    sim.reset()
    beyond = np.mean(np.abs(sim.physics.qvel) > scale)
    if distribution == "uniform":
        assert beyond == 0.0 and np.abs(sim.physics.qvel).max() > 0.9 * scale
    else:
        assert 0.25 < beyond < 0.40  # P(|N(0, 1)| > 1) = 0.317


def test_episode_totals_are_reported_at_an_episodes_end_and_zero_elsewhere():
    sim = RobotBatch("hopper", 3, seed=0, max_episode_steps=4)
    sim.reset()
    total, length = np.zeros(3), np.zeros(3, dtype=int)
    ends = 0
    for t in range(9):
        result = sim.step(np.full((3, 3), 0.5 * (t % 3 - 1)))
        total += result.reward
        length += 1
        np.testing.assert_allclose(result.episode_return, np.where(result.done, total, 0.0), rtol=1e-12)
        np.testing.assert_array_equal(result.episode_length, np.where(result.done, length, 0))
        ends += int(result.done.sum())
        total[result.done], length[result.done] = 0.0, 0
    assert ends >= 6  # two time-limit ends per env, at least


@pytest.mark.parametrize("robot_name, env_id", [("hopper", "Hopper-v5"), ("halfcheetah", "HalfCheetah-v5")])
def test_a_seeded_reset_draws_gymnasiums_initial_state(robot_name, env_id):
    """One env seeded s starts where Gymnasium's env reset with seed s does: both draw qpos then qvel from
    numpy's PCG64 seeded through a SeedSequence of s, around the model's initial state."""
    env = gym.make(env_id).unwrapped
    for seed in (0, 7):
        env.reset(seed=seed)
        sim = RobotBatch(robot_name, 1, seed=seed)
        sim.reset()
        np.testing.assert_array_equal(sim.physics.qpos[0], env.data.qpos)
        np.testing.assert_array_equal(sim.physics.qvel[0], env.data.qvel)


@pytest.mark.parametrize("previous_action", [True, False])
def test_obs_dim_is_the_observations_width(previous_action):
    sim = RobotBatch("hopper", 2, seed=0, observe_previous_action=previous_action)
    assert sim.obs_dim == sim.reset().shape[1] == 11 + 3 * previous_action


def test_the_robot_and_size_may_be_named_and_every_option_must_be():
    sim = RobotBatch(robot="hopper", num_envs=2, seed=0)
    assert sim.num_envs == 2 and sim.robot.name == "hopper"
    with pytest.raises(TypeError):
        RobotBatch("hopper", 2, None)  # dynamics and the rest are keyword-only
