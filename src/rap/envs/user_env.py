"""A user's own Gymnasium MuJoCo env, made from what a robot file names (`rap.envs.robot_file`): a registered id,
or `module:Class` with the module looked for beside the file first.

Reading a robot file makes one to check the file against it; a robot file's spec makes one for its nominal model
(`RobotSpec.load_model`), and the generic backend makes N (`rap.sim.generic`). It sits below both the file format
and the spec, so that the spec needs nothing of the format (tests/test_layers.py: one direction between files).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

import mujoco

from rap.util.errors import UserError

__all__ = ["make_user_env", "user_model"]


def _entry_point(env: str, folder: Path):
    """The class of a `module:Class` entry, its module looked for in `folder` (the robot file's) first."""
    module_name, _, class_name = env.partition(":")
    candidate = folder / f"{module_name.replace('.', os.sep)}.py"
    try:
        if candidate.is_file():
            spec = importlib.util.spec_from_file_location(f"rap_user_robot.{module_name}", candidate)
            module = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = module
            spec.loader.exec_module(module)
        else:
            module = importlib.import_module(module_name)
    except Exception as error:  # the user's module may fail in any way while it is imported
        raise UserError(f"robot.env {env!r}: importing {module_name} failed ({type(error).__name__}: {error}); "
                        f"put {module_name}.py beside the robot file or make it importable") from error
    if not hasattr(module, class_name):
        raise UserError(f"robot.env {env!r}: {module_name} has no {class_name}")
    return getattr(module, class_name)


def make_user_env(env: str, kwargs: dict, folder: str | os.PathLike):
    """A fresh instance of the robot file's env (its `unwrapped` env: rap counts the time limit itself)."""
    import gymnasium as gym

    folder = Path(folder)
    try:
        if ":" in env:
            instance = _entry_point(env, folder)(**kwargs)
        else:
            instance = gym.make(env, disable_env_checker=True, **kwargs)
    except UserError:
        raise
    except Exception as error:  # gym.make and the user's constructor raise many types
        raise UserError(f"robot.env {env!r} could not be made ({type(error).__name__}: "
                        f"{str(error).splitlines()[0] if str(error) else ''}); give a registered Gymnasium id or "
                        "module:Class, and check robot.kwargs") from error
    unwrapped = instance.unwrapped
    model = getattr(unwrapped, "model", None)
    if not isinstance(model, mujoco.MjModel) or not hasattr(unwrapped, "data"):
        instance.close()
        raise UserError(f"robot.env {env!r} is not a MuJoCo env (its unwrapped env has no MjModel `model` and "
                        "`data`); rap robot files need a Gymnasium MujocoEnv")
    for method in ("set_state", "_get_obs"):
        if not callable(getattr(unwrapped, method, None)):
            instance.close()
            raise UserError(f"robot.env {env!r} has no {method}(); rap needs a gymnasium MujocoEnv subclass "
                            "(set_state) with an _get_obs() that returns the observation")
    return unwrapped


def user_model(robot) -> mujoco.MjModel:
    """The nominal model of a robot file's env, compiled by the env itself."""
    env = make_user_env(robot.gymnasium_id, dict(robot.env_kwargs), Path(robot.robot_file).parent)
    model = env.model
    env.close()
    return model

