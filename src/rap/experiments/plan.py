"""Planning a study before running it (`rap experiment STUDY --plan`): its jobs, the env steps they train and
evaluate, the CPU-hours those take at a measured rate, and the wall time on K nodes of C cores. Nothing is
trained and nothing is written.

The jobs are the study's own (rap.experiments.study): the hyper-parameter trials (with `select_hparams`), then
the runs, then the swap matrices, each phase finishing before the next starts. A run is one task of
`max(physics_threads, 2)` CPUs and a swap matrix one of `physics_threads`, as the Ray backend asks for them.

Env steps, per run: training (`total_steps` rounded up to whole iterations), the attack suite's fresh adversaries
(`attack_seeds` of `attack_steps` each, rounded up to the `fast` preset's iterations, as they train), and
evaluation at most (every episode of every case of every suite running to the time limit; episodes that fall
end sooner). Swap matrices are evaluation too (agents x adversaries x episodes).

Time = env steps / (a rate in env steps per CPU-second x the job's CPUs): a job is assumed to run as fast per CPU
as the measurement below did. The rates are measured ones (BENCHMARKS.md), or the user's (`rate`) for every env
step. A phase's wall time on K nodes of C cores places the jobs in study order, each on the first node with
enough free CPUs once one is free, as the Ray backend submits them all and the cluster runs what fits.
"""

from __future__ import annotations

import heapq
import math
import os
from dataclasses import dataclass
from pathlib import Path

from rap.envs.robots import get_robot
from rap.eval.suites import get_suite
from rap.eval.targets import EvalTarget
from rap.experiments.runs import suite_options
from rap.experiments.spec import RunSpec, StudySpec, parse_method, plan_hparam_trials, plan_runs
from rap.experiments.study import plan_swaps, run_job
from rap.train.config import make_config
from rap.util.errors import UserError

__all__ = ["EVAL_RATE_HOPPER", "FAST_RUN_RATES", "PHASES", "TRAIN_RATES_HOPPER", "PlannedJob", "StudyPlan",
           "check_cluster", "eval_rate", "plan_command", "plan_lines", "plan_study", "schedule_seconds", "train_rate"]

# Measured rates (the project's 2-core AMD EPYC), in env steps per CPU-second of a job.
# - paper preset, Hopper RAP-3: 7,695 env steps/s of training on both cores with 2 physics threads
#   (docs/research/speed-history.md, "The paper preset's remaining overheads", the paper ratio again, 17 Dec
#   16:04-16:11 UTC, median of 3 repeats); other robots are derived from it (below).
TRAIN_RATES_HOPPER = {"paper": 7_695 / 2}
# - fast preset (as it is since 24 Dec: DESIGN decisions 11 and 12, validations included), physics on 1 thread:
#   each run's env steps over its `done.json` wall_seconds, the median over the committed runs of each kind, one
#   run a core. A run asks for 2 CPUs (max(physics_threads, 2)) and uses about one core, so the rate per CPU it
#   holds is half the run's own. Runs with adversaries (any number; the attack suite's attackers too) apart from
#   runs without. Measured 24-25 Dec (docs/research/speed-history.md, "The fast preset's rates, run by run"):
#   Hopper PPO and DR: budget-ladder/ppo-validated seeds 0-9 and hopper-5m DR seeds 0-4 (15 runs, 11,370-17,430);
#   Hopper RAP-3: budget-ladder/rap3-validated seeds 0-9 (7,747-14,742);
#   HalfCheetah PPO: halfcheetah-5m PPO seeds 0-9 (15,277-19,593);
#   HalfCheetah with adversaries: halfcheetah-5m's adversary-nominal-20 seeds 0-9 and rap-3-nominal-20 seeds 0-3
#   (12,384-15,434; the budget ladder's 2M-step RAP-3 runs, 20,176-21,223, were timed on a quieter machine and
#   had made the adversarial rate the faster of the two);
#   Ant PPO and RAP-3: budget-ladder/ant-ppo-validated and ant-rap3-validated seeds 0-4, 1M steps (5,159-6,818,
#   4,938-6,534).
FAST_RUN_RATES = {("hopper", False): 15_943, ("hopper", True): 12_140, ("halfcheetah", False): 17_896,
                  ("halfcheetah", True): 14_184, ("ant", False): 6_343, ("ant", True): 6_215}
FAST_RUN_CPUS = 2
# the share of a paper iteration spent in `sim.step` (physics, observation, reward, resets): the median 0.63
# (docs/research/speed-history.md, "The paper preset's remaining overheads"); the fast preset's, 70.3 s of a
# 133.5 s 1M-step run (17 Dec 19:33 UTC, BENCHMARKS.md "Headline figures"), before 24 Dec's preset
PHYSICS_SHARE = {"paper": 0.63, "fast": 70.3 / 133.5}
# The batched simulator's env steps/s per robot, 64 envs, 2 threads, all in one command (BENCHMARKS.md,
# "Simulator throughput", column (a), the Intel machine, 15 Dec 10:39 UTC): only their ratios to Hopper are used.
# A robot without a measured rate takes Hopper's with its physics share scaled by that ratio (derived).
SIMULATOR_RATES = {"hopper": 28_682, "halfcheetah": 69_292, "ant": 9_845, "walker2d": 21_312, "swimmer": 48_183,
                   "humanoid": 8_837}
# evaluation: the full Hopper grid with a trained policy, 1,119,209 env steps in 66.6 s on 2 threads (BENCHMARKS.md,
# "Speed", "The full Hopper grid with a trained policy", 13 Dec, quiet); other robots scaled by the same ratios,
# since evaluation runs at the physics limit (HalfCheetah's so derived, 40,600 a 2-CPU run, against 31,000-42,000
# measured in halfcheetah-5m's grid evaluations, one thread: results/halfcheetah-5m/README.md)
EVAL_RATE_HOPPER = 1_119_209 / 66.6 / 2
RATE_SOURCE = ("measured on a 2-core AMD EPYC: fast-preset training, the committed runs' done.json of Hopper, "
               "HalfCheetah and Ant with and without adversaries (24-25 Dec, one run a core, a run's 2 CPUs); "
               "paper-preset Hopper training 7,695 env steps/s on 2 cores (17 Dec); Hopper grid evaluation "
               "1,119,209 env steps in 66.6 s (13 Dec); other robots scaled from Hopper by their simulator speed "
               "(BENCHMARKS.md, simulator throughput), not measured")
PHASES = ("hyper-parameter trials", "runs", "swap matrices")


def _robot_key(robot: str) -> str | None:
    """The rate table's name for a robot, None for one it has no figure for (a robot file)."""
    key = get_robot(robot).key
    return key if key in SIMULATOR_RATES else None


def _no_rate(robot: str) -> UserError:
    return UserError(f"no measured rate for robot {get_robot(robot).name} (BENCHMARKS.md measures "
                     f"{', '.join(SIMULATOR_RATES)}); give --rate STEPS_PER_CPU_SECOND")


def train_rate(preset: str, robot: str, adversarial: bool = True) -> float:
    """Training env steps per CPU-second of `preset` on `robot`, for a run with adversaries or without: the
    measured rate where there is one (FAST_RUN_RATES), else Hopper's with its physics share scaled by the robot's
    simulator speed relative to Hopper's (derived)."""
    key = _robot_key(robot)
    if key is None:
        raise _no_rate(robot)
    if preset == "fast":
        if (key, adversarial) in FAST_RUN_RATES:
            return FAST_RUN_RATES[(key, adversarial)] / FAST_RUN_CPUS
        hopper = FAST_RUN_RATES[("hopper", adversarial)] / FAST_RUN_CPUS
    else:
        hopper = TRAIN_RATES_HOPPER[preset]
    share = PHYSICS_SHARE[preset]
    return hopper / (share * SIMULATOR_RATES["hopper"] / SIMULATOR_RATES[key] + 1 - share)


def eval_rate(robot: str) -> float:
    """Evaluation env steps per CPU-second on `robot` (Hopper's measured grid rate, scaled by simulator speed)."""
    key = _robot_key(robot)
    if key is None:
        raise _no_rate(robot)
    return EVAL_RATE_HOPPER * SIMULATOR_RATES[key] / SIMULATOR_RATES["hopper"]


@dataclass(frozen=True)
class PlannedJob:
    """One task of a study: its phase (PHASES), label, robot, CPUs and env steps by kind, and its CPU-seconds."""

    phase: str
    label: str
    environment: str
    method: str
    robot: str
    cpus: int
    train_steps: int
    attack_steps: int
    eval_steps: int
    cpu_seconds: float

    @property
    def seconds(self) -> float:
        """Wall time of the job on its CPUs."""
        return self.cpu_seconds / self.cpus


def _stub_target(run: RunSpec) -> EvalTarget:
    """What the suites' case builders read of a run (its robot, adversaries, strength), without trained files."""
    config = run.config
    return EvalTarget(run.relative_dir, run.relative_dir, get_robot(config.robot), None,
                      (None,) * config.num_adversaries, config.observe_previous_action,
                      config.resolved_adversary_strength, config.force_adversary)


def _suite_steps(run: RunSpec) -> tuple[int, int]:
    """(evaluation env steps at most, attack training env steps) of a run's suites."""
    config, target = run.config, _stub_target(run)
    evaluation = attack = 0
    for suite in run.suites:
        name, options = suite_options(run, suite)
        if name == "attack":  # its cases: the agent alone, then each fresh attacker (whose training is not run here)
            cases = 1 + options.attack_seeds
            attacker = make_config(config.robot, num_adversaries=1, total_steps=options.attack_steps, preset="fast")
            attack += options.attack_seeds * attacker.num_iterations * attacker.samples_per_iteration
        else:
            cases = len(get_suite(name).build_cases(target, options))
        evaluation += cases * options.episodes * config.max_episode_steps
    return evaluation, attack


def _run_jobs(phase: str, runs: list[RunSpec], rate: float | None) -> list[PlannedJob]:
    jobs = []
    for run in runs:
        config = run.config
        train = config.num_iterations * config.samples_per_iteration
        evaluation, attack = _suite_steps(run)
        if rate is None:
            adversarial = config.num_adversaries > 0
            cpu_seconds = (train / train_rate(config.preset, config.robot, adversarial)
                           + attack / train_rate("fast", config.robot, adversarial=True)
                           + evaluation / eval_rate(config.robot))
        else:
            cpu_seconds = (train + attack + evaluation) / rate
        jobs.append(PlannedJob(phase, run.label, run.environment, run.method, config.robot,
                               run_job(run, Path(".")).cpus, train, attack, evaluation, cpu_seconds))
    return jobs


def _check_rate(rate: float | None) -> None:
    if rate is not None and not (isinstance(rate, (int, float)) and not isinstance(rate, bool)
                                 and math.isfinite(rate) and rate > 0):
        raise UserError(f"--rate is env steps per CPU-second and must be a positive number, got {rate!r}")


@dataclass(frozen=True)
class StudyPlan:
    """A study's jobs, phase by phase (PHASES order), and the rate they were costed at (None: measured)."""

    study: StudySpec
    jobs: tuple[PlannedJob, ...]
    rate: float | None

    def phase(self, name: str) -> list[PlannedJob]:
        return [job for job in self.jobs if job.phase == name]

    @property
    def cpu_hours(self) -> float:
        return sum(job.cpu_seconds for job in self.jobs) / 3600

    def wall_seconds(self, nodes: int, cpus_per_node: int) -> dict[str, float]:
        """Each phase's wall time on `nodes` nodes of `cpus_per_node` CPUs (phases run one after another)."""
        return {name: schedule_seconds([(job.seconds, job.cpus) for job in self.phase(name)], nodes, cpus_per_node)
                for name in PHASES}


def plan_study(study: StudySpec, rate: float | None = None) -> StudyPlan:
    """Every job of `study` with its env steps and CPU-seconds, at `rate` env steps per CPU-second for every env step
    (None: the measured rates above). Reads and writes nothing."""
    _check_rate(rate)
    trials = plan_hparam_trials(study) if study.select_hparams else []
    runs = plan_runs(study)  # the selection changes the runs' lambda and learning rate, not their cost
    jobs = _run_jobs(PHASES[0], trials, rate) + _run_jobs(PHASES[1], runs, rate)
    for swap in plan_swaps(study, runs):
        members = [run for run in runs if run.relative_dir in swap.run_dirs]
        adversaries = sum(run.config.num_adversaries for run in members)
        steps = len(members) * adversaries * swap.episodes * members[0].config.max_episode_steps
        cpu_seconds = steps / (rate or eval_rate(members[0].config.robot))
        jobs.append(PlannedJob(PHASES[2], swap.label, swap.environment, swap.method, members[0].config.robot,
                               swap.num_threads, 0, 0, steps, cpu_seconds))
    return StudyPlan(study, tuple(jobs), rate)


def check_cluster(nodes: int, cpus_per_node: int) -> None:
    """UserError unless both are positive integers."""
    for name, value in (("--nodes", nodes), ("--cpus-per-node", cpus_per_node)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise UserError(f"{name} must be a positive integer, got {value!r}")


def schedule_seconds(jobs: list[tuple[float, int]], nodes: int, cpus_per_node: int) -> float:
    """The wall time of (seconds, cpus) jobs placed in order on `nodes` nodes of `cpus_per_node` CPUs: each job
    starts on the first node with enough free CPUs as soon as one has them (a job holds its CPUs till it ends)."""
    check_cluster(nodes, cpus_per_node)
    free = [cpus_per_node] * nodes
    running: list[tuple[float, int, int]] = []  # (end, node, cpus)
    now = 0.0
    for seconds, cpus in jobs:
        if cpus > cpus_per_node:
            raise UserError(f"a job asks for {cpus} CPUs, more than a node's {cpus_per_node}; give --cpus-per-node "
                            f"{cpus} or more (a run's CPUs are max(physics_threads, 2))")
        while (node := next((i for i, f in enumerate(free) if f >= cpus), None)) is None:
            now, ended, released = heapq.heappop(running)
            free[ended] += released
        free[node] -= cpus
        heapq.heappush(running, (now + seconds, node, cpus))
    return max((end for end, _, _ in running), default=0.0)


# ----------------------------------------------------------------------------------------------- printing
def _duration(seconds: float) -> str:
    hours = seconds / 3600
    if hours >= 48:
        return f"{hours / 24:,.1f} days ({hours:,.0f} h)"
    if hours >= 1:
        return f"{hours:,.1f} h"
    return f"{seconds / 60:,.1f} min"


def _waves(jobs: list[PlannedJob], nodes: int, cpus_per_node: int) -> str:
    """`N waves of M at once (m a node)` for jobs of one size, else ""."""
    sizes = {job.cpus for job in jobs}
    if len(sizes) != 1:
        return ""
    per_node = cpus_per_node // sizes.pop()
    at_once = nodes * per_node
    waves = math.ceil(len(jobs) / at_once)
    return f"{waves} wave{'s' if waves > 1 else ''} of {min(at_once, len(jobs))} at once ({per_node} a node)"


def plan_lines(plan: StudyPlan, nodes: int, cpus_per_node: int) -> list[str]:
    """What `rap experiment --plan` prints: the jobs by environment and method, env steps and CPU-hours, and the wall
    time on `nodes` nodes of `cpus_per_node` CPUs."""
    check_cluster(nodes, cpus_per_node)
    study = plan.study
    lines = [f"plan of study {study.name} ({study.preset} preset, {len(study.seeds)} seeds, {study.total_steps:,} env "
             "steps a run): nothing is trained or written",
             f"{'phase':<22} {'environment':<18} {'method':<16} {'jobs':>5} {'CPUs':>4} {'train a job':>14} "
             f"{'attack a job':>13} {'eval a job, max':>16} {'CPU-h a job':>11} {'CPU-h':>10}"]
    for phase in PHASES:
        groups: dict[tuple[str, str], list[PlannedJob]] = {}
        for job in plan.phase(phase):
            groups.setdefault((job.environment, job.method), []).append(job)
        for (environment, method), jobs in groups.items():
            first = jobs[0]
            lines.append(f"{phase:<22} {environment:<18} {method:<16} {len(jobs):>5} {first.cpus:>4} "
                         f"{first.train_steps:>14,} {first.attack_steps:>13,} {first.eval_steps:>16,} "
                         f"{first.cpu_seconds / 3600:>11,.2f} {sum(j.cpu_seconds for j in jobs) / 3600:>10,.1f}")
    total = {kind: sum(getattr(job, kind) for job in plan.jobs)
             for kind in ("train_steps", "attack_steps", "eval_steps")}
    runs = plan.phase(PHASES[1])
    trials = plan.phase(PHASES[0])
    swaps = len(plan.phase(PHASES[2]))
    lines.append(f"{len(runs)} run{'s' if len(runs) != 1 else ''}, {len(trials)} hyper-parameter trials"
                 + ("" if study.select_hparams else " (--select-hparams adds the paper's grid on seed 0)")
                 + f", {swaps} swap {'matrix' if swaps == 1 else 'matrices'}")
    lines.append(f"env steps: training {total['train_steps']:,}, attackers {total['attack_steps']:,}, evaluation at "
                 f"most {total['eval_steps']:,}")
    if plan.rate is None:
        robots = list(dict.fromkeys(job.robot for job in plan.jobs))  # in study order
        adversarial = [parse_method(method).num_adversaries > 0 for method in study.methods]
        kinds = [kind for kind in (False, True) if kind in adversarial]
        for what, rate in ((f"training ({study.preset})", lambda robot, kind: train_rate(study.preset, robot, kind)),
                           ("attackers (fast)", lambda robot, kind: train_rate("fast", robot, True)),
                           ("evaluation", lambda robot, kind: eval_rate(robot))):
            if what.startswith("attackers") and not total["attack_steps"]:
                continue
            parts = []
            for robot in robots:
                values = {kind: rate(robot, kind) for kind in (kinds if what.startswith("training") else [True])}
                if len(set(values.values())) == 1:  # one rate for both kinds (the paper preset's, evaluation)
                    parts.append(f"{get_robot(robot).name} {next(iter(values.values())):,.0f}")
                else:
                    parts.extend(f"{get_robot(robot).name} {'with' if kind else 'without'} adversaries {value:,.0f}"
                                 for kind, value in values.items())
            lines.append(f"rate, {what}, env steps per CPU-second: " + ", ".join(parts))
        lines.append(f"rates: {RATE_SOURCE}")
    else:
        lines.append(f"rate: {plan.rate:,g} env steps per CPU-second for every env step (--rate)")
    lines.append(f"CPU-hours: {plan.cpu_hours:,.{0 if plan.cpu_hours >= 100 else 1}f} (the CPUs each job holds, for "
                 "as long as it runs)")
    walls = plan.wall_seconds(nodes, cpus_per_node)
    parts = []
    for phase in PHASES:
        if plan.phase(phase):
            waves = _waves(plan.phase(phase), nodes, cpus_per_node)
            parts.append(f"{phase} {_duration(walls[phase])}" + (f", {waves}" if waves else ""))
    lines.append(f"wall time on {nodes} node{'s' if nodes > 1 else ''} of {cpus_per_node} CPUs: "
                 f"{_duration(sum(walls.values()))} in all; " + "; ".join(parts))
    return lines


def plan_command(study: StudySpec, *, rate: float | None = None, nodes: int | None = None,
                 cpus_per_node: int | None = None) -> list[str]:
    """`rap experiment STUDY --plan`: the plan's lines, on 1 node of this machine's CPUs unless told otherwise
    (at least as many as the largest job asks for: the local backend runs a 2-CPU run on one core too)."""
    nodes = 1 if nodes is None else nodes
    plan = plan_study(study, rate)
    if cpus_per_node is None:
        available = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        cpus_per_node = max([available, *(job.cpus for job in plan.jobs)])
    check_cluster(nodes, cpus_per_node)
    return plan_lines(plan, nodes, cpus_per_node)
