"""Uncertainty sets: named parameters with ranges, evaluated on a grid or a seeded sample (issue 13).

An `UncertaintySet` is a robot's list of `SetAxis` (a parameter kind, the elements it changes, a range, and
whether the range is of scales or of absolute values); `settings()` expands it into `DynamicsSetting`s, one
per point. Other robust-RL benchmarks judge a policy by its worst point over such a set (docs/REFERENCE.md
section 10).

Built in, per robot (`builtin_sets`):

- `paper`: the paper's validation grid, torso-mass scale x every geom's friction scale over the robot's ranges
  (REFERENCE 3), 11 points per axis;
- `m2td3-1d`, `m2td3-2d`, `m2td3-3d`: the sets of M2TD3 (Tanabe et al. 2022) for Hopper, HalfCheetah,
  Walker2d and Ant, with their published ranges, and `rrls-1d`, `-2d`, `-3d`, RRLS's reading of them (the same
  but for HalfCheetah's 1-D range and one Ant body). They are **absolute** values in the model's
  units, not scales: `worldfriction` is the sliding friction of the geoms that take the model file's default
  friction (the floor on Hopper and Walker2d, every geom on HalfCheetah), masses are kilograms of one body
  (by the body index their code writes). docs/REFERENCE.md section 10 gives the sources and what the names
  mean.

A user's set is a TOML file (`load_set_file`; examples/uncertainty/):

    name = "hopper-gravity-damping"
    robot = "hopper"
    points = 7                      # per axis, both bounds included; or: sample = 50 and sample_seed = 0
    [[axis]]
    label = "gravity"
    parameter = "gravity"           # a kind of rap.envs.dynamics.PARAMETER_KINDS
    range = [0.5, 1.5]              # scales of the nominal value (absolute = true: model units)
    [[axis]]
    label = "floor friction"
    parameter = "friction"
    targets = ["floor"]             # elements by name or index; left out: every element of that kind
    absolute = true
    range = [0.2, 2.0]
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rap.envs.dynamics import PARAMETER_KINDS, DynamicsSetting, ParameterChange
from rap.envs.robots import ROBOTS, get_robot
from rap.util.errors import UserError

__all__ = ["DEFAULT_SET", "SetAxis", "UncertaintySet", "builtin_sets", "load_set", "load_set_file"]

DEFAULT_SET = "paper"
MAX_POINTS = 100_000  # a set larger than this is refused: each point is a batch of episodes


@dataclass(frozen=True)
class SetAxis:
    """One parameter of a set: `kind` on the elements `targets` (None: every element of that kind; each
    listed element gets the same value), over `[low, high]`, scales of nominal unless `absolute`."""

    label: str
    kind: str
    low: float
    high: float
    targets: tuple[int | str, ...] | None = None
    absolute: bool = False

    def __post_init__(self) -> None:
        if self.kind not in PARAMETER_KINDS:
            raise UserError(f"axis {self.label!r}: unknown parameter {self.kind!r}; choose one of "
                            f"{', '.join(PARAMETER_KINDS)}")
        low, high = float(self.low), float(self.high)
        floor = 0.0 if self.kind == "damping" else None
        if not (math.isfinite(low) and math.isfinite(high)) or high < low or \
                (low < 0 if floor == 0.0 else low <= 0):
            bound = ">= 0" if floor == 0.0 else "> 0"
            raise UserError(f"axis {self.label!r}: range [{self.low}, {self.high}] is impossible; it needs "
                            f"{bound} low <= high")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        if self.targets is not None:
            object.__setattr__(self, "targets", tuple(self.targets))

    def changes(self, value: float) -> list[ParameterChange]:
        targets = (None,) if self.targets is None else self.targets
        return [ParameterChange(self.kind, target, value, self.absolute) for target in targets]

    def describe(self) -> str:
        where = "every element" if self.targets is None else ", ".join(map(str, self.targets))
        unit = "absolute" if self.absolute else "scale of nominal"
        return f"{self.label}: {self.kind} of {where}, {unit}, [{self.low:g}, {self.high:g}]"


@dataclass(frozen=True)
class UncertaintySet:
    """A robot's parameters with ranges, and how they are covered: `points` per axis (a grid with both bounds
    included, `[points ** len(axes)]` settings) or, with `sample`, that many points drawn uniformly with
    `sample_seed`. `source` says where the set comes from (a citation, or the file it was read from)."""

    name: str
    robot: str
    axes: tuple[SetAxis, ...]
    points: int = 10
    sample: int | None = None
    sample_seed: int = 0
    source: str = ""
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        robot = get_robot(self.robot)
        object.__setattr__(self, "robot", robot.name)
        object.__setattr__(self, "axes", tuple(self.axes))
        if not self.axes:
            raise UserError(f"uncertainty set {self.name!r} has no axis; give at least one parameter")
        labels = [axis.label for axis in self.axes]
        if len(set(labels)) != len(labels):
            raise UserError(f"uncertainty set {self.name!r} names an axis twice ({labels}); give each a label")
        for what, value in (("points", self.points), ("sample", self.sample)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise UserError(f"uncertainty set {self.name!r}: {what} must be a positive integer, got {value!r}")
        if self.size > MAX_POINTS:
            raise UserError(f"uncertainty set {self.name!r} has {self.size:,} points (more than {MAX_POINTS:,}); "
                            "give fewer points per axis (--points) or a sample (--sample N)")
        for axis in self.axes:  # unknown elements fail now, naming the valid ones
            DynamicsSetting(parameters=tuple(axis.changes(axis.low))).model_fields(robot.name)

    @property
    def size(self) -> int:
        return self.sample if self.sample is not None else self.points ** len(self.axes)

    def coordinates(self) -> np.ndarray:
        """The set's points, `[size, len(axes)]`: the grid (axis 0 slowest) or the seeded sample."""
        lows = np.array([axis.low for axis in self.axes])
        highs = np.array([axis.high for axis in self.axes])
        if self.sample is not None:
            rng = np.random.default_rng(self.sample_seed)
            return lows + (highs - lows) * rng.random((self.sample, len(self.axes)))
        values = [np.linspace(lo, hi, self.points) for lo, hi in zip(lows, highs)]
        return np.array(list(itertools.product(*values)), dtype=np.float64).reshape(-1, len(self.axes))

    def settings(self) -> list[DynamicsSetting]:
        """One setting per point, named `label=value,...` in axis order."""
        out = []
        for point in self.coordinates():
            name = ",".join(f"{axis.label.replace(' ', '_')}={value:.4g}" for axis, value in zip(self.axes, point))
            changes = tuple(change for axis, value in zip(self.axes, point) for change in axis.changes(value))
            out.append(DynamicsSetting(name=name, parameters=changes))
        return out

    def with_coverage(self, points: int | None = None, sample: int | None = None,
                      sample_seed: int | None = None) -> UncertaintySet:
        """The same set with another grid density or a sample instead (None keeps what the set says)."""
        from dataclasses import replace
        changes = {}
        if points is not None:
            changes.update(points=points, sample=None)
        if sample is not None:
            changes["sample"] = sample
        if sample_seed is not None:
            changes["sample_seed"] = sample_seed
        return replace(self, **changes)

    def describe(self) -> dict:
        """The set as the suite's JSON records it."""
        return {"name": self.name, "robot": self.robot, "source": self.source,
                "axes": [{"label": a.label, "parameter": a.kind, "targets": None if a.targets is None else
                          list(a.targets), "absolute": a.absolute, "range": [a.low, a.high]} for a in self.axes],
                "points_per_axis": None if self.sample is not None else self.points, "sample": self.sample,
                "sample_seed": self.sample_seed if self.sample is not None else None, "notes": list(self.notes)}


# ---------------------------------------------------------------------------------------------- built in
M2TD3_SOURCE = ("M2TD3 (Tanabe et al. 2022), akimotolab/M2TD3 configs/environment/*.yaml and utils/make_env.py; "
                "reused by RRLS (docs/REFERENCE.md section 10)")
M2TD3_NOTES = ("absolute values in model units, as published (ranges of gym v2 models; Gymnasium v5's nominal "
               "masses may lie outside them)",
               "worldfriction: the sliding friction of the geoms that take the model file's default friction; "
               "MuJoCo combines two geoms' friction by their maximum (docs/REFERENCE.md section 10)",
               "masses change body_mass only, inertia kept, no mj_setConst, as M2TD3 does",
               "grid points include the upper bound (RRLS's np.arange leaves it out)")

# robot -> the published axes in order (M2TD3's change_param_names); a set of dimension d takes the first d
# (the files Hopperv2-3_3_3_4, HalfCheetahv2-3_4_7_4, Walker2dv2-3_4_5_6, Antv2-3_3_3_3, whose 1-D and 2-D
# files are prefixes with the same ranges: Hopperv2-1_3, -2_3_3; HalfCheetahv2-1_4, -2_4_7; Walker2dv2-1_4,
# -2_4_5; Antv2-1_3, -2_3_3)
_M2TD3_AXES: dict[str, tuple[SetAxis, ...]] = {
    "hopper": (SetAxis("worldfriction", "friction", 0.1, 3.0, ("floor",), absolute=True),
               SetAxis("torsomass", "mass", 0.1, 3.0, (1,), absolute=True),
               SetAxis("thighmass", "mass", 0.1, 4.0, (2,), absolute=True)),
    # every geom of half_cheetah.xml takes its default friction (.4 .1 .1)
    "halfcheetah": (SetAxis("worldfriction", "friction", 0.1, 4.0, None, absolute=True),
                    SetAxis("torsomass", "mass", 0.1, 7.0, (1,), absolute=True),
                    SetAxis("backthighmass", "mass", 0.1, 3.0, (2,), absolute=True)),
    "walker2d": (SetAxis("worldfriction", "friction", 0.1, 4.0, ("floor",), absolute=True),
                 SetAxis("torsomass", "mass", 0.1, 5.0, (1,), absolute=True),
                 SetAxis("thighmass", "mass", 0.1, 6.0, (2,), absolute=True)),
    # body 4 is the unnamed lower segment of the front-left leg, in gym v2's ant.xml as in v5's: M2TD3 calls it
    # frontrightlegmass (front_right_leg is body 5); carried as their code writes it
    "ant": (SetAxis("torsomass", "mass", 0.1, 3.0, (1,), absolute=True),
            SetAxis("frontleftlegmass", "mass", 0.01, 3.0, (2,), absolute=True),
            SetAxis("frontrightlegmass", "mass", 0.01, 3.0, (4,), absolute=True)),
}
# RRLS (SuReLI/RRLS, rrls/envs/*.py, `*ParamsBound` and `change_params`) writes the same parameters on
# Gymnasium's v4 envs, with two differences: HalfCheetah's 1-D friction stops at 3.0 (M2TD3's
# HalfCheetahv2-1_3), and Ant's frontrightlegmass is body 5, front_right_leg itself
RRLS_SOURCE = ("RRLS (Zouitine et al. 2024), SuReLI/RRLS rrls/envs/*.py: *ParamsBound and change_params "
               "(docs/REFERENCE.md section 10)")
_RRLS_AXES = {**_M2TD3_AXES,
              "ant": (*_M2TD3_AXES["ant"][:2], SetAxis("frontrightlegmass", "mass", 0.01, 3.0, (5,), absolute=True))}
_RRLS_ONE_DIM = {"halfcheetah": (SetAxis("worldfriction", "friction", 0.1, 3.0, None, absolute=True),)}
# points per axis of the built-in sets: RRLS's 10 for one and two axes; 3-D at 10 would be 1,000 points
_M2TD3_POINTS = {1: 10, 2: 10, 3: 6}


def builtin_sets(robot: str) -> dict[str, UncertaintySet]:
    """The built-in sets of a robot, by name: `paper` for every robot, `m2td3-<d>d` and `rrls-<d>d` where
    M2TD3 and RRLS published."""
    spec = get_robot(robot)
    lo_m, hi_m = spec.mass_range
    lo_f, hi_f = spec.named_friction_range(None)
    sets = {DEFAULT_SET: UncertaintySet(
        DEFAULT_SET, spec.name, (SetAxis("torso_mass", "mass", lo_m, hi_m, (spec.torso_body,)),
                                 SetAxis("friction", "friction", lo_f, hi_f, None)),
        points=11, source="the paper's validation grid (REFERENCE 3), as a set: scales of nominal")}
    for family, table, source in (("m2td3", _M2TD3_AXES, M2TD3_SOURCE), ("rrls", _RRLS_AXES, RRLS_SOURCE)):
        for dims in (1, 2, 3):
            if spec.name not in table:
                continue
            axes = table[spec.name][:dims]
            if family == "rrls" and dims == 1 and spec.name in _RRLS_ONE_DIM:
                axes = _RRLS_ONE_DIM[spec.name]
            name = f"{family}-{dims}d"
            sets[name] = UncertaintySet(name, spec.name, axes, points=_M2TD3_POINTS[dims], source=source,
                                        notes=M2TD3_NOTES)
    return sets


def load_set_file(path: str | Path, robot: str | None = None) -> UncertaintySet:
    """A user's set from a TOML file (the module docstring's form); `robot` must match the file's when given."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as error:
        raise UserError(f"cannot read uncertainty set file {path}: {error.strerror}") from None
    except tomllib.TOMLDecodeError as error:
        raise UserError(f"uncertainty set file {path} is not valid TOML ({error})") from None
    known = {"name", "robot", "points", "sample", "sample_seed", "axis", "source", "notes"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise UserError(f"uncertainty set file {path} has unknown keys {unknown}; known: {', '.join(sorted(known))}")
    file_robot = data.get("robot", robot)
    if file_robot is None:
        raise UserError(f"uncertainty set file {path} names no robot; add robot = \"hopper\" (one of "
                        f"{', '.join(ROBOTS)})")
    if robot is not None and get_robot(file_robot).name != get_robot(robot).name:
        raise UserError(f"uncertainty set file {path} is for {file_robot}, not {robot}; evaluate a {file_robot} "
                        "policy with it")
    axes = []
    for index, entry in enumerate(data.get("axis", [])):
        if not isinstance(entry, dict):
            raise UserError(f"uncertainty set file {path}: [[axis]] {index} is not a table")
        allowed = {"label", "parameter", "range", "targets", "absolute"}
        extra = sorted(set(entry) - allowed)
        if extra:
            raise UserError(f"uncertainty set file {path}: axis {index} has unknown keys {extra}; known: "
                            f"{', '.join(sorted(allowed))}")
        if "parameter" not in entry or "range" not in entry:
            raise UserError(f"uncertainty set file {path}: axis {index} needs parameter and range = [low, high]")
        bounds = entry["range"]
        if not (isinstance(bounds, list) and len(bounds) == 2 and
                all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)):
            raise UserError(f"uncertainty set file {path}: axis {index} range must be [low, high], got {bounds!r}")
        targets = entry.get("targets")
        if targets is not None and (not isinstance(targets, list) or not targets):
            raise UserError(f"uncertainty set file {path}: axis {index} targets must be a non-empty list of "
                            "element names or indices")
        axes.append(SetAxis(str(entry.get("label", entry["parameter"])), str(entry["parameter"]), bounds[0],
                            bounds[1], None if targets is None else tuple(targets), bool(entry.get("absolute", False))))
    return UncertaintySet(str(data.get("name", path.stem)), file_robot, tuple(axes), points=data.get("points", 10),
                          sample=data.get("sample"), sample_seed=data.get("sample_seed", 0),
                          source=str(data.get("source", f"file {path.name}")),
                          notes=tuple(map(str, data.get("notes", ()))))


def load_set(name_or_path: str | None, robot: str) -> UncertaintySet:
    """A built-in set of `robot` by name (None: `DEFAULT_SET`), or a TOML file by path."""
    name = DEFAULT_SET if name_or_path is None else str(name_or_path)
    sets = builtin_sets(robot)
    if name in sets:
        return sets[name]
    if name.endswith(".toml") or Path(name).is_file():
        if not Path(name).is_file():
            raise UserError(f"no uncertainty set file at {name}")
        return load_set_file(name, robot)
    raise UserError(f"unknown uncertainty set {name!r} for {robot}; choose one of {', '.join(sets)}, or give a "
                    "TOML file (examples/uncertainty/)")
