"""Studies as data: which runs a study trains and evaluates (issue 5).

A study is methods x seeds x environments at one budget and preset, plus the evaluation suites every run gets
and the methods whose seeds are swapped against each other. `StudySpec` holds the choices; `plan_runs` expands
them into one `RunSpec` (a fully resolved `TrainConfig` and what to evaluate) per run directory.

Names on the command line and in study files:

- methods: `ppo` (0 adversaries), `adversary` (1), `rap-N` (a population of N >= 2), `rap-N-worst-K` (with the
  worst-k schedule), `rarl` and `rap-force-N` (one or N force adversaries, `--adversary force`, with the
  robot's default bodies and bound; `rap-force-N-worst-K` too), `dr` (domain randomization over the
  environment's friction range), `dr-RANGE` (over another named range of the robot, e.g. `dr-good` in
  `halfcheetah`, which is evaluated on the released "bad" range);
- environments: a robot (`hopper`, `halfcheetah`, `ant`), optionally with a named friction range
  (`halfcheetah-good`, `halfcheetah-bad`); the range sets the DR training set and the evaluation grid/holdouts;
- seeds: `0,1,2`, `0-4` or a mix (`0-2,7`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from rap.envs.robot_file import is_robot_file
from rap.envs.robots import ROBOTS, get_robot
from rap.envs.uncertainty import load_set
from rap.eval.suites import DEFAULT_EPISODES, SUITES, split_suite_spec
from rap.train.config import PRESETS, TrainConfig, check_settings, make_config
from rap.train.settings import flatten_table
from rap.util.errors import UserError
from rap.util.names import (ADVERSARY, DEFAULT_ATTACK_SEEDS, DEFAULT_ATTACK_STEPS, DR, METHOD_FORMS, PPO,
                            method_dir_name, method_name, parse_method_name, split_adversary_kind, split_dr_range,
                            split_nominal, split_schedule)

__all__ = [
    "DEFAULT_TOTAL_STEPS",
    "HPARAM_GRIDS",
    "STUDIES",
    "Environment",
    "Method",
    "RunSpec",
    "StudySpec",
    "load_study",
    "parse_environment",
    "parse_method",
    "parse_seeds",
    "plan_hparam_trials",
    "plan_runs",
    "with_hparams",
]

# the paper trained 70M steps (REFERENCE 2: 700 iterations of 100k samples); the fast preset is for 1-5M
DEFAULT_TOTAL_STEPS = {"fast": 1_000_000, "paper": 70_000_000}
PAPER_SEEDS = tuple(range(10))  # REFERENCE 2 / 5: ten seeds, 0-9

# REFERENCE 2 search grids of (GAE lambda) x (learning rate), trained on seed 0, chosen on the validation grid
HPARAM_GRIDS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "hopper": ((0.5, 0.9, 1.0), (5e-5, 5e-4)),
    "ant": ((0.5, 0.9, 1.0), (5e-5, 5e-4)),
    "halfcheetah": ((0.9, 0.95, 1.0), (3e-4, 5e-4)),
}
HPARAM_TRIAL_SEED = 0

# fields of TrainConfig that the study itself sets for each run; a study file's train_overrides may set the rest
STUDY_FIELDS = {"robot", "num_adversaries", "domain_randomization", "friction_range", "dr_friction_range",
                "total_steps", "seed", "preset", "sampling", "worst_k", "adversary_kind",
                "nominal_share"}  # set by a study's methods, never by its train_overrides


# ---------------------------------------------------------------------------------------------- names
@dataclass(frozen=True)
class Method:
    """A training method: `name` as written (`rap-3`), and the config it stands for."""

    name: str
    num_adversaries: int
    domain_randomization: bool
    worst_k: int | None = None  # rap-N-worst-K: the worst-k population schedule (rap.train.sampling)
    dr_range: str | None = None  # dr-RANGE: DR over that named friction range, evaluated on the environment's
    adversary_kind: str = "action"  # rarl, rap-force-N: force adversaries (rap.envs.adversaries)
    nominal_percent: int | None = None  # ...-nominal-P: P% of the episodes without an adversary (REFERENCE 13)

    @property
    def dir_name(self) -> str:
        """The run-directory component: `ppo`, `adversary`, `rap3`, `rap5worst2`, `dr`."""
        return method_dir_name(self.name)

    @property
    def schedule(self) -> dict:
        """The TrainConfig fields of the population schedule (none for the paper's uniform draw), of the share
        of episodes without an adversary (every adversarial method sets it: 0 unless named `-nominal-P`, whatever
        the preset's default) and of a DR training range other than the environment's."""
        fields = {} if self.worst_k is None else {"sampling": "worst-k", "worst_k": self.worst_k}
        if self.adversary_kind != "action":
            fields["adversary_kind"] = self.adversary_kind
        if self.num_adversaries >= 1:  # explicit, so that `rap-N` is the paper's RAP under any preset's default
            fields["nominal_share"] = (self.nominal_percent or 0) / 100
        return fields if self.dr_range is None else {**fields, "dr_friction_range": self.dr_range}


def parse_method(text: str) -> Method:
    """`ppo`, `adversary`, `rap-N` (N >= 2), `rap-N-worst-K` (1 <= K <= N), `dr` or `dr-RANGE` (a named
    friction range; whether the robot has it is checked with the environment); UserError naming the accepted
    forms otherwise."""
    shared, nominal_percent = split_nominal(text)
    if nominal_percent is not None and not 1 <= nominal_percent <= 99:
        raise UserError(f"method {text!r}: -nominal-P leaves P% of the episodes without an adversary, 1 <= P <= 99")
    action_form, adversary_kind = split_adversary_kind(shared)
    base, worst_k = split_schedule(action_form)
    base, dr_range = split_dr_range(base)
    if adversary_kind == "force" and base not in (ADVERSARY,) and not base.startswith("rap-"):
        raise UserError(f"unknown method {text!r}; choose {METHOD_FORMS}")
    try:
        num_adversaries, domain_randomization = parse_method_name(base)
    except UserError:
        if adversary_kind == "force":
            raise UserError(f"method {text!r}: rap-force-N needs N >= 2 (one force adversary is `rarl`)") from None
        raise
    if worst_k is not None and not (num_adversaries >= 2 and 1 <= worst_k <= num_adversaries):
        raise UserError(f"method {text!r}: worst-K needs a population, {METHOD_FORMS}")
    if nominal_percent is not None and num_adversaries < 1:
        raise UserError(f"method {text!r}: -nominal-P leaves episodes without an adversary, so the method needs "
                        "adversaries")
    return Method(method_name(num_adversaries, domain_randomization, worst_k, dr_range, adversary_kind,
                              nominal_percent),
                  num_adversaries, domain_randomization, worst_k, dr_range, adversary_kind, nominal_percent)


@dataclass(frozen=True)
class Environment:
    """A robot and the named friction range its DR training and evaluation use (None: the robot's default)."""

    robot: str
    friction_range: str | None

    @property
    def label(self) -> str:
        """`hopper`, `halfcheetah-good`, a robot file's robot name: the directory component and the report's
        section name."""
        if is_robot_file(self.robot):
            return get_robot(self.robot).name
        return self.robot if self.friction_range is None else f"{self.robot}-{self.friction_range}"

    @property
    def text(self) -> str:
        """How a study file names it: the label, or a robot file's path."""
        return self.robot if is_robot_file(self.robot) else self.label


def parse_environment(text: str) -> Environment:
    """`ROBOT`, `ROBOT-RANGE` (a named friction range of that robot, e.g. `halfcheetah-good`), or a robot file
    (`PATH.toml`, rap.envs.robot_file)."""
    if is_robot_file(text):
        get_robot(text)  # a bad file fails here, in one line
        return Environment(str(text), None)
    robot, _, range_name = str(text).partition("-")
    if robot not in ROBOTS:
        raise UserError(f"unknown environment {text!r}; choose a robot ({', '.join(ROBOTS)}), optionally with a "
                        "named friction range such as halfcheetah-good")
    get_robot(robot).named_friction_range(range_name or None)  # ValueError naming the robot's ranges
    return Environment(robot, range_name or None)


def parse_seeds(text: str) -> tuple[int, ...]:
    """`0,1,2`, `0-4` or a mix such as `0-2,7`, in the order given; ValueError on anything else or a repeat."""
    seeds: list[int] = []
    for part in str(text).split(","):
        match = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if match is None:
            raise UserError(f"seeds {text!r} do not parse; give integers >= 0 separated by commas, or ranges like "
                            "0-4 (--seeds 0,1,2 or --seeds 0-4)")
        first = int(match.group(1))
        last = int(match.group(2)) if match.group(2) is not None else first
        if last < first:
            raise UserError(f"seed range {part.strip()!r} runs backwards; write it low-high, e.g. 0-4")
        seeds.extend(range(first, last + 1))
    if len(set(seeds)) != len(seeds):
        raise UserError(f"seeds {text!r} name a seed twice; list each seed once")
    return tuple(seeds)


# ---------------------------------------------------------------------------------------------- study
@dataclass(frozen=True)
class StudySpec:
    """A study: every (environment, method, seed) run, trained at `total_steps` with `preset`, then evaluated.

    Attributes:
        name: a label (a predefined study's name, or the study file's `name`/stem).
        environments: environment names (`hopper`, `halfcheetah-good`), in report order.
        methods: method names (`ppo`, `adversary`, `rap-3`, `dr`), in report order.
        seeds: training seeds; REFERENCE 5 used 0-9.
        method_seeds: other seeds for some methods, `{"rap-5": [0, 1, 2, 3, 4]}` (or `"0-4"`): a method listed
            here trains these seeds instead of `seeds` (fewer seeds for the costly or secondary methods).
        total_steps: env steps per run.
        preset: `fast` or `paper` (rap.train.config).
        suites: evaluation suites every run gets (`adversaries` only on runs that have adversaries);
            `uncertainty:SET` is the uncertainty suite on a set (built-in name or TOML file), plain
            `uncertainty` its default set; `noise` the noise suite at its default scales.
        swap_methods: methods whose seeds' agents and adversaries are swapped (REFERENCE 5 swap matrix).
        attack_methods: methods whose agents also get the `attack` suite: fresh adversaries trained against the
            frozen agent (paper hypothesis H1, exploitability), `attack_seeds` of them for `attack_steps` env
            steps each.
        attack_adversaries: the kinds of those fresh adversaries: `action` (the paper's, default) and/or
            `force` (RARL's, robot defaults or the run's own; results in eval/attack_force.*), so that agents
            trained against either kind meet both.
        episodes: episodes per setting in every suite and per adversary in swaps (REFERENCE 3: 20).
        stochastic: sample actions in evaluation, as the paper's rollouts did (REFERENCE 5: "stochastic
            rollouts"); False evaluates the mean action.
        eval_seed: seeds the evaluation episodes; the same for every run, so that methods are compared on the
            same initial states.
        select_hparams: choose (GAE lambda, learning rate) per environment and method on the validation grid
            first (REFERENCE 2 search grids, seed 0), then train the seeds with the choice.
        train_overrides: settings for every run, by the names `rap settings` lists (`num_envs`,
            `agent.ent_coef`, ...; rap.train.settings), applied after the preset.
        method_overrides: settings per method, `{"rap-3": {"agent.ent_coef": 0.01}}`, on top of train_overrides.
        suite_options: per suite entry, another coverage than the study's: `{"uncertainty:m2td3-3d": {"points":
            5, "episodes": 4}}`. `episodes` replaces `episodes` for that suite; `points` (uncertainty suites only)
            the set's points per axis. A set of many points at the study's 20 episodes can cost more than the
            training (docs/STUDY_DIR.md, "Choosing a suite's coverage").
    """

    name: str
    environments: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...] = PAPER_SEEDS
    total_steps: int = DEFAULT_TOTAL_STEPS["fast"]
    preset: str = "fast"
    suites: tuple[str, ...] = ("nominal", "grid", "holdout")
    swap_methods: tuple[str, ...] = ()
    attack_methods: tuple[str, ...] = ()
    attack_steps: int = DEFAULT_ATTACK_STEPS
    attack_seeds: int = DEFAULT_ATTACK_SEEDS
    attack_adversaries: tuple[str, ...] = ("action",)
    episodes: int = DEFAULT_EPISODES
    stochastic: bool = True
    eval_seed: int = 0
    select_hparams: bool = False
    train_overrides: dict = field(default_factory=dict)
    method_overrides: dict = field(default_factory=dict)
    suite_options: dict = field(default_factory=dict)
    method_seeds: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("environments", "methods", "seeds", "suites", "swap_methods", "attack_methods",
                     "attack_adversaries"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
                raise UserError(f"study field {name} must be a list, got {value!r}")
            object.__setattr__(self, name, tuple(value))
        object.__setattr__(self, "environments", tuple(parse_environment(e).text for e in self.environments))
        object.__setattr__(self, "methods", tuple(parse_method(m).name for m in self.methods))
        object.__setattr__(self, "swap_methods", tuple(parse_method(m).name for m in self.swap_methods))
        object.__setattr__(self, "attack_methods", tuple(parse_method(m).name for m in self.attack_methods))
        object.__setattr__(self, "train_overrides", dict(self.train_overrides))
        for seed in self.seeds:
            if not _is_seed(seed):
                raise UserError(f"seeds must be integers >= 0, got {seed!r}")
        object.__setattr__(self, "method_seeds", _checked_method_seeds(self.method_seeds, self.methods))
        for what, values in (("environment", self.environments), ("method", self.methods),
                             ("seed", self.seeds), ("suite", self.suites)):
            if not values:
                raise UserError(f"a study needs at least one {what}")
            if len(set(values)) != len(values):
                raise UserError(f"the study lists a {what} twice ({list(values)}); list each once")
        for suite in self.suites:
            if not isinstance(suite, str):
                raise UserError(f"unknown suite {suite!r}; choose among {', '.join(SUITES)}")
            name, uncertainty_set = split_suite_spec(suite)
            if name not in SUITES:
                raise UserError(f"unknown suite {suite!r}; choose among {', '.join(SUITES)} (uncertainty:SET picks "
                                "an uncertainty set)")
            if name == "uncertainty":
                for environment in self.environments:  # the set must exist for every robot of the study
                    load_set(uncertainty_set, parse_environment(environment).robot)
        object.__setattr__(self, "suite_options", _checked_suite_options(self.suite_options, self.suites))
        for method in self.swap_methods:
            if method not in self.methods:
                raise UserError(f"swap method {method!r} is not among the study's methods {list(self.methods)}")
            if parse_method(method).num_adversaries == 0:
                raise UserError(f"swap method {method!r} trains no adversaries; swap matrices need adversaries")
        for method in self.attack_methods:
            if method not in self.methods:
                raise UserError(f"attack method {method!r} is not among the study's methods {list(self.methods)}")
        if (not self.attack_adversaries or len(set(self.attack_adversaries)) != len(self.attack_adversaries)
                or any(kind not in ("action", "force") for kind in self.attack_adversaries)):
            raise UserError(f"study field attack_adversaries lists action and/or force, each once; got "
                            f"{list(self.attack_adversaries)}")
        for name in ("attack_steps", "attack_seeds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UserError(f"study field {name} must be a positive integer, got {value!r}")
        if self.preset not in PRESETS:
            raise UserError(f"unknown preset {self.preset!r}; choose one of {', '.join(PRESETS)}")
        if isinstance(self.total_steps, bool) or not isinstance(self.total_steps, int) or self.total_steps < 1:
            raise UserError(f"total steps must be a positive integer, got {self.total_steps!r}")
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or self.episodes < 1:
            raise UserError(f"episodes per setting must be a positive integer, got {self.episodes!r}")
        if not isinstance(self.stochastic, bool) or not isinstance(self.select_hparams, bool):
            raise UserError("study fields stochastic and select_hparams must be true or false")
        if not isinstance(self.train_overrides, dict) or not isinstance(self.method_overrides, dict):
            raise UserError("study fields train_overrides and method_overrides must be JSON objects")
        overrides = {"train_overrides": flatten_table(self.train_overrides)}
        for method, settings in self.method_overrides.items():
            if parse_method(method).name not in self.methods:
                raise UserError(f"method_overrides names {method!r}, which is not among the study's methods "
                                f"{list(self.methods)}")
            if not isinstance(settings, dict):
                raise UserError(f"method_overrides[{method!r}] must be a JSON object of settings, got {settings!r}")
            overrides[f"method_overrides[{method!r}]"] = flatten_table(settings)
        for where, settings in overrides.items():
            for key in settings:
                if key in STUDY_FIELDS:
                    raise UserError(f"{where} cannot set {key!r}: the study sets robot, method, budget, seed and "
                                    "preset; any other name `rap settings` lists may be set")
            check_settings(settings)  # unknown names and wrong types, named
        object.__setattr__(self, "train_overrides", overrides.pop("train_overrides"))
        object.__setattr__(self, "method_overrides", {parse_method(method).name: settings for method, settings
                                                      in zip(self.method_overrides, overrides.values())})
        plan_runs(self)  # every run's config is built once here, so a bad combination fails before any run

    def seeds_of(self, method: str) -> tuple[int, ...]:
        """The seeds `method` trains: its `method_seeds`, else the study's `seeds`."""
        return tuple(self.method_seeds.get(method, self.seeds))

    def to_dict(self) -> dict:
        """The JSON form stored in study.json (lists, not tuples, so that it compares equal after a reload)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def changed_fields(self, other: dict) -> dict[str, tuple]:
        """{field: (stored value there, this value here)} for each field that differs from the dict `other`,
        in field-name order.

        A field `other` lacks reads as its default: a study file written before the field existed (the
        attack fields, say) still names the same study."""
        mine = self.to_dict()
        theirs = {**{key: value for key, value in _FIELD_DEFAULTS.items() if key not in other}, **other}
        return {key: (theirs.get(key), mine.get(key)) for key in sorted(set(mine) | set(theirs))
                if mine.get(key) != theirs.get(key)}

    def differences(self, other: dict) -> list[str]:
        """`field: stored value there, this value here` for each field that differs from the dict `other`."""
        return [f"{key}: {there!r} there, {here!r} here" for key, (there, here) in self.changed_fields(other).items()]

    @property
    def evaluation_fields(self) -> frozenset[str]:
        """The fields that say only how the trained runs are evaluated: a change of one re-evaluates (and
        recomputes swaps) without retraining. With `select_hparams` the trials' grid evaluation chooses the
        training hyper-parameters, so episodes, stochastic and eval_seed then shape training too."""
        return EVALUATION_FIELDS - (SELECTION_FIELDS if self.select_hparams else frozenset())


# StudySpec fields that change what is evaluated, not what is trained (StudySpec.evaluation_fields)
EVALUATION_FIELDS = frozenset({"suites", "swap_methods", "attack_methods", "attack_steps", "attack_seeds",
                               "attack_adversaries", "episodes", "stochastic", "eval_seed", "suite_options"})
# what --select-hparams trains with (its trials' grid episodes follow suite_options["grid"] where given)
SELECTION_FIELDS = frozenset({"episodes", "stochastic", "eval_seed", "suite_options"})
SUITE_OPTION_KEYS = ("episodes", "points")


def _is_seed(value) -> bool:
    """A training seed: an integer >= 0 (not a bool)."""
    return not isinstance(value, bool) and isinstance(value, int) and value >= 0


def _checked_method_seeds(method_seeds, methods: tuple[str, ...]) -> dict:
    """`StudySpec.method_seeds` checked: study methods, each with a non-empty list of distinct seeds >= 0 (a
    `"0-4"` text is parsed); returned by canonical method name, in `methods` order, seeds as lists."""
    if not isinstance(method_seeds, dict):
        raise UserError(f"study field method_seeds must be a JSON object of method -> seeds, got {method_seeds!r}")
    checked = {}
    for method, seeds in method_seeds.items():
        name = parse_method(method).name
        if name not in methods:
            raise UserError(f"method_seeds names {method!r}, which is not among the study's methods {list(methods)}")
        if isinstance(seeds, str):
            seeds = parse_seeds(seeds)
        if isinstance(seeds, (bytes, dict)) or not hasattr(seeds, "__iter__") or not list(seeds):
            raise UserError(f"method_seeds[{method!r}] must list seeds (e.g. \"0-4\" or [0, 1]), got {seeds!r}")
        seeds = list(seeds)
        if not all(map(_is_seed, seeds)):
            raise UserError(f"method_seeds[{method!r}]: seeds must be integers >= 0, got {seeds!r}")
        if len(set(seeds)) != len(seeds):
            raise UserError(f"method_seeds[{method!r}] names a seed twice ({seeds}); list each seed once")
        checked[name] = seeds
    return {method: checked[method] for method in methods if method in checked}


def _checked_suite_options(options, suites: tuple[str, ...]) -> dict:
    """`StudySpec.suite_options` checked: entries of `suites`, each a JSON object of positive integers
    `episodes` and (uncertainty suites only) `points` >= 2; returned with its entries in `suites` order."""
    if not isinstance(options, dict):
        raise UserError(f"study field suite_options must be a JSON object keyed by suite, got {options!r}")
    checked = {}
    for entry, values in options.items():
        if entry not in suites:
            raise UserError(f"suite_options names {entry!r}, which is not among the study's suites {list(suites)}")
        if not isinstance(values, dict) or not values:
            raise UserError(f"suite_options[{entry!r}] must be a JSON object such as {{\"episodes\": 5}}, got "
                            f"{values!r}")
        for key, value in values.items():
            if key not in SUITE_OPTION_KEYS:
                raise UserError(f"suite_options[{entry!r}] has {key!r}; it takes {' and '.join(SUITE_OPTION_KEYS)}")
            if key == "points" and split_suite_spec(entry)[0] != "uncertainty":
                raise UserError(f"suite_options[{entry!r}]: only uncertainty suites have points per axis")
            lowest = 2 if key == "points" else 1
            if isinstance(value, bool) or not isinstance(value, int) or value < lowest:
                raise UserError(f"suite_options[{entry!r}][{key!r}] must be an integer >= {lowest}, got {value!r}")
        checked[entry] = dict(values)
    return {entry: checked[entry] for entry in suites if entry in checked}

# the JSON form of each field's default, for study files written before a field existed
_FIELD_DEFAULTS = json.loads(json.dumps({
    f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
    for f in dataclasses.fields(StudySpec)
    if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING}))


def _study(name: str, **fields) -> StudySpec:
    return StudySpec(name=name, **fields)


# REFERENCE 5: the paper's main comparison per robot, its adversary-number sweep, and HalfCheetah's DR ranges
_MAIN = dict(methods=(PPO, ADVERSARY, method_name(3), method_name(5), DR), suites=("nominal", "grid", "holdout"),
             swap_methods=(ADVERSARY, method_name(3)), attack_methods=(PPO, ADVERSARY, method_name(3)))
STUDIES: dict[str, dict] = {
    "paper-main": dict(environments=("hopper", "halfcheetah", "ant"), **_MAIN),
    "hopper-main": dict(environments=("hopper",), **_MAIN),
    "adversary-sweep": dict(environments=("hopper",),
                            methods=(ADVERSARY, *(method_name(n) for n in (2, 3, 5, 7, 9, 11))),
                            suites=("grid", "holdout"), attack_methods=(ADVERSARY, method_name(3))),
    "cheetah-dr-ranges": dict(environments=("halfcheetah-bad", "halfcheetah-good"), methods=(PPO, DR),
                              suites=("nominal", "grid", "holdout"), attack_methods=(PPO,)),
}


def _read_study_file(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise UserError(f"study file {path} is not valid JSON ({error.msg} at line {error.lineno})") from error
    if not isinstance(data, dict):
        raise UserError(f"study file {path} must hold a JSON object with the study's fields")
    known = {f.name for f in dataclasses.fields(StudySpec)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise UserError(f"study file {path} has unknown fields {unknown}; known fields: {', '.join(sorted(known))}")
    for required in ("environments", "methods"):
        if required not in data:
            raise UserError(f"study file {path} lacks {required!r}; a study names its environments and methods")
    data.setdefault("name", path.stem)
    if isinstance(data.get("seeds"), str):  # "0-4" reads as on the command line
        data["seeds"] = parse_seeds(data["seeds"])
    return data


def load_study(study: str, *, seeds: str | None = None, total_steps: int | None = None, preset: str | None = None,
               episodes: int | None = None, select_hparams: bool | None = None, suites: str | None = None,
               attack_steps: int | None = None, attack_seeds: int | None = None) -> StudySpec:
    """A predefined study by name, or a study JSON file by path, with the command line's choices on top
    (`suites`: comma-separated, as `--suites nominal,grid`).

    Without --total-steps the study file's budget is used, else the preset's default (DEFAULT_TOTAL_STEPS).
    """
    if study in STUDIES:
        fields = dict(name=study, **STUDIES[study])
    elif study.endswith(".json") or os.path.isfile(study):
        path = Path(study)
        if not path.is_file():
            raise FileNotFoundError(f"no study file at {study}")
        fields = _read_study_file(path)
    else:
        raise UserError(f"unknown study {study!r}; choose one of {', '.join(STUDIES)}, or give a study JSON file")
    if preset is not None:
        fields["preset"] = preset
    fields.setdefault("preset", "fast")
    if fields["preset"] not in PRESETS:
        raise UserError(f"unknown preset {fields['preset']!r}; choose one of {', '.join(PRESETS)}")
    if total_steps is not None:
        fields["total_steps"] = total_steps
    fields.setdefault("total_steps", DEFAULT_TOTAL_STEPS[fields["preset"]])
    if seeds is not None:
        fields["seeds"] = parse_seeds(seeds)
    if episodes is not None:
        fields["episodes"] = episodes
    if select_hparams is not None:
        fields["select_hparams"] = select_hparams
    if suites is not None:
        fields["suites"] = [name.strip() for name in str(suites).split(",") if name.strip()]
    if attack_steps is not None:
        fields["attack_steps"] = attack_steps
    if attack_seeds is not None:
        fields["attack_seeds"] = attack_seeds
    return StudySpec(**fields)


# ----------------------------------------------------------------------------------------------- runs
@dataclass(frozen=True)
class RunSpec:
    """One run of a study: its place, its full config and what to evaluate on it.

    Attributes:
        environment: the environment label (`hopper`, `halfcheetah-good`).
        method: the method name (`rap-3`).
        relative_dir: the run directory inside the study directory (`runs/hopper/rap3/seed0`).
        config: the resolved training config.
        suites: the suites to run on it, each into `eval/<suite>.csv` / `.json`.
        episodes, stochastic, eval_seed: evaluation options (StudySpec).
        attack_steps, attack_seeds: the `attack` suite's budget (StudySpec), where `suites` holds it.
        suite_coverage: (suite entry, episodes or None, points or None) for the suites whose coverage
            StudySpec.suite_options sets; `episodes_for` and `points_for` read it.
    """

    environment: str
    method: str
    relative_dir: str
    config: TrainConfig
    suites: tuple[str, ...]
    episodes: int
    stochastic: bool
    eval_seed: int
    attack_steps: int = DEFAULT_ATTACK_STEPS
    attack_seeds: int = DEFAULT_ATTACK_SEEDS
    suite_coverage: tuple[tuple[str, int | None, int | None], ...] = ()

    @property
    def label(self) -> str:
        return self.relative_dir

    def episodes_for(self, suite: str) -> int:
        """Episodes per setting of a suite entry: its `suite_options` episodes, else the study's."""
        return next((episodes for entry, episodes, _ in self.suite_coverage if entry == suite and episodes),
                    self.episodes)

    def points_for(self, suite: str) -> int | None:
        """An uncertainty suite entry's points per axis from `suite_options`; None: the set's own."""
        return next((points for entry, _, points in self.suite_coverage if entry == suite), None)


def _suite_coverage(study: StudySpec) -> tuple[tuple[str, int | None, int | None], ...]:
    return tuple((entry, values.get("episodes"), values.get("points")) for entry, values in study.suite_options.items())


def _config(study: StudySpec, environment: Environment, method: Method, seed: int) -> TrainConfig:
    settings = {**study.train_overrides, **study.method_overrides.get(method.name, {})}
    return make_config(environment.robot, num_adversaries=method.num_adversaries, total_steps=study.total_steps,
                       seed=seed, preset=study.preset, domain_randomization=method.domain_randomization,
                       friction_range=environment.friction_range, settings=settings, **method.schedule)


def with_hparams(config: TrainConfig, gae_lambda: float, learning_rate: float) -> TrainConfig:
    """The config with (GAE lambda, learning rate) set for the agent and the adversaries alike (REFERENCE 2: one
    pair per configuration)."""
    agent = dataclasses.replace(config.agent, gae_lambda=gae_lambda, learning_rate=learning_rate)
    adversary = dataclasses.replace(config.adversary, gae_lambda=gae_lambda, learning_rate=learning_rate)
    return dataclasses.replace(config, agent=agent, adversary=adversary)


def _suites_for(study: StudySpec, method: Method) -> tuple[str, ...]:
    # the adversaries suite plays a run's own adversaries: runs without any have nothing for it to play
    suites = tuple(s for s in study.suites if s != "adversaries" or method.num_adversaries > 0)
    if method.name not in study.attack_methods:
        return suites
    attacks = tuple("attack" if kind == "action" else f"attack:{kind}" for kind in study.attack_adversaries)
    return suites + tuple(a for a in attacks if a not in suites)


def plan_runs(study: StudySpec, hparams: dict[tuple[str, str], tuple[float, float]] | None = None) -> list[RunSpec]:
    """Every main run, environment-major then method then seed: `runs/<environment>/<method>/seed<k>`.

    `hparams` maps (environment, method) to the selected (GAE lambda, learning rate); without an entry the
    preset's values stay (the paper preset's are the paper's own selection, PAPER_LAMBDA_LR).
    """
    runs = []
    for environment in map(parse_environment, study.environments):
        for method in map(parse_method, study.methods):
            for seed in study.seeds_of(method.name):
                config = _config(study, environment, method, seed)
                chosen = (hparams or {}).get((environment.label, method.name))
                if chosen is not None:
                    config = with_hparams(config, *chosen)
                runs.append(RunSpec(environment.label, method.name,
                                    f"runs/{environment.label}/{method.dir_name}/seed{seed}", config,
                                    _suites_for(study, method), study.episodes, study.stochastic, study.eval_seed,
                                    study.attack_steps, study.attack_seeds, _suite_coverage(study)))
    return runs


def trial_name(gae_lambda: float, learning_rate: float) -> str:
    """The directory of one hyper-parameter trial: `lambda0.9_lr0.0005`."""
    return f"lambda{gae_lambda:g}_lr{learning_rate:g}"


def plan_hparam_trials(study: StudySpec) -> list[RunSpec]:
    """The selection runs: every (lambda, lr) of the robot's REFERENCE 2 grid, on seed 0, evaluated on the
    validation grid only: `hparams/<environment>/<method>/lambda<l>_lr<r>/seed0`."""
    trials = []
    for environment in map(parse_environment, study.environments):
        if environment.robot not in HPARAM_GRIDS:
            raise UserError(f"the paper gives no hyper-parameter search grid for {environment.robot} (REFERENCE 2: "
                            f"{', '.join(HPARAM_GRIDS)}); leave it out of --select-hparams")
        lambdas, learning_rates = HPARAM_GRIDS[environment.robot]
        for method in map(parse_method, study.methods):
            base = _config(study, environment, method, HPARAM_TRIAL_SEED)
            for gae_lambda in lambdas:
                for learning_rate in learning_rates:
                    trials.append(RunSpec(
                        environment.label, method.name,
                        f"hparams/{environment.label}/{method.dir_name}/{trial_name(gae_lambda, learning_rate)}/"
                        f"seed{HPARAM_TRIAL_SEED}",
                        with_hparams(base, gae_lambda, learning_rate), ("grid",), study.episodes, study.stochastic,
                        study.eval_seed, suite_coverage=_suite_coverage(study)))
    return trials
