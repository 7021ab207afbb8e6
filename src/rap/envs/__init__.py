"""Robots and dynamics changes as data (no learning framework)."""

from rap.envs.dynamics import (
    DomainRandomization,
    DynamicsSampler,
    DynamicsSetting,
    FixedDynamics,
    apply_dynamics,
    grid_values,
    holdout_settings,
    parse_setting,
    validation_grid,
)
from rap.envs.robots import ROBOTS, RobotSpec, get_robot

__all__ = [
    "ROBOTS",
    "DomainRandomization",
    "DynamicsSampler",
    "DynamicsSetting",
    "FixedDynamics",
    "RobotSpec",
    "apply_dynamics",
    "get_robot",
    "grid_values",
    "holdout_settings",
    "parse_setting",
    "validation_grid",
]
