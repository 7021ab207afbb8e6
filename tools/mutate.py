"""Mutation testing of the core modules with cosmic-ray, in copies of the working tree (docs/MUTATION.md).

    python tools/mutate.py                                  # every module of tests/mutation_map.toml (`make mutate`)
    python tools/mutate.py --module src/rap/ppo/gae.py      # one module (`make mutate MODULE=...`), or a folder
    python tools/mutate.py --list                           # the mutants each module would get, and nothing run

For each module named in `tests/mutation_map.toml` this

1. copies the working tree's files as they are now (tracked, and untracked but not ignored; `results/` left out)
   into `--work` (default `build/mutation/`, ignored by git), one copy per job, and checks that `import rap`
   there imports the copy: the working tree itself is never written, so it may be in use meanwhile;
2. has cosmic-ray list the module's mutants (`cosmic-ray init`), then marks as skipped those the map leaves out
   (an operator outside `[operators] keep`, the -1 half of the number replacements, anything in a type
   annotation, which `from __future__ import annotations` never evaluates, or in a `raise` statement, whose
   arguments are only the message) and those the map records as equivalent, each with its reason;
3. runs the module's tests from the map unmutated once (they must pass; the time sets the per-mutant timeout),
   then every remaining mutant with cosmic-ray (`cosmic-ray exec`): the mutant is written into the copy's file,
   only those tests run (`pytest -x`, the slow tier deselected), and a failure or a timeout kills it;
4. writes `report.md` (per module: mutants, killed, equivalent, survived, seconds per mutant; each survivor's
   diff) and `summary.json` into `--work`, and prints the table.

The jobs (default: one per CPU) take modules from a shared queue, the largest first, each in its own copy with
its own JAX compilation cache, so a mutant's tests reuse the compiled calls its mutation does not change. A
session is kept in `--work/sessions/`: running again after an interruption goes on with the mutants not yet
run, unless the module, its tests' selection or the map changed, which starts that module over.

After new tests, `--survivors` runs again only the mutants that survived a module's last session, against the
working tree's tests as they are now: the quick check that each new test kills the survivor it was written for
(the module's source must be the session's: each survivor's mutation is made again and must give the same diff).
The session keeps the old results of the other mutants, and its key is left as it was, so the next full pass
over that module starts over.
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import json
import os
import queue
import re
import shlex
import shutil
import sqlite3
import subprocess
import sys
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from cosmic_ray.mutating import mutate_code
from cosmic_ray.plugins import get_operator
from cosmic_ray.work_db import WorkDB, use_db
from cosmic_ray.work_item import TestOutcome, WorkerOutcome, WorkResult

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "tests" / "mutation_map.toml"
COSMIC_RAY = Path(sys.executable).with_name("cosmic-ray")


@dataclass
class Module:
    path: str  # relative to the repository root, e.g. src/rap/ppo/gae.py
    tests: list[str]
    select: str | None = None
    equivalent: list[dict] = field(default_factory=list)

    @property
    def slug(self) -> str:
        return self.path.removeprefix("src/").removesuffix(".py").replace("/", ".")


def load_map(path: Path = MAP) -> tuple[dict, list[Module]]:
    data = tomllib.loads(path.read_text())
    modules = [Module(path=name, tests=entry["tests"], select=entry.get("select"),
                      equivalent=entry.get("equivalent", [])) for name, entry in data["modules"].items()]
    return data, modules


def pytest_command(module: Module) -> str:
    """The command cosmic-ray runs for each mutant of `module`, in a copy's root."""
    words = [sys.executable, "-m", "pytest", "-x", "-q", "--no-header", "-p", "no:cacheprovider", "-o", "addopts=",
             "-m", "not slow", *module.tests]
    if module.select:
        words += ["-k", module.select]
    return shlex.join(words)


# ------------------------------------------------------------------------------------------------- copies
def working_tree_files() -> list[str]:
    """The files git tracks, and those it does not track but would not ignore (`results/` aside)."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            check=True, capture_output=True).stdout
    return [name for name in listed.decode().split("\0") if name and not name.startswith("results/")]


def make_copy(target: Path) -> None:
    """A fresh copy of the working tree's files as they are now (tracked files deleted meanwhile left out), so a
    copy left mutated by a killed run never carries over."""
    if target.exists():
        shutil.rmtree(target)
    for name in working_tree_files():
        source = ROOT / name
        if source.is_file():
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target / name)


def copy_environment(copy: Path, cache: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(copy / "src"), env.get("PYTHONPATH")]))
    env["RAP_JAX_CACHE_DIR"] = str(cache)  # one cache per copy, kept across its mutants
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def prepared_copy(work: Path, name: str) -> tuple[Path, dict]:
    """A fresh copy `work/copy-NAME` and the environment that makes it the `rap` that Python imports."""
    copy = work / f"copy-{name}"
    make_copy(copy)
    env = copy_environment(copy, work / f"jax-cache-{name}")
    check_imports_the_copy(copy, env)
    return copy, env


def check_imports_the_copy(copy: Path, env: dict) -> None:
    found = subprocess.run([sys.executable, "-c", "import rap; print(rap.__file__)"], cwd=copy, env=env,
                           check=True, capture_output=True, text=True).stdout.strip()
    if not Path(found).resolve().is_relative_to(copy.resolve()):
        raise SystemExit(f"mutate: `import rap` in {copy} imports {found}, not the copy; nothing was mutated")


# ---------------------------------------------------------------------------------------------- filters
def _annotation_and_raise_spans(source: str) -> list[tuple[tuple[int, int], tuple[int, int], str]]:
    """Where the type annotations and the raise statements are, as (line, column) pairs as cosmic-ray counts them
    (columns in characters; `ast` counts UTF-8 bytes)."""
    lines = source.splitlines()

    def start(node: ast.AST) -> tuple[int, int]:
        return node.lineno, len(lines[node.lineno - 1].encode()[:node.col_offset].decode())

    def end(node: ast.AST) -> tuple[int, int]:
        return node.end_lineno, len(lines[node.end_lineno - 1].encode()[:node.end_col_offset].decode())

    spans = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            args = node.args
            annotated = [a for a in (*args.posonlyargs, *args.args, *args.kwonlyargs, args.vararg, args.kwarg)
                         if a is not None and a.annotation is not None]
            parts = [a.annotation for a in annotated] + ([node.returns] if node.returns is not None else [])
            spans += [(start(p), end(p), "annotation") for p in parts]
        elif isinstance(node, ast.AnnAssign):
            spans.append((start(node.annotation), end(node.annotation), "annotation"))
        elif isinstance(node, ast.Raise):
            spans.append((start(node), end(node), "raise"))
    return spans


def mutated_line(source: str, mutation) -> tuple[str, str]:
    """The mutated line before and after the mutation, stripped (how the map names an equivalent mutant)."""
    operator = get_operator(mutation.operator_name)(**(mutation.operator_args or {}))
    mutated = mutate_code(source, operator, mutation.occurrence) or source
    line = mutation.start_pos[0] - 1
    return source.splitlines()[line].strip(), mutated.splitlines()[line].strip()


def why_skipped(mutation, source: str, spans, keep: re.Pattern, module: Module) -> str | None:
    """Why the map leaves this mutation out, or None when it runs."""
    name = mutation.operator_name
    if not keep.fullmatch(name):
        return "operator not kept"
    if name == "core/NumberReplacer" and mutation.occurrence % 2 == 1:
        return "number -1 (the +1 mutant of the same number runs)"
    position = tuple(mutation.start_pos)
    for start, end, kind in spans:
        if start <= position < end:
            return "in an annotation" if kind == "annotation" else "in a raise statement (its message)"
    if module.equivalent:
        original, mutated = mutated_line(source, mutation)
        for entry in module.equivalent:
            if entry["operator"] == name and entry["line"] == original and entry["mutated"] == mutated:
                return "equivalent: " + entry["why"]
    return None


def filter_session(db: WorkDB, copy: Path, module: Module, keep: re.Pattern) -> None:
    source = (copy / module.path).read_text()
    spans = _annotation_and_raise_spans(source)
    for item in list(db.pending_work_items):
        reason = why_skipped(item.mutations[0], source, spans, keep, module)
        if reason is not None:
            db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.SKIPPED, output=reason))


# --------------------------------------------------------------------------------------------------- runs
def new_session(session: Path, module: Module, copy: Path, env: dict, keep: re.Pattern) -> int:
    """A fresh cosmic-ray session of the module's mutants, those the map leaves out marked; returns how many
    cosmic-ray generated."""
    session.parent.mkdir(parents=True, exist_ok=True)
    session.unlink(missing_ok=True)
    config = session.with_suffix(".toml")
    write_config(config, module, timeout=60.0)
    subprocess.run([str(COSMIC_RAY), "init", str(config), str(session)], cwd=copy, env=env, check=True)
    with use_db(str(session), WorkDB.Mode.open) as db:
        generated = db.num_work_items
        filter_session(db, copy, module, keep)
    return generated


def session_key(copy: Path, module: Module, settings: dict) -> str:
    text = json.dumps([(copy / module.path).read_text(), pytest_command(module), module.equivalent, settings],
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def write_config(path: Path, module: Module, timeout: float) -> None:
    path.write_text(f'[cosmic-ray]\nmodule-path = {json.dumps(module.path)}\ntimeout = {timeout:.1f}\n'
                    f'excluded-modules = []\ntest-command = {json.dumps(pytest_command(module))}\n\n'
                    '[cosmic-ray.distributor]\nname = "local"\n')


def configured_baseline(module: Module, copy: Path, env: dict, settings: dict, config: Path,
                        log) -> tuple[float, float] | None:
    """Run the module's tests unmutated in `copy`; when they pass, write cosmic-ray's `config` with the timeout
    their time sets (timeout_factor x it, at least timeout_min_seconds) and return (their seconds, the timeout),
    else None."""
    started = time.monotonic()
    baseline = subprocess.run(shlex.split(pytest_command(module)), cwd=copy, env=env, capture_output=True, text=True)
    seconds = time.monotonic() - started
    if baseline.returncode != 0:
        log(f"{module.path}: its tests fail unmutated; skipped\n{baseline.stdout[-3000:]}")
        return None
    timeout = max(settings["timeout_min_seconds"], settings["timeout_factor"] * seconds)
    write_config(config, module, timeout)
    return seconds, timeout


def run_module(module: Module, copy: Path, env: dict, work: Path, settings: dict, keep: re.Pattern,
               log) -> dict:
    sessions = work / "sessions"
    sessions.mkdir(parents=True, exist_ok=True)
    session, config, key_file = (sessions / f"{module.slug}.sqlite", sessions / f"{module.slug}.toml",
                                 sessions / f"{module.slug}.key")
    key = session_key(copy, module, settings)
    if not (session.exists() and key_file.exists() and key_file.read_text() == key):
        new_session(session, module, copy, env, keep)
        key_file.write_text(key)
    baseline = configured_baseline(module, copy, env, settings, config, log)
    if baseline is None:
        return {"module": module.path, "error": "baseline failed"}
    baseline_seconds, timeout = baseline
    with use_db(str(session), WorkDB.Mode.open) as db:
        pending = sum(1 for _ in db.pending_work_items)
    log(f"{module.path}: {pending} mutants to run, tests {baseline_seconds:.1f} s unmutated, timeout {timeout:.0f} s")
    started = time.monotonic()
    subprocess.run([str(COSMIC_RAY), "exec", str(config), str(session)], cwd=copy, env=env, check=True)
    seconds = time.monotonic() - started
    summary = summarize(session, module)
    summary.update(baseline_seconds=round(baseline_seconds, 2), exec_seconds=round(seconds, 1),
                   seconds_per_mutant=round(seconds / pending, 2) if pending else None, ran_now=pending)
    log(f"{module.path}: {summary['killed']} killed, {summary['survived']} survived of {summary['mutants']} "
        f"({summary['equivalent']} equivalent) in {seconds:.0f} s")
    return summary


class SessionMismatch(Exception):
    """A survivors' run that cannot reuse the module's session; nothing of it was changed."""


def _changed_lines(diff: str) -> tuple[list[str], list[str]]:
    """The lines a unified diff removes and adds, stripped."""
    lines = [line for line in diff.splitlines() if not line.startswith(("---", "+++"))]
    return ([line[1:].strip() for line in lines if line.startswith("-")],
            [line[1:].strip() for line in lines if line.startswith("+")])


def rerun_survivors(module: Module, copy: Path, env: dict, work: Path, settings: dict, keep: re.Pattern,
                    log) -> dict:
    """Run again the mutants that survived `module`'s session, with the copy's tests; the others' results stay."""
    session = work / "sessions" / f"{module.slug}.sqlite"
    if not session.exists():
        raise SessionMismatch(f"no session in {session.parent}; run the full pass first")
    source = (copy / module.path).read_text()
    with use_db(str(session), WorkDB.Mode.open) as db:
        survivors = [(item, result) for item, result in db.completed_work_items
                     if result.worker_outcome == WorkerOutcome.NORMAL and result.test_outcome == TestOutcome.SURVIVED]
    for item, result in survivors:
        mutation = item.mutations[0]
        before, after = mutated_line(source, mutation)
        removed, added = _changed_lines(result.diff or "")
        if before not in removed or after not in added:
            raise SessionMismatch(f"changed since its session (line {mutation.start_pos[0]} is {before!r} now, "
                                  f"the survivor's diff changed {' '.join(removed)!r}); run the full pass")
    with sqlite3.connect(session) as connection:  # cosmic-ray's WorkDB cannot forget a result
        connection.executemany("DELETE FROM work_results WHERE job_id = ?", [(item.job_id,) for item, _ in survivors])
    with use_db(str(session), WorkDB.Mode.open) as db:
        filter_session(db, copy, module, keep)  # survivors the map now calls equivalent are counted so
        pending = sum(1 for _ in db.pending_work_items)
    config = work / "sessions" / f"{module.slug}-survivors.toml"
    if configured_baseline(module, copy, env, settings, config, log) is None:
        return {"module": module.path, "error": "baseline failed"}
    log(f"{module.path}: {len(survivors)} survivors, {pending} run again ({len(survivors) - pending} now "
        "equivalent)")
    started = time.monotonic()
    if pending:
        subprocess.run([str(COSMIC_RAY), "exec", str(config), str(session)], cwd=copy, env=env, check=True)
    summary = summarize(session, module)
    summary.update(exec_seconds=round(time.monotonic() - started, 1), ran_now=pending, survivors_rerun=True)
    log(f"{module.path}: of {len(survivors)} survivors, {summary['survived']} survive the tests now")
    return summary


def summarize(session: Path, module: Module) -> dict:
    counts = dict(mutants=0, killed=0, timeouts=0, survived=0, equivalent=0, incompetent=0, skipped=0, pending=0)
    survivors, skipped = [], {}
    with use_db(str(session), WorkDB.Mode.open) as db:
        counts["pending"] = sum(1 for _ in db.pending_work_items)
        for item, result in db.completed_work_items:
            mutation = item.mutations[0]
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                if (result.output or "").startswith("equivalent: "):
                    counts["mutants"] += 1
                    counts["equivalent"] += 1
                else:
                    counts["skipped"] += 1
                    skipped[result.output] = skipped.get(result.output, 0) + 1
                continue
            counts["mutants"] += 1
            if result.worker_outcome != WorkerOutcome.NORMAL or result.test_outcome == TestOutcome.INCOMPETENT:
                counts["incompetent"] += 1
            elif result.test_outcome == TestOutcome.SURVIVED:
                counts["survived"] += 1
                survivors.append({"operator": mutation.operator_name, "line": mutation.start_pos[0],
                                  "definition": mutation.definition_name, "diff": result.diff})
            else:
                counts["killed"] += 1
                counts["timeouts"] += result.output == "timeout"
    counts["mutants"] += counts["pending"]
    return {"module": module.path, **counts, "skipped_why": skipped,
            "survivors": sorted(survivors, key=lambda s: s["line"])}


def report(summaries: list[dict], work: Path, command: str, suffix: str = "") -> str:
    """`report{suffix}.md` and `summary{suffix}.json` in `work`; returns the report's text."""
    lines = [f"# Mutation testing ({time.strftime('%Y-%m-%d %H:%M %Z')})", "", f"`{command}`, tools/mutate.py", "",
             "| module | mutants | killed (timeouts) | equivalent | survived | incompetent | not run | s/mutant |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for s in summaries:
        if "error" in s:
            lines.append(f"| `{s['module']}` | {s['error']} | | | | | | |")
            continue
        lines.append(f"| `{s['module']}` | {s['mutants']} | {s['killed']} ({s['timeouts']}) | {s['equivalent']} | "
                     f"{s['survived']} | {s['incompetent']} | {s['pending']} | {s.get('seconds_per_mutant') or '-'} |")
    for s in summaries:
        for survivor in s.get("survivors", []):
            lines += ["", f"## Survivor: {s['module']}:{survivor['line']} ({survivor['definition']}, "
                          f"{survivor['operator']})", "", "```diff", survivor["diff"].strip(), "```"]
    text = "\n".join(lines) + "\n"
    (work / f"report{suffix}.md").write_text(text)
    (work / f"summary{suffix}.json").write_text(json.dumps(summaries, indent=2))
    return text


# --------------------------------------------------------------------------------------------------- main
def chosen(modules: list[Module], wanted: list[str]) -> list[Module]:
    if not wanted:
        return modules
    picked = [m for m in modules if any(m.path == w.rstrip("/") or m.path.startswith(w.rstrip("/") + "/")
                                        for w in wanted)]
    if not picked:
        raise SystemExit(f"mutate: {' '.join(wanted)} names no module of {MAP.relative_to(ROOT)}: "
                         + ", ".join(m.path for m in modules))
    return picked


def list_mutants(modules: list[Module], keep: re.Pattern, work: Path) -> None:
    copy, env = prepared_copy(work, "list")
    total = 0
    for module in modules:
        session = work / "sessions" / f"{module.slug}-list.sqlite"
        generated = new_session(session, module, copy, env, keep)
        counts = summarize(session, module)
        total += counts["pending"]
        print(f"{module.path}: {counts['pending']} to run, {counts['equivalent']} equivalent, of {generated} "
              f"generated ({counts['skipped_why']})")
    print(f"total: {total} mutants to run")


def estimate(modules: list[Module], keep: re.Pattern, work: Path, jobs: int) -> None:
    """Each module's tests run unmutated twice in one copy (the second run with the compilation cache warm), and
    the pass's bounds: every mutant's tests run to the end (all survive) against a start-up only (all killed by
    their first test, taken as the time of a run that collects the tests and runs none)."""
    copy, env = prepared_copy(work, "estimate")
    started = time.monotonic()
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
                    "--collect-only", "tests/test_ppo.py"], cwd=copy, env=env, capture_output=True)
    startup = time.monotonic() - started
    high = low = 0.0
    for module in modules:
        new_session(work / "sessions" / f"{module.slug}-estimate.sqlite", module, copy, env, keep)
        count = summarize(work / "sessions" / f"{module.slug}-estimate.sqlite", module)["pending"]
        times = []
        for _ in range(2):
            started = time.monotonic()
            subprocess.run(shlex.split(pytest_command(module)), cwd=copy, env=env, capture_output=True)
            times.append(time.monotonic() - started)
        high += count * times[1]
        low += count * startup
        print(f"{module.path}: {count} mutants, tests {times[0]:.1f} s cold, {times[1]:.1f} s warm: "
              f"{count * startup / 60:.0f}-{count * times[1] / 60:.0f} min", flush=True)
    print(f"start-up {startup:.1f} s; the pass: {low / 60 / jobs:.0f}-{high / 60 / jobs:.0f} min with {jobs} job(s) "
          "(a mutant in compiled code recompiles: nearer the cold time)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--module", action="append", default=[], help="a module or folder of the map (repeatable)")
    parser.add_argument("--jobs", type=int, default=0, help="modules run at once (0: one per CPU)")
    parser.add_argument("--work", type=Path, default=ROOT / "build" / "mutation", help="copies, sessions, report")
    parser.add_argument("--list", action="store_true", help="count each module's mutants and run nothing")
    parser.add_argument("--estimate", action="store_true",
                        help="time each module's tests unmutated (cold and warm) and bound the pass's time")
    parser.add_argument("--survivors", action="store_true",
                        help="run again only the mutants that survived each module's last session, with the "
                             "tests as they are now")
    args = parser.parse_args(argv)
    data, modules = load_map()
    modules = chosen(modules, [w for arg in args.module for w in arg.split()])
    settings = data["run"]
    keep = re.compile("|".join(f"(?:{pattern})" for pattern in data["operators"]["keep"]))
    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    jobs = min(args.jobs or os.cpu_count() or 1, len(modules))
    if args.list:
        list_mutants(modules, keep, work)
        return 0
    if args.estimate:
        estimate(modules, keep, work, jobs)
        return 0
    lock = threading.Lock()

    def log(line: str) -> None:
        with lock:
            print(f"[{time.strftime('%H:%M:%S')}] {line}", flush=True)

    todo: queue.Queue[Module] = queue.Queue()
    sizes = {m.path: (ROOT / m.path).stat().st_size for m in modules}
    for module in sorted(modules, key=lambda m: -sizes[m.path]):  # the largest first, so the jobs end together
        todo.put(module)
    summaries, failures = [], []

    # a failure here stops before any run; a survivors' run has its own copies, so it may go beside a full pass
    copies = [prepared_copy(work, f"survivors-{number}" if args.survivors else str(number)) for number in range(jobs)]
    run = rerun_survivors if args.survivors else run_module

    def job(copy: Path, env: dict) -> None:
        while True:
            try:
                module = todo.get_nowait()
            except queue.Empty:
                return
            try:
                summary = run(module, copy, env, work, settings, keep, log)
            except Exception as error:  # one module's failure leaves the others running
                failures.append(module.path)
                summary = {"module": module.path, "error": f"{type(error).__name__}: {error}"}
            with lock:
                summaries.append(summary)

    started = time.monotonic()
    threads = [threading.Thread(target=job, args=copy_and_env) for copy_and_env in copies]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    order = {m.path: i for i, m in enumerate(modules)}
    summaries.sort(key=lambda s: order[s["module"]])
    command = "python tools/mutate.py " + " ".join(sys.argv[1:] if argv is None else argv)
    suffix = "-survivors" if args.survivors else ""
    print(report(summaries, work, command.strip(), suffix))
    print(f"{time.monotonic() - started:.0f} s with {jobs} job(s); report: {work / f'report{suffix}.md'}")
    return 1 if failures or any("error" in s for s in summaries) else 0


if __name__ == "__main__":
    sys.exit(main())
