"""What describes a robot (`RobotSpec`) and its parts: the reset noise, the health rules, the default force
adversary (`rap.envs.force_adversary`).

The described robots are values of these types (`rap.envs.robots`, with every number's source), and a robot file
is read into one (`rap.envs.robot_file`); both import this module, and it imports neither, so a robot's spec does
not depend on the file format that can describe it (issue 39; tests/test_layers.py finds any import circle).
Every name here is importable from `rap.envs.robots` too, as before.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import mujoco

from rap.envs.force_adversary import ForceAdversary
from rap.envs.user_env import user_model
from rap.util.errors import UserError

__all__ = ["AntHealth", "HopperHealth", "ResetNoise", "RobotSpec", "gymnasium_asset_path"]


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

    def named_friction_range(self, range_name: str | None, option: str | None = None) -> tuple[float, float]:
        """The friction range called `range_name` ("good"/"bad" for HalfCheetah), or the default one.

        A name the robot lacks is a UserError in the one wording every command uses (`friction_range_refusal`):
        with `option` (how the user gave the name, e.g. "--friction-range") it starts with that option and says
        to leave it out; without, with "unknown friction range 'NAME' for ROBOT"."""
        if range_name is None:
            return self.friction_range
        table = dict(self.friction_ranges)
        if range_name not in table:
            raise UserError(self.friction_range_refusal(range_name, option))
        return table[range_name]

    def friction_range_refusal(self, range_name: str, option: str | None = None) -> str:
        """Why `range_name` names none of this robot's friction ranges, and what to give instead: its one range,
        which has no name, or the names it has, each with its range. `option`: as in `named_friction_range`."""
        if not self.friction_ranges:
            low, high = self.friction_range
            told = (f"{self.name} has a single friction range, {low:g}-{high:g}, with no name (only HalfCheetah "
                    "names its ranges, good and bad: REFERENCE 3)")
            advice = f"leave out {option}" if option is not None else "leave the range out"
        else:
            told = (f"{self.name}'s friction ranges are "
                    f"{', '.join(f'{name} ({lo:g}-{hi:g})' for name, (lo, hi) in self.friction_ranges)}")
            advice = "give one of them"
        start = (f"{option} {range_name}" if option is not None
                 else f"unknown friction range {range_name!r} for {self.name}")
        return f"{start}: {told}; {advice}"

    def load_model(self) -> mujoco.MjModel:
        """The nominal model, compiled fresh from Gymnasium's asset (the caller may change it).

        HalfCheetah's asset sets `<compiler settotalmass="14"/>`, which MuJoCo 4 deprecates (compiling it prints a
        warning and writes MUJOCO_LOG.TXT into the working directory). The same model, bit for bit, comes from
        compiling without it and then scaling the compiled model as MuJoCo advises: `mj_setTotalmass`, then
        `mj_setConst`, and the two statistics the compiler derives from the masses (mj_setConst leaves them).
        """
        if self.generic:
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
