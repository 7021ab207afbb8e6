"""Batched evaluation: every (case, episode) of a suite is one env of ONE `RobotBatch` (issue 4).

Each env runs exactly one episode; once it ends the env leaves the step's `active` mask, so no physics is spent
on it. Each step makes one onnxruntime call for the agent over the active rows and one per adversary over the
active rows of the envs it acts in (each env keeps one adversary for its episode, REFERENCE 1).

Episode e of every case starts from the same initial state, drawn with the robot's reset noise from the seed:
cases are compared on common initial states, and episodes within a case differ by their reset noise. With
sampled actions (the default) episode e of every case also meets the same action noise: at each step one
standard normal row per episode index is drawn for the agent (and one for the adversaries, from a stream of
their own), whichever envs are still running. An episode is therefore the same measurement in any suite or
batch it runs in: the attack suite's case without an adversary repeats the nominal suite's episodes exactly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from rap.envs.adversaries import ForceAdversary
from rap.envs.robots import RobotSpec
from rap.eval.policy import ActionSource, require_sampling
from rap.eval.suites import Suite, SuiteCase, SuiteOptions, friction_range_of, get_suite
from rap.eval.targets import EvalTarget
from rap.sim.episodes import action_noise_streams, episode_seeds, initial_states
from rap.sim.generic import make_batch
from rap.util.errors import UserError
from rap.util.names import RESULT_COLUMNS, UPRIGHT_SHARE
from rap.util.progress import progress_bar

__all__ = ["RESULT_COLUMNS", "SuitePlan", "SuiteResult", "episode_columns", "evaluate_cases", "plan_suite",
           "run_plan", "run_suite"]

# one row per episode: RESULT_COLUMNS (rap.util.names), the columns of eval/<suite>.csv that the report reads


def check_episodes(episodes: int) -> int:
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise UserError(f"episodes per setting must be a positive integer, got {episodes!r} (--episodes N, N >= 1)")
    return int(episodes)


def check_sampling(target: EvalTarget, cases: list[SuiteCase]) -> None:
    """ValueError unless the agent and every case's adversary can sample (`--stochastic`)."""
    require_sampling(target.agent)
    for case in cases:
        if case.adversary is not None:
            require_sampling(case.adversary)


def batch_force_adversary(cases: list[SuiteCase]) -> ForceAdversary | None:
    """What the cases' adversaries push, when they are force adversaries; one batch takes one kind (and one force
    adversary's bodies and bound), so a UserError says when the cases mix them."""
    kinds = {getattr(case.adversary, "force_adversary", None) for case in cases if case.adversary is not None}
    if len(kinds) > 1:
        raise UserError("these cases mix adversary kinds (action adversaries, or force adversaries on different "
                        "bodies or bounds); evaluate each kind in its own suite or swap")
    return next(iter(kinds)) if kinds else None


def evaluate_cases(target: EvalTarget, cases: list[SuiteCase], episodes_per_case: int, *, stochastic: bool = True,
                   seed: int = 0, num_threads: int | None = None, progress: bool = True,
                   desc: str = "eval", record_upright: bool = False) -> pd.DataFrame:
    """Run `episodes_per_case` episodes of every case, all together in one batch of C * E envs.

    `stochastic`: sample every action (agent and adversaries) from its policy's distribution, as the paper's
    rollouts did (REFERENCE 5), with the per-episode noise of the module docstring; False: the mean actions.
    Returns a DataFrame of C * E rows, case-major: `case` (index into `cases`), `episode` (0..E-1), `return`,
    `length`, and with `record_upright` `upright_share`: the share of the episode's steps after which the torso
    pointed up (`RobotBatch.torso_up` > 0; the posture suite's measure, docs/USAGE.md "Posture").
    """
    episodes_per_case = check_episodes(episodes_per_case)
    if not cases:
        raise UserError("a suite needs at least one case to evaluate")
    if stochastic:
        check_sampling(target, cases)
    num_envs = len(cases) * episodes_per_case
    case_of_env = np.repeat(np.arange(len(cases)), episodes_per_case)  # [N]
    episode_of_env = np.tile(np.arange(episodes_per_case), len(cases))  # [N]
    initial_seed, action_seed, noise_seed = episode_seeds(seed)

    sim = make_batch(target.robot, num_envs, dynamics=[cases[c].setting for c in case_of_env],
                     adversary_strength=target.adversary_strength,
                     clamp_perturbed_action=target.clamp_perturbed_action,
                     observe_previous_action=target.observe_previous_action, num_threads=num_threads,
                     seed=initial_seed, autoreset=False, force_adversary=batch_force_adversary(cases))
    sim.reset()
    qpos, qvel = initial_states(target.robot, episodes_per_case, initial_seed)
    sim.set_state(qpos[episode_of_env], qvel[episode_of_env])
    obs = sim.observe()

    # one group of envs per adversary object, so that each adversary is one call per step
    groups: dict[int, tuple[ActionSource, list[int]]] = {}
    for env, case_index in enumerate(case_of_env):
        adversary = cases[case_index].adversary
        if adversary is not None:
            groups.setdefault(id(adversary), (adversary, []))[1].append(env)
    adversary_groups = [(adversary, np.array(envs)) for adversary, envs in groups.values()]
    agent_noise, adversary_noise = action_noise_streams(action_seed)
    # the noise suite's cases: the envs of each noise spec (rap.eval.noise), drawn from their own stream
    noisy: dict[object, list[int]] = {}
    for env, case_index in enumerate(case_of_env):
        if cases[case_index].noise is not None:
            noisy.setdefault(cases[case_index].noise, []).append(env)
    noise_groups = [(spec, np.array(envs)) for spec, envs in noisy.items()]
    noise_rng = np.random.default_rng(noise_seed)
    gym_obs_dim = sim.gym_obs_dim

    returns = np.zeros(num_envs)
    lengths = np.zeros(num_envs, dtype=np.int64)
    active = np.ones(num_envs, dtype=bool)
    upright_steps = np.zeros(num_envs, dtype=np.int64)
    agent_action = np.zeros((num_envs, sim.action_dim))
    adversary_action = np.zeros((num_envs, sim.adversary_dim)) if adversary_groups else None
    try:
        with progress_bar(total=num_envs * sim.max_episode_steps, unit="step", unit_scale=True, desc=desc,
                          disable=not progress) as bar:
            step = 0
            while active.any():
                rows = np.flatnonzero(active)
                seen = obs
                acting_noise = [(spec, envs[active[envs]]) for spec, envs in noise_groups if spec.applies(step)]
                for spec, envs in acting_noise:
                    if spec.target == "observation" and len(envs):
                        seen = obs.copy() if seen is obs else seen
                        seen[envs, :gym_obs_dim] += spec.draw(noise_rng, (len(envs), gym_obs_dim))
                # this step's noise rows, one per episode index, drawn whichever envs still run
                agent_rows = agent_noise.standard_normal((episodes_per_case, sim.action_dim)) if stochastic else None
                adversary_rows = (adversary_noise.standard_normal((episodes_per_case, sim.adversary_dim))
                                  if stochastic and adversary_groups else None)
                agent_action[rows] = target.agent.act(
                    seen[rows], None if agent_rows is None else agent_rows[episode_of_env[rows]])
                for spec, envs in acting_noise:
                    if spec.target == "action" and len(envs):
                        agent_action[envs] += spec.draw(noise_rng, (len(envs), sim.action_dim))
                for adversary, envs in adversary_groups:
                    acting = envs[active[envs]]
                    if len(acting):
                        adversary_action[acting] = adversary.act(
                            obs[acting], None if adversary_rows is None else adversary_rows[episode_of_env[acting]])
                result = sim.step(agent_action, adversary_action, active=active)
                if record_upright:
                    upright_steps[rows] += sim.torso_up()[rows] > 0
                done = result.done
                returns[done] = result.episode_return[done]
                lengths[done] = result.episode_length[done]
                active &= ~done
                obs = result.obs
                step += 1
                # the total is every env's time limit; an episode that ends early counts the steps it did not
                # need as done, so the total never changes and the bar reaches it with the last episode's end
                bar.update(len(rows) + int(np.maximum(sim.max_episode_steps - lengths[done], 0).sum()))
    finally:
        sim.close()
    table = pd.DataFrame({"case": case_of_env, "episode": episode_of_env, "return": returns, "length": lengths})
    if record_upright:
        table[UPRIGHT_SHARE] = upright_steps / lengths
    return table


def episode_columns(suite: Suite) -> list[str]:
    """The columns of a suite's `eval/<suite>.csv`: RESULT_COLUMNS, then the posture suite's `upright_share`."""
    return [*RESULT_COLUMNS, UPRIGHT_SHARE] if suite.records_upright else list(RESULT_COLUMNS)


@dataclass(frozen=True)
class SuitePlan:
    """A suite resolved for one target: the cases `[C]` and `options.episodes` (never None) per case."""

    suite: Suite
    target: EvalTarget
    options: SuiteOptions
    cases: list[SuiteCase]
    # how long building the cases took: the attack suite trains its attackers here (a study's cost, not a result)
    planning_seconds: float = 0.0


def plan_suite(target: EvalTarget, suite: str | Suite, options: SuiteOptions = SuiteOptions()) -> SuitePlan:
    """Build and check a suite's cases without running anything (bad input fails here, before any file)."""
    started = time.perf_counter()
    suite = get_suite(suite) if isinstance(suite, str) else suite
    episodes = suite.default_episodes if options.episodes is None else check_episodes(options.episodes)
    options = replace(options, episodes=episodes)
    friction_range_of(target.robot, options.friction_range)  # a range the robot lacks, before any episode
    if options.stochastic:  # before the cases: the attack suite's trains attackers against the sampling agent
        require_sampling(target.agent)
    cases = suite.build_cases(target, options)
    if options.stochastic:
        check_sampling(target, cases)
    return SuitePlan(suite, target, options, cases, planning_seconds=time.perf_counter() - started)


@dataclass(frozen=True)
class SuiteResult:
    """One suite's results: the plan it ran and the tidy per-episode table `[C * E rows]`: RESULT_COLUMNS plus
    `case`, the row's index into `plan.cases`."""

    plan: SuitePlan
    episodes: pd.DataFrame
    # the suite's cost on this machine: planning (the attack's training) and its episodes, in seconds of wall
    # time; None for a result not made by run_plan. Recorded in `<suite>.json` (`timing`), never compared.
    wall_seconds: float | None = None

    @property
    def name(self) -> str:
        """The stem of its result files: the suite's name, or what the suite makes of its options
        (`uncertainty_<set>`)."""
        suite = self.plan.suite
        return suite.name if suite.file_stem is None else suite.file_stem(self.plan.target.robot, self.plan.options)

    def per_case(self) -> pd.DataFrame:
        """One row per case, in case order: setting, mass_scale, friction_scale, adversary, episodes, mean, std
        (sample, 0 for one episode), worst (lowest return), p10 (10th percentile), mean_length."""
        keys = ["setting", "mass_scale", "friction_scale", "adversary"]
        grouped = self.episodes.groupby("case", sort=True)
        table = grouped[keys].first()
        returns = grouped["return"]
        table["episodes"] = returns.size()
        table["mean"] = returns.mean()
        table["std"] = returns.std(ddof=1).fillna(0.0)
        table["worst"] = returns.min()
        table["p10"] = returns.quantile(0.10)
        table["mean_length"] = grouped["length"].mean()
        return table.reset_index(drop=True)


def run_plan(plan: SuitePlan, *, num_threads: int | None = None, progress: bool = True) -> SuiteResult:
    """Run a planned suite in one batch; returns its tidy per-episode table."""
    started = time.perf_counter()
    runs = evaluate_cases(plan.target, plan.cases, plan.options.episodes, stochastic=plan.options.stochastic,
                          seed=plan.options.seed, num_threads=num_threads, progress=progress,
                          desc=f"{plan.target.label} {plan.suite.name}", record_upright=plan.suite.records_upright)
    case_rows = pd.DataFrame({
        "setting": [case.setting.name for case in plan.cases],
        # a setting of named parameters (an uncertainty set's point) has neither scale; its name says its point
        "mass_scale": [np.nan if case.setting.parameters else case.setting.mass_scale for case in plan.cases],
        # one all-geom friction scale describes a grid cell; a holdout scales geoms differently and has none
        "friction_scale": [np.nan if case.setting.geom_friction_scales or case.setting.parameters
                           else case.setting.friction_scale for case in plan.cases],
        "adversary": [case.adversary_label for case in plan.cases],
    })
    table = case_rows.iloc[runs["case"]].reset_index(drop=True)
    table.insert(0, "suite", plan.suite.name)
    measured = episode_columns(plan.suite)
    table = pd.concat([table, runs[measured[RESULT_COLUMNS.index("episode"):]]], axis=1)
    table["case"] = runs["case"]
    return SuiteResult(plan, table[[*measured, "case"]],
                       wall_seconds=plan.planning_seconds + time.perf_counter() - started)


def run_suite(target: EvalTarget, suite: str | Suite = "nominal", options: SuiteOptions = SuiteOptions(), *,
              num_threads: int | None = None, progress: bool = True) -> SuiteResult:
    """Plan and run one suite on `target`: all its settings x episodes in one batch (see the module docstring).

    `suite` is a registered name or a `Suite`; for example `run_suite(load_run(dir), "grid",
    SuiteOptions(episodes=20)).per_case()` gives the 121 cells' mean, std, worst and 10th-percentile returns.
    """
    return run_plan(plan_suite(target, suite, options), num_threads=num_threads, progress=progress)
