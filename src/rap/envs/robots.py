"""The robots as data: one frozen description per robot, no per-robot environment code.

Every number here is a fact from docs/REFERENCE.md: section 4 (Gymnasium v5 constants), section 1 (adversary
strength per robot) and section 3 (validation ranges and holdout tables, by geom index). The paper covers Hopper,
HalfCheetah and Ant; the RAP facts of Walker2d, Swimmer and Humanoid are the project's own choice, made the way
the paper made its own (REFERENCE 3, "Robots the paper did not run").  The simulator
(`rap.sim`) reads these descriptions; nothing else in the project spells a robot constant again.

The types are `rap.envs.robot_spec`'s. `get_robot` finds a robot by name or reads a robot file
(`rap.envs.robot_file`), so this module imports the file format and the format imports only the types, never this
module (tests/test_layers.py fails on an import circle).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import mujoco

from rap.envs.force_adversary import ForceAdversary
from rap.envs.robot_file import is_robot_file, load_robot_file
# the types live in robot_spec.py, which a robot file's reader imports too (one direction: tests/test_layers.py);
# importable from here as before
from rap.envs.robot_spec import AntHealth, HopperHealth, ResetNoise, RobotSpec, gymnasium_asset_path
from rap.util.errors import UserError

__all__ = [
    "HOLDOUT_NAMES",
    "ROBOTS",
    "AntHealth",
    "HopperHealth",
    "ResetNoise",
    "RobotSpec",
    "get_robot",
    "gymnasium_asset_path",
]

HOLDOUT_NAMES = ("A", "B", "C", "D", "E", "F", "G", "H")

HOPPER = RobotSpec(
    name="hopper",
    gymnasium_id="Hopper-v5",
    xml_file="hopper.xml",
    frame_skip=4,
    qpos_skip=1,
    qvel_clip=10.0,
    forward_reward_weight=1.0,
    ctrl_cost_weight=1e-3,
    healthy_reward=1.0,
    contact_cost_weight=0.0,
    contact_force_range=(-1.0, 1.0),
    forward_body=None,
    health=HopperHealth(),
    reset_noise=ResetNoise(scale=5e-3, qvel_distribution="uniform"),
    adversary_strength=0.25,
    mass_range=(0.7, 1.3),
    friction_range=(0.7, 1.3),
    friction_ranges=(),
    # geom order: 0 floor, 1 torso, 2 thigh, 3 leg, 4 foot
    holdouts=(
        ("A", (1, 3)), ("B", (0, 2)), ("C", (3, 4)), ("D", (0, 1, 2)),
        ("E", (1, 4)), ("F", (0, 3, 2)), ("G", (4, 0)), ("H", (2, 3)),
    ),
)

HALFCHEETAH = RobotSpec(
    name="halfcheetah",
    gymnasium_id="HalfCheetah-v5",
    xml_file="half_cheetah.xml",
    frame_skip=5,
    qpos_skip=1,
    qvel_clip=None,
    forward_reward_weight=1.0,
    ctrl_cost_weight=0.1,
    healthy_reward=0.0,
    contact_cost_weight=0.0,
    contact_force_range=(-1.0, 1.0),
    forward_body=None,
    health=None,
    reset_noise=ResetNoise(scale=0.1, qvel_distribution="normal"),
    adversary_strength=0.10,
    mass_range=(0.5, 1.5),
    # the released ("bad") range is the default: it is what produced the published numbers
    friction_range=(0.1, 0.9),
    friction_ranges=(("bad", (0.1, 0.9)), ("good", (0.5, 1.5))),
    # geom order: floor, torso, head, bthigh, bshin, bfoot, fthigh, fshin, ffoot
    holdouts=(
        ("A", (1, 2, 6)), ("B", (0, 2, 7)), ("C", (3, 4, 5)), ("D", (0, 1, 2)),
        ("E", (1, 4, 8)), ("F", (3, 5, 8)), ("G", (3, 6, 7)), ("H", (2, 7, 8)),
    ),
)

ANT = RobotSpec(
    name="ant",
    gymnasium_id="Ant-v5",
    xml_file="ant.xml",
    frame_skip=5,
    qpos_skip=2,
    qvel_clip=None,
    forward_reward_weight=1.0,
    ctrl_cost_weight=0.5,
    healthy_reward=1.0,
    # kept from v5 although the contact forces are left out of the 27-d observation (issue 2)
    contact_cost_weight=5e-4,
    contact_force_range=(-1.0, 1.0),
    forward_body="torso",
    health=AntHealth(),
    reset_noise=ResetNoise(scale=0.1, qvel_distribution="normal"),
    adversary_strength=0.15,
    mass_range=(0.5, 1.5),
    friction_range=(0.1, 0.9),
    friction_ranges=(),
    # geom order: 0 floor, 1 torso, 2 aux_1, 3 left_leg, 4 left_ankle, 5 aux_2, 6 right_leg,
    # 7 right_ankle, 8 aux_3, 9 back_leg, 10-13 rest; the released names index bodies, not geoms
    holdouts=(
        ("A", (2, 3, 7)), ("B", (1, 3, 8)), ("C", (4, 5, 6)), ("D", (1, 2, 3)),
        ("E", (2, 5, 9)), ("F", (4, 6, 9)), ("G", (4, 7, 8)), ("H", (3, 8, 9)),
    ),
    # RRLS's RARL set (AntParamsBound.RARL): x and y on the torso and both front legs, +-3 N (REFERENCE 10)
    force_adversary=ForceAdversary(("torso", "front_left_leg", "front_right_leg"), ("fx", "fy"), 3.0),
)

# The robots below are not in the paper: their adversary strength, ranges and holdouts are the project's own
# choice, made the way the paper made its own (REFERENCE 3, "Robots the paper did not run").

# Walker2d is Hopper with a second leg: the same v5 constants, reward and strength, its own healthy ranges and
# geoms (dataclasses.replace keeps the shared values in one place, HOPPER's).
WALKER2D = dataclasses.replace(
    HOPPER,
    name="walker2d",
    gymnasium_id="Walker2d-v5",
    xml_file="walker2d_v5.xml",
    health=HopperHealth(z_range=(0.8, 2.0), angle_range=(-1.0, 1.0), state_range=None),
    # geom order: 0 floor, 1 torso, 2 thigh, 3 leg, 4 foot (Hopper's five, in Hopper's order), 5 thigh_left,
    # 6 leg_left, 7 foot_left; A-D are Hopper's tests, E-H Hopper's with the right leg mirrored to the left
    holdouts=HOPPER.holdouts[:4] + (("E", (1, 7)), ("F", (0, 6, 5)), ("G", (7, 0)), ("H", (5, 6))),
)

SWIMMER = RobotSpec(
    name="swimmer",
    gymnasium_id="Swimmer-v5",
    xml_file="swimmer.xml",
    frame_skip=4,
    qpos_skip=2,
    qvel_clip=None,
    forward_reward_weight=1.0,
    ctrl_cost_weight=1e-4,
    healthy_reward=0.0,
    contact_cost_weight=0.0,
    contact_force_range=(-1.0, 1.0),
    forward_body=None,
    health=None,
    reset_noise=ResetNoise(scale=0.1, qvel_distribution="uniform"),
    adversary_strength=0.10,
    mass_range=(0.5, 1.5),
    # no geom of swimmer.xml collides (contype = conaffinity = 0): friction changes nothing (REFERENCE 3)
    friction_range=(0.5, 1.5),
    friction_ranges=(),
    # geom order: 0 floor, 1 front (torso), 2 mid, 3 back
    holdouts=(
        ("A", (1,)), ("B", (2,)), ("C", (3,)), ("D", (1, 2)),
        ("E", (2, 3)), ("F", (1, 3)), ("G", (0, 1)), ("H", (1, 2, 3)),
    ),
    force_adversary=ForceAdversary(("torso",), ("fx", "fy", "fz"), 5.0),  # RARL's SwimmerAdv (REFERENCE 10)
)

HUMANOID = RobotSpec(
    name="humanoid",
    gymnasium_id="Humanoid-v5",
    xml_file="humanoid.xml",
    frame_skip=5,
    qpos_skip=2,
    qvel_clip=None,
    forward_reward_weight=1.25,
    ctrl_cost_weight=0.1,
    healthy_reward=5.0,
    contact_cost_weight=5e-7,
    contact_force_range=(-math.inf, math.inf),
    contact_cost_range=(-math.inf, 10.0),
    forward_body=None,
    forward_mass_center=True,
    obs_data_fields=(("cinert", 1), ("cvel", 1), ("qfrc_actuator", 6), ("cfrc_ext", 1)),
    action_bound=0.4,
    health=AntHealth(z_range=(1.0, 2.0), closed=False, require_finite=False),
    reset_noise=ResetNoise(scale=1e-2, qvel_distribution="uniform"),
    adversary_strength=0.06,
    mass_range=(0.7, 1.3),
    friction_range=(0.7, 1.3),
    friction_ranges=(),
    # geom order: 0 floor, 1 torso1, 2 head, 3 uwaist, 4 lwaist, 5 butt, 6 right_thigh1, 7 right_shin1,
    # 8 right_foot, 9 left_thigh1, 10 left_shin1, 11 left_foot, 12 right_uarm1, 13 right_larm, 14 right_hand,
    # 15 left_uarm1, 16 left_larm, 17 left_hand
    holdouts=(
        ("A", (0, 1, 2)), ("B", (1, 8, 11)), ("C", (6, 7, 8)), ("D", (9, 10, 11)),
        ("E", (3, 4, 5)), ("F", (8, 10, 14)), ("G", (7, 11, 17)), ("H", (12, 13, 15)),
    ),
    force_adversary=ForceAdversary(("torso",), ("fx", "fy", "fz"), 10.0),  # RARL's HumanoidAdv (REFERENCE 10)
)

# robots read from robot files in this process, by name (get_robot registers them)
USER_ROBOTS: dict[str, RobotSpec] = {}
ROBOTS: dict[str, RobotSpec] = {robot.name: robot for robot in (HOPPER, HALFCHEETAH, ANT, WALKER2D, SWIMMER,
                                                                  HUMANOID)}


def get_robot(name: str | RobotSpec) -> RobotSpec:
    """The robot called `name` (case-insensitive; Gymnasium ids such as `Hopper-v5` are accepted too)."""
    if isinstance(name, RobotSpec):
        return name
    if is_robot_file(name):
        robot = load_robot_file(name)
        if robot.name in ROBOTS:
            raise UserError(f"{name}: robot.name {robot.name!r} is a described robot's name; give the file's robot "
                            "another name")
        USER_ROBOTS[robot.name] = robot  # found by its name too from now on, in this process
        return robot
    key = str(name).lower()
    for robot in ROBOTS.values():
        if key in (robot.name, robot.gymnasium_id.lower(), f"rap/{robot.gymnasium_id.lower()}"):
            return robot
    if str(name) in USER_ROBOTS:
        return USER_ROBOTS[str(name)]
    raise UserError(f"unknown robot {name!r}; choose one of {', '.join(ROBOTS)}, or give a robot file "
                    "(PATH.toml, examples/robots/)")


@functools.lru_cache(maxsize=None)
def nominal_model(robot_name: str) -> mujoco.MjModel:
    """A cached nominal model per robot, read-only by convention: dynamics are applied to copies."""
    return get_robot(robot_name).load_model()
