"""Dynamics changes as data (DESIGN decision 4).

A `DynamicsSetting` is a small frozen value: a friction scale per geom and a mass scale per body, each relative
to the nominal model. Applying it always starts from the nominal values, so settings never compound across
resets. The validation grid, the domain-randomization sampler and the holdout tests (REFERENCE 3) are lists or
samplers of such values, and evaluation runs many of them in one batch.

    >>> from rap.envs import get_robot
    >>> hopper = get_robot("hopper")
    >>> setting = DynamicsSetting.scaled(friction=0.7, torso_mass=1.3)
    >>> friction, mass = setting.resolve(hopper)
    >>> friction.shape, float(friction[0]), float(mass[1])
    ((5,), 0.7, 1.3)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np

from rap.envs.robots import HOLDOUT_NAMES, RobotSpec, get_robot, nominal_model

__all__ = [
    "DomainRandomization",
    "DynamicsSampler",
    "DynamicsSetting",
    "FixedDynamics",
    "apply_dynamics",
    "grid_values",
    "holdout_settings",
    "validation_grid",
]

GeomKey = int | str
BodyKey = int | str


@dataclass(frozen=True)
class DynamicsSetting:
    """A change of dynamics relative to the nominal model.

    Attributes:
        name: a label for tables ("nominal", "m1.30_f0.70", "A").
        friction_scale: scale of every geom's whole friction row (sliding, torsional, rolling) not listed in
            `geom_friction_scales`; REFERENCE 3: the floor is a geom like any other and is included.
        geom_friction_scales: (geom name or index, scale) pairs overriding `friction_scale` per geom.
        body_mass_scales: (body name or index, scale) pairs; unlisted bodies keep their nominal mass.
        mass_scale, for tables: the torso mass scale, when the setting has one.
    """

    name: str = "nominal"
    friction_scale: float = 1.0
    geom_friction_scales: tuple[tuple[GeomKey, float], ...] = ()
    body_mass_scales: tuple[tuple[BodyKey, float], ...] = ()

    def __post_init__(self) -> None:
        scales = [("friction_scale", self.friction_scale)]
        scales += [(f"friction scale of geom {k!r}", v) for k, v in self.geom_friction_scales]
        scales += [(f"mass scale of body {k!r}", v) for k, v in self.body_mass_scales]
        for what, value in scales:
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{what} must be a positive finite number, got {value!r}")
        # tuples, so that settings hash and compare by value
        object.__setattr__(self, "geom_friction_scales", tuple(map(tuple, self.geom_friction_scales)))
        object.__setattr__(self, "body_mass_scales", tuple(map(tuple, self.body_mass_scales)))

    @classmethod
    def scaled(cls, friction: float = 1.0, torso_mass: float = 1.0, torso_body: str = "torso",
               name: str | None = None) -> DynamicsSetting:
        """All geoms' friction scaled by `friction`, the torso body's mass by `torso_mass` (a grid cell)."""
        label = name if name is not None else f"m{torso_mass:.2f}_f{friction:.2f}"
        masses = ((torso_body, float(torso_mass)),) if torso_mass != 1.0 else ()
        return cls(name=label, friction_scale=float(friction), body_mass_scales=masses)

    @property
    def mass_scale(self) -> float:
        """The torso mass scale for tables: the first listed body's scale, 1.0 when none is listed."""
        return float(self.body_mass_scales[0][1]) if self.body_mass_scales else 1.0

    def resolve(self, robot: RobotSpec | str | mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
        """Per-geom friction scale `[ngeom]` and per-body mass scale `[nbody]` for a robot's (or any) model.

        Raises ValueError naming the valid geoms or bodies when a name or index is unknown.
        """
        if isinstance(robot, mujoco.MjModel):
            model, label = robot, "this model"
        else:
            robot = get_robot(robot)
            model, label = nominal_model(robot.name), robot.name
        friction = np.full(model.ngeom, self.friction_scale)
        for key, scale in self.geom_friction_scales:
            friction[_object_id(model, mujoco.mjtObj.mjOBJ_GEOM, key, label)] = scale
        mass = np.ones(model.nbody)
        for key, scale in self.body_mass_scales:
            mass[_object_id(model, mujoco.mjtObj.mjOBJ_BODY, key, label)] = scale
        return friction, mass

    def renamed(self, name: str) -> DynamicsSetting:
        return dataclasses.replace(self, name=name)


NOMINAL = DynamicsSetting()


def _object_id(model: mujoco.MjModel, kind: mujoco.mjtObj, key: GeomKey, robot_name: str) -> int:
    count = model.ngeom if kind == mujoco.mjtObj.mjOBJ_GEOM else model.nbody
    names = [mujoco.mj_id2name(model, kind, i) or f"#{i}" for i in range(count)]
    what = "geom" if kind == mujoco.mjtObj.mjOBJ_GEOM else "body"
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        if 0 <= key < count:
            return int(key)
    elif isinstance(key, str) and key in names:
        return names.index(key)
    valid = ", ".join(f"{i}={n}" for i, n in enumerate(names))
    raise ValueError(f"unknown {what} {key!r} for {robot_name}; valid {what}s (index=name): {valid}")


def apply_dynamics(model: mujoco.MjModel, nominal: mujoco.MjModel, friction_scale: np.ndarray,
                   mass_scale: np.ndarray) -> None:
    """Write nominal * scale into `model` in place: geom_friction `[ngeom, 3]` rows and body_mass `[nbody]`.

    Always from the nominal values, so repeated application never compounds (DESIGN decision 4). Like the
    released code, mass changes do not call mj_setConst: derived constants stay nominal.
    """
    model.geom_friction[:] = nominal.geom_friction * friction_scale[:, None]
    model.body_mass[:] = nominal.body_mass * mass_scale


def _check_range(lo: float, hi: float, what: str) -> None:
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 or hi < lo:
        raise ValueError(f"{what} range ({lo}, {hi}) is impossible: it needs 0 < low <= high")


def grid_values(value_range: tuple[float, float], num_values: int = 11) -> np.ndarray:
    """`linspace(lo, hi, num_values)` (REFERENCE 3: 11 values per axis), checked: `[num_values]`."""
    lo, hi = value_range
    _check_range(lo, hi, "scale")
    if num_values < 1:
        raise ValueError(f"a grid needs at least one value per axis, got {num_values}")
    return np.linspace(lo, hi, num_values)


def validation_grid(robot: RobotSpec | str, friction_range_name: str | None = None,
                    num_values: int = 11) -> list[DynamicsSetting]:
    """The 11 x 11 torso-mass scale x all-geom friction scale grid, mass-major: `[num_values**2]` settings."""
    robot = get_robot(robot)
    masses = grid_values(robot.mass_range, num_values)
    frictions = grid_values(robot.named_friction_range(friction_range_name), num_values)
    return [DynamicsSetting.scaled(friction=f, torso_mass=m, torso_body=robot.torso_body)
            for m in masses for f in frictions]


def holdout_settings(robot: RobotSpec | str, friction_range_name: str | None = None) -> list[DynamicsSetting]:
    """Holdout tests A-H: the listed geoms get the range's maximum friction scale, every other geom (floor
    included) the minimum; mass nominal. By geom index, as REFERENCE 3 requires."""
    robot = get_robot(robot)
    lo, hi = robot.named_friction_range(friction_range_name)
    return [DynamicsSetting(name=test, friction_scale=lo,
                            geom_friction_scales=tuple((g, hi) for g in robot.holdout_geoms(test)))
            for test in HOLDOUT_NAMES]


@runtime_checkable
class DynamicsSampler(Protocol):
    """Draws one setting per episode; `sample(rng, count)` returns `count` settings."""

    def sample(self, rng: np.random.Generator, count: int) -> list[DynamicsSetting]: ...


@dataclass(frozen=True)
class FixedDynamics:
    """A sampler that always gives the same setting."""

    setting: DynamicsSetting = NOMINAL

    def sample(self, rng: np.random.Generator, count: int) -> list[DynamicsSetting]:
        return [self.setting] * count


@dataclass(frozen=True)
class DomainRandomization:
    """REFERENCE 3: each episode draws one of the friction values and, independently, one of the mass values,
    uniformly (the validation grid's axes are the training set)."""

    friction_values: tuple[float, ...]
    mass_values: tuple[float, ...]
    torso_body: str = "torso"

    def __post_init__(self) -> None:
        if not self.friction_values or not self.mass_values:
            raise ValueError("domain randomization needs at least one friction value and one mass value")
        for v in (*self.friction_values, *self.mass_values):
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"domain-randomization scales must be positive, got {v!r}")

    @classmethod
    def for_robot(cls, robot: RobotSpec | str, friction_range_name: str | None = None,
                  num_values: int = 11) -> DomainRandomization:
        robot = get_robot(robot)
        return cls(friction_values=tuple(grid_values(robot.named_friction_range(friction_range_name), num_values)),
                   mass_values=tuple(grid_values(robot.mass_range, num_values)), torso_body=robot.torso_body)

    def sample(self, rng: np.random.Generator, count: int) -> list[DynamicsSetting]:
        friction_index = rng.integers(len(self.friction_values), size=count)
        mass_index = rng.integers(len(self.mass_values), size=count)
        return [DynamicsSetting.scaled(friction=self.friction_values[f], torso_mass=self.mass_values[m],
                                       torso_body=self.torso_body)
                for f, m in zip(friction_index, mass_index)]


def as_sampler(dynamics: DynamicsSetting | DynamicsSampler | None) -> DynamicsSampler:
    if dynamics is None:
        return FixedDynamics()
    if isinstance(dynamics, DynamicsSetting):
        return FixedDynamics(dynamics)
    if isinstance(dynamics, DynamicsSampler):
        return dynamics
    raise TypeError(f"dynamics must be a DynamicsSetting or a sampler with .sample(rng, count), got {dynamics!r}")


def per_env_samplers(dynamics: DynamicsSetting | DynamicsSampler | Sequence | None,
                     num_envs: int) -> list[DynamicsSampler]:
    """One sampler per env: a single setting/sampler is shared, a sequence gives each env its own."""
    if isinstance(dynamics, Sequence) and not isinstance(dynamics, str):
        if len(dynamics) != num_envs:
            raise ValueError(f"got {len(dynamics)} dynamics settings for {num_envs} envs; give one per env "
                             "or a single setting/sampler for all")
        return [as_sampler(d) for d in dynamics]
    sampler = as_sampler(dynamics)
    return [sampler] * num_envs
