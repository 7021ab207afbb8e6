"""Every field of a training config by one dotted name, from the command line, a TOML file, a study file or Python.

A setting names a field of `TrainConfig` (`num_envs`, `normalize_rewards`) or of one learner's `PPOConfig`
(`agent.ent_coef`, `adversary.learning_rate`). The same names work everywhere:

- `rap train --set agent.ent_coef=0.01` (repeatable) and `rap train --config FILE.toml`;
- a study file's `train_overrides` (every run) and `method_overrides` (per method);
- `make_config(..., settings={"agent.ent_coef": 0.01})` in Python.

`rap settings` lists the names with their defaults under each preset and their meanings (`FIELD_HELP` in
rap.train.config). A value is checked against the field's type here, and against its range by the config's own
checks; a bad one is a `UserError` that names the setting. What was set is recorded in the config
(`TrainConfig.settings`, so in `config.json`).

This module knows nothing of the config classes beyond their dataclass fields, so `rap.train.config` can use it
without an import cycle.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path

from rap.util.errors import UserError

__all__ = ["FieldType", "convert_value", "field_types", "flatten_table", "parse_assignment", "read_settings_file",
           "suggest"]

NONE_WORDS = ("none", "null")
TRUE_WORDS, FALSE_WORDS = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


@dataclasses.dataclass(frozen=True)
class FieldType:
    """A config field's type as the settings read it: a base (bool, int, float, str, or a tuple of one of
    those) and whether None is allowed."""

    base: type
    element: type | None = None  # for tuples: the element type
    optional: bool = False

    @property
    def text(self) -> str:
        base = f"list of {self.element.__name__}" if self.base is tuple else self.base.__name__
        return base + (" or none" if self.optional else "")


def _field_type(hint) -> FieldType:
    args = typing.get_args(hint)
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        inner = [arg for arg in args if arg is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"unsupported config field type {hint!r}")
        return dataclasses.replace(_field_type(inner[0]), optional=True)
    if origin is tuple:
        return FieldType(tuple, element=args[0])
    if hint in (bool, int, float, str):
        return FieldType(hint)
    raise TypeError(f"unsupported config field type {hint!r}")


def field_types(cls) -> dict[str, FieldType]:
    """Each plain field of the dataclass `cls` (not a nested dataclass) and its `FieldType`."""
    hints = typing.get_type_hints(cls)
    out = {}
    for item in dataclasses.fields(cls):
        hint = hints[item.name]
        if dataclasses.is_dataclass(hint):
            continue
        out[item.name] = _field_type(hint)
    return out


def _scalar(name: str, value, base: type, from_text: bool):
    """One value of type `base`; `from_text` values are the command line's strings."""
    wrong = UserError(f"{name} must be {'an' if base is int else 'a'} {_type_word(base)}, got {value!r}")
    if base is str:
        if not isinstance(value, str):
            raise wrong
        return value
    if base is bool:
        if isinstance(value, bool):
            return value
        if from_text and isinstance(value, str) and value.lower() in TRUE_WORDS + FALSE_WORDS:
            return value.lower() in TRUE_WORDS
        raise wrong
    if isinstance(value, bool):
        raise wrong
    if from_text and isinstance(value, str):
        try:
            value = int(value) if base is int else float(value)
        except ValueError:
            try:  # 1e6 for an integer field
                number = float(value)
            except ValueError:
                raise wrong from None
            if base is not int or not number.is_integer():
                raise wrong from None
            value = int(number)
    if base is int:
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if not isinstance(value, int):
            raise wrong
        return value
    if not isinstance(value, (int, float)):
        raise wrong
    if not math.isfinite(value):
        raise UserError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _type_word(base: type) -> str:
    return {bool: "boolean (true or false)", int: "integer", float: "number", str: "string"}[base]


def convert_value(name: str, value, kind: FieldType, *, from_text: bool = False):
    """`value` as field `name` of type `kind` holds it, or a UserError naming the setting and the type.

    `from_text`: the value is the command line's string (`0.01`, `true`, `none`, `64,64`); otherwise it is a
    typed value from TOML, JSON or Python (a list for a tuple field).
    """
    if kind.optional and (value is None or (isinstance(value, str) and value.lower() in NONE_WORDS)):
        return None
    if kind.base is tuple:
        if from_text and isinstance(value, str):
            value = [part.strip() for part in value.strip("[]() ").split(",") if part.strip()]
        if not isinstance(value, (list, tuple)) or not value:
            raise UserError(f"{name} must be a non-empty {kind.text}, got {value!r}")
        return tuple(_scalar(name, item, kind.element, from_text) for item in value)
    return _scalar(name, value, kind.base, from_text)


def suggest(name: str, known) -> str:
    """`; did you mean agent.ent_coef?` when a known name is close to `name`, else empty."""
    close = [k for k in known if k.endswith("." + name)][:2] if "." not in name else []  # `agent.ent_coef`
    close = close or difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f"; did you mean {' or '.join(close)}?" if close else ""


def parse_assignment(text: str) -> tuple[str, str]:
    """`agent.ent_coef=0.01` -> ("agent.ent_coef", "0.01"); UserError naming the form otherwise."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip() or not value.strip():
        raise UserError(f"--set {text!r} does not parse; give NAME=VALUE, e.g. --set agent.ent_coef=0.01 "
                        "(`rap settings` lists the names)")
    return name.strip(), value.strip()


def flatten_table(table: Mapping, prefix: str = "") -> dict:
    """A TOML or JSON table with learner sub-tables (`[agent]`, `{"agent": {...}}`) as dotted names."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_table(value, prefix=name + "."))
        else:
            out[name] = value
    return out


def read_settings_file(path: str | Path) -> dict:
    """A TOML settings file as dotted names -> typed values (checked later against the fields).

    Top-level keys are TrainConfig fields; `[agent]` and `[adversary]` tables hold each learner's PPO fields
    (dotted keys such as `agent.ent_coef = 0.01` work too, as TOML reads them as tables).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no settings file at {path}; --config takes a TOML file (examples/settings/)")
    try:
        table = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise UserError(f"settings file {path} is not valid TOML ({error})") from error
    return flatten_table(table)
