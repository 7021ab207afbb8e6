"""The repository stays lean (issue 39 item 4), checked on what git holds (`git ls-files`), not on the disk.

- No checkpoint of finished work under results/. rap writes a study run's checkpoint (`checkpoint.npz`,
  `checkpoint.json`), which the repository's .gitignore leaves out; while the run is unfinished, a `.gitignore`
  of its own (the carry mark, `rap.experiments.runs.carry_checkpoint`) takes the checkpoint back in, so that a
  clone resumes it, and rap deletes both once the run is trained and evaluated (docs/STUDY_DIR.md). So a
  committed checkpoint needs a committed carry mark beside it, and neither may stay once the run is finished.
- Every run directory under results/ stays within RUN_BUDGET_BYTES of committed files.

Both checks skip only where the tests do not run in a git checkout of the project (an unpacked archive, say).
"""

import json
import shutil
import subprocess
from pathlib import Path, PurePosixPath

import pytest

from rap.experiments.runs import CARRY_FILE

REPO = Path(__file__).resolve().parents[1]
RESULTS = "results"
CHECKPOINT_NAMES = ("checkpoint.npz", "checkpoint.json", "checkpoint.pt")
# the line of the carry mark that takes the checkpoint back out of the ignore rules (rap.experiments.runs.CARRY_TEXT)
CARRY_LINE = "!/checkpoint.npz"
# A run's committed bytes, measured 2026-12-25 on the 301 runs of results/: 0.4 to 1.0 MB (median per study), at
# most 1.9 MB (results/budget-ladder/*-validated-kept, which keep 26 validated agents), and a carried checkpoint
# adds 0.5 to 1.1 MB (3.0 MB for the largest before the ladders dropped theirs). Per kind, mean per run in MB:
# metrics.csv 0.06-0.8 (about 330 bytes an iteration), eval/*.csv 0.07-0.15, figures 0.12-0.16, ONNX 0.03-0.14,
# JSON 0.05-0.1 (BENCHMARKS.md). 4 MiB leaves room for a longer run's metrics and a checkpoint, and a hundred runs
# at the budget still fit one push (512 MiB).
RUN_BUDGET_BYTES = 4 * 2**20
# what makes a directory a run directory (docs/RUN_DIR.md): its config.json and one file a run writes
RUN_MARKERS = ("policy.json", "done.json", "metrics.csv", "checkpoint.json")


def git(repo: Path, *args: str, data: bytes | None = None) -> bytes:
    return subprocess.run(["git", "-C", str(repo), *args], input=data, capture_output=True, check=True).stdout


def is_git_checkout(repo: Path) -> bool:
    if shutil.which("git") is None:
        return False
    try:
        top = git(repo, "rev-parse", "--show-toplevel").decode().strip()
    except subprocess.CalledProcessError:
        return False
    return Path(top).resolve() == repo.resolve()


def committed_files(repo: Path, under: str = RESULTS) -> dict[str, tuple[str, int]]:
    """Path -> (object id, bytes) of every file git's index holds under `under`."""
    listing = git(repo, "ls-files", "--stage", "-z", "--", under)
    entries = {}
    for entry in filter(None, listing.split(b"\0")):
        meta, path = entry.decode().split("\t", 1)
        entries[path] = meta.split()[1]
    if not entries:
        return {}
    checked = git(repo, "cat-file", "--batch-check=%(objectsize)", data="\n".join(entries.values()).encode() + b"\n")
    return {path: (sha, int(size)) for (path, sha), size in zip(entries.items(), checked.split())}


def committed_texts(repo: Path, shas: list[str]) -> dict[str, str]:
    """Object id -> its text, read from git in one call (`git cat-file --batch`)."""
    if not shas:
        return {}
    out = git(repo, "cat-file", "--batch", data="\n".join(shas).encode() + b"\n")
    texts, at = {}, 0
    while at < len(out):
        header_end = out.index(b"\n", at)
        sha, _, size = out[at:header_end].decode().split()
        texts[sha] = out[header_end + 1:header_end + 1 + int(size)].decode(errors="replace")
        at = header_end + 1 + int(size) + 1  # the object, then a newline
    return texts


def run_directories(paths) -> list[str]:
    folders: dict[str, set[str]] = {}
    for path in paths:
        folders.setdefault(str(PurePosixPath(path).parent), set()).add(PurePosixPath(path).name)
    return sorted(folder for folder, names in folders.items()
                  if "config.json" in names and any(marker in names for marker in RUN_MARKERS))


def study_of(folder: str, paths: set[str]) -> str | None:
    """The nearest folder above `folder` (or itself) with a committed study.json (docs/STUDY_DIR.md)."""
    for candidate in [PurePosixPath(folder), *PurePosixPath(folder).parents]:
        if str(candidate / "study.json") in paths:
            return str(candidate)
    return None


def study_run_is_evaluated(folder: str, study: str, files: dict, paths: set[str], repo: Path) -> bool:
    """Whether a trained run of a study has been evaluated, as far as the committed files tell: a study deletes a
    run's carry mark right after writing its evaluations (rap.experiments.runs.run_one), so a commit taken
    meanwhile holds a trained run with its mark. The run counts as evaluated once its study has written
    report.md (only after every run is trained and evaluated: rap.experiments.study.run_study) and its eval/
    holds a summary per suite of study.json (a grown study's new runs, evaluated after the old report)."""
    if f"{study}/report.md" not in paths:
        return False
    try:
        suites = json.loads(committed_texts(repo, [files[f"{study}/study.json"][0]]).popitem()[1])["study"]["suites"]
    except (ValueError, KeyError, TypeError):
        return True  # an unreadable study.json cannot tell; report.md says the study ended
    summaries = [p for p in paths if p.startswith(f"{folder}/eval/") and p.endswith(".json")]
    return len(summaries) >= len(suites)


def checkpoint_violations(repo: Path) -> list[str]:
    """What breaks the carry rule in the committed tree, one line each."""
    files = committed_files(repo)
    paths = set(files)
    ignore_texts = committed_texts(repo, [sha for p, (sha, _) in files.items() if PurePosixPath(p).name == CARRY_FILE])

    def carries(folder: str) -> bool:
        mark = files.get(f"{folder}/{CARRY_FILE}")
        return mark is not None and CARRY_LINE in ignore_texts[mark[0]].splitlines()

    violations = []
    for path in sorted(paths):
        name = PurePosixPath(path).name
        if name not in CHECKPOINT_NAMES:
            continue
        folder = str(PurePosixPath(path).parent)
        mark = f"{folder}/{CARRY_FILE}"
        if name == "checkpoint.pt":  # rap writes none since the JAX core; nothing un-ignores one
            violations.append(f"{path}: a PyTorch-era checkpoint; delete it (git rm)")
        elif not carries(folder):
            violations.append(f"{path}: committed without the carry mark ({mark} with {CARRY_LINE}) of an "
                              "unfinished run; delete it (git rm)")
    for folder in sorted({str(PurePosixPath(p).parent) for p in paths if PurePosixPath(p).name == CARRY_FILE}):
        if not carries(folder):
            continue  # some other .gitignore, not a carry mark
        if f"{folder}/done.json" not in paths:
            continue  # not trained yet: the mark keeps its checkpoint for a clone to resume
        study = study_of(folder, paths)
        if study is not None and not study_run_is_evaluated(folder, study, files, paths, repo):
            continue  # trained, maybe still being evaluated: its study deletes the mark once it is
        kept = [name for name in CHECKPOINT_NAMES if f"{folder}/{name}" in paths]
        violations.append(f"{folder}: finished (done.json{', its study reported' if study else ''}) but keeps its "
                          f"carry mark{' and ' + ', '.join(kept) if kept else ''}; delete them (git rm)")
    return violations


def budget_violations(repo: Path, budget_bytes: int = RUN_BUDGET_BYTES) -> list[str]:
    """Run directories whose committed files exceed the budget, one line each with its largest files."""
    files = committed_files(repo)
    runs = run_directories(files)
    sizes: dict[str, dict[str, int]] = {run: {} for run in runs}
    for path, (_, size) in files.items():
        owner = max((run for run in runs if path.startswith(run + "/")), key=len, default=None)
        if owner is not None:
            sizes[owner][path] = size
    violations = []
    for run, run_files in sizes.items():
        total = sum(run_files.values())
        if total > budget_bytes:
            largest = sorted(run_files.items(), key=lambda item: -item[1])[:3]
            violations.append(f"{run}: {total:,} committed bytes, over the budget of {budget_bytes:,}; largest: "
                              + ", ".join(f"{PurePosixPath(p).name} {s:,}" for p, s in largest))
    return violations


needs_checkout = pytest.mark.skipif(not is_git_checkout(REPO), reason="not a git checkout of the project")


@needs_checkout
def test_results_hold_no_checkpoint_of_finished_work():
    violations = checkpoint_violations(REPO)
    assert not violations, f"{len(violations)} against docs/STUDY_DIR.md's carry rule:\n" + "\n".join(violations)


@needs_checkout
def test_every_run_in_results_stays_within_its_committed_byte_budget():
    violations = budget_violations(REPO)
    assert not violations, "\n".join(violations)


@needs_checkout
def test_results_hold_run_directories():
    # the checks above pass vacuously if the listing or the run detection breaks
    assert len(run_directories(committed_files(REPO))) >= 100


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_the_checks_fail_on_a_repository_that_breaks_the_rules(tmp_path):
    from rap.experiments.runs import CARRY_TEXT

    def write(path: str, text: str = "{}") -> None:
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text(text)

    def run(folder: str, *, done: bool, checkpoint: bool, mark: bool) -> None:
        write(f"{folder}/config.json")
        write(f"{folder}/metrics.csv", "iteration\n1\n")
        if done:
            write(f"{folder}/done.json")
        if checkpoint:
            write(f"{folder}/checkpoint.npz", "npz")
            write(f"{folder}/checkpoint.json")
        if mark:
            write(f"{folder}/{CARRY_FILE}", CARRY_TEXT)

    git(tmp_path, "init", "-q")
    run("results/ladder/finished-unmarked", done=True, checkpoint=True, mark=False)
    run("results/ladder/finished-marked", done=True, checkpoint=True, mark=True)
    run("results/ladder/unfinished", done=False, checkpoint=True, mark=True)
    run("results/ladder/released", done=True, checkpoint=False, mark=False)
    write("results/open-study/study.json")
    run("results/open-study/runs/evaluating", done=True, checkpoint=True, mark=True)
    write("results/reported-study/study.json", '{"study": {"suites": ["nominal", "grid"]}}')
    write("results/reported-study/report.md", "# report")
    run("results/reported-study/runs/hopper/rap/seed0", done=True, checkpoint=False, mark=True)
    write("results/reported-study/runs/hopper/rap/seed0/eval/nominal.json")
    write("results/reported-study/runs/hopper/rap/seed0/eval/grid.json")
    run("results/reported-study/runs/hopper/rap/seed1", done=True, checkpoint=True, mark=True)  # grown, evaluating
    write("results/reported-study/runs/hopper/rap/seed1/eval/nominal.json")
    write("results/old/checkpoint.pt", "torch")
    write("results/other/.gitignore", "*.png\n")
    write("results/ladder/big/config.json")
    write("results/ladder/big/policy.json")
    write("results/ladder/big/agent.onnx", "x" * 3000)
    # committed the way they would be: the carried checkpoints through their marks, the others by force
    git(tmp_path, "add", "-f", "results")
    git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "fixture")

    assert checkpoint_violations(tmp_path) == [
        "results/ladder/finished-unmarked/checkpoint.json: committed without the carry mark "
        "(results/ladder/finished-unmarked/.gitignore with !/checkpoint.npz) of an unfinished run; delete it (git rm)",
        "results/ladder/finished-unmarked/checkpoint.npz: committed without the carry mark "
        "(results/ladder/finished-unmarked/.gitignore with !/checkpoint.npz) of an unfinished run; delete it (git rm)",
        "results/old/checkpoint.pt: a PyTorch-era checkpoint; delete it (git rm)",
        "results/ladder/finished-marked: finished (done.json) but keeps its carry mark and checkpoint.npz, "
        "checkpoint.json; delete them (git rm)",
        "results/reported-study/runs/hopper/rap/seed0: finished (done.json, its study reported) but keeps its carry "
        "mark; delete them (git rm)",
    ]
    violations = budget_violations(tmp_path, budget_bytes=2000)
    assert len(violations) == 1 and violations[0].startswith("results/ladder/big: 3,004 committed bytes, over the "
                                                              "budget of 2,000; largest: agent.onnx 3,000")
    # deleting what the messages name leaves a repository that passes
    git(tmp_path, "rm", "-q", "-r", "results/ladder/finished-unmarked/checkpoint.npz",
        "results/ladder/finished-unmarked/checkpoint.json", "results/old/checkpoint.pt",
        "results/ladder/finished-marked/checkpoint.npz", "results/ladder/finished-marked/checkpoint.json",
        f"results/ladder/finished-marked/{CARRY_FILE}", f"results/reported-study/runs/hopper/rap/seed0/{CARRY_FILE}")
    assert checkpoint_violations(tmp_path) == []
    assert budget_violations(tmp_path, budget_bytes=4000) == []
