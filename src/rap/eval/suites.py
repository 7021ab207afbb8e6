"""Evaluation suites: each a list of cases (a dynamics setting, optionally an adversary acting throughout) run
for a number of episodes per case (issue 4).

Built in:

- `nominal`: the unchanged robot;
- `grid`: the 11 x 11 torso-mass scale x all-geom friction scale validation grid (REFERENCE 3), mass-major;
- `holdout`: tests A-H by geom index (REFERENCE 3);
- `posture`: the nominal robot's episodes again (the same episodes as `nominal`'s: rap.eval.runner), each
  also recording the share of its steps with the torso upright. It tells a gait apart that a return cannot:
  HalfCheetah's seeds that score about 1,800 run on their backs (docs/USAGE.md, "Posture");
- `adversaries`: the run's own trained adversaries, each in turn, on the nominal robot. The released code never
  applied them at evaluation (REFERENCE 1 / issue 4); here they act through `RobotBatch.step`'s adversary
  action, clipped to eps, or as forces on their bodies for force adversaries (`rap.envs.adversaries`).

A new suite is a `Suite` value handed to `register_suite`; its `build_cases(target, options)` returns the cases,
with any adversary it brings (a fresh one it trained, say) as an `ActionSource` inside them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from rap.envs.dynamics import DynamicsSetting, holdout_settings, validation_grid
from rap.envs.robots import RobotSpec
from rap.eval.figures import grid_heatmap
from rap.eval.noise_spec import NoiseSpec
from rap.eval.policy import ActionSource
from rap.eval.targets import EvalTarget
from rap.util.errors import UserError
from rap.util.names import DEFAULT_ATTACK_SEEDS, DEFAULT_ATTACK_STEPS, UPRIGHT_MAJORITY, UPRIGHT_SHARE
from rap.util.text import action_mode, counted

__all__ = ["SUITES", "Suite", "SuiteCase", "SuiteOptions", "friction_range_of", "get_suite", "register_suite",
           "split_suite_spec", "suites_for"]

DEFAULT_EPISODES = 20  # REFERENCE 3 and 5: 20 rollouts per grid cell, per holdout test, per model


@dataclass(frozen=True)
class SuiteCase:
    """One group of episodes: all run on `setting`, with `adversary` (None: no adversary) acting every step.

    `adversary_label` names the adversary in tables ("" without one; the run's adversary index for the
    `adversaries` suite). `noise` (the `noise` suite's) perturbs what the agent observes or commands.
    """

    setting: DynamicsSetting
    adversary: ActionSource | None = None
    adversary_label: str = ""
    noise: NoiseSpec | None = None  # observation or action noise throughout (the noise suite's cases)


def friction_range_of(robot: RobotSpec, range_name: str | None) -> tuple[float, float]:
    """The friction range `range_name` names for `robot` (None: its default), or a UserError that says which names
    it has, as every command words it (`RobotSpec.friction_range_refusal`). Checked before any episode runs
    (`plan_suite`), since the nominal suite itself uses no range but its results record it (`eval/<suite>.json`)."""
    return robot.named_friction_range(range_name, option="--friction-range")


@dataclass(frozen=True)
class SuiteOptions:
    """Choices shared by every suite.

    Attributes:
        episodes: episodes per case; None for the suite's default.
        friction_range: a named friction range ("good"/"bad" for HalfCheetah); None for the robot's default.
        stochastic: sample a ~ N(mean, exp(log_std)) each step, as the paper's rollouts did (REFERENCE 5; the
            default of `rap eval` and of studies alike); False: the deterministic action (`--deterministic`).
        seed: seeds the episodes' initial states (reset noise) and, with `stochastic`, the action noise.
        attack_steps: env steps each fresh adversary of the `attack` suite trains for (one default for
            `rap eval` and studies, rap.util.names.DEFAULT_ATTACK_STEPS).
        attack_seeds: how many fresh adversaries (training seeds) the `attack` suite trains.
        attack_adversary: their kind: "action" (the paper's, eps) or "force" (RARL's, rap.envs.adversaries;
            results in `eval/attack_force.*`).
        physics_threads: MuJoCo threads of any training a suite does (the attack's); None for the preset's.
        uncertainty_set: the `uncertainty` suite's set: a built-in name of the robot or a TOML file (None:
            the default set, rap.envs.uncertainty.DEFAULT_SET).
        points: the uncertainty set's points per axis instead of its own (None: the set's).
        sample: evaluate that many seeded random points of the set instead of its grid.
        threshold: the uncertainty suite reports the fraction of points whose mean return is at least this.
        noise_scales: the `noise` suite's scales (None: rap.eval.noise.DEFAULT_NOISE_SCALES).
        noise_start, noise_every: its schedule: noise from episode step `noise_start`, every `noise_every`-th.
        progress: show progress bars (the attack's training); not a property of the result, never written.
    """

    episodes: int | None = None
    friction_range: str | None = None
    stochastic: bool = True
    seed: int = 0
    attack_steps: int = DEFAULT_ATTACK_STEPS
    attack_seeds: int = DEFAULT_ATTACK_SEEDS
    attack_adversary: str = "action"
    physics_threads: int | None = None
    uncertainty_set: str | None = None
    points: int | None = None
    sample: int | None = None
    threshold: float | None = None
    noise_scales: tuple[float, ...] | None = None
    noise_start: int = 0
    noise_every: int = 1
    progress: bool = True

    @property
    def action_mode(self) -> str:
        """How actions were chosen, as every summary line says it."""
        return action_mode(self.stochastic)

    @property
    def figure_note(self) -> str:
        """What a figure's title says about how it was measured: `20 episodes per setting, sampled actions`."""
        return f"{counted(self.episodes, 'episode')} per setting, {self.action_mode}"


@dataclass(frozen=True)
class Suite:
    """A named, registered suite.

    Attributes:
        name: the `--suite` value and the stem of its result files (`eval/<name>.csv`).
        description: one line for help texts.
        build_cases: (target, options) -> the cases `[num_cases]`; raises ValueError when the target cannot
            take this suite.
        default_episodes: episodes per case when `options.episodes` is None.
        in_all: whether `--suite all` runs it.
        needs_adversaries: `--suite all` leaves it out for a target without adversaries.
        draw: optional (result) -> matplotlib Figure (or None: no figure for this result), saved as
            `eval/<name>.png`.
        summarize: optional (result) -> dict of further entries for `eval/<name>.json`.
        file_stem: optional (robot, options) -> the result files' stem instead of `name` (one per set, say).
        records_upright: its episodes also record how long the torso stayed upright (`upright_share`, the
            posture suite's).
    """

    name: str
    description: str
    build_cases: Callable[[EvalTarget, SuiteOptions], list[SuiteCase]]
    default_episodes: int = DEFAULT_EPISODES
    in_all: bool = True
    needs_adversaries: bool = False
    draw: Callable | None = None
    summarize: Callable | None = None
    file_stem: Callable | None = None
    records_upright: bool = False


SUITES: dict[str, Suite] = {}


def register_suite(suite: Suite) -> Suite:
    """Add a suite to the registry (`rap eval --suite NAME` then finds it); names are unique."""
    if suite.name in SUITES or suite.name == "all":
        raise UserError(f"a suite called {suite.name!r} is already registered; give the new one another name")
    SUITES[suite.name] = suite
    return suite


def split_suite_spec(text: str) -> tuple[str, str | None]:
    """A study's suite entry: `grid` -> ("grid", None); `uncertainty:m2td3-2d` -> ("uncertainty", "m2td3-2d"),
    the uncertainty suite with a set (a built-in name or a TOML file); `attack:force` -> ("attack", "force"),
    the attack with fresh force adversaries. Only those two suites take an argument."""
    name, sep, argument = str(text).partition(":")
    if sep and name not in ("uncertainty", "attack"):
        raise UserError(f"suite {text!r}: only uncertainty (uncertainty:SET) and attack (attack:force) take an "
                        "argument")
    if sep and not argument:
        raise UserError(f"suite {text!r} names nothing after ':'; write uncertainty:SET (e.g. uncertainty:m2td3-2d) "
                        "or attack:force")
    if name == "attack" and sep and argument not in ("action", "force"):
        raise UserError(f"suite {text!r}: the attack's adversaries are action or force (attack:force)")
    return name, (argument or None)


def get_suite(name: str) -> Suite:
    if name not in SUITES:
        raise UserError(f"unknown suite {name!r}; choose one of {', '.join([*SUITES, 'all'])}")
    return SUITES[name]


def suites_for(name: str, target: EvalTarget) -> list[Suite]:
    """The suites `--suite name` runs: that one, or for "all" every suite in `all` that the target can take."""
    if name == "all":
        return [s for s in SUITES.values() if s.in_all and (target.adversaries or not s.needs_adversaries)]
    return [get_suite(name)]


def _nominal_cases(target: EvalTarget, options: SuiteOptions) -> list[SuiteCase]:
    return [SuiteCase(DynamicsSetting())]


def _grid_cases(target: EvalTarget, options: SuiteOptions) -> list[SuiteCase]:
    return [SuiteCase(setting) for setting in validation_grid(target.robot, options.friction_range)]


def _holdout_cases(target: EvalTarget, options: SuiteOptions) -> list[SuiteCase]:
    return [SuiteCase(setting) for setting in holdout_settings(target.robot, options.friction_range)]


def _adversary_cases(target: EvalTarget, options: SuiteOptions) -> list[SuiteCase]:
    if not target.adversaries:
        raise UserError(f"{target.label} has no adversaries (policy.json lists none); the adversaries suite "
                        "needs a run trained with adversaries")
    return [SuiteCase(DynamicsSetting(), adversary, str(k)) for k, adversary in enumerate(target.adversaries)]


register_suite(Suite("nominal", "the unchanged robot", _nominal_cases))
register_suite(Suite("grid", "11 x 11 torso-mass x friction validation grid (REFERENCE 3)", _grid_cases,
                     draw=grid_heatmap))
register_suite(Suite("holdout", "holdout tests A-H, by geom index (REFERENCE 3)", _holdout_cases))
def _posture_summary(result) -> dict:
    """`eval/posture.json`'s further entries: the mean upright share and how many episodes ran upright (more
    than half their steps with the torso up)."""
    shares = result.episodes[UPRIGHT_SHARE]
    return {"upright_share_mean": float(shares.mean()), "upright_episodes": int((shares > UPRIGHT_MAJORITY).sum())}


register_suite(Suite("posture", "the nominal robot, recording how long the torso stays upright", _nominal_cases,
                     in_all=False, summarize=_posture_summary, records_upright=True))
register_suite(Suite("adversaries", "the run's own adversaries, each in turn, on the nominal robot",
                     _adversary_cases, needs_adversaries=True))
