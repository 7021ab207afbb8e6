"""Training throughput, updates included, against the physics-only rate of the same batch, in one process.

1. Hopper, RAP with 3 adversaries, `fast` preset (32 envs x 64 steps per iteration): env steps per second of
   whole training iterations (the compiled rollout step for the agent and the adversaries, GAE, both PPO
   updates at once), against `mujoco.rollout` stepping the same number of envs on the same threads
   (benchmarks/physics_baseline.py). Printed twice: the medians of separate repeats (the figure since issue 9),
   and the median over `iterations x repeats` iterations each timed between two physics-only runs of the batch
   (`time_interleaved`, 128 steps each), which pairs every iteration with the machine's speed at that moment:
   the first line moves by +-0.1 from one command to the next with the baseline's draw, the second by +-0.03.
2. The wall time of n = 11 adversaries against n = 1 for the same number of steps: the population is a tensor
   axis, so RAP-11 should cost about what RAP-1 costs (DESIGN decision 2).
3. With `--paper`: the same ratio for the `paper` preset (100 envs x 1000 steps = 100k samples per iteration),
   each training iteration timed between two physics-only runs of the batch (`time_interleaved`); the
   median over iterations is reported.
4. With `--force`: RAP-3 with force adversaries (`--adversary force`, Hopper's default: the torso pushed in x and
   z, rap.envs.adversaries) against RAP-3 with the paper's action adversaries, interleaved: the ratio of their
   training rates (issue 12 asks for force within 10% of action).
5. With `--set NAME=VALUE` (repeatable, as `rap train --set` takes them): RAP-3 `fast` with those settings,
   timed interleaved with the plain `fast` RAP-3 and the physics of item 1, so that a candidate default's ratio
   (issue 23 asks for >= 0.55) stands beside today's default's from the same command.
6. With `--full-run`: the wall time of a whole `rap train` of RAP-3 Hopper, `fast` preset, 1M env steps,
   compilation, checkpoints and export included (`rap.train.start_run` into a temporary folder).

Runs are interleaved and the medians reported, so that load on a shared machine hits every variant alike; each
timed trainer first runs one warm-up iteration (compilation, first-touch allocations).

    python benchmarks/train_throughput.py [--iterations 4] [--repeats 3] [--phases] [--lockstep] [--paper] [--force]
                                         [--full-run] [--only-paper] [--only-force] [--set NAME=VALUE ...]

Each paper iteration prints its own ratio and the hypervisor's steal while it and its physics ran, and the
command ends with the steal over all of it (`physics_baseline.StealMeter`): on a shared virtual machine a burst
of steal slows the two-thread physics far more than the updates, so a ratio taken under it says more about the
machine than the code.

`--phases` also prints where an iteration's time goes for n = 1 and n = 11 (rollout, physics within it, update),
from the timing columns `Trainer.iterate` writes into metrics.csv. `--lockstep` also times n = 11 with the
population's update in the lockstep layout (one row per member, `Learner.num_rows = P`), interleaved with the
others: the baseline of the packed rows (`rap.ppo.update`), in the same process.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time

import jax
import numpy as np

from rap.train.config import check_settings, make_config
from rap.train.loop import Trainer
from rap.train.run import start_run
from rap.train.settings import parse_assignment

from physics_baseline import StealMeter, steal_text, time_rollout


def time_training(num_adversaries: int, iterations: int, preset: str = "fast", adversary_kind: str = "action",
                  lockstep: bool = False, settings: dict | None = None) -> tuple[float, float, list[dict]]:
    """(env steps per second, wall seconds, metrics rows) over `iterations` iterations after one warm-up;
    `lockstep`: the population's update with one row per member (R = P), the layout before packed rows;
    `settings`: `rap train --set` values on top of the preset."""
    trainer = Trainer(make_config("hopper", num_adversaries=num_adversaries, preset=preset, total_steps=10**9,
                                  seed=0, adversary_kind=adversary_kind, settings=settings or None))
    if lockstep and trainer.adversaries is not None:
        trainer.adversaries.num_rows = num_adversaries
    trainer.iterate()
    start = time.perf_counter()
    rows = [trainer.iterate() for _ in range(iterations)]
    elapsed = time.perf_counter() - start
    trainer.close()
    return iterations * trainer.config.samples_per_iteration / elapsed, elapsed, rows


PAPER_PHYSICS_STEPS = 200  # 200 steps of the 100 envs, about 1.5 s: long enough to average, short enough to repeat
FAST_PHYSICS_STEPS = 128  # 128 steps of the 32 envs, about 0.25 s: an iteration's rollout is 64


def paper_config():
    """RAP-3 Hopper with the `paper` preset, the configuration the paper ratio is measured on."""
    return make_config("hopper", num_adversaries=3, preset="paper", total_steps=10**9, seed=0)


def fast_config():
    """RAP-3 Hopper with the `fast` preset (today's default), the configuration the fast ratio is measured on."""
    return make_config("hopper", num_adversaries=3, preset="fast", total_steps=10**9, seed=0)


def time_interleaved(config, iterations: int, physics_steps: int) -> list[dict]:
    """Training iterations of `config`, each between two physics-only runs of the same batch in the same process.

    Each iteration's ratio is its training rate over the mean of the physics rates just before and just after
    it (`physics_steps` steps each), so that the machine's drift (a third between runs minutes apart on a shared
    VM) falls on both sides of the ratio alike. The baseline's random controls are not the policy's gait, so the
    iteration's own `sim.step` time over its wall time (``share``: the same batch's physics, with the
    observation, reward and resets, at the same moment) is returned beside it. Returns per iteration: ``rate``,
    ``physics``, ``ratio``, ``share``, ``steal`` and its metrics ``row``.
    """
    trainer = Trainer(config)
    trainer.iterate()  # warm-up: compilation, first-touch allocations

    def physics_rate() -> float:
        return time_rollout(config.robot, config.num_envs, config.physics_threads, physics_steps)

    before, out = physics_rate(), []
    for _ in range(iterations):
        with StealMeter() as steal:
            start = time.perf_counter()
            row = trainer.iterate()
            seconds = time.perf_counter() - start
            after = physics_rate()
        physics, rate = (before + after) / 2, config.samples_per_iteration / seconds
        out.append(dict(rate=rate, physics=physics, ratio=rate / physics, share=row["physics_seconds"] / seconds,
                        steal=steal.fraction, row=row))
        before = after
    trainer.close()
    return out


def time_paper_interleaved(iterations: int) -> list[dict]:
    """`time_interleaved` for RAP-3 `paper` iterations (100k samples each)."""
    return time_interleaved(paper_config(), iterations, PAPER_PHYSICS_STEPS)


def phases_of(rows: list[dict], samples_per_iteration: int) -> dict[str, float]:
    phases = {name: float(np.mean([row[f"{name}_seconds"] for row in rows])) for name in ("rollout", "physics",
                                                                                          "update")}
    phases["iteration"] = float(np.mean([samples_per_iteration / row["steps_per_second"] for row in rows]))
    return phases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--phases", action="store_true", help="also print the per-phase breakdown, n = 1 and 11")
    parser.add_argument("--paper", action="store_true", help="also measure the paper preset (slow: 100k/iteration)")
    parser.add_argument("--force", action="store_true", help="also compare RAP-3 force adversaries with action ones")
    parser.add_argument("--full-run", action="store_true", help="also time a whole 1M-step RAP-3 fast run")
    parser.add_argument("--only-force", action="store_true", help="measure only the --force comparison")
    parser.add_argument("--only-paper", action="store_true", help="measure only the paper preset (--paper alone)")
    parser.add_argument("--set", dest="assignments", action="append", default=[], metavar="NAME=VALUE",
                        help="also time fast RAP-3 with these settings, interleaved with the plain preset")
    parser.add_argument("--lockstep", action="store_true",
                        help="also time n = 11 with the lockstep update (R = P), interleaved with the packed one")
    args = parser.parse_args()
    args.settings = check_settings(dict(parse_assignment(text) for text in args.assignments), from_text=True)
    with StealMeter() as steal:
        measure(args)
    print(f"the hypervisor's steal over the whole command: {steal_text(steal.fraction)} (figures taken under "
          "more than a few percent are the machine's, not the code's)")


def measure(args: argparse.Namespace) -> None:
    config = make_config("hopper", num_adversaries=3, preset="fast")
    print(f"# train_throughput: hopper, fast preset: {config.num_envs} envs x {config.rollout_len} steps = "
          f"{config.samples_per_iteration} samples/iteration, {config.agent.epochs} epochs x "
          f"minibatch {config.agent.minibatch_size}, {config.physics_threads} physics threads; "
          f"{args.iterations} iterations x {args.repeats} interleaved repeats (medians); {platform.machine()}, "
          f"jax {jax.__version__}")
    if args.force or args.only_force:
        kinds: dict[str, list[float]] = {"action": [], "force": []}
        for _ in range(args.repeats):
            for kind in kinds:
                kinds[kind].append(time_training(3, args.iterations, adversary_kind=kind)[0])
        action, force = np.median(kinds["action"]), np.median(kinds["force"])
        print(f"fast RAP-3, force adversaries (torso, x and z): {force:,.0f} env steps/s; action adversaries: "
              f"{action:,.0f}; ratio force/action {force / action:.2f}")
        if args.only_force:
            return
    if not args.only_paper:
        rates = {"rap3": [], "physics": [], "settings": []}
        variants = (1, 11, "11-lockstep") if args.lockstep else (1, 11)
        walls = {n: [] for n in variants}
        rows = {n: [] for n in variants}
        for _ in range(args.repeats):
            rates["rap3"].append(time_training(3, args.iterations)[0])
            rates["physics"].append(time_rollout("hopper", config.num_envs, config.physics_threads, 300))
            if args.settings:
                rates["settings"].append(time_training(3, args.iterations, settings=args.settings)[0])
            for n in variants:
                _, wall, n_rows = time_training(11 if n == "11-lockstep" else n, args.iterations,
                                                lockstep=n == "11-lockstep")
                walls[n].append(wall)
                rows[n].extend(n_rows)
        rap3, physics = np.median(rates["rap3"]), np.median(rates["physics"])
        wall1, wall11 = np.median(walls[1]), np.median(walls[11])
        print(f"fast RAP-3 training: {rap3:,.0f} env steps/s; physics only (mujoco.rollout, same batch): "
              f"{physics:,.0f}; ratio {rap3 / physics:.2f}")
        if args.settings:
            candidate = np.median(rates["settings"])
            print(f"fast RAP-3 with {args.settings}: {candidate:,.0f} env steps/s; ratio to physics "
                  f"{candidate / physics:.2f}; to the plain preset {candidate / rap3:.2f}")
        # the same ratio with each iteration between two physics runs: the baseline's draw, which moves the
        # line above by +-0.1 from one command to the next (BENCHMARKS.md), falls on both sides of each ratio
        items = time_interleaved(fast_config(), args.iterations * args.repeats, FAST_PHYSICS_STEPS)
        ratios, shares = [item["ratio"] for item in items], [item["share"] for item in items]
        print(f"fast RAP-3, each iteration between two physics-only runs of its batch: ratio, median of "
              f"{len(items)} iterations: {np.median(ratios):.2f} (quartiles {np.quantile(ratios, 0.25):.2f}-"
              f"{np.quantile(ratios, 0.75):.2f}); sim.step's share of the iteration, median {np.median(shares):.2f}")
        print(f"wall time for {args.iterations} iterations: n=1 {wall1:.2f} s, n=11 {wall11:.2f} s; "
              f"ratio n=11/n=1 {wall11 / wall1:.2f}")
        if args.lockstep:
            lockstep = np.median(walls["11-lockstep"])
            print(f"n=11 with the lockstep update (R = 11): {lockstep:.2f} s; ratio to n=1 {lockstep / wall1:.2f}; "
                  f"packed / lockstep {wall11 / lockstep:.2f}")
        if args.phases:
            for n in variants:
                phases = phases_of(rows[n], config.samples_per_iteration)
                print(f"phases, n={n}: " + ", ".join(f"{name} {seconds:.3f} s" for name, seconds in phases.items()))
    if args.paper or args.only_paper:
        paper = paper_config()
        ratios, shares, rates, physics_rates, paper_rows = [], [], [], [], []
        for repeat in range(args.repeats):
            for item in time_paper_interleaved(max(1, args.iterations // 2)):
                ratios.append(item["ratio"])
                shares.append(item["share"])
                rates.append(item["rate"])
                physics_rates.append(item["physics"])
                paper_rows.append(item["row"])
                # each iteration's own ratio, with the steal it met: a burst skews the ratio it falls in
                print(f"  paper repeat {repeat}: training {item['rate']:,.0f}, physics only {item['physics']:,.0f} "
                      f"(before and after), ratio {item['ratio']:.2f}; sim.step's share of the iteration "
                      f"{item['share']:.2f} ({steal_text(item['steal'])})")
        print(f"paper RAP-3 training ({paper.num_envs} envs x {paper.rollout_len} steps): {np.median(rates):,.0f} "
              f"env steps/s; physics only: {np.median(physics_rates):,.0f}; ratio, median of {len(ratios)} "
              f"iterations: {np.median(ratios):.2f} (quartiles {np.quantile(ratios, 0.25):.2f}-"
              f"{np.quantile(ratios, 0.75):.2f}); sim.step's share, median {np.median(shares):.2f}")
        phases = phases_of(paper_rows, paper.samples_per_iteration)
        print("phases, paper n=3: " + ", ".join(f"{name} {seconds:.3f} s" for name, seconds in phases.items()))
    if args.full_run:
        run_config = make_config("hopper", num_adversaries=3, preset="fast", total_steps=1_000_000, seed=0)
        with tempfile.TemporaryDirectory() as folder, StealMeter() as run_steal:
            start = time.perf_counter()
            start_run(run_config, f"{folder}/run", progress=False)
            wall = time.perf_counter() - start
        steps = run_config.num_iterations * run_config.samples_per_iteration
        print(f"full run: rap train hopper RAP-3 fast, {steps:,} env steps: {wall:.1f} s wall, compilation and "
              f"export included ({steal_text(run_steal.fraction)})")


if __name__ == "__main__":
    main()
