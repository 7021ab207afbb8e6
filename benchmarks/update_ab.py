"""The PPO update of this tree against the same update of another commit, interleaved in one process.

Machine speed on a shared 2-core VM drifts by a third between runs (docs/research/speed-history.md, "How to measure
on this machine"), so two trees timed one after the other compare the machine's moods. This loads the baseline
commit's `rap/ppo/update.py` (`git show COMMIT:src/rap/ppo/update.py`) as a second module beside this tree's, and
times both on the same batches, alternating: for each n in `--members` (0: the agent of a PPO run, P = 1; n >= 1:
the population of a RAP-n run), a Hopper `fast` trainer (seed 0, one physics thread) runs `--warmup` iterations, the
learner's batches of the next `--batches` iterations are kept, and each is updated by both modules `--repeats` times
(the first round, which compiles, is not counted). Printed per n: the median wall time of an update in each and
their ratio. The baseline module is only the update; everything it imports (losses, networks, optimizer) is this
tree's, so a commit whose update needs another tree's helpers cannot be compared this way.

    python benchmarks/update_ab.py --baseline 5d3f53a [--members 0 3 11] [--warmup 20] [--batches 4] [--repeats 6]

One thread each (`taskset -c 1` recommended, as for benchmarks/update_cost.py).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import jax

import rap.ppo.update as current

from update_packing import collect_batches

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def baseline_module(commit: str):
    """The commit's `rap.ppo.update`, loaded as a module of its own (named `update_at_<commit>`)."""
    source = subprocess.run(["git", "-C", ROOT, "show", f"{commit}:src/rap/ppo/update.py"], capture_output=True,
                            text=True)
    if source.returncode != 0:
        sys.exit(f"update_ab: cannot read src/rap/ppo/update.py at {commit!r}: {source.stderr.strip()}")
    name = f"update_at_{commit}"
    path = os.path.join(tempfile.mkdtemp(prefix="rap-update-ab-"), f"{name}.py")
    with open(path, "w") as handle:
        handle.write(source.stdout)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while the class is made
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", required=True, help="the commit whose update is the baseline")
    parser.add_argument("--members", type=int, nargs="+", default=[0, 3, 11])
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--batches", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=6)
    args = parser.parse_args()
    baseline = baseline_module(args.baseline)
    print(f"# update_ab: this tree's rap.ppo.update against {args.baseline}'s, interleaved on the same batches; "
          f"{args.batches} batches x {args.repeats - 1} timed rounds; {platform.machine()}, affinity "
          f"{sorted(os.sched_getaffinity(0))}, jax {jax.__version__}")
    for num_adversaries in args.members:
        learner, batches = collect_batches(num_adversaries, args.warmup, args.batches)
        rows = current.rows_per_step(learner.num_members)
        seconds = {"baseline": [], "this tree": []}
        for round_index in range(args.repeats):
            for name, module in (("baseline", baseline), ("this tree", current)):
                for batch in batches:
                    start = time.perf_counter()
                    jax.block_until_ready(module.ppo_update(learner.state, batch, jax.random.PRNGKey(0),
                                                            learner.learning_rate, spec=learner.spec,
                                                            hp=learner.hyperparams, num_rows=rows))
                    if round_index:
                        seconds[name].append(time.perf_counter() - start)
        old, new = statistics.median(seconds["baseline"]), statistics.median(seconds["this tree"])
        who = f"RAP-{num_adversaries} population" if num_adversaries else "PPO agent"
        print(f"{who} (P = {learner.num_members}, R = {rows}): baseline {1e3 * old:.1f} ms, this tree "
              f"{1e3 * new:.1f} ms per update; this tree / baseline {new / old:.2f}")


if __name__ == "__main__":
    main()
