"""The robots as data: one frozen description per robot, no per-robot environment code.

Every number here is a fact from docs/REFERENCE.md: section 4 (Gymnasium v5 constants), section 1 (adversary
strength per robot) and section 3 (validation ranges and holdout tables, by geom index). The paper covers Hopper,
HalfCheetah and Ant; the RAP facts of Walker2d, Swimmer and Humanoid are the project's own choice, made the way
the paper made its own (REFERENCE 3, "Robots the paper did not run").  The simulator
(`rap.sim`) reads these descriptions; nothing else in the project spells a robot constant again.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from dataclasses import dataclass

import mujoco

from rap.envs.adversaries import ForceAdversary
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


@dataclass(frozen=True)
class ResetNoise:
    """Gymnasium v5 reset noise: qpos += U(-scale, scale); qvel += U(-scale, scale) or scale * N(0, 1)."""

    scale: float
    qvel_distribution: str  # "uniform" (Hopper, Walker2d, Swimmer, Humanoid) or "normal" (HalfCheetah, Ant)


@dataclass(frozen=True)
class HopperHealth:
    """Hopper-v5 health: every state entry after the first two in `state_range` (open interval),
    z = qpos[1] in `z_range`, angle = qpos[2] in `angle_range`, all strict inequalities.

    Walker2d-v5 checks z and angle alone: `state_range=None`."""

    z_range: tuple[float, float] = (0.7, float("inf"))
    angle_range: tuple[float, float] = (-0.2, 0.2)
    state_range: tuple[float, float] | None = (-100.0, 100.0)


@dataclass(frozen=True)
class AntHealth:
    """Ant-v5 health: the state is finite and torso z = qpos[2] in `z_range` (closed interval).

    Humanoid-v5 checks z alone, in the open interval: `closed=False, require_finite=False`."""

    z_range: tuple[float, float] = (0.2, 1.0)
    closed: bool = True
    require_finite: bool = True


@dataclass(frozen=True)
class RobotSpec:
    """One robot: its model, the Gymnasium v5 reward/observation/termination constants and the RAP facts.

    Attributes:
        name: the short name used on the command line (`hopper`).
        gymnasium_id: the Gymnasium environment this robot reproduces step for step (`Hopper-v5`).
        xml_file: model file from Gymnasium's assets folder.
        frame_skip: physics steps per agent step (REFERENCE 4).
        qpos_skip: leading qpos entries left out of the observation (x, or x and y for Ant).
        qvel_clip: Hopper and Walker2d clip qvel to +-10 in their observation; None for no clipping.
        forward_reward_weight, ctrl_cost_weight, healthy_reward, contact_cost_weight: reward constants.
        contact_force_range: Ant-v5 clips cfrc_ext to this range inside the contact cost.
        contact_cost_range: Humanoid-v5 clips the whole contact cost to this range (Ant-v5: no clip).
        forward_body: None to measure forward progress on qpos[0] (Hopper, HalfCheetah, Walker2d, Swimmer); a
            body name to measure it on that body's xpos (Ant-v5's `main_body`), which after mj_step lags one
            substep.
        forward_mass_center: measure forward progress on the x of the whole model's centre of mass, from xipos
            and body_mass (Humanoid-v5's `mass_center`, with the env's current masses); lags like xpos.
        obs_data_fields: MjData arrays appended to the observation after qpos and qvel, each as (field, first
            row), flattened per env: Humanoid-v5's cinert[1:], cvel[1:], qfrc_actuator[6:], cfrc_ext[1:].
        action_bound: the agent's action is clipped to [-bound, bound], the actuators' ctrlrange and
            Gymnasium's action space (1 for all but Humanoid, 0.4).
        health: the termination rule, or None for a robot that never terminates (HalfCheetah, Swimmer).
        reset_noise: the reset distribution.
        adversary_strength: eps, the bound on each adversary action entry (REFERENCE 1: the values used for
            the published runs, not the paper text's 0.25 for all).
        mass_range: torso-mass scale range of the validation grid (REFERENCE 3).
        friction_range: all-geom friction scale range of the validation grid and holdouts.
        friction_ranges: named alternative friction ranges (HalfCheetah's "bad" as released, and "good").
        holdouts: test name -> geom indices that get the range's maximum friction (REFERENCE 3).
        torso_body: the body whose mass the grid scales.
        force_adversary: the default force adversary (`--adversary force`): bodies, axes and bound, from RARL's
            environments or RRLS's (`rap.envs.adversaries`, REFERENCE 10).
        robot_file: the TOML file a user's robot was read from (`rap.envs.robot_file`); such a robot runs on the
            generic backend (`rap.sim.generic`), and most fields above are unused for it. None for the described
            robots.
        env_kwargs: (name, value) pairs of the robot file's env keyword arguments.
        friction_geoms: the geoms (by index) whose friction the grid and holdouts change; None for all geoms
            (REFERENCE 3: the paper's robots scale every geom, the floor included).
    """

    name: str
    gymnasium_id: str
    xml_file: str
    frame_skip: int
    qpos_skip: int
    qvel_clip: float | None
    forward_reward_weight: float
    ctrl_cost_weight: float
    healthy_reward: float
    contact_cost_weight: float
    contact_force_range: tuple[float, float]
    forward_body: str | None
    health: HopperHealth | AntHealth | None
    reset_noise: ResetNoise
    adversary_strength: float
    mass_range: tuple[float, float]
    friction_range: tuple[float, float]
    friction_ranges: tuple[tuple[str, tuple[float, float]], ...]
    holdouts: tuple[tuple[str, tuple[int, ...]], ...]
    torso_body: str = "torso"
    max_episode_steps: int = 1000
    contact_cost_range: tuple[float, float] = (-math.inf, math.inf)
    forward_mass_center: bool = False
    obs_data_fields: tuple[tuple[str, int], ...] = ()
    action_bound: float = 1.0
    force_adversary: ForceAdversary = ForceAdversary(("torso",), ("fx", "fz"), 5.0)  # RARL: sagittal, 5 N
    robot_file: str | None = None
    env_kwargs: tuple = ()
    friction_geoms: tuple[int, ...] | None = None

    @property
    def generic(self) -> bool:
        """Whether the robot comes from a robot file and runs on the generic backend (`rap.sim.generic`)."""
        return self.robot_file is not None

    @property
    def key(self) -> str:
        """What config.json and policy.json call the robot, so that `get_robot` finds it again in another
        process: the name of a described robot, the path of a robot file."""
        return self.robot_file if self.robot_file is not None else self.name

    @property
    def xml_path(self) -> str:
        return gymnasium_asset_path(self.xml_file)

    @property
    def uses_contact_forces(self) -> bool:
        """Whether the reward or the observation reads cfrc_ext, which only mj_rnePostConstraint after the step
        computes."""
        return self.contact_cost_weight != 0.0 or any(name == "cfrc_ext" for name, _ in self.obs_data_fields)

    def holdout_geoms(self, test: str) -> tuple[int, ...]:
        table = dict(self.holdouts)
        if test not in table:
            raise UserError(f"unknown holdout test {test!r} for {self.name}; choose one of {', '.join(table)}")
        return table[test]

    def named_friction_range(self, range_name: str | None) -> tuple[float, float]:
        """The friction range called `range_name` ("good"/"bad" for HalfCheetah), or the default one."""
        if range_name is None:
            return self.friction_range
        table = dict(self.friction_ranges)
        if range_name not in table:
            choices = ", ".join(table) or "none (this robot has a single friction range)"
            raise UserError(f"unknown friction range {range_name!r} for {self.name}; choose one of {choices}")
        return table[range_name]

    def load_model(self) -> mujoco.MjModel:
        """The nominal model, compiled fresh from Gymnasium's asset (the caller may change it).

        HalfCheetah's asset sets `<compiler settotalmass="14"/>`, which MuJoCo 4 deprecates (compiling it prints a
        warning and writes MUJOCO_LOG.TXT into the working directory). The same model, bit for bit, comes from
        compiling without it and then scaling the compiled model as MuJoCo advises: `mj_setTotalmass`, then
        `mj_setConst`, and the two statistics the compiler derives from the masses (mj_setConst leaves them).
        """
        if self.generic:
            from rap.envs.robot_file import user_model

            return user_model(self)
        spec = mujoco.MjSpec.from_file(self.xml_path)
        total_mass = spec.compiler.settotalmass
        if total_mass <= 0:  # -1: not set
            return spec.compile()
        spec.compiler.settotalmass = -1
        model = spec.compile()
        mujoco.mj_setTotalmass(model, total_mass)
        mujoco.mj_setConst(model, mujoco.MjData(model))
        model.stat.meanmass = float(model.body_mass[1:].mean())  # the world body (0) has no mass
        model.stat.meaninertia = float(model.dof_M0.mean())
        return model


def gymnasium_asset_path(xml_file: str) -> str:
    """Path of a model file shipped in Gymnasium's MuJoCo assets folder."""
    import gymnasium.envs.mujoco as gym_mujoco  # a data lookup only; the package ships the robot models

    return os.path.join(os.path.dirname(gym_mujoco.__file__), "assets", xml_file)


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
    from rap.envs.robot_file import is_robot_file, load_robot_file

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
