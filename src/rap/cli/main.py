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
def robots() -> None:
    """List the robots with their RAP facts (adversary strength, ranges, holdouts)."""
    from rap.envs.robots import ROBOTS

    for robot in ROBOTS.values():
        holdouts = " ".join(f"{name}={','.join(map(str, geoms))}" for name, geoms in robot.holdouts)
        click.echo(f"{robot.name:<12} {robot.gymnasium_id:<15} eps={robot.adversary_strength:<5} "
                   f"mass={robot.mass_range} friction={robot.friction_range} holdouts: {holdouts}")


def main() -> None:
    cli(prog_name="rap")


if __name__ == "__main__":
    main()
