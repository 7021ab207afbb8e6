"""Dynamics changes as data (DESIGN decision 4).

A `DynamicsSetting` is a small frozen value: a friction scale per geom and a mass scale per body, each relative
to the nominal model. Applying it always starts from the nominal values, so settings never compound across
resets. The validation grid, the domain-randomization sampler and the holdout tests (REFERENCE 3) are lists or
samplers of such values, and evaluation runs many of them in one batch.

Beyond the paper's two scales, a setting may carry `ParameterChange`s of any model parameter by name (the
kinds in `PARAMETER_KINDS`: a body's mass, with or without its inertia, a geom's friction, gravity, an
actuator's gear, a joint's damping), as scales of the nominal value or as absolute values (the M2TD3/RRLS
uncertainty sets' convention, docs/REFERENCE.md section 10). `DynamicsSetting.model_fields` gives the
absolute model fields a setting asks for; the simulator and `apply_setting` write them. Derived constants are
not recomputed (no `mj_setConst`): a Gymnasium env whose model fields are written the same way sees the same
physics (docs/REFERENCE.md section 10, "mass and inertia").

    >>> from rap.envs import get_robot
    >>> hopper = get_robot("hopper")
    >>> setting = DynamicsSetting.scaled(friction=0.7, torso_mass=1.3)
    >>> friction, mass = setting.resolve(hopper)
    >>> friction.shape, float(friction[0]), float(mass[1])
    ((5,), 0.7, 1.3)
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np

from rap.envs.robots import HOLDOUT_NAMES, RobotSpec, get_robot, nominal_model
from rap.util.errors import UserError

__all__ = [
    "DYNAMICS_FIELDS",
    "PARAMETER_KINDS",
    "DomainRandomization",
    "DynamicsSampler",
    "DynamicsSetting",
    "FixedDynamics",
    "ParameterChange",
    "apply_dynamics",
    "apply_setting",
    "grid_values",
    "holdout_settings",
    "parse_setting",
    "validation_grid",
]

GeomKey = int | str
BodyKey = int | str

# the model fields a setting may change, as `mujoco.batch.Batch.expand` names them (MjOption's as "opt.<name>")
DYNAMICS_FIELDS = ("geom_friction", "body_mass", "body_inertia", "opt.gravity", "actuator_gear", "dof_damping")

# parameter kind -> (the model elements it addresses, what it changes); docs/REFERENCE.md section 10
PARAMETER_KINDS = {
    "mass": ("body", "body_mass only, inertia kept (the paper's and M2TD3/RRLS's change)"),
    "mass_inertia": ("body", "body_mass and body_inertia scaled alike (a uniformly denser body)"),
    "friction": ("geom", "scale: the whole friction row (sliding, torsional, rolling); absolute: sliding only"),
    "gravity": ("model", "opt.gravity; absolute: its magnitude along the nominal direction"),
    "gear": ("actuator", "actuator_gear (motor strength); absolute: the first gear component"),
    "damping": ("joint", "dof_damping of the joint's degrees of freedom"),
}
_ELEMENTS = {"body": mujoco.mjtObj.mjOBJ_BODY, "geom": mujoco.mjtObj.mjOBJ_GEOM,
             "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR, "joint": mujoco.mjtObj.mjOBJ_JOINT}


@dataclass(frozen=True)
class ParameterChange:
    """One model parameter set relative to nominal (`absolute=False`: value is a scale) or to a value in the
    model's units (`absolute=True`: kg for masses, the sliding coefficient for friction, m/s^2 for gravity).

    Attributes:
        kind: one of `PARAMETER_KINDS`.
        target: the element by name or index (a body, geom, actuator or joint as the kind says; an actuator
            also by the name of the joint it drives); None: every element of that kind (not for an absolute
            mass or damping). Gravity has no target.
        value: the scale or the absolute value; > 0 (a damping may be 0).
        absolute: see above.
    """

    kind: str
    target: int | str | None
    value: float
    absolute: bool = False

    def __post_init__(self) -> None:
        if self.kind not in PARAMETER_KINDS:
            raise UserError(f"unknown parameter {self.kind!r}; choose one of {', '.join(PARAMETER_KINDS)}")
        value = float(self.value)
        floor_ok = value >= 0 if self.kind == "damping" else value > 0
        if not (np.isfinite(value) and floor_ok):
            limit = ">= 0" if self.kind == "damping" else "> 0"
            raise UserError(f"{self.kind} {'value' if self.absolute else 'scale'} must be finite and {limit}, "
                            f"got {self.value!r}")
        if self.kind == "gravity" and self.target is not None:
            raise UserError(f"gravity has no target element, got {self.target!r}")
        if self.kind in ("mass", "mass_inertia") and self.absolute and self.target is None:
            raise UserError(f"an absolute {self.kind} names its body (target); a scale may apply to every body")
        if self.kind == "damping" and self.absolute and self.target is None:
            # every joint includes the root's (free or slide) joints, whose nominal damping is 0: an absolute
            # value there would add drag to the whole body; a scale leaves them at 0
            raise UserError("an absolute damping names its joints (target); a scale may apply to every joint")
        object.__setattr__(self, "value", value)

    @property
    def label(self) -> str:
        """`mass[torso]=1.30x`, `friction[floor]=0.40`: for setting names and tables."""
        where = "" if self.target is None else f"[{self.target}]"
        return f"{self.kind}{where}={self.value:.4g}{'' if self.absolute else 'x'}"

    def write(self, fields: dict[str, np.ndarray], nominal: mujoco.MjModel, label: str) -> None:
        """Write this change into `fields` (absolute model fields, `DYNAMICS_FIELDS`), from the nominal values."""
        kind, value = self.kind, self.value
        if kind == "gravity":
            base = nominal.opt.gravity
            fields["opt.gravity"][:] = base * value if not self.absolute else base / np.linalg.norm(base) * value
            return
        ids = _element_ids(nominal, PARAMETER_KINDS[kind][0], self.target, label)
        if kind in ("mass", "mass_inertia"):
            base = nominal.body_mass[ids]
            mass = np.full_like(base, value) if self.absolute else base * value
            fields["body_mass"][ids] = mass
            if kind == "mass_inertia":
                ratio = np.divide(mass, base, out=np.ones_like(base), where=base > 0)
                fields["body_inertia"][ids] = nominal.body_inertia[ids] * ratio[:, None]
        elif kind == "friction":
            if self.absolute:
                fields["geom_friction"][ids, 0] = value
            else:
                fields["geom_friction"][ids] = nominal.geom_friction[ids] * value
        elif kind == "gear":
            if self.absolute:
                fields["actuator_gear"][ids, 0] = value
            else:
                fields["actuator_gear"][ids] = nominal.actuator_gear[ids] * value
        elif kind == "damping":
            dofs = np.concatenate([_joint_dofs(nominal, j) for j in ids]) if len(ids) else np.zeros(0, int)
            fields["dof_damping"][dofs] = value if self.absolute else nominal.dof_damping[dofs] * value


def _element_names(model: mujoco.MjModel, element: str) -> list[str]:
    kind = _ELEMENTS[element]
    count = {"body": model.nbody, "geom": model.ngeom, "actuator": model.nu, "joint": model.njnt}[element]
    return [mujoco.mj_id2name(model, kind, i) or f"#{i}" for i in range(count)]


def _element_ids(model: mujoco.MjModel, element: str, target, label: str) -> np.ndarray:
    """The element indices a target addresses: `[k]` int (every element for None; bodies skip the world)."""
    names = _element_names(model, element)
    if target is None:
        first = 1 if element == "body" else 0
        return np.arange(first, len(names))
    if isinstance(target, (int, np.integer)) and not isinstance(target, bool) and 0 <= target < len(names):
        return np.array([int(target)])
    if isinstance(target, str) and target in names:
        return np.array([names.index(target)])
    if element == "actuator" and isinstance(target, str):
        # an actuator by the joint it drives (Hopper's motors have no names)
        joints = _element_names(model, "joint")
        driven = [a for a in range(model.nu) if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)
                  and joints[model.actuator_trnid[a, 0]] == target]
        if driven:
            return np.array(driven)
    valid = ", ".join(f"{i}={n}" for i, n in enumerate(names))
    extra = " (or the joint an actuator drives)" if element == "actuator" else ""
    plural = "bodies" if element == "body" else f"{element}s"
    raise UserError(f"unknown {element} {target!r} for {label}; valid {plural} (index=name){extra}: {valid}")


def _joint_dofs(model: mujoco.MjModel, joint: int) -> np.ndarray:
    """The degrees of freedom of a joint: free 6, ball 3, slide and hinge 1."""
    width = {int(mujoco.mjtJoint.mjJNT_FREE): 6, int(mujoco.mjtJoint.mjJNT_BALL): 3}.get(int(model.jnt_type[joint]), 1)
    start = model.jnt_dofadr[joint]
    return np.arange(start, start + width)


def nominal_fields(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Copies of a model's `DYNAMICS_FIELDS`."""
    return {name: np.array(_model_field(model, name), dtype=np.float64) for name in DYNAMICS_FIELDS}


def _model_field(model: mujoco.MjModel, name: str) -> np.ndarray:
    return model.opt.gravity if name == "opt.gravity" else getattr(model, name)


@dataclass(frozen=True)
class DynamicsSetting:
    """A change of dynamics relative to the nominal model.

    Attributes:
        name: a label for tables ("nominal", "m1.30_f0.70", "A").
        friction_scale: scale of every geom's whole friction row (sliding, torsional, rolling) not listed in
            `geom_friction_scales`; REFERENCE 3: the floor is a geom like any other and is included.
        geom_friction_scales: (geom name or index, scale) pairs overriding `friction_scale` per geom.
        body_mass_scales: (body name or index, scale) pairs; unlisted bodies keep their nominal mass.
        parameters: further `ParameterChange`s, written after the scales above in order (a later change of
            the same element replaces an earlier one; each is computed from the nominal value).
        friction_geoms: the geoms `friction_scale` applies to (a robot file's friction geoms); None for every
            geom (the paper's robots); the others keep their nominal friction.
        mass_scale, for tables: the torso mass scale, when the setting has one.
    """

    name: str = "nominal"
    friction_scale: float = 1.0
    geom_friction_scales: tuple[tuple[GeomKey, float], ...] = ()
    body_mass_scales: tuple[tuple[BodyKey, float], ...] = ()
    parameters: tuple[ParameterChange, ...] = ()
    friction_geoms: tuple[GeomKey, ...] | None = None

    def __post_init__(self) -> None:
        scales = [("friction_scale", self.friction_scale)]
        scales += [(f"friction scale of geom {k!r}", v) for k, v in self.geom_friction_scales]
        scales += [(f"mass scale of body {k!r}", v) for k, v in self.body_mass_scales]
        for what, value in scales:
            if not np.isfinite(value) or value <= 0:
                raise UserError(f"{what} must be a positive finite number, got {value!r}")
        # tuples, so that settings hash and compare by value
        object.__setattr__(self, "geom_friction_scales", tuple(map(tuple, self.geom_friction_scales)))
        object.__setattr__(self, "body_mass_scales", tuple(map(tuple, self.body_mass_scales)))
        object.__setattr__(self, "parameters", tuple(self.parameters))
        if self.friction_geoms is not None:
            object.__setattr__(self, "friction_geoms", tuple(self.friction_geoms))

    @classmethod
    def scaled(cls, friction: float = 1.0, torso_mass: float = 1.0, torso_body: str = "torso",
               name: str | None = None, friction_geoms: tuple[GeomKey, ...] | None = None) -> DynamicsSetting:
        """All geoms' friction (or `friction_geoms`') scaled by `friction`, the torso body's mass by `torso_mass`
        (a grid cell)."""
        label = name if name is not None else f"m{torso_mass:.2f}_f{friction:.2f}"
        masses = ((torso_body, float(torso_mass)),) if torso_mass != 1.0 else ()
        return cls(name=label, friction_scale=float(friction), body_mass_scales=masses, friction_geoms=friction_geoms)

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
        friction = np.full(model.ngeom, self.friction_scale if self.friction_geoms is None else 1.0)
        for key in self.friction_geoms or ():
            friction[_object_id(model, mujoco.mjtObj.mjOBJ_GEOM, key, label)] = self.friction_scale
        for key, scale in self.geom_friction_scales:
            friction[_object_id(model, mujoco.mjtObj.mjOBJ_GEOM, key, label)] = scale
        mass = np.ones(model.nbody)
        for key, scale in self.body_mass_scales:
            mass[_object_id(model, mujoco.mjtObj.mjOBJ_BODY, key, label)] = scale
        return friction, mass

    def model_fields(self, robot: RobotSpec | str | mujoco.MjModel) -> dict[str, np.ndarray]:
        """The absolute `DYNAMICS_FIELDS` of the changed model (geom_friction `[ngeom, 3]`, body_mass
        `[nbody]`, body_inertia `[nbody, 3]`, opt.gravity `[3]`, actuator_gear `[nu, 6]`, dof_damping `[nv]`),
        each from the nominal values, so settings never compound. Raises UserError naming the valid elements
        when a target is unknown."""
        if isinstance(robot, mujoco.MjModel):
            model, label = robot, "this model"
        else:
            robot = get_robot(robot)
            model, label = nominal_model(robot.name), robot.name
        friction, mass = self.resolve(robot)
        fields = nominal_fields(model)
        fields["geom_friction"] = model.geom_friction * friction[:, None]
        fields["body_mass"] = model.body_mass * mass
        for change in self.parameters:
            change.write(fields, model, label)
        return fields

    @property
    def is_scaled_grid_cell(self) -> bool:
        """Whether the setting is described by the table columns mass_scale and friction_scale alone."""
        return not self.geom_friction_scales and not self.parameters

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
    raise UserError(f"unknown {what} {key!r} for {robot_name}; valid {what}s (index=name): {valid}")


def apply_dynamics(model: mujoco.MjModel, nominal: mujoco.MjModel, friction_scale: np.ndarray,
                   mass_scale: np.ndarray) -> None:
    """Write nominal * scale into `model` in place: geom_friction `[ngeom, 3]` rows and body_mass `[nbody]`.

    Always from the nominal values, so repeated application never compounds (DESIGN decision 4). Like the
    released code, mass changes do not call mj_setConst: derived constants stay nominal.
    """
    model.geom_friction[:] = nominal.geom_friction * friction_scale[:, None]
    model.body_mass[:] = nominal.body_mass * mass_scale


def apply_setting(model: mujoco.MjModel, nominal: mujoco.MjModel, setting: DynamicsSetting) -> None:
    """Write a setting's `model_fields` into `model` in place (a Gymnasium env's `env.unwrapped.model`, say),
    from the nominal model's values; no `mj_setConst`, as a Gymnasium user writing the fields would do."""
    for name, value in setting.model_fields(nominal).items():
        _model_field(model, name)[:] = value


def _check_range(lo: float, hi: float, what: str) -> None:
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 or hi < lo:
        raise UserError(f"{what} range ({lo}, {hi}) is impossible: it needs 0 < low <= high")


def grid_values(value_range: tuple[float, float], num_values: int = 11) -> np.ndarray:
    """`linspace(lo, hi, num_values)` (REFERENCE 3: 11 values per axis), checked: `[num_values]`."""
    lo, hi = value_range
    _check_range(lo, hi, "scale")
    if num_values < 1:
        raise UserError(f"a grid needs at least one value per axis, got {num_values}")
    return np.linspace(lo, hi, num_values)


def validation_grid(robot: RobotSpec | str, friction_range_name: str | None = None,
                    num_values: int = 11) -> list[DynamicsSetting]:
    """The 11 x 11 torso-mass scale x all-geom friction scale grid, mass-major: `[num_values**2]` settings."""
    robot = get_robot(robot)
    masses = grid_values(robot.mass_range, num_values)
    frictions = grid_values(robot.named_friction_range(friction_range_name), num_values)
    return [DynamicsSetting.scaled(friction=f, torso_mass=m, torso_body=robot.torso_body,
                                   friction_geoms=robot.friction_geoms)
            for m in masses for f in frictions]


def holdout_settings(robot: RobotSpec | str, friction_range_name: str | None = None) -> list[DynamicsSetting]:
    """Holdout tests A-H: the listed geoms get the range's maximum friction scale, every other geom (floor
    included) the minimum; mass nominal. By geom index, as REFERENCE 3 requires."""
    robot = get_robot(robot)
    lo, hi = robot.named_friction_range(friction_range_name)
    if robot.generic:  # a robot file's own tests, by the names it gives them
        tests = [name for name, _ in robot.holdouts]
        if not tests:
            raise UserError(f"{robot.robot_file} declares no holdout tests; add a [rap.holdouts] table to run the "
                            "holdout suite")
    else:
        tests = list(HOLDOUT_NAMES)
    return [DynamicsSetting(name=test, friction_scale=lo, friction_geoms=robot.friction_geoms,
                            geom_friction_scales=tuple((g, hi) for g in robot.holdout_geoms(test)))
            for test in tests]


SETTING_FORMS = ("nominal; friction=F and/or torso_mass=M, comma-separated (friction=0.8,torso_mass=1.2); a grid "
                 "cell as tables name it (m1.20_f0.80); or a holdout test A-H")
_SETTING_KEYS = ("friction", "torso_mass")


def parse_setting(text: str, robot: RobotSpec | str, friction_range_name: str | None = None) -> DynamicsSetting:
    """A setting from its command-line form (`SETTING_FORMS`); UserError naming the forms otherwise.

    Scales are relative to the nominal model: `friction=F` scales every geom's friction (the floor's too, as
    the grid does), `torso_mass=M` the torso's mass. A holdout test takes the range's extremes, as
    `holdout_settings` does.

        >>> setting = parse_setting("friction=0.8,torso_mass=1.2", "hopper")
        >>> setting.name, setting.friction_scale, setting.body_mass_scales
        ('m1.20_f0.80', 0.8, (('torso', 1.2),))
        >>> parse_setting("m0.70_f1.30", "hopper") == parse_setting("torso_mass=0.7,friction=1.3", "hopper")
        True
        >>> parse_setting("B", "hopper").geom_friction_scales
        ((0, 1.3), (2, 1.3))
    """
    robot = get_robot(robot)
    text = str(text).strip()
    if text == "nominal":
        return NOMINAL
    if text in HOLDOUT_NAMES:
        return holdout_settings(robot, friction_range_name)[HOLDOUT_NAMES.index(text)]
    values: dict[str, float] = {}
    cell = re.fullmatch(r"m([0-9.]+)_f([0-9.]+)", text)
    if cell is not None:
        values = {"torso_mass": cell.group(1), "friction": cell.group(2)}
    else:
        for part in text.split(","):
            key, sep, value = (piece.strip() for piece in part.partition("="))
            if not sep or key not in _SETTING_KEYS:
                raise UserError(f"setting {text!r} does not parse: give {SETTING_FORMS}")
            if key in values:
                raise UserError(f"setting {text!r} gives {key} twice; give it once")
            values[key] = value
    scales = {}
    for key, value in values.items():
        try:
            scales[key] = float(value)
        except ValueError:
            raise UserError(f"setting {text!r}: {key}={value!r} is not a number") from None
        if not math.isfinite(scales[key]) or scales[key] <= 0:
            raise UserError(f"setting {text!r}: {key} must be a positive scale (1 is nominal), got {value}")
    return DynamicsSetting.scaled(friction=scales.get("friction", 1.0), torso_mass=scales.get("torso_mass", 1.0),
                                  torso_body=robot.torso_body)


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
    friction_geoms: tuple[int, ...] | None = None  # a robot file's friction geoms; None: every geom

    def __post_init__(self) -> None:
        if not self.friction_values or not self.mass_values:
            raise UserError("domain randomization needs at least one friction value and one mass value")
        for v in (*self.friction_values, *self.mass_values):
            if not np.isfinite(v) or v <= 0:
                raise UserError(f"domain-randomization scales must be positive, got {v!r}")

    @classmethod
    def for_robot(cls, robot: RobotSpec | str, friction_range_name: str | None = None,
                  num_values: int = 11) -> DomainRandomization:
        robot = get_robot(robot)
        return cls(friction_values=tuple(grid_values(robot.named_friction_range(friction_range_name), num_values)),
                   mass_values=tuple(grid_values(robot.mass_range, num_values)), torso_body=robot.torso_body,
                   friction_geoms=robot.friction_geoms)

    def sample(self, rng: np.random.Generator, count: int) -> list[DynamicsSetting]:
        friction_index = rng.integers(len(self.friction_values), size=count)
        mass_index = rng.integers(len(self.mass_values), size=count)
        return [DynamicsSetting.scaled(friction=self.friction_values[f], torso_mass=self.mass_values[m],
                                       torso_body=self.torso_body, friction_geoms=self.friction_geoms)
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
            raise UserError(f"got {len(dynamics)} dynamics settings for {num_envs} envs; give one per env "
                            "or a single setting/sampler for all")
        return [as_sampler(d) for d in dynamics]
    sampler = as_sampler(dynamics)
    return [sampler] * num_envs
