"""The `rap` command line: thin, each command parses its options and calls one function."""

from __future__ import annotations

import sys

import click

ROBOT_CHOICES = ("hopper", "halfcheetah", "ant")


class RapGroup(click.Group):
    """Turns the library's ValueErrors into a one-line error and exit code 2, never a traceback."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except (ValueError, FileNotFoundError, FileExistsError) as error:
            click.echo(f"rap: error: {error}", err=True)
            sys.exit(2)


@click.group(cls=RapGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="rap-rl")
def cli() -> None:
    """Robust RL with adversarial populations (RAP): train robust MuJoCo policies and measure robustness."""


@cli.command()
@click.option("--env", "robot", type=click.Choice(ROBOT_CHOICES), default="hopper", show_default=True)
@click.option("--num-envs", type=int, default=64, show_default=True)
@click.option("--steps", type=int, default=500, show_default=True, help="agent steps per env")
@click.option("--threads", type=int, default=None, help="physics threads (default: all cores, at most 8)")
@click.option("--adversary/--no-adversary", default=True, show_default=True,
              help="add a random adversary action of the robot's strength")
@click.option("--seed", type=int, default=0, show_default=True)
def simulate(robot: str, num_envs: int, steps: int, threads: int | None, adversary: bool, seed: int) -> None:
    """Step the batched simulator with random actions and report env steps per second."""
    from rap.sim.run import simulate_random

    report = simulate_random(robot, num_envs=num_envs, steps=steps, num_threads=threads, adversary=adversary,
                             seed=seed)
    click.echo(report)


@cli.command()
@click.option("--env", "robot", type=click.Choice(ROBOT_CHOICES), help="the robot to train")
@click.option("--num-adversaries", type=int, default=0, show_default=True,
              help="0: plain PPO; 1: one adversary; n >= 2: RAP with a population of n")
@click.option("--total-steps", type=int, default=1_000_000, show_default=True, help="env steps to train for")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", "out_dir", type=click.Path(file_okay=False), help="the run directory (must not exist)")
@click.option("--preset", default="fast", show_default=True,
              help="fast (small budgets on a laptop) or paper (REFERENCE 2 exactly)")
@click.option("--domain-randomization", is_flag=True, help="the DR baseline: a grid cell per episode, no adversary")
@click.option("--friction-range", type=click.Choice(["good", "bad"]), default=None,
              help="HalfCheetah's friction range for DR and evaluation (default: bad, as released)")
@click.option("--num-envs", type=int, default=None, help="override the preset's number of envs")
@click.option("--rollout-len", type=int, default=None, help="override the preset's steps per env per iteration")
@click.option("--physics-threads", type=int, default=None, help="MuJoCo threads (default 2)")
@click.option("--checkpoint-every", type=int, default=None, help="iterations between checkpoints")
@click.option("--no-bootstrap-truncation", is_flag=True,
              help="treat the time limit as terminal, as the released code did")
@click.option("--resume", "resume_dir", type=click.Path(file_okay=False), default=None,
              help="continue the run in this directory from its last checkpoint")
@click.option("--quiet", is_flag=True, help="no progress bar")
def train(robot, num_adversaries, total_steps, seed, out_dir, preset, domain_randomization, friction_range,
          num_envs, rollout_len, physics_threads, checkpoint_every, no_bootstrap_truncation, resume_dir,
          quiet) -> None:
    """Train an agent (with 0, 1 or n adversaries, or domain randomization) and export its policies."""
    from rap.train.config import make_config
    from rap.train.run import resume_run, start_run

    if resume_dir is not None:
        if robot is not None or out_dir is not None:
            raise ValueError("--resume DIR continues a run with its own config; give no --env or --out with it")
        run_dir = resume_run(resume_dir, progress=not quiet)
    else:
        if robot is None or out_dir is None:
            raise ValueError("give --env ROBOT and --out DIR (or --resume DIR to continue a run)")
        overrides = {key: value for key, value in dict(num_envs=num_envs, rollout_len=rollout_len,
                                                       physics_threads=physics_threads,
                                                       checkpoint_every=checkpoint_every).items()
                     if value is not None}
        if no_bootstrap_truncation:
            overrides["bootstrap_truncation"] = False
        config = make_config(robot, num_adversaries=num_adversaries, total_steps=total_steps, seed=seed,
                             preset=preset, domain_randomization=domain_randomization,
                             friction_range=friction_range, **overrides)
        run_dir = start_run(config, out_dir, progress=not quiet)
    click.echo(f"run finished: {run_dir} (agent.onnx, policy.json, metrics.csv)")


@cli.command()
def robots() -> None:
    """List the robots with their RAP facts (adversary strength, ranges, holdouts)."""
    from rap.envs.robots import ROBOTS

    for robot in ROBOTS.values():
        holdouts = " ".join(f"{name}={','.join(map(str, geoms))}" for name, geoms in robot.holdouts)
        click.echo(f"{robot.name:<12} {robot.gymnasium_id:<15} eps={robot.adversary_strength:<5} "
                   f"mass={robot.mass_range} friction={robot.friction_range} holdouts: {holdouts}")


@cli.command("eval")
@click.argument("run_dir", required=False)
@click.option("--suite", required=True,
              help="nominal, grid, holdout, adversaries (the run's own, each in turn), all (those four), or attack "
                   "(fresh adversaries trained against the frozen agent)")
@click.option("--episodes", type=int, default=None, help="episodes per setting (per adversary) [default: 20]")
@click.option("--stochastic", is_flag=True, help="sample a ~ N(mean, exp(log_std)) each step (the paper's rollouts)")
@click.option("--friction-range", default=None, help="named friction range: good or bad (HalfCheetah)")
@click.option("--seed", type=int, default=0, show_default=True, help="seeds reset noise and action noise")
@click.option("--policy", default=None, help="evaluate this ONNX policy (agent.onnx contract) instead of a run")
@click.option("--env", "robot", default=None, help="the robot a --policy acts on: hopper, halfcheetah or ant")
@click.option("--out", default=None, help="results folder [default: RUN_DIR/eval; required with --policy]")
@click.option("--threads", type=int, default=None, help="physics threads (default: all cores, at most 8)")
@click.option("--attack-steps", type=int, default=200_000, show_default=True,
              help="attack suite: env steps each fresh adversary trains for")
@click.option("--attack-seeds", type=int, default=3, show_default=True,
              help="attack suite: number of fresh adversaries (seeds)")
def eval_(run_dir: str | None, suite: str, episodes: int | None, stochastic: bool, friction_range: str | None,
          seed: int, policy: str | None, robot: str | None, out: str | None, threads: int | None,
          attack_steps: int, attack_seeds: int) -> None:
    """Evaluate a run (or an ONNX policy) on robustness suites; writes <suite>.csv, <suite>.json (and grid.png)."""
    from rap.eval.commands import eval_command

    for line in eval_command(run_dir, suite=suite, policy=policy, robot=robot, out=out, episodes=episodes,
                             stochastic=stochastic, friction_range=friction_range, seed=seed, num_threads=threads,
                             attack_steps=attack_steps, attack_seeds=attack_seeds):
        click.echo(line)


@cli.command()
@click.argument("run_dirs", nargs=-1, required=True)
@click.option("--out", required=True, help="folder for swap.csv, swap_long.csv, swap.png")
@click.option("--episodes", type=int, default=None, help="episodes per adversary [default: 20]")
@click.option("--stochastic", is_flag=True, help="sample actions instead of taking the mean")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--threads", type=int, default=None, help="physics threads (default: all cores, at most 8)")
def swap(run_dirs: tuple[str, ...], out: str, episodes: int | None, stochastic: bool, seed: int,
         threads: int | None) -> None:
    """Swap matrix: the agent of each run against the adversaries of every run (rows agent, columns adversary)."""
    from rap.eval.commands import swap_command

    for line in swap_command(list(run_dirs), out=out, episodes=episodes, stochastic=stochastic, seed=seed,
                             num_threads=threads):
        click.echo(line)


@cli.command()
@click.argument("study")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="the study directory (created; re-running the same command continues it)")
@click.option("--seeds", default=None, help="0,1,2 or 0-4 [default: the study's, 0-9 as in the paper]")
@click.option("--total-steps", type=int, default=None,
              help="env steps per run [default: the study file's, else 1M with fast and 70M with paper]")
@click.option("--preset", default=None, help="fast or paper [default: the study file's, else fast]")
@click.option("--select-hparams", is_flag=True, default=None,
              help="first choose (GAE lambda, lr) per method on the validation grid (REFERENCE 2 grids, seed 0)")
@click.option("--episodes", type=int, default=None, help="evaluation episodes per setting [default: 20]")
@click.option("--backend", default="local", show_default=True,
              help="local (this machine) or ray (tasks on an existing cluster, see --address)")
@click.option("--address", default=None, help="the Ray cluster's HOST:PORT (with --backend ray)")
@click.option("--workers", type=int, default=None, help="local backend: runs at a time, in subprocesses [default 1]")
@click.option("--quiet", is_flag=True, help="no progress bars or per-run lines")
def experiment(study, out_dir, seeds, total_steps, preset, select_hparams, episodes, backend, address, workers,
               quiet) -> None:
    """Run a STUDY (paper-main, hopper-main, adversary-sweep, cheetah-dr-ranges, or a study JSON file) into
    --out: train and evaluate every run, swap matrices, then report.md."""
    from rap.experiments import StudyFailed, load_study, run_study

    spec = load_study(study, seeds=seeds, total_steps=total_steps, preset=preset, episodes=episodes,
                      select_hparams=select_hparams)
    try:
        outcome = run_study(spec, out_dir, backend=backend, address=address, workers=workers, progress=not quiet,
                            log=(lambda line: None) if quiet else None)
    except StudyFailed as failure:
        click.echo(f"rap: error: {failure}", err=True)
        sys.exit(1)
    click.echo(f"study {spec.name}: {outcome.runs} runs ({outcome.trained} trained now, {outcome.skipped} already "
               f"finished), {outcome.swaps} swap matrices computed -> {outcome.report}")


@cli.command()
@click.argument("study_dir", type=click.Path(file_okay=False))
def report(study_dir: str) -> None:
    """Redraw STUDY_DIR/report.md with its figures and tables from the study's saved files."""
    from rap.report import build_report

    click.echo(f"report: {build_report(study_dir)}")


def main() -> None:
    cli(prog_name="rap")


if __name__ == "__main__":
    main()
