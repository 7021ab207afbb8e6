"""`python -m rap_research`: the research tool's command line. Each subcommand parses its options and calls one
function of the package; a user's mistake is one line and exit code 2, as in the `rap` command (`RapGroup`)."""

from __future__ import annotations

from pathlib import Path

import click

from rap.cli.main import PRESET_CHOICES, RapGroup, env_option
from rap.util.errors import UserError

__all__ = ["cli", "main"]

LADDERS = "results/budget-ladder"  # where the committed ladders are (results/budget-ladder/README.md)
EXISTING_DIR = click.Path(exists=True, file_okay=False, path_type=Path)


def parse_seeds(text: str) -> tuple[int, ...]:
    from rap.experiments.spec import parse_seeds as parse  # rap.experiments loads JAX: not for --help

    return parse(text)


def _seeds(text: str | None) -> tuple[int, ...] | None:
    return None if text is None else parse_seeds(text)


def _measures(text: str) -> tuple[str, ...]:
    from rap_research.measures import check_measures

    return check_measures([part.strip() for part in text.split(",") if part.strip()])


def threads_option(default: int = 1):
    return click.option("--threads", "--physics-threads", "threads", type=click.IntRange(min=1), default=default,
                        show_default=True, help="MuJoCo threads of each evaluation (speed only, not results)")


def episodes_option():
    from rap_research.measures import LADDER_EPISODES

    return click.option("--episodes", type=click.IntRange(min=1), default=LADDER_EPISODES, show_default=True,
                        help="sampled episodes per setting (the ladders' 10; the studies use 20)")


def seeds_filter_option():
    return click.option("--seeds", default=None, metavar="0-4|0,2,5",
                        help="only these seeds [default: every seed of the folder]")


@click.group(cls=RapGroup, context_settings={"help_option_names": ["-h", "--help"]})
def cli() -> None:
    """Research experiments on rap's learning: budget ladders and the analyses that read them.

    Each subcommand answers one question and caches what it computes beside the runs it reads
    (src/rap_research/cache.py), so that it can be run again, stopped and continued, or shared between
    processes that work on different seeds."""


@cli.command()
@click.option("--name", required=True, help="the ladder's folder under --out")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("runs/ladder"),
              show_default=True, help=f"where ladder folders go (the committed ones: {LADDERS})")
@env_option("the robot", default="hopper", show_default=True)
@click.option("--num-adversaries", type=click.IntRange(min=0), default=3, show_default=True,
              help="0: PPO, 1: one adversary, n >= 2: RAP-n")
@click.option("--preset", type=click.Choice(PRESET_CHOICES), default="fast", show_default=True)
@click.option("--seeds", default="0-4", show_default=True, metavar="0-4|0,2,5",
              help="training seeds (choose on development seeds 0-4; report 5-9 only afterwards)")
@click.option("--budgets", default="1M,3M,5M", show_default=True, metavar="1M,5M|1000000,5000000",
              help="the rungs, in env steps (k and M allowed)")
@click.option("--set", "assignments", multiple=True, metavar="NAME=VALUE",
              help="a config field by name, after the preset, as `rap train --set` takes it (repeatable)")
@click.option("--config", "config_file", type=click.Path(dir_okay=False, exists=True), default=None,
              metavar="FILE.toml", help="settings from a TOML file, as `rap train --config` (examples/settings/); "
                                        "--set goes on top of it")
@episodes_option()
@click.option("--measures", default="nominal,grid,holdout,nominal_deterministic", show_default=True,
              help="what each rung measures: the studies' nominal, grid and holdout means (sampled actions) and "
                   "the nominal return with deterministic actions")
@threads_option()
def ladder(name, out, robot, num_adversaries, preset, seeds, budgets, assignments, config_file, episodes, measures,
           threads) -> None:
    """Does a configuration gain from budget? Train it and measure its delivered agent at each budget.

    Every seed climbs one run from rung to rung (a learning rate annealed over the run trains a run per rung).
    Each rung records the studies' measures of the delivered agent (DESIGN decision 12: the run's best
    validated agent, agent.onnx), that agent's action std and the last iterate's. Run the same command again to
    go on, here or in a clone: measured rungs are skipped, and an unfinished ladder's runs carry their
    checkpoints in git until every rung asked for is measured (src/rap_research/ladder.py)."""
    from rap.train.config import settings_from_command_line

    from rap_research.ladder import PUBLISHED_PPO_1M, LadderSpec, parse_budgets, run_ladder, summary_lines

    settings = settings_from_command_line(config_file, assignments)
    spec = LadderSpec(folder=out / name, robot=robot, num_adversaries=num_adversaries, preset=preset,
                      settings=settings, seeds=parse_seeds(seeds), budgets=parse_budgets(budgets), episodes=episodes,
                      measures=_measures(measures), physics_threads=threads)
    spec.config(spec.seeds[0], spec.budgets[0])  # a bad setting or robot is refused before anything is written
    click.echo(f"{name}: {robot} with {num_adversaries} adversaries, {preset} preset, settings {settings or 'none'}, "
               f"seeds {list(spec.seeds)}, budgets {[f'{b:,}' for b in spec.budgets]}, {episodes} episodes per "
               "setting")
    summary = run_ladder(spec, click.echo)
    for line in summary_lines(summary):
        click.echo(line)
    if num_adversaries == 0 and 1_000_000 in spec.budgets and robot in PUBLISHED_PPO_1M:
        click.echo(f"published PPO at 1M, training-episode returns (docs/REFERENCE.md section 6): "
                   f"{PUBLISHED_PPO_1M[robot]}")


@cli.command()
@click.argument("folder", type=EXISTING_DIR)
def summary(folder: Path) -> None:
    """A ladder folder's rungs over its seeds, as `ladder` prints them at its end, from its ladder.json files."""
    from rap_research.ladder import folder_summary, summary_lines

    for line in summary_lines(folder_summary(folder)):
        click.echo(line)


@cli.command()
@click.argument("candidate", type=EXISTING_DIR)
@click.argument("baseline", type=EXISTING_DIR)
@click.option("--budget", required=True, help="the rung, in env steps (k and M allowed)")
@click.option("--seeds", default=None, metavar="0-4|0,2,5", help="[default: every seed both have at the rung]")
def compare(candidate: Path, baseline: Path, budget: str, seeds: str | None) -> None:
    """Two ladders at one rung, paired seed by seed: a candidate against a baseline."""
    from rap_research.ladder import compare_lines, parse_budgets

    (rung,) = parse_budgets(budget)
    for line in compare_lines(candidate, baseline, rung, _seeds(seeds)):
        click.echo(line)


@cli.command()
@click.argument("folder", type=EXISTING_DIR)
@click.option("--budgets", default=None, metavar="LOW,HIGH", help="the two rungs [default: the lowest and highest]")
@click.option("--eval-seeds", default="0-9", show_default=True, help="the evaluation seeds to draw")
@click.option("--measures", default="nominal,holdout,nominal_deterministic", show_default=True)
@seeds_filter_option()
@episodes_option()
@threads_option()
def draws(folder, budgets, eval_seeds, measures, seeds, episodes, threads) -> None:
    """How much of a ladder's change between two rungs is the evaluation's own draw? Its rung agents on other
    evaluation seeds (seed 0 must give the ladder's own figures)."""
    from rap_research.draws import rung_draws
    from rap_research.ladder import parse_budgets

    rung_draws(folder, None if budgets is None else parse_budgets(budgets), list(parse_seeds(eval_seeds)),
               _measures(measures), _seeds(seeds), episodes, threads, click.echo)


@cli.command()
@click.argument("folder", type=EXISTING_DIR)
@click.option("--rules", default="4x3,11x1,4x8", show_default=True, metavar="PxE[+M],...",
              help="P x P validation sub-grid, E episodes a cell, a later agent replaces the kept one when it "
                   "scores more than M above it; the first rule is the baseline of the paired differences")
@seeds_filter_option()
@episodes_option()
@threads_option()
def choose(folder, rules, seeds, episodes, threads) -> None:
    """Which rule should choose a run's delivered agent? Rules compared on a ladder's kept validated agents
    (a ladder trained with --set validation_keep_agents=true)."""
    from rap_research.choose import choose_validated

    choose_validated(folder, [rule.strip() for rule in rules.split(",") if rule.strip()], _seeds(seeds), threads,
                     episodes, click.echo)


@cli.command()
@click.argument("folder", type=EXISTING_DIR)
@seeds_filter_option()
def curve(folder, seeds) -> None:
    """How a ladder's own iterates move with budget: validation and training return per million env steps, read
    from its runs' metrics.csv."""
    from rap_research.curve import validation_curve

    validation_curve(folder, _seeds(seeds), click.echo)


@cli.command()
@click.argument("run", type=EXISTING_DIR)
@click.option("--agent", default="agent_last.onnx", show_default=True, help="the agent file in the run directory")
@click.option("--nudges", type=int, default=8, show_default=True, help="k = 0 .. NUDGES-1: actions times 1 + k * 1e-7")
def nudge(run, agent, nudges) -> None:
    """How much of a validation's noise no seed removes: one agent on its run's validation episodes, its actions
    nudged by a relative 1e-7."""
    from rap_research.nudge import validation_noise

    validation_noise(run, agent, nudges, click.echo)


@cli.command()
@click.argument("runs", nargs=-1, required=True, type=EXISTING_DIR)
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True)
@click.option("--adversaries", is_flag=True,
              help="also each adversary's return and pushes, and the return against its mean push")
@click.option("--agent", type=click.Path(dir_okay=False, exists=True), default=None,
              help="evaluate this ONNX agent instead of the run's agent.onnx (one run only)")
def gain(runs, episodes, adversaries, agent) -> None:
    """Does an agent expect weaker actuators than the robot has? Its nominal return with its actions scaled
    down (REFERENCE 14)."""
    from rap_research.gain import gain_probe

    if agent is not None and len(runs) != 1:
        raise UserError("--agent replaces one run's agent: give one run directory")
    for run in runs:
        gain_probe(str(run), episodes, adversaries, click.echo, agent)


@cli.command("study-curves")
@click.argument("studies", nargs=-1, required=True, type=EXISTING_DIR)
@env_option("the robot whose runs are drawn", default="hopper", show_default=True)
@click.option("--methods", default="ppo,rap3", show_default=True, help="method folders under runs/ROBOT")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="path without suffix: writes OUT.png and OUT.csv")
def study_curves(studies, robot, methods, out) -> None:
    """Training curves of several studies on one figure: the training return against env steps (log axis), a
    colour per method and a line style per study (made for the paper preset's study beside the fast one's)."""
    from rap_research.studies import write_study_curves

    write_study_curves(list(studies), robot, [m.strip() for m in methods.split(",") if m.strip()], out, click.echo)


@cli.command()
@click.argument("study", type=EXISTING_DIR)
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="CSV path [default: STUDY/holdout_bands.csv]")
def bands(study, out) -> None:
    """Each seed's mean on each holdout test beside the paper's mean +- its spread, and whether it is inside."""
    from rap_research.studies import write_holdout_bands

    write_holdout_bands(study, out, click.echo)


def main() -> None:
    cli(prog_name="python -m rap_research")
