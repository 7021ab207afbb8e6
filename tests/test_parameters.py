"""Dynamics parameters by name (issue 13, part 1): each kind changes exactly the model fields and elements it
names, from the nominal values, identically on both physics backends; bad names fail in one line."""

import copy

import mujoco
import numpy as np
import pytest

from rap.envs import DYNAMICS_FIELDS, DynamicsSetting, ParameterChange, apply_setting
from rap.envs.dynamics import nominal_fields
from rap.envs.robots import nominal_model
from rap.sim import RobotBatch

HOPPER = nominal_model("hopper")


def changed_entries(setting: DynamicsSetting, model=HOPPER) -> dict[str, list[tuple]]:
    """Per field, the indices whose value differs from nominal."""
    fields, nominal = setting.model_fields(model), nominal_fields(model)
    return {name: sorted(map(tuple, np.argwhere(~np.isclose(fields[name], nominal[name], rtol=0, atol=0))))
            for name in DYNAMICS_FIELDS if not np.array_equal(fields[name], nominal[name])}


def one(*changes) -> DynamicsSetting:
    return DynamicsSetting(name="test", parameters=changes)


def test_mass_changes_one_body_mass_and_keeps_its_inertia():
    setting = one(ParameterChange("mass", "thigh", 1.5))
    assert changed_entries(setting) == {"body_mass": [(2,)]}
    assert setting.model_fields(HOPPER)["body_mass"][2] == pytest.approx(1.5 * HOPPER.body_mass[2])


def test_mass_inertia_scales_the_inertia_alike_and_an_absolute_mass_sets_kilograms():
    setting = one(ParameterChange("mass_inertia", "torso", 2.0, absolute=True))
    fields = setting.model_fields(HOPPER)
    assert changed_entries(setting) == {"body_mass": [(1,)], "body_inertia": [(1, 0), (1, 1), (1, 2)]}
    ratio = 2.0 / HOPPER.body_mass[1]
    assert fields["body_mass"][1] == 2.0
    np.testing.assert_allclose(fields["body_inertia"][1], HOPPER.body_inertia[1] * ratio)


def test_friction_scale_is_the_whole_row_and_an_absolute_friction_is_the_sliding_coefficient():
    scaled = one(ParameterChange("friction", "foot_geom", 0.5))
    assert changed_entries(scaled) == {"geom_friction": [(4, 0), (4, 1), (4, 2)]}
    absolute = one(ParameterChange("friction", "floor", 0.3, absolute=True))
    assert changed_entries(absolute) == {"geom_friction": [(0, 0)]}
    assert absolute.model_fields(HOPPER)["geom_friction"][0, 0] == 0.3
    every = one(ParameterChange("friction", None, 2.0))
    assert len(changed_entries(every)["geom_friction"]) == 3 * HOPPER.ngeom


def test_gravity_gear_and_damping():
    gravity = one(ParameterChange("gravity", None, 0.5))
    assert changed_entries(gravity) == {"opt.gravity": [(2,)]}
    assert gravity.model_fields(HOPPER)["opt.gravity"][2] == pytest.approx(-9.81 * 0.5)
    magnitude = one(ParameterChange("gravity", None, 3.7, absolute=True)).model_fields(HOPPER)["opt.gravity"]
    np.testing.assert_allclose(magnitude, [0, 0, -3.7])
    # Hopper's motors have no names: an actuator by the joint it drives
    gear = one(ParameterChange("gear", "leg_joint", 0.6))
    assert changed_entries(gear) == {"actuator_gear": [(1, 0)]}
    assert gear.model_fields(HOPPER)["actuator_gear"][1, 0] == pytest.approx(120.0)
    damping = one(ParameterChange("damping", "foot_joint", 3.0))
    assert changed_entries(damping) == {"dof_damping": [(5,)]}
    # a free joint has six degrees of freedom
    ant = nominal_model("ant")
    free = one(ParameterChange("damping", "root", 0.7, absolute=True))
    assert changed_entries(free, ant) == {"dof_damping": [(d,) for d in range(6)]}


def test_changes_are_from_nominal_never_compounding_and_a_later_change_replaces_an_earlier_one():
    setting = one(ParameterChange("mass", "torso", 2.0), ParameterChange("mass", "torso", 1.5))
    assert setting.model_fields(HOPPER)["body_mass"][1] == pytest.approx(1.5 * HOPPER.body_mass[1])
    model = nominal_model("hopper").__copy__()
    for _ in range(3):
        apply_setting(model, HOPPER, setting)
    assert model.body_mass[1] == pytest.approx(1.5 * HOPPER.body_mass[1])
    # the paper's scales first, then the parameters
    paper = DynamicsSetting(friction_scale=0.5, parameters=(ParameterChange("friction", "floor", 0.9, True),))
    friction = paper.model_fields(HOPPER)["geom_friction"]
    assert friction[0, 0] == 0.9 and friction[0, 1] == pytest.approx(0.5 * HOPPER.geom_friction[0, 1])
    assert friction[1, 0] == pytest.approx(0.5 * HOPPER.geom_friction[1, 0])


@pytest.mark.parametrize("backend", ["batch", "threads"])
def test_the_simulator_writes_the_fields_and_an_env_returns_to_nominal(backend):
    gravity = one(ParameterChange("gravity", None, 0.5), ParameterChange("gear", None, 0.8))
    sim = RobotBatch("hopper", 3, dynamics=[gravity, DynamicsSetting(), gravity], seed=0, backend=backend)
    sim.reset()
    g = sim.physics.dynamics("opt.gravity")
    np.testing.assert_allclose(g[:, 2], [-9.81 * 0.5, -9.81, -9.81 * 0.5])
    np.testing.assert_allclose(sim.physics.dynamics("actuator_gear")[:, 0, 0], [160.0, 200.0, 160.0])
    sim.close()


def test_both_backends_step_the_changed_physics_identically_and_it_differs_from_nominal():
    setting = one(ParameterChange("gravity", None, 0.6), ParameterChange("damping", None, 4.0),
                  ParameterChange("mass_inertia", "foot", 1.4))
    actions = np.random.default_rng(0).uniform(-1, 1, size=(40, 2, 3))
    trajectories = {}
    for name, backend, dynamics in (("batch", "batch", setting), ("threads", "threads", setting),
                                    ("nominal", "batch", None)):
        sim = RobotBatch("hopper", 2, dynamics=dynamics, seed=1, backend=backend, autoreset=False)
        sim.reset()
        trajectories[name] = np.stack([sim.step(a).obs for a in actions])
        sim.close()
    np.testing.assert_allclose(trajectories["batch"], trajectories["threads"], atol=1e-9, rtol=0)
    assert np.abs(trajectories["batch"] - trajectories["nominal"]).max() > 1e-2


@pytest.mark.parametrize("change, message", [
    (dict(kind="size", target="torso", value=1.1), "unknown parameter 'size'; choose one of mass"),
    (dict(kind="mass", target="torso", value=0.0), "mass scale must be finite and > 0"),
    (dict(kind="gravity", target="floor", value=1.0), "gravity has no target element"),
    (dict(kind="mass", target=None, value=3.0, absolute=True), "an absolute mass names its body"),
    (dict(kind="damping", target=None, value=2.0, absolute=True), "an absolute damping names its joints"),
])
def test_bad_changes_are_refused_in_one_line(change, message):
    with pytest.raises(ValueError, match=message):
        ParameterChange(**change)


def test_an_unknown_element_names_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown body 'tail' for hopper; valid bodies .*1=torso"):
        one(ParameterChange("mass", "tail", 1.2)).model_fields("hopper")
    with pytest.raises(ValueError, match=r"unknown actuator 'hip' .*the joint an actuator drives"):
        one(ParameterChange("gear", "hip", 1.2)).model_fields("hopper")
    with pytest.raises(ValueError, match="unknown body 'tail'"):
        RobotBatch("hopper", 1, dynamics=one(ParameterChange("mass", "tail", 1.2)))


def test_a_gymnasium_env_reads_the_same_fields_and_no_derived_constant_changes():
    """What a Gymnasium user sees writing the fields: apply_setting changes the named fields and leaves MuJoCo's
    derived constants (mj_setConst's body_subtreemass, dof_invweight0) at their nominal values."""
    model = nominal_model("hopper").__copy__()
    setting = one(ParameterChange("mass_inertia", "torso", 2.0))
    apply_setting(model, HOPPER, setting)
    assert model.body_mass[1] == pytest.approx(2 * HOPPER.body_mass[1])
    np.testing.assert_array_equal(model.body_subtreemass, HOPPER.body_subtreemass)
    np.testing.assert_array_equal(model.dof_invweight0, HOPPER.dof_invweight0)
    reference = nominal_model("hopper").__copy__()
    reference.body_mass[1] *= 2
    reference.body_inertia[1] *= 2
    data, expected = mujoco.MjData(model), mujoco.MjData(reference)
    for d, m in ((data, model), (expected, reference)):
        mujoco.mj_step(m, d, 200)
    np.testing.assert_array_equal(data.qpos, expected.qpos)


# ------------------------------------------------------------------ the rules the mutation pass found unchecked
def test_a_change_is_labelled_by_kind_target_value_and_whether_it_is_a_scale():
    assert ParameterChange("mass", "torso", 1.3).label == "mass[torso]=1.3x"
    assert ParameterChange("friction", "floor", 0.4, absolute=True).label == "friction[floor]=0.4"
    assert ParameterChange("gravity", None, 0.8).label == "gravity=0.8x"


def test_element_zero_is_an_index_like_any_other():
    fields = one(ParameterChange("friction", 0, 0.5)).model_fields(HOPPER)  # geom 0 is Hopper's floor
    np.testing.assert_allclose(fields["geom_friction"][0], 0.5 * HOPPER.geom_friction[0])
    np.testing.assert_array_equal(fields["geom_friction"][1:], HOPPER.geom_friction[1:])


def test_only_an_actuator_may_be_named_by_its_joint():
    gear = one(ParameterChange("gear", "thigh_joint", 2.0)).model_fields(HOPPER)["actuator_gear"]
    assert gear[0, 0] == 2.0 * HOPPER.actuator_gear[0, 0] and np.array_equal(gear[1:], HOPPER.actuator_gear[1:])
    with pytest.raises(ValueError, match="unknown body 'thigh_joint'"):
        one(ParameterChange("mass", "thigh_joint", 1.5)).model_fields(HOPPER)


def test_a_ball_joints_damping_covers_its_three_degrees_of_freedom():
    model = mujoco.MjModel.from_xml_string("""
        <mujoco><worldbody><body><freejoint/><geom size="0.1"/>
          <body pos="0 0 0.3"><joint name="ball" type="ball" damping="1"/><geom size="0.1"/>
            <body pos="0 0 0.3"><joint name="hinge" type="hinge" damping="1"/><geom size="0.1"/></body>
          </body></body></worldbody></mujoco>""")
    damping = one(ParameterChange("damping", "ball", 3.0)).model_fields(model)["dof_damping"]
    np.testing.assert_array_equal(damping, [0, 0, 0, 0, 0, 0, 3, 3, 3, 1])  # free (6), ball (3), hinge (1)


def test_a_scaled_cell_names_its_torso_mass_only_when_it_changes():
    assert DynamicsSetting.scaled() == DynamicsSetting(name="m1.00_f1.00")
    assert DynamicsSetting.scaled(torso_mass=2.0).body_mass_scales == (("torso", 2.0),)
    assert DynamicsSetting.scaled(friction=0.7).body_mass_scales == ()
    assert DynamicsSetting.scaled(0.7, 1.3).is_scaled_grid_cell
    assert not DynamicsSetting(geom_friction_scales=((0, 1.3),)).is_scaled_grid_cell
    assert not one(ParameterChange("gravity", None, 0.8)).is_scaled_grid_cell


def test_apply_dynamics_writes_nominal_times_the_scales():
    from rap.envs.dynamics import apply_dynamics

    model = copy.deepcopy(HOPPER)  # the cached nominal model stays untouched
    friction, mass = np.linspace(0.5, 1.5, model.ngeom), np.linspace(0.6, 1.4, model.nbody)
    for _ in range(2):  # twice: from nominal, never compounding
        apply_dynamics(model, HOPPER, friction, mass)
    np.testing.assert_allclose(model.geom_friction, HOPPER.geom_friction * friction[:, None])
    np.testing.assert_allclose(model.body_mass, HOPPER.body_mass * mass)


def test_a_grid_axis_may_hold_one_value_or_a_range_of_one_point():
    from rap.envs.dynamics import grid_values

    np.testing.assert_array_equal(grid_values((0.7, 1.3), 1), [0.7])
    np.testing.assert_array_equal(grid_values((1.0, 1.0), 3), [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="at least one value"):
        grid_values((0.7, 1.3), 0)


@pytest.mark.parametrize("text, friction, mass", [("friction=0.8,torso_mass=1.2", 0.8, 1.2),
                                                  ("torso_mass=1.2", 1.0, 1.2), ("friction=0.8", 0.8, 1.0),
                                                  ("m1.20_f0.80", 0.8, 1.2)])
def test_a_setting_parses_from_its_command_line_form(text, friction, mass):
    from rap.envs.dynamics import parse_setting

    setting = parse_setting(text, "hopper")
    assert setting.friction_scale == friction and setting.mass_scale == mass


@pytest.mark.parametrize("text, message", [("friction0.8", "does not parse"), ("gravity=0.8", "does not parse"),
                                           ("friction=0.8,friction=0.9", "twice"),
                                           ("friction=-1", "positive scale"), ("torso_mass=0", "positive scale"),
                                           ("friction=abc", "not a number")])
def test_a_bad_setting_text_is_refused_in_one_line(text, message):
    from rap.envs.dynamics import parse_setting

    with pytest.raises(ValueError, match=message) as error:
        parse_setting(text, "hopper")
    assert "\n" not in str(error.value)


def test_samplers_are_frozen_since_one_is_shared_by_every_env():
    import dataclasses

    from rap.envs import DomainRandomization
    from rap.envs.dynamics import FixedDynamics

    for sampler in (FixedDynamics(), DomainRandomization.for_robot("hopper")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            sampler.torso_body = "thigh"


def test_a_robot_files_holdouts_are_the_tests_it_names():
    from rap.envs import holdout_settings

    tests = holdout_settings("examples/robots/inverted-double-pendulum.toml")
    assert [t.name for t in tests] == ["A", "B", "C", "D"]  # its own four, not the paper's A-H
    assert len(holdout_settings("hopper")) == 8


@pytest.mark.parametrize("friction, mass", [((0.0,), (1.0,)), ((1.0,), (-0.5,)), ((float("nan"),), (1.0,)),
                                            ((1.0,), (float("inf"),))])
def test_domain_randomization_refuses_a_scale_that_is_not_positive_and_finite(friction, mass):
    from rap.envs import DomainRandomization

    with pytest.raises(ValueError, match="scales must be positive"):
        DomainRandomization(friction_values=friction, mass_values=mass)


def test_mass_inertia_scales_a_light_bodys_inertia_too_and_every_body_but_the_world():
    model = mujoco.MjModel.from_xml_string("""
        <mujoco><worldbody><body name="light"><freejoint/>
          <inertial pos="0 0 0" mass="0.5" diaginertia="0.01 0.02 0.03"/></body></worldbody></mujoco>""")
    fields = one(ParameterChange("mass_inertia", "light", 2.0)).model_fields(model)
    np.testing.assert_allclose(fields["body_inertia"][1], [0.02, 0.04, 0.06])
    every = one(ParameterChange("mass", None, 2.0)).model_fields(HOPPER)["body_mass"]
    np.testing.assert_allclose(every, 2.0 * HOPPER.body_mass)  # bodies 1.. doubled, the world's 0 kept 0


def test_damping_on_a_model_without_joints_changes_nothing():
    model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size="1"/></worldbody></mujoco>')
    assert one(ParameterChange("damping", None, 2.0)).model_fields(model)["dof_damping"].shape == (0,)


def test_friction_geoms_limit_the_friction_scale_to_those_geoms():
    friction, _ = DynamicsSetting(friction_scale=0.5, friction_geoms=(1, 3)).resolve("hopper")
    np.testing.assert_array_equal(friction, [1.0, 0.5, 1.0, 0.5, 1.0])


def test_an_index_one_past_the_last_element_is_unknown():
    with pytest.raises(ValueError, match=f"unknown geom {HOPPER.ngeom}"):
        DynamicsSetting(geom_friction_scales=((HOPPER.ngeom, 2.0),)).resolve("hopper")
    with pytest.raises(ValueError, match=f"unknown body {HOPPER.nbody}"):
        DynamicsSetting(body_mass_scales=((HOPPER.nbody, 2.0),)).resolve("hopper")


@pytest.mark.parametrize("bad", [(0.7, float("inf")), (float("nan"), 1.3), (0.0, 1.3), (-0.5, 1.3), (1.3, 0.7)])
def test_an_impossible_grid_range_is_refused(bad):
    from rap.envs.dynamics import grid_values

    with pytest.raises(ValueError, match="impossible"):
        grid_values(bad)


def test_nominal_and_a_holdout_parse_by_name():
    from rap.envs import holdout_settings
    from rap.envs.dynamics import NOMINAL, parse_setting

    assert parse_setting("nominal", "hopper") is NOMINAL
    assert parse_setting("B", "hopper") == holdout_settings("hopper")[1]


def test_a_massless_body_keeps_its_inertia_finite_under_mass_inertia():
    model = mujoco.MjModel.from_xml_string("""
        <mujoco><worldbody><body name="mount" pos="0 0 1"/>
          <body name="light"><freejoint/><inertial pos="0 0 0" mass="0.5" diaginertia="0.01 0.02 0.03"/></body>
        </worldbody></mujoco>""")
    assert model.body_mass[1] == 0.0  # the mount: a static body with nothing on it
    with np.errstate(all="raise"):  # 0 / 0 would be a nan
        inertia = one(ParameterChange("mass_inertia", None, 2.0)).model_fields(model)["body_inertia"]
    np.testing.assert_array_equal(inertia[1], model.body_inertia[1])
    np.testing.assert_allclose(inertia[2], 2.0 * model.body_inertia[2])


def test_an_absolute_gear_sets_the_first_gear_component_only():
    gear = one(ParameterChange("gear", "thigh_joint", 50.0, absolute=True)).model_fields(HOPPER)["actuator_gear"]
    assert gear[0, 0] == 50.0
    np.testing.assert_array_equal(gear[0, 1:], HOPPER.actuator_gear[0, 1:])


def test_a_change_of_an_element_one_past_the_last_is_refused():
    with pytest.raises(ValueError, match=f"unknown body {HOPPER.nbody}"):
        one(ParameterChange("mass", HOPPER.nbody, 1.5)).model_fields(HOPPER)
