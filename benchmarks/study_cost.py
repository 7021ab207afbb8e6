"""What a study cost, against what `rap experiment --plan` priced it at (issue 38: each study's wall time and
CPU-hours against its plan).

Measured, from the files the study wrote into its folder:
  (a) training: each run's `done.json` `wall_seconds` (a resumed run's counts its training only, never the
      time it stood still);
  (b) evaluation (its attackers' training included): each `eval/<suite>.json`'s `timing.wall_seconds` where the
      file has it (rap writes it since 25 Dec 2026, rap.eval.tables.suite_summary). Older files lack it, and
      then a suite's time is the step from the file written before it (the run's `done.json`, or the suite
      before) to its own JSON. File times hold only in the working tree where the study ran (a clone's files
      carry the time of the checkout), and a step longer than --gap seconds is the study standing still between
      two sessions (or a suite added to a finished run later): it is left out and counted, and the line says so;
  (c) swap matrices: `runs.json`'s `timing.wall_seconds` where it has it, else the step from the last file
      written before each matrix's folder to its last file.
The plan: `rap.experiments.plan.plan_study` of the same study file with today's rates, job by job. Its "CPU-h"
counts the CPUs a job holds (2 on a 2-CPU node); one run a core, as these studies ran (`--workers 1`, physics
on one thread), takes a job's wall time of one core, so the plan's job hours are what (a)+(b) measure.

    python benchmarks/study_cost.py results/halfcheetah-5m.json results/halfcheetah-5m [--gap 600]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from collections import Counter, defaultdict
from pathlib import Path

from rap.experiments.plan import plan_study
from rap.experiments.spec import load_study


def _mtime(path: Path) -> float:
    return path.stat().st_mtime


def run_cost(run_dir: Path, gap: float) -> dict:
    """One run: training seconds, evaluation seconds (measured or from file times), and the steps left out."""
    done = run_dir / "done.json"
    if not done.is_file():
        return {"finished": False}
    training = float(json.loads(done.read_text())["wall_seconds"])
    suites = sorted((run_dir / "eval").glob("*.json"), key=_mtime)
    evaluation, left_out, timed, from_files = 0.0, [], 0, 0
    before = _mtime(done)
    for path in suites:
        summary = json.loads(path.read_text())
        step = _mtime(path) - before
        before = max(before, _mtime(path))
        if "timing" in summary:
            evaluation += float(summary["timing"]["wall_seconds"])
            timed += 1
        elif 0 <= step <= gap:
            evaluation += step
            from_files += 1
        else:
            left_out.append(path.stem)
    return {"finished": True, "training": training, "evaluation": evaluation, "left_out": left_out,
            "timed": timed, "from_files": from_files}


def swap_costs(study_dir: Path, gap: float) -> dict[str, float | None]:
    """Each swap matrix's seconds (None where the step is longer than `gap`), by `<env>/<method>`."""
    everything = sorted(_mtime(p) for p in study_dir.rglob("*") if p.is_file() and "swap" not in p.parts)
    costs = {}
    for folder in sorted(p for p in (study_dir / "swap").glob("*/*") if p.is_dir()):
        times = [_mtime(p) for p in folder.rglob("*") if p.is_file()]
        record = json.loads((folder / "runs.json").read_text()) if (folder / "runs.json").is_file() else {}
        if "timing" in record:  # written by rap since 25 Dec 2026 (rap.experiments.runs.run_swap)
            costs[f"{folder.parent.name}/{folder.name}"] = float(record["timing"]["wall_seconds"])
            everything = sorted([*everything, *times])
            continue
        first, last = min(times), max(times)
        earlier = [t for t in everything if t < first]
        step = last - earlier[-1] if earlier else None
        costs[f"{folder.parent.name}/{folder.name}"] = step if step is not None and step <= gap else None
        everything = sorted([*everything, *times])
    return costs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("study_file", help="the study file, e.g. results/halfcheetah-5m.json")
    parser.add_argument("study_dir", help="its --out folder, in the working tree where it ran")
    parser.add_argument("--gap", type=float, default=600.0,
                        help="a step between two file writes longer than this many seconds is a stop (default 600)")
    args = parser.parse_args()
    study_dir = Path(args.study_dir)
    record = json.loads((study_dir / "study.json").read_text())
    plan = plan_study(load_study(args.study_file))
    planned = {job.label: job for job in plan.jobs}  # runs/<env>/<method>/seed<s>, swap/<env>/<method>
    measured = defaultdict(lambda: {"runs": 0, "training": 0.0, "evaluation": 0.0, "left_out": [], "timed": 0,
                                    "from_files": 0, "planned": 0.0, "unfinished": 0})
    for relative in record["runs"]:
        job = planned[relative]
        row = measured[job.method]
        cost = run_cost(study_dir / relative, args.gap)
        if not cost["finished"]:
            row["unfinished"] += 1
            continue
        row["runs"] += 1
        row["planned"] += job.seconds
        row["training"] += cost["training"]
        row["evaluation"] += cost["evaluation"]
        row["left_out"] += [f"{relative}/eval/{stem}" for stem in cost["left_out"]]
        row["timed"] += cost["timed"]
        row["from_files"] += cost["from_files"]
    print(f"study {record['study']['name']} at {study_dir}; the plan: rap.experiments.plan at this tree's rates, "
          "for the finished runs")
    print(f"{'method':24} {'runs':>5} {'training h':>11} {'eval h':>7} {'measured h':>11} {'plan h':>7} "
          f"{'ratio':>6}  suites timed / from file times / left out; runs unfinished")
    total_measured = total_planned = 0.0
    left_out = []
    for method, row in measured.items():
        hours, plan_hours = (row["training"] + row["evaluation"]) / 3600, row["planned"] / 3600
        total_measured, total_planned = total_measured + hours, total_planned + plan_hours
        left_out += row["left_out"]
        print(f"{method:24} {row['runs']:5d} {row['training'] / 3600:11.2f} {row['evaluation'] / 3600:7.2f} "
              f"{hours:11.2f} {plan_hours:7.2f} {hours / plan_hours if plan_hours else float('nan'):6.2f}  "
              f"{row['timed']} / {row['from_files']} / {len(row['left_out'])}; {row['unfinished']}")
    for key, seconds in (swap_costs(study_dir, args.gap) if (study_dir / "swap").is_dir() else {}).items():
        job = planned.get(f"swap/{key}")
        shown = "left out (a stop)" if seconds is None else f"{seconds / 3600:.2f} h"
        if seconds is not None and job is not None:
            total_measured, total_planned = total_measured + seconds / 3600, total_planned + job.seconds / 3600
        print(f"swap matrix {key}: {shown}; planned {'?' if job is None else f'{job.seconds / 3600:.2f} h'}")
    ratio = total_measured / total_planned if total_planned else float("nan")
    print(f"in all: {total_measured:.2f} h of one core measured against {total_planned:.2f} h planned for the same "
          f"work (measured / planned {ratio:.2f}); the plan's CPU-h count the 2 CPUs a job holds: "
          f"{2 * total_planned:.2f}")
    if left_out:
        by_suite = Counter(path.rsplit("/", 1)[1] for path in left_out)
        print(f"left out (a step over {args.gap:.0f} s: a stop, or a suite added later), by suite: "
              + ", ".join(f"{suite} x {count}" for suite, count in by_suite.most_common()))
    print(f"machine: {os.uname().nodename}, {_cpu_name()}")


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as file:
            names = [line.split(":", 1)[1].strip() for line in file if line.startswith("model name")]
        return statistics.mode(names) if names else "unknown CPU"
    except OSError:
        return "unknown CPU"


if __name__ == "__main__":
    main()
