"""Robots and dynamics changes as data (no learning framework)."""

from rap.envs.dynamics import (
    DYNAMICS_FIELDS,
    PARAMETER_KINDS,
    DomainRandomization,
    DynamicsSampler,
    DynamicsSetting,
    FixedDynamics,
    ParameterChange,
    apply_dynamics,
    apply_setting,
    grid_values,
    holdout_settings,
    parse_setting,
    validation_grid,
)
from rap.envs.robots import ROBOTS, RobotSpec, get_robot

__all__ = [
    "DYNAMICS_FIELDS",
    "PARAMETER_KINDS",
    "ROBOTS",
    "DomainRandomization",
    "DynamicsSampler",
    "DynamicsSetting",
    "FixedDynamics",
    "ParameterChange",
    "RobotSpec",
    "apply_dynamics",
    "apply_setting",
    "get_robot",
    "grid_values",
    "holdout_settings",
    "parse_setting",
    "validation_grid",
]
