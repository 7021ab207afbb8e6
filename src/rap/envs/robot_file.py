"""A user's robot from a TOML file: a Gymnasium MuJoCo env the package does not describe, with its RAP facts.

`rap train --env PATH.toml` (and every command or study file that takes a robot) reads such a file. The robot
then runs on the generic backend (`rap.sim.generic`): N copies of the user's own Gymnasium env, so that it is
exact to that env because it is that env. The file:

    [robot]
    env = "InvertedDoublePendulum-v5"    # a registered Gymnasium id, or "module:Class" (the module is looked
                                          # for beside this file first), a MujocoEnv subclass
    name = "double-pendulum"             # optional; default: the file's stem
    max_episode_steps = 1000             # optional; default: the registration's, else 1000
    [robot.kwargs]                        # optional keyword arguments of the env
    reset_noise_scale = 0.1

    [rap]
    adversary_strength = 0.1             # eps, in the env's action units (REFERENCE 1 for the paper's robots)
    torso_body = "pole"                  # the body whose mass the validation grid scales
    mass_range = [0.7, 1.3]              # its scale range
    friction_range = [0.7, 1.3]          # the friction scale range of the grid and the holdouts
    friction_geoms = ["pole", "pole2"]   # optional: the geoms the grid's friction scales (default: all)
    [rap.holdouts]                        # optional: test name -> geoms (by name) that get the range's maximum
    A = ["pole"]                         # friction while the other friction geoms get its minimum
    [rap.force]                           # optional: the default force adversary (--adversary force)
    bodies = ["pole"]
    axes = ["fx", "fz"]
    bound = 2.0                           # newtons; default 1.0

Every mistake is a `UserError` naming the field and the fix, raised before anything is written.
"""

from __future__ import annotations

import functools
import math
import os
import tomllib
from pathlib import Path

import mujoco

from rap.envs.force_adversary import FORCE_AXES, ForceAdversary
from rap.envs.robot_spec import ResetNoise, RobotSpec
# made here to check a file against its env; importable from here as before (rap.sim.generic)
from rap.envs.user_env import make_user_env, user_model
from rap.util.errors import UserError

__all__ = ["is_robot_file", "load_robot_file", "make_user_env", "user_model"]

ROBOT_KEYS = {"env", "name", "max_episode_steps", "kwargs"}
RAP_KEYS = {"adversary_strength", "torso_body", "mass_range", "friction_range", "friction_geoms", "holdouts",
            "force"}


def is_robot_file(name) -> bool:
    """Whether a robot name is a path to a robot file (it ends in `.toml`)."""
    return isinstance(name, (str, os.PathLike)) and os.fspath(name).lower().endswith(".toml")


def _table(data: dict, key: str, where: Path) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise UserError(f"{where}: [{key}] must be a table")
    return value


def _range(value, field: str, where: Path) -> tuple[float, float]:
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise UserError(f"{where}: rap.{field} must be [low, high], two numbers, got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0 or hi < lo:
        raise UserError(f"{where}: rap.{field} = [{lo:g}, {hi:g}] is empty or inverted; it needs 0 < low <= high")
    return lo, hi


def _names(model: mujoco.MjModel, kind: mujoco.mjtObj, count: int) -> list[str]:
    return [mujoco.mj_id2name(model, kind, i) or "" for i in range(count)]


@functools.lru_cache(maxsize=None)
def _load(path: str):
    where = Path(path)
    if not where.is_file():
        raise UserError(f"robot file {path} does not exist; give the path of a .toml robot file "
                        "(examples/robots/)")
    try:
        data = tomllib.loads(where.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise UserError(f"{where} is not valid TOML ({error})") from error
    robot, rap = _table(data, "robot", where), _table(data, "rap", where)
    for section, keys, known in (("robot", robot, ROBOT_KEYS), ("rap", rap, RAP_KEYS)):
        unknown = sorted(set(keys) - known)
        if unknown:
            raise UserError(f"{where}: unknown field {section}.{unknown[0]}; [{section}] takes "
                            f"{', '.join(sorted(known))}")
    for section, key in (("robot", "env"), ("rap", "adversary_strength"), ("rap", "torso_body"),
                         ("rap", "mass_range"), ("rap", "friction_range")):
        if key not in (robot if section == "robot" else rap):
            raise UserError(f"{where}: the field {section}.{key} is missing (examples/robots/ shows every field)")
    env = robot["env"]
    if not isinstance(env, str) or not env:
        raise UserError(f"{where}: robot.env must be a Gymnasium id or module:Class, got {env!r}")
    kwargs = _table(robot, "kwargs", where)
    name = robot.get("name", where.stem)
    if not isinstance(name, str) or not name:
        raise UserError(f"{where}: robot.name must be a non-empty string, got {name!r}")
    instance = make_user_env(env, kwargs, where.parent)
    model = instance.model
    try:
        max_steps = robot.get("max_episode_steps")
        if max_steps is None:
            spec = getattr(instance, "spec", None)
            max_steps = spec.max_episode_steps if spec is not None and spec.max_episode_steps else 1000
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise UserError(f"{where}: robot.max_episode_steps must be an integer >= 1, got {max_steps!r}")
        strength = rap["adversary_strength"]
        if isinstance(strength, bool) or not isinstance(strength, (int, float)) or not math.isfinite(strength) \
                or strength < 0:
            raise UserError(f"{where}: rap.adversary_strength must be a number >= 0, got {strength!r}")
        bodies = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)
        geoms = _names(model, mujoco.mjtObj.mjOBJ_GEOM, model.ngeom)
        torso = rap["torso_body"]
        if torso not in bodies[1:] or not torso:
            raise UserError(f"{where}: rap.torso_body {torso!r} is not a body of {env}; its bodies are "
                            f"{', '.join(b for b in bodies[1:] if b)}")

        def geom_ids(value, field: str) -> tuple[int, ...]:
            if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
                raise UserError(f"{where}: rap.{field} must be a non-empty list of geom names, got {value!r}")
            for geom in value:
                if geom not in geoms:
                    named = ", ".join(g for g in geoms if g) or "none (name the geoms in the model)"
                    raise UserError(f"{where}: rap.{field} names {geom!r}, which is not a geom of {env}; its named "
                                    f"geoms are {named}")
            if len(set(value)) != len(value):
                raise UserError(f"{where}: rap.{field} names a geom twice ({', '.join(value)}); name each once")
            return tuple(geoms.index(geom) for geom in value)

        friction_geoms = geom_ids(rap["friction_geoms"], "friction_geoms") if "friction_geoms" in rap else None
        holdouts = []
        for test, value in _table(rap, "holdouts", where).items():
            ids = geom_ids(value, f"holdouts.{test}")
            outside = [geoms[g] for g in ids if friction_geoms is not None and g not in friction_geoms]
            if outside:
                raise UserError(f"{where}: rap.holdouts.{test} names {outside[0]!r}, which is not among "
                                "rap.friction_geoms; a holdout changes friction geoms only")
            holdouts.append((str(test), ids))
        force_data = _table(rap, "force", where)
        unknown = sorted(set(force_data) - {"bodies", "axes", "bound"})
        if unknown:
            raise UserError(f"{where}: unknown field rap.force.{unknown[0]}; it takes bodies, axes, bound")
        force = ForceAdversary(tuple(force_data.get("bodies", [torso])), tuple(force_data.get("axes", FORCE_AXES[:3])),
                               force_data.get("bound", 1.0))
        for body in force.bodies:
            if body not in bodies[1:]:
                raise UserError(f"{where}: rap.force.bodies names {body!r}, which is not a body of {env}")
        frame_skip = int(getattr(instance, "frame_skip", 1))
        action_space = instance.action_space
        bound = float(max(abs(action_space.low).max(), abs(action_space.high).max()))
        mass_range = _range(rap["mass_range"], "mass_range", where)
        friction_range = _range(rap["friction_range"], "friction_range", where)
    finally:
        instance.close()
    return RobotSpec(
        name=name, gymnasium_id=env, xml_file="", frame_skip=frame_skip, qpos_skip=0, qvel_clip=None,
        forward_reward_weight=0.0, ctrl_cost_weight=0.0, healthy_reward=0.0, contact_cost_weight=0.0,
        contact_force_range=(-math.inf, math.inf), forward_body=None, health=None,
        reset_noise=ResetNoise(scale=0.0, qvel_distribution="uniform"), adversary_strength=float(strength),
        mass_range=mass_range, friction_range=friction_range, friction_ranges=(), holdouts=tuple(holdouts),
        torso_body=torso, max_episode_steps=max_steps, action_bound=bound, force_adversary=force,
        robot_file=str(where), env_kwargs=tuple(sorted(kwargs.items())), friction_geoms=friction_geoms)


def load_robot_file(path: str | os.PathLike):
    """The `RobotSpec` a robot file declares (cached per path): `robot_file` set, so that it runs on the generic
    backend; holdouts and friction geoms by index, as the paper's robots have them."""
    return _load(os.fspath(path))
