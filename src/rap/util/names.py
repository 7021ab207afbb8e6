"""The one home of the names that files and tables share across layers: method names, file-format versions and
the result columns that one layer writes and another reads.

Pure Python (no numpy, JAX, MuJoCo or Gymnasium), so that every layer may import it. Changing a value here
changes what rap writes and what it accepts: committed results (`results/`) were written with these values.

Methods, as studies, tables and reports name them:

    >>> method_name(0), method_name(1), method_name(3), method_name(0, domain_randomization=True)
    ('ppo', 'adversary', 'rap-3', 'dr')
    >>> parse_method_name("rap-5"), method_dir_name("rap-5")
    ((5, False), 'rap5')
    >>> sorted(["rap-3", "dr", "adversary", "ppo", "rap-11"], key=method_sort_key)
    ['ppo', 'dr', 'adversary', 'rap-3', 'rap-11']

A population schedule other than the paper's uniform draw is part of the name (`--sampling worst-k`):

    >>> method_name(5, worst_k=2), split_schedule("rap-5-worst-2"), method_dir_name("rap-5-worst-2")
    ('rap-5-worst-2', ('rap-5', 2), 'rap5worst2')

Force adversaries (`--adversary force`, RARL) have their own names: one is `rarl`, a population `rap-force-N`:

    >>> method_name(1, adversary_kind="force"), method_name(3, adversary_kind="force", worst_k=2)
    ('rarl', 'rap-force-3-worst-2')
    >>> split_adversary_kind("rap-force-3"), split_adversary_kind("rarl"), method_dir_name("rap-force-3")
    (('rap-3', 'force'), ('adversary', 'force'), 'rapforce3')

A share of episodes without an adversary (`nominal_share`, ours: docs/REFERENCE.md section 13) is a suffix, in
percent of the episodes:

    >>> method_name(3, nominal_percent=20), method_dir_name("rap-3-nominal-20")
    ('rap-3-nominal-20', 'rap3nominal20')
    >>> split_nominal("rap-3-worst-2-nominal-20")
    ('rap-3-worst-2', 20)

A run's `config.json` and `policy.json` carry the family instead (`rap` without the population size):

    >>> method_family(3), method_family(0, domain_randomization=True)
    ('rap', 'dr')
"""

from __future__ import annotations

import re

from rap.util.errors import UserError

__all__ = [
    "ADVERSARY",
    "CHECKPOINT_FORMAT",
    "DEFAULT_ATTACK_SEEDS",
    "DEFAULT_ATTACK_STEPS",
    "DR",
    "ENV_STEPS",
    "EPISODE_RETURN_MEAN",
    "METHOD_FORMS",
    "POLICY_FORMAT",
    "PPO",
    "PUBLISHED_FORMAT",
    "RAP",
    "RAP_FORCE",
    "RARL",
    "RESULT_COLUMNS",
    "UPRIGHT_MAJORITY",
    "UPRIGHT_SHARE",
    "STUDY_FORMAT",
    "SUITE_NAMES",
    "TIMING_COLUMNS",
    "VALIDATION_RETURN",
    "method_dir_name",
    "method_family",
    "method_name",
    "method_sort_key",
    "parse_method_name",
    "split_adversary_kind",
    "split_dr_range",
    "split_nominal",
    "split_schedule",
]

# ------------------------------------------------------------------------------------------------ methods
PPO = "ppo"  # no adversary
ADVERSARY = "adversary"  # one adversary
RAP = "rap"  # a population of n >= 2 adversaries: the family; a study's method is `rap-<n>`
DR = "dr"  # domain randomization (no adversary)
RARL = "rarl"  # one force adversary (RARL, Pinto et al. 2017)
RAP_FORCE = "rap-force"  # a population of force adversaries: `rap-force-<n>`
METHOD_FORMS = (f"{PPO}, {ADVERSARY}, {RAP}-N (N >= 2 adversaries), {RAP}-N-worst-K (worst-k sampling, "
                f"1 <= K <= N), {RARL} (one force adversary), {RAP_FORCE}-N (N >= 2 force adversaries), {DR} "
                f"or {DR}-RANGE (DR over a named friction range, e.g. {DR}-good); a method with adversaries may end "
                f"in -nominal-P (P% of the episodes without an adversary, 1 <= P <= 99, e.g. {RAP}-3-nominal-20)")
_RAP_NAME = re.compile(rf"{RAP}-(\d+)")
_RAP_FORCE_NAME = re.compile(rf"{RAP_FORCE}-(\d+)")
_WORST = re.compile(r"(.+)-worst-(\d+)")
_DR_RANGE = re.compile(rf"{DR}-([a-z]+)")
_NOMINAL = re.compile(r"(.+)-nominal-(\d+)")


def method_family(num_adversaries: int, domain_randomization: bool = False) -> str:
    """`ppo`, `adversary`, `rap` or `dr`: what a run's config.json and policy.json call its method."""
    if domain_randomization:
        return DR
    return {0: PPO, 1: ADVERSARY}.get(int(num_adversaries), RAP)


def method_name(num_adversaries: int, domain_randomization: bool = False, worst_k: int | None = None,
                dr_range: str | None = None, adversary_kind: str = "action", nominal_percent: int | None = None) -> str:
    """`ppo`, `adversary`, `rap-N`, `rap-N-worst-K`, `rarl`, `rap-force-N`, `dr` or `dr-RANGE`: the method as
    studies, tables and reports name it (`dr_range`: DR over that named friction range rather than the
    environment's; `adversary_kind` "force": RARL's force adversaries; `nominal_percent`: that share of the
    episodes without an adversary, a `-nominal-P` suffix)."""
    family = method_family(num_adversaries, domain_randomization)
    name = f"{RAP}-{int(num_adversaries)}" if family == RAP else family
    if adversary_kind == "force" and family in (ADVERSARY, RAP):
        name = RARL if family == ADVERSARY else f"{RAP_FORCE}-{int(num_adversaries)}"
    if family == DR and dr_range is not None:
        name = f"{DR}-{dr_range}"
    name = name if worst_k is None else f"{name}-worst-{int(worst_k)}"
    return name if not nominal_percent else f"{name}-nominal-{int(nominal_percent)}"


def split_nominal(text: str) -> tuple[str, int | None]:
    """(the method without its share of episodes without an adversary, P) of `...-nominal-P`; (text, None)
    otherwise."""
    match = _NOMINAL.fullmatch(str(text))
    return (match.group(1), int(match.group(2))) if match else (str(text), None)


def split_dr_range(text: str) -> tuple[str, str | None]:
    """(`dr`, RANGE) of `dr-RANGE`; (text, None) otherwise."""
    match = _DR_RANGE.fullmatch(str(text))
    return (DR, match.group(1)) if match else (str(text), None)


def split_adversary_kind(text: str) -> tuple[str, str]:
    """(the action-adversary name with the same population, "force") of `rarl` and `rap-force-N...`;
    (text, "action") otherwise."""
    text = str(text)
    if text == RARL or text.startswith(RARL + "-"):
        return ADVERSARY + text[len(RARL):], "force"
    if text.startswith(RAP_FORCE + "-"):
        return RAP + text[len(RAP_FORCE):], "force"
    return text, "action"


def split_schedule(text: str) -> tuple[str, int | None]:
    """(the method without its schedule, K) of `rap-N-worst-K`; (text, None) for the paper's uniform draw."""
    match = _WORST.fullmatch(str(text))
    return (match.group(1), int(match.group(2))) if match else (str(text), None)


def parse_method_name(text: str) -> tuple[int, bool]:
    """(number of adversaries, domain randomization) of a method name; UserError naming the forms otherwise."""
    fixed = {PPO: (0, False), ADVERSARY: (1, False), DR: (0, True)}
    if text in fixed:
        return fixed[text]
    match = _RAP_NAME.fullmatch(str(text))
    if match is None:
        raise UserError(f"unknown method {text!r}; choose {METHOD_FORMS}")
    count = int(match.group(1))
    if count < 2:
        raise UserError(f"method {text!r}: {RAP}-N needs N >= 2 (one adversary is the method `{ADVERSARY}`, "
                         f"none is `{PPO}`)")
    return count, False


def method_dir_name(name: str) -> str:
    """The run-directory component of a method name: `ppo`, `adversary`, `rap3`, `dr`."""
    return name.replace("-", "")


def method_sort_key(name: str) -> tuple[int, int, int, str]:
    """The paper's column order: PPO, DR (over the environment's range, then over named ranges by name), then by
    number of adversaries (a worst-k schedule after the uniform one), then force adversaries the same way;
    unknown names last; a share of episodes without an adversary after the same method without it."""
    plain, nominal_percent = split_nominal(name)
    if nominal_percent is not None:
        family, count, schedule, rest = method_sort_key(plain)
        return family, count, schedule + nominal_percent / 1000, rest
    kind_base, kind = split_adversary_kind(name)
    if kind == "force":
        family, count, schedule, _ = method_sort_key(kind_base)
        return (3, count, schedule, "") if family == 2 else (4, 0, 0, str(name))
    base, worst_k = split_schedule(name)
    schedule = 0 if worst_k is None else worst_k
    base, dr_range = split_dr_range(base)
    if base == PPO:
        return (0, 0, schedule, "")
    if base == DR:
        return (1, 0 if dr_range is None else 1, schedule, dr_range or "")
    if base == ADVERSARY:
        return (2, 1, schedule, "")
    match = _RAP_NAME.fullmatch(base)
    return (2, int(match.group(1)), schedule, "") if match else (4, 0, 0, str(name))


# ------------------------------------------------------------------------------------------- file formats
POLICY_FORMAT = "rap-policy/1"  # policy.json (docs/RUN_DIR.md)
CHECKPOINT_FORMAT = "rap-checkpoint/2"  # checkpoint.npz's meta; /1 was a torch.save pickle (before the JAX core)
STUDY_FORMAT = "rap-study/1"  # study.json (docs/STUDY_DIR.md)
PUBLISHED_FORMAT = "rap-published/1"  # rap/report/published.json, the paper's numbers

# ------------------------------------------------------------------------------------------------ suites
# the evaluation suites `rap eval --suite` and study files name (rap.eval.suites registers them; "all" runs
# every suite marked in_all); here so that the CLI can list them without importing the evaluation layer
SUITE_NAMES = ("nominal", "grid", "holdout", "posture", "adversaries", "attack", "uncertainty", "noise")
# the attack suite's budget, the one default of `rap eval --suite attack`, `SuiteOptions` and a study's
# attack_steps / attack_seeds: 300k steps of a fresh adversary halve some 1M-step agents' returns (issue 10)
DEFAULT_ATTACK_STEPS = 300_000
DEFAULT_ATTACK_SEEDS = 3

# ---------------------------------------------------------------------------------------------- columns
# eval/<suite>.csv, one row per episode (issue 4): `adversary` is "" for none, `friction_scale` empty where
# geoms differ (holdouts); the report reads these files
RESULT_COLUMNS = ["suite", "setting", "mass_scale", "friction_scale", "adversary", "episode", "return", "length"]
# the posture suite's further column: the share of an episode's steps with the torso upright (RobotBatch.torso_up)
UPRIGHT_SHARE = "upright_share"
# an episode runs upright, and a seed does on average over its episodes, above this share (docs/USAGE.md "Posture")
UPRIGHT_MAJORITY = 0.5
# metrics.csv columns that studies and reports read (training writes one row per iteration)
ENV_STEPS = "env_steps"
EPISODE_RETURN_MEAN = "episode_return_mean"
AGENT_STD = "agent_std"  # metrics.csv: the agent policy's std, mean over action dimensions (rap.train.loop)
# metrics.csv, at each validation: the agent's mean return on the validation sub-grid (rap.train.validation)
VALIDATION_RETURN = "validation_return"
# metrics.csv of a run with adversaries (rap.train.loop): the agent's mean return over the iteration's ended
# episodes without an adversary (runs with nominal_share > 0), and against member k, with member k's action std
NOMINAL_RETURN = "nominal_return"
MEMBER_RETURN = "adversary_{member}_return"
MEMBER_STD = "adversary_{member}_std"
ADVERSARY_STD = "adversary_std"  # the adversaries' action std over the samples they acted on in the iteration
# metrics.csv's columns that measure time: the only ones in which two runs of one seed on one machine differ
TIMING_COLUMNS = frozenset({"wall_seconds", "steps_per_second", "rollout_seconds", "physics_seconds", "update_seconds",
                            "validation_seconds"})
