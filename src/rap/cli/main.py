"""The `rap` command line: thin, each command parses its options and calls one function."""

from __future__ import annotations

import sys

import click

from rap import GYMNASIUM_IDS
from rap.util.errors import UserError
from rap.util.interrupts import Interrupted
from rap.util.names import DEFAULT_ATTACK_SEEDS, DEFAULT_ATTACK_STEPS, SUITE_NAMES
from rap.util.text import counted

# the robot table's names, in its order, without importing MuJoCo here: rap.GYMNASIUM_IDS is kept equal to
# rap.envs.robots.ROBOTS by a test, and ROBOT_CHOICES to it (both in tests/test_layers.py)
ROBOT_CHOICES = tuple(GYMNASIUM_IDS.values())
PRESET_CHOICES = ("fast", "paper")  # rap.train.config.PRESETS (a test keeps them equal)
FRICTION_RANGES = ("good", "bad")  # HalfCheetah's named ranges (REFERENCE 3)
BACKENDS = ("local", "ray")
RESUME_OPTIONS = {"resume_dir", "total_steps", "quiet"}  # the only `rap train` options that go with --resume
# `rap train` options named otherwise than the config field they set (the rest are named as their fields)
OPTION_FIELDS = {"no_bootstrap_truncation": "bootstrap_truncation", "no_previous_action": "observe_previous_action"}
DEFAULTS = (None, click.core.ParameterSource.DEFAULT, click.core.ParameterSource.DEFAULT_MAP)


class RapGroup(click.Group):
    """Turns a user's mistake into a one-line error and exit code 2: a bad option (click's usage errors, which
    click itself prints as a usage block), a `UserError`, or a missing, existing or
    non-directory path that our own checks name (raised with a message, no errno). Anything else, a plain
    ValueError from numpy or JAX or an OSError with an errno, is a bug (or a check we lack) and keeps its
    traceback. Work that a SIGINT or SIGTERM stopped after saving itself (`rap.util.interrupts.Interrupted`)
    prints where it stopped and how to go on, in one line, and exits 128 + the signal (130, 143)."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except Interrupted as interrupted:
            click.echo(f"rap: {interrupted}", err=True)
            sys.exit(interrupted.exit_code)
        except click.UsageError as error:  # a bad option value or a missing argument: one line, as for the rest
            where = f"; see `{error.ctx.command_path} --help`" if error.ctx is not None else ""
            click.echo(f"rap: error: {error.format_message().rstrip('.')}{where}", err=True)
            sys.exit(2)
        except UserError as error:
            click.echo(f"rap: error: {error}", err=True)
            sys.exit(2)
        except (FileNotFoundError, FileExistsError, NotADirectoryError) as error:
            if error.errno is not None:
                raise
            click.echo(f"rap: error: {error}", err=True)
            sys.exit(2)


# The options several commands share, defined once so that they have one name, type, choice list and help text.
class RobotType(click.ParamType):
    """A described robot's name (one of ROBOT_CHOICES), or the path of a robot file (`PATH.toml`, read and
    checked by the command itself: rap.envs.robot_file)."""

    name = "robot"

    def get_metavar(self, param, ctx=None) -> str:
        return f"[{'|'.join(ROBOT_CHOICES)}|PATH.toml]"

    def convert(self, value, param, ctx):
        text = str(value)
        if text.lower().endswith(".toml") or text.lower() in ROBOT_CHOICES:
            return text if text.lower().endswith(".toml") else text.lower()
        self.fail(f"{text!r} is neither a robot ({', '.join(ROBOT_CHOICES)}) nor a robot file (PATH.toml, "
                  "examples/robots/)", param, ctx)


def env_option(help_text: str, **kwargs):
    return click.option("--env", "robot", type=RobotType(), help=help_text, **kwargs)


def seed_option(help_text: str):
    # a plain int: the layer below checks the range, with the same message from the CLI and the Python API
    return click.option("--seed", type=int, default=0, show_default=True, help=help_text)


def physics_threads_option(default_text: str = "all cores, at most 8"):
    return click.option("--physics-threads", "physics_threads", type=click.IntRange(min=1), default=None,
                        help=f"MuJoCo threads [default: {default_text}]")


def friction_range_option(help_text: str):
    return click.option("--friction-range", type=click.Choice(FRICTION_RANGES), default=None, help=help_text)


def quiet_option():
    return click.option("--quiet", is_flag=True, help="no progress bars")


def stochastic_option():
    # one convention for rap eval, swap, render and studies: sampled actions (REFERENCE 5); --stochastic stays
    # accepted, as the default it names
    return click.option("--stochastic/--deterministic", default=True,
                        help="sample a ~ N(mean, exp(log_std)) each step, as the paper's rollouts did and studies "
                             "do [default], or take the deterministic mean action; every summary line says which")


@click.group(cls=RapGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="rap-rl")
def cli() -> None:
    """Robust RL with adversarial populations (RAP): train robust MuJoCo policies and measure robustness."""


@cli.command()
@env_option("the robot to step", default="hopper", show_default=True)
@click.option("--num-envs", type=int, default=64, show_default=True)
@click.option("--steps", type=int, default=500, show_default=True, help="agent steps per env")
@physics_threads_option()
@click.option("--adversary/--no-adversary", default=True, show_default=True,
              help="add a random adversary action of the robot's strength")
@seed_option("seeds the initial states and the random actions")
def simulate(robot: str, num_envs: int, steps: int, physics_threads: int | None, adversary: bool, seed: int) -> None:
    """Step the batched simulator with random actions and report env steps per second."""
    from rap.sim.run import simulate_random

    report = simulate_random(robot, num_envs=num_envs, steps=steps, num_threads=physics_threads, adversary=adversary,
                             seed=seed)
    click.echo(report)


@cli.command()
@env_option("the robot to train")
@click.option("--num-adversaries", type=int, default=0, show_default=True,
              help="0: plain PPO; 1: one adversary; n >= 2: RAP with a population of n")
@click.option("--total-steps", type=int, default=1_000_000, show_default=True,
              help="env steps to train for, rounded up to whole iterations (num_envs x rollout_len env steps each; "
                   "training starts by saying how many). With --resume: extend the run to this many")
@seed_option("seeds the initial weights, the env resets, the adversary draws and the action noise")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), help="the run directory (must not exist)")
@click.option("--preset", type=click.Choice(PRESET_CHOICES), default="fast", show_default=True,
              help="fast (small budgets on a laptop) or paper (REFERENCE 2 exactly)")
@click.option("--domain-randomization", is_flag=True, help="the DR baseline: a grid cell per episode, no adversary")
@friction_range_option("HalfCheetah's friction range for DR and evaluation [default: bad, as released]")
@click.option("--dr-friction-range", type=click.Choice(FRICTION_RANGES), default=None,
              help="with --domain-randomization: draw from this named friction range instead, while evaluation "
                   "keeps --friction-range's")
@click.option("--num-envs", type=int, default=None, help="override the preset's number of envs")
@click.option("--rollout-len", type=int, default=None, help="override the preset's steps per env per iteration")
@physics_threads_option("the preset's, 2")
@click.option("--checkpoint-every", type=int, default=None, help="iterations between checkpoints")
@click.option("--no-bootstrap-truncation", is_flag=True,
              help="treat the time limit as terminal, as the released code did")
@click.option("--no-previous-action", is_flag=True,
              help="an ablation: the policies observe only the robot's observation, not the previous perturbed "
                   "action the paper appends (docs/REFERENCE.md section 1, Observation)")
@click.option("--sampling", type=click.Choice(["uniform", "worst-k"]), default="uniform", show_default=True,
              help="each episode's adversary: uniform over the population (the paper), or worst-k (mostly the K "
                   "members the agent does worst against, with a uniform floor; docs: rap/train/sampling.py)")
@click.option("--worst-k", type=int, default=None, metavar="K", help="with --sampling worst-k: how many members")
@click.option("--adversary", "adversary_kind", type=click.Choice(["action", "force"]), default="action",
              show_default=True,
              help="action: the paper's bounded action added to the agent's; force: RARL's bounded external forces "
                   "on named bodies (docs: rap/envs/adversaries.py; `rap robots` lists each robot's defaults)")
@click.option("--force-bodies", default=None, metavar="NAME[,NAME...]",
              help="with --adversary force: the bodies pushed [default: the robot's]")
@click.option("--force-bound", type=float, default=None, metavar="NEWTONS",
              help="with --adversary force: the largest force per axis, > 0 [default: the robot's]")
@click.option("--nominal-share", type=float, default=None, metavar="Q",
              help="with adversaries: the share of episodes, in [0, 1), the agent runs alone, without an adversary "
                   "(ours, not the paper's: docs/REFERENCE.md section 13; the study method rap-N-nominal-P) "
                   "[default: 0, the paper's RAP]")
@click.option("--set", "assignments", multiple=True, metavar="NAME=VALUE",
              help="set any config field by name, after the preset (repeatable): e.g. --set agent.ent_coef=0.01 "
                   "--set adversary.learning_rate=1e-4 --set normalize_rewards=false; `rap settings` lists every "
                   "name with its default under each preset and its meaning")
@click.option("--config", "config_file", type=click.Path(dir_okay=False), default=None, metavar="FILE.toml",
              help="settings from a TOML file: top-level fields and [agent] / [adversary] tables, by the names "
                   "`rap settings` lists (examples/settings/); --set goes on top of it")
@click.option("--resume", "resume_dir", type=click.Path(file_okay=False), default=None,
              help="continue the run in this directory from its last checkpoint (with its own config; only "
                   "--total-steps and --quiet may go with it)")
@quiet_option()
@click.pass_context
def train(ctx, robot, num_adversaries, total_steps, seed, out_dir, preset, domain_randomization, friction_range,
          dr_friction_range, num_envs, rollout_len, physics_threads, checkpoint_every, no_bootstrap_truncation,
          no_previous_action, sampling, worst_k, adversary_kind, force_bodies, force_bound, nominal_share, assignments,
          config_file, resume_dir, quiet) -> None:
    """Train an agent (with 0, 1 or n adversaries, or domain randomization) and export its policies.

    Every field of the config can be set by name with --set NAME=VALUE or --config FILE.toml (`rap settings`
    lists them); config.json records what was set."""
    from rap.train.config import make_config, settings_from_command_line
    from rap.train.run import delivered_agent_line, finished_env_steps, resume_run, start_run

    log = None if quiet else click.echo
    if resume_dir is not None:
        given = [param.opts[0] for param in ctx.command.params
                 if param.name not in RESUME_OPTIONS and ctx.get_parameter_source(param.name) not in DEFAULTS]
        if given:
            raise UserError(f"--resume DIR continues a run with the config it was started with; only --total-steps "
                            f"(to extend it) and --quiet go with it, not {', '.join(given)}")
        extend_to = total_steps if ctx.get_parameter_source("total_steps") not in DEFAULTS else None
        finished = finished_env_steps(resume_dir, extend_to)
        run_dir = resume_run(resume_dir, progress=not quiet, total_steps=extend_to, log=log)
        if finished is not None:
            click.echo(f"already finished: {run_dir} has trained {finished:,} env steps; give --total-steps more "
                       "than that to train it further")
            return
    else:
        settings = settings_from_command_line(config_file, assignments)
        for param in ctx.command.params:  # a field given by its own option and by name: which one was meant?
            field_name = OPTION_FIELDS.get(param.name, param.name)
            if field_name in settings and ctx.get_parameter_source(param.name) not in DEFAULTS:
                raise UserError(f"{field_name} is given twice, by {param.opts[0]} and by --set/--config; give it "
                                "once")
        robot = robot if robot is not None else settings.get("robot")
        if robot is None or out_dir is None:
            raise UserError("give --env ROBOT and --out DIR (or --resume DIR to continue a run)")
        if friction_range is not None or dr_friction_range is not None:
            from rap.envs.robots import get_robot

            spec = get_robot(robot)  # a range the robot lacks, worded as rap eval words it
            spec.named_friction_range(friction_range, option="--friction-range")
            spec.named_friction_range(dr_friction_range, option="--dr-friction-range")
        overrides = {key: value for key, value in dict(num_envs=num_envs, rollout_len=rollout_len,
                                                       physics_threads=physics_threads,
                                                       checkpoint_every=checkpoint_every).items()
                     if value is not None}
        if no_bootstrap_truncation:
            overrides["bootstrap_truncation"] = False
        if no_previous_action:
            overrides["observe_previous_action"] = False
        if sampling != "uniform" or worst_k is not None:
            overrides.update(sampling=sampling, worst_k=worst_k)
        if dr_friction_range is not None:
            overrides["dr_friction_range"] = dr_friction_range
        if nominal_share is not None:
            overrides["nominal_share"] = nominal_share
        if adversary_kind != "action" or force_bodies is not None or force_bound is not None:
            overrides.update(adversary_kind=adversary_kind, force_bound=force_bound,
                             force_bodies=None if force_bodies is None else tuple(
                                 name.strip() for name in force_bodies.split(",")))
        config = make_config(robot, num_adversaries=num_adversaries, total_steps=total_steps, seed=seed,
                             preset=preset, domain_randomization=domain_randomization,
                             friction_range=friction_range, settings=settings, **overrides)
        run_dir = start_run(config, out_dir, progress=not quiet, log=log)
    click.echo(f"run finished: {run_dir} (agent.onnx, policy.json, metrics.csv)")
    delivered = delivered_agent_line(run_dir)
    if delivered is not None:
        click.echo(delivered)


@cli.command()
@env_option("the robot whose defaults are shown: the paper column is the paper's configuration of that robot "
            "(REFERENCE 2; '-' for a robot the paper did not run), and of the fast column it changes agent.min_std "
            "(Ant's 0.05: REFERENCE 12)",
            default="hopper", show_default=True)
@click.option("--num-adversaries", type=click.IntRange(min=0), default=0, show_default=True,
              help="the population size whose defaults are shown: it changes the paper column's gae_lambda and "
                   "learning_rate (agent's and adversary's: REFERENCE 2 tunes them per configuration) and the fast "
                   "column's nominal_share (0.2 with adversaries, 0 without: REFERENCE 13)")
def settings(robot: str, num_adversaries: int) -> None:
    """List every config field that `rap train --set NAME=VALUE`, `--config FILE.toml` and a study file's
    train_overrides / method_overrides accept: its default under each preset and its meaning."""
    from rap.train.config import describe_settings

    rows = [("name", "fast", "paper", "meaning"), *describe_settings(robot, num_adversaries)]
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    for row in rows:
        click.echo("  ".join(cell.ljust(width) for cell, width in zip(row[:3], widths)) + "  " + row[3])


@cli.command()
def robots() -> None:
    """List the robots with their RAP facts (adversary strength, ranges, holdouts)."""
    from rap.envs.robots import ROBOTS

    for robot in ROBOTS.values():
        holdouts = " ".join(f"{name}={','.join(map(str, geoms))}" for name, geoms in robot.holdouts)
        force = robot.force_adversary
        click.echo(f"{robot.name:<12} {robot.gymnasium_id:<15} eps={robot.adversary_strength:<5} "
                   f"mass={robot.mass_range} friction={robot.friction_range} holdouts: {holdouts} "
                   f"force: {','.join(force.bodies)} {'/'.join(force.axes)} <= {force.bound:g} N")


def parse_scales(text: str | None) -> tuple[float, ...] | None:
    """`0.05,0.1` -> (0.05, 0.1); UserError naming the form otherwise."""
    if text is None:
        return None
    try:
        return tuple(float(part) for part in text.split(","))
    except ValueError:
        raise UserError(f"--noise-scales {text!r} does not parse; give numbers separated by commas, e.g. "
                        "0.05,0.1,0.2") from None


@cli.command("eval")
@click.argument("run_dir", required=False)
@click.option("--suite", required=True, type=click.Choice([*SUITE_NAMES, "all"]),
              help="nominal, grid, holdout, adversaries (the run's own, each in turn), all (those four), attack "
                   "(fresh adversaries trained against the frozen agent), uncertainty (every point of --set) or noise "
                   "(observation and action noise)")
@click.option("--episodes", type=int, default=None, help="episodes per setting (per adversary) [default: 20]")
@stochastic_option()
@friction_range_option("HalfCheetah's named friction range for the grid and holdouts [default: the run's, else bad]")
@seed_option("seeds the episodes' initial states (reset noise) and the action noise (sampled actions)")
@click.option("--policy", default=None,
              help="evaluate this ONNX policy instead of a run: one input (the observation), the action an output "
                   "(rap's agent.onnx, or as torch or Stable-Baselines3 export it; see --policy-output)")
@click.option("--policy-output", default=None, metavar="NAME",
              help="with --policy: the output that is the action [default: 'action' if there is one, else the "
                   "first output]")
@env_option("the robot a --policy acts on")
@click.option("--out", default=None, help="results folder [default: RUN_DIR/eval; required with --policy]")
@physics_threads_option()
@click.option("--attack-steps", type=int, default=DEFAULT_ATTACK_STEPS, show_default=True,
              help="attack suite: env steps each fresh adversary trains for (a study's default too)")
@click.option("--attack-seeds", type=int, default=DEFAULT_ATTACK_SEEDS, show_default=True,
              help="attack suite: number of fresh adversaries (seeds)")
@click.option("--attack-adversary", type=click.Choice(["action", "force"]), default="action", show_default=True,
              help="attack suite: train action adversaries (eps) or force adversaries (the run's bodies and bound, "
                   "else the robot's; results in attack_force.*)")
@click.option("--set", "uncertainty_set", default=None, metavar="NAME|FILE",
              help="uncertainty suite: a built-in set of the robot (paper, m2td3-1d/2d/3d, rrls-1d/2d/3d) or a TOML "
                   "file (examples/uncertainty/) [default: paper]")
@click.option("--points", type=int, default=None, help="uncertainty suite: points per axis [default: the set's]")
@click.option("--sample", type=int, default=None, help="uncertainty suite: that many seeded random points instead")
@click.option("--threshold", type=float, default=None,
              help="uncertainty suite: also report the fraction of points with mean return >= this")
@click.option("--noise-scales", default=None, metavar="S1,S2,...",
              help="noise suite: per-dimension scales (Gaussian std, uniform half-width) [default: 0.01,0.05,0.1,0.2]")
@click.option("--noise-start", type=int, default=0, show_default=True,
              help="noise suite: first episode step with noise")
@click.option("--noise-every", type=int, default=1, show_default=True, help="noise suite: noise every k-th step")
@quiet_option()
def eval_(run_dir: str | None, suite: str, episodes: int | None, stochastic: bool, friction_range: str | None,
          seed: int, policy: str | None, policy_output: str | None, robot: str | None, out: str | None,
          physics_threads: int | None,
          attack_steps: int, attack_seeds: int, attack_adversary: str, uncertainty_set: str | None,
          points: int | None, sample: int | None, threshold: float | None, noise_scales: str | None, noise_start: int,
          noise_every: int, quiet: bool) -> None:
    """Evaluate a run (or an ONNX policy) on robustness suites; writes <suite>.csv, <suite>.json (and grid.png)."""
    from rap.eval.commands import eval_command

    for line in eval_command(run_dir, suite=suite, policy=policy, robot=robot, out=out, episodes=episodes,
                             stochastic=stochastic, friction_range=friction_range, seed=seed,
                             num_threads=physics_threads, attack_steps=attack_steps, attack_seeds=attack_seeds,
                             attack_adversary=attack_adversary, uncertainty_set=uncertainty_set, points=points,
                             sample=sample, threshold=threshold,
                             noise_scales=parse_scales(noise_scales), noise_start=noise_start,
                             noise_every=noise_every, policy_output=policy_output, progress=not quiet):
        click.echo(line)


@cli.command()
@click.argument("run_dirs", nargs=-1, required=True)
@click.option("--out", required=True, help="folder for swap.csv, swap_long.csv, swap.png")
@click.option("--episodes", type=int, default=None, help="episodes per adversary [default: 20]")
@stochastic_option()
@seed_option("seeds the episodes' initial states (reset noise) and the action noise (sampled actions)")
@physics_threads_option()
@quiet_option()
def swap(run_dirs: tuple[str, ...], out: str, episodes: int | None, stochastic: bool, seed: int,
         physics_threads: int | None, quiet: bool) -> None:
    """Swap matrix: the agent of each run against the adversaries of every run (rows agent, columns adversary)."""
    from rap.eval.commands import swap_command

    for line in swap_command(list(run_dirs), out=out, episodes=episodes, stochastic=stochastic, seed=seed,
                             num_threads=physics_threads, progress=not quiet):
        click.echo(line)


@cli.command()
@click.argument("run_dir", required=False)
@click.option("--out", required=True,
              help="the video: FILE.gif (always works) or FILE.mp4 (needs rap-rl[video]); or FILE.png, a still of "
                   "--stills moments, one row each")
@click.option("--policy", default=None, help="show this ONNX policy (agent.onnx contract) instead of a run's agent")
@env_option("the robot a --policy acts on")
@click.option("--setting", default=None,
              help="dynamics: friction=F,torso_mass=M (scales; either or both), a grid cell (m1.20_f0.80), a "
                   "holdout test A-H, or nominal [default]")
@click.option("--adversary", type=int, default=None, metavar="K", help="RUN_DIR/adversary_K.onnx acts every step")
@click.option("--compare-setting", default=None,
              help="side by side: the same agent under --setting (default nominal) and under this setting")
@click.option("--compare-run", default=None,
              help="side by side: this run's agent next to RUN_DIR's, same setting and adversary (PPO next to RAP)")
@seed_option("the episode's initial state (and its action noise), as `rap eval --episodes 1 "
             "--seed S` runs it")
@click.option("--steps", type=int, default=None, help="agent steps at most [default: the time limit, 1000]")
@friction_range_option("HalfCheetah's named friction range for holdout settings [default: the run's, else bad]")
@click.option("--width", type=int, default=480, show_default=True, help="pixels per panel")
@click.option("--height", type=int, default=360, show_default=True, help="pixels per panel")
@stochastic_option()
@click.option("--no-caption", is_flag=True, help="no label, time and return drawn on the frames")
@click.option("--stills", type=int, default=None, metavar="N",
              help="a .png's rows: N moments evenly spaced over --steps, top to bottom, the last state last "
                   "[default: 6]")
@quiet_option()
def render(run_dir, out, policy, robot, setting, adversary, compare_setting, compare_run, seed, steps,
           friction_range, width, height, stochastic, no_caption, stills, quiet) -> None:
    """Record one episode of an agent as a video (or a .png still of a few moments), headless: optionally under a
    dynamics setting, with one of the run's adversaries, or side by side with another setting or run."""
    from rap.util.gl import choose_gl_backend

    choose_gl_backend()  # before MuJoCo loads: EGL or OSMesa where there is no display
    from rap.eval.render import render_command

    lines = render_command(run_dir, out=out, policy=policy, robot=robot, setting=setting, adversary=adversary,
                           seed=seed, steps=steps, compare_setting=compare_setting, compare_run=compare_run,
                           friction_range=friction_range, width=width, height=height, stochastic=stochastic,
                           caption=not no_caption, stills=stills,
                           warn=lambda line: click.echo(f"rap: warning: {line}", err=True))
    for line in [] if quiet else lines:
        click.echo(line)


@cli.command()
@click.argument("study")
@click.option("--out", "out_dir", default=None, type=click.Path(file_okay=False),
              help="the study directory (created; re-running the same command continues it); not with --plan")
@click.option("--seeds", default=None, help="0,1,2 or 0-4 [default: the study's, 0-9 as in the paper]")
@click.option("--total-steps", type=int, default=None,
              help="env steps per run [default: the study file's, else 1M with fast and 70M with paper]")
@click.option("--preset", type=click.Choice(PRESET_CHOICES), default=None,
              help="fast or paper [default: the study file's, else fast]")
@click.option("--select-hparams", is_flag=True, default=None,
              help="first choose (GAE lambda, lr) per method on the validation grid (REFERENCE 2 grids, seed 0)")
@click.option("--episodes", type=int, default=None, help="evaluation episodes per setting [default: 20]")
@click.option("--suites", default=None, metavar="SUITE[,SUITE...]",
              help="the suites every run is evaluated on, e.g. nominal,grid [default: the study's]; a re-run with "
                   "other evaluation options re-evaluates (saying what it redoes), never retrains")
@click.option("--attack-steps", type=int, default=None,
              help=f"env steps of each fresh attacker of the study's attack_methods [default: the study's, else "
                   f"{DEFAULT_ATTACK_STEPS:,}]")
@click.option("--attack-seeds", type=int, default=None,
              help=f"fresh attackers per attacked run [default: the study's, else {DEFAULT_ATTACK_SEEDS}]")
@click.option("--backend", type=click.Choice(BACKENDS), default="local", show_default=True,
              help="local (this machine) or ray (tasks on an existing cluster, see --address)")
@click.option("--address", default=None, help="the Ray cluster's HOST:PORT (with --backend ray)")
@click.option("--workers", type=int, default=None, help="local backend: runs at a time, in subprocesses [default 1]")
@click.option("--quiet", is_flag=True, help="no progress bars and no per-run lines")
@click.option("--adopt", "adopt", multiple=True, type=click.Path(file_okay=False), metavar="RUN_DIR",
              help="a run trained before (rap train, a ladder, another study) that is one of this study's runs: "
                   "copied in, not retrained (repeatable; its config must be the study's run's; "
                   "docs/STUDY_DIR.md)")
@click.option("--plan", is_flag=True,
              help="print the runs, env steps, CPU-hours and wall time the study needs; trains and writes nothing")
@click.option("--rate", type=float, default=None, metavar="STEPS_PER_CPU_SECOND",
              help="with --plan: env steps per CPU-second for every env step [default: the rates measured in "
                   "BENCHMARKS.md]")
@click.option("--nodes", type=int, default=None, help="with --plan: the cluster's nodes [default: 1]")
@click.option("--cpus-per-node", type=int, default=None,
              help="with --plan: CPUs of each node [default: this machine's]")
def experiment(study, out_dir, seeds, total_steps, preset, select_hparams, episodes, backend, address, workers,
               quiet, suites=None, attack_steps=None, attack_seeds=None, plan=False, rate=None, nodes=None,
               cpus_per_node=None, adopt=()) -> None:
    """Run a STUDY (paper-main, hopper-main, adversary-sweep, cheetah-dr-ranges, or a study JSON file) into
    --out: train and evaluate every run, swap matrices, then report.md. With --plan, only say what that takes."""
    from rap.experiments import StudyFailed, load_study, run_study

    planning = [name for name, value in (("--rate", rate), ("--nodes", nodes), ("--cpus-per-node", cpus_per_node))
                if value is not None]
    if planning and not plan:
        raise UserError(f"{', '.join(planning)} go{'es' if len(planning) == 1 else ''} with --plan")
    if out_dir is None and not plan:
        raise click.UsageError("Missing option '--out' (the study directory; only --plan goes without it)",
                               ctx=click.get_current_context())

    spec = load_study(study, seeds=seeds, total_steps=total_steps, preset=preset, episodes=episodes,
                      select_hparams=select_hparams, suites=suites, attack_steps=attack_steps,
                      attack_seeds=attack_seeds)
    if plan:  # before anything touches --out
        from rap.experiments.plan import plan_command

        for line in plan_command(spec, rate=rate, nodes=nodes, cpus_per_node=cpus_per_node):
            click.echo(line)
        return
    try:
        outcome = run_study(spec, out_dir, backend=backend, address=address, workers=workers, progress=not quiet,
                            log=(lambda line: None) if quiet else None, adopt=adopt)
    except StudyFailed as failure:
        click.echo(f"rap: error: {failure}", err=True)
        sys.exit(1)
    click.echo(f"study {spec.name}: {counted(outcome.runs, 'run')} ({outcome.trained} trained now, "
               f"{outcome.skipped} already finished), {counted(outcome.swaps, 'swap matrix', 'swap matrices')} "
               f"computed -> {outcome.report}")


@cli.command()
@click.argument("study_dir", type=click.Path(file_okay=False))
def report(study_dir: str) -> None:
    """Redraw STUDY_DIR/report.md with its figures and tables from the study's saved files."""
    from rap.report import build_report

    click.echo(f"report: {build_report(study_dir)}")


@cli.command()
@click.argument("study_dirs", nargs=-1, required=True, type=click.Path(file_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="folder for summary.md, table1.csv and m2td3.csv")
def summary(study_dirs: tuple[str, ...], out_dir: str) -> None:
    """The paper's Table 1 and the M2TD3 table across STUDY_DIRS, read from their reports' tables (draw each
    with `rap report` first), each row's verdict from its bootstrap interval."""
    from rap.report.summary import write_summary

    click.echo(f"summary: {write_summary(study_dirs, out_dir)}")


def main() -> None:
    cli(prog_name="rap")


if __name__ == "__main__":
    main()
