"""Every citation of the project's own docs resolves inside the repository.

- each "REFERENCE n" (also "REFERENCE.md section n") cited in the code, tests, docs and READMEs names a section
  "## n." of docs/REFERENCE.md, and each "DESIGN decision k" a numbered decision of docs/DESIGN.md;
- outside docs/, the two files are named by their path (docs/REFERENCE.md, docs/DESIGN.md), never bare;
- every relative Markdown link, and every path under docs/, benchmarks/, tests/, examples/ or src/ that
  README.md, BENCHMARKS.md or docs/*.md mentions, exists (paths with placeholders or globs are skipped, and so
  is a path written right after a colon: a file of an older commit as `git show` takes it, `<commit>:<path>`,
  or a file of another repository, `<owner>/<repo>:<path>`);
- nothing in the repository points at the team's private folder, which users never get.

Each checker returns the problems it finds, so the tests at the bottom also show that a broken citation, link
or path is caught.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "docs" / "REFERENCE.md"
DESIGN = ROOT / "docs" / "DESIGN.md"

# spelled in two pieces so that this file does not match itself
PRIVATE_FOLDERS = ("../" + "shared", "/work/" + "shared")

_NUMBER = r"\d+(?![\w]|\.\d)"  # "5" in "REFERENCE 5." or "REFERENCE 5)", not "70" in "70M"
_NUMBERS = rf"{_NUMBER}(?:\s*(?:,|/|and)\s*(?:section\s+)?{_NUMBER})*"
REFERENCE_CITATION = re.compile(rf"\bREFERENCE(?:\.md)?:?\s+(?:sections?\s+)?({_NUMBERS})")
DESIGN_CITATION = re.compile(rf"\bDESIGN(?:\.md)?,?\s+decisions?\s+({_NUMBERS})")
REFERENCE_SECTION = re.compile(r"^## (\d+)\. \S", re.MULTILINE)
DESIGN_DECISION = re.compile(r"^(\d+)\. \*\*", re.MULTILINE)
BARE_DOC_NAME = re.compile(r"(?<![\w/.-])(REFERENCE|DESIGN)\.md")

MARKDOWN_LINK = re.compile(r"\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
PATH_MENTION = re.compile(r"(?<![\w./-])((?:docs|benchmarks|tests|examples|src)/[^\s`'\"()\[\]|,;]*)")
PLACEHOLDER = re.compile(r"[<>*?{}$]")


def _numbers(match: re.Match) -> list[int]:
    return [int(n) for n in re.findall(r"\d+", match.group(1))]


def cited_files() -> list[Path]:
    """The files whose citations must resolve: src/, tests/, docs/, benchmarks/, the READMEs, BENCHMARKS.md."""
    files = [ROOT / "README.md", ROOT / "BENCHMARKS.md", *sorted(ROOT.glob("results/*/README.md"))]
    this_file = Path(__file__).resolve()  # its examples of broken citations are deliberate
    for folder in ("src", "tests", "docs", "benchmarks"):
        files += sorted(p for p in (ROOT / folder).rglob("*")
                        if p.is_file() and p.suffix in {".py", ".md", ".json", ".txt", ".toml", ".yaml"}
                        and "__pycache__" not in p.parts and not any(part.endswith(".egg-info") for part in p.parts))
    return [p for p in files if p.is_file() and p.resolve() != this_file]


def reference_sections(text: str) -> list[int]:
    return [int(n) for n in REFERENCE_SECTION.findall(text)]


def design_decisions(text: str) -> list[int]:
    """The numbered decisions of the "## Decisions" section."""
    match = re.search(r"^## Decisions\s*$(.*?)(?=^## |\Z)", text, re.MULTILINE | re.DOTALL)
    return [int(n) for n in DESIGN_DECISION.findall(match.group(1))] if match else []


def unresolved_citations(text: str, where: str, sections: set[int], decisions: set[int]) -> list[str]:
    problems = []
    for match in REFERENCE_CITATION.finditer(text):
        problems += [f"{where}: {match.group(0)!r} cites REFERENCE {n}, which docs/REFERENCE.md has no section for"
                     for n in _numbers(match) if n not in sections]
    for match in DESIGN_CITATION.finditer(text):
        problems += [f"{where}: {match.group(0)!r} cites DESIGN decision {n}, which docs/DESIGN.md does not have"
                     for n in _numbers(match) if n not in decisions]
    return problems


def bare_doc_names(text: str, where: str) -> list[str]:
    """Outside docs/, "REFERENCE.md" and "DESIGN.md" must be written as docs/REFERENCE.md, docs/DESIGN.md."""
    return [f"{where}: {match.group(0)!r} without its folder (write docs/{match.group(0)})"
            for match in BARE_DOC_NAME.finditer(text)]


def broken_paths(text: str, source: Path) -> list[str]:
    """Relative links (against the file's folder) and repository paths (against the root) that do not exist."""
    where = source.relative_to(ROOT)
    problems = []
    for match in MARKDOWN_LINK.finditer(text):
        target = match.group(1).split("#", 1)[0]
        if not target or re.match(r"^[a-z][a-z0-9+.-]*:", target) or PLACEHOLDER.search(target):
            continue  # an anchor in the same file, a URL (https:, mailto:), a placeholder
        if not (source.parent / target).exists():
            problems.append(f"{where}: link {match.group(0)!r} points at {target}, which does not exist")
    for match in PATH_MENTION.finditer(text):
        path = match.group(1).split("::", 1)[0].split("#", 1)[0].rstrip(".:")
        if PLACEHOLDER.search(path) or text[match.start() - 1:match.start()] == ":":
            continue  # a placeholder or glob; <commit>:<path> or <owner>/<repo>:<path>, not a file of this tree
        if not (ROOT / path).exists():
            problems.append(f"{where}: path {path} does not exist")
    return problems


def repository_files() -> list[Path]:
    """Tracked and untracked-but-not-ignored files (git), or, without git, the tree less the usual outputs."""
    try:
        listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"], cwd=ROOT,
                                capture_output=True, check=True, timeout=60).stdout.decode().split("\0")
        return [ROOT / name for name in listed if name and (ROOT / name).is_file()]
    except (OSError, subprocess.SubprocessError):
        skip = {".git", ".venv", "build", "runs", "__pycache__", ".pytest_cache"}
        return [p for p in ROOT.rglob("*") if p.is_file() and not skip.intersection(p.relative_to(ROOT).parts)
                and not any(part.endswith(".egg-info") for part in p.parts)]


def private_folder_mentions(text: str, where: str) -> list[str]:
    return [f"{where}: refers to {folder}" for folder in PRIVATE_FOLDERS if folder in text]


def _read_text(path: Path) -> str | None:
    if path.stat().st_size > 5_000_000:
        return None
    data = path.read_bytes()
    if b"\0" in data:
        return None  # binary (PNG, ONNX, npz)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def _markdown_docs() -> list[Path]:
    return [ROOT / "README.md", ROOT / "BENCHMARKS.md", *sorted((ROOT / "docs").glob("*.md"))]


# ---------------------------------------------------------------------------------------------------- the tests
def test_reference_and_design_exist_with_numbered_sections():
    sections = reference_sections(REFERENCE.read_text())
    assert sections == list(range(1, len(sections) + 1)) and len(sections) >= 10, sections
    decisions = design_decisions(DESIGN.read_text())
    assert decisions == list(range(1, len(decisions) + 1)) and len(decisions) >= 9, decisions


def test_every_reference_and_design_citation_resolves():
    sections = set(reference_sections(REFERENCE.read_text()))
    decisions = set(design_decisions(DESIGN.read_text()))
    problems, cited = [], 0
    for path in cited_files():
        text = path.read_text()
        cited += len(REFERENCE_CITATION.findall(text)) + len(DESIGN_CITATION.findall(text))
        problems += unresolved_citations(text, str(path.relative_to(ROOT)), sections, decisions)
    assert cited > 50, f"only {cited} citations found: is the scan looking in the right places?"
    assert not problems, "\n".join(problems)


def test_doc_files_are_named_by_their_path_outside_docs():
    problems = []
    for path in cited_files():
        if path.parent != ROOT / "docs":
            problems += bare_doc_names(path.read_text(), str(path.relative_to(ROOT)))
    assert not problems, "\n".join(problems)


def test_links_and_paths_in_the_docs_exist():
    problems = []
    for path in _markdown_docs():
        problems += broken_paths(path.read_text(), path)
    assert not problems, "\n".join(problems)


def test_nothing_refers_to_the_private_folder():
    problems = []
    for path in repository_files():
        text = _read_text(path)
        if text is not None:
            problems += private_folder_mentions(text, str(path.relative_to(ROOT)))
    assert not problems, "\n".join(problems)


# ------------------------------------------------------------------------------- the checkers catch what is broken
@pytest.mark.parametrize("text, expected", [
    ("see REFERENCE 99.", [99]),
    ("(REFERENCE 3 and 42: grids)", [42]),
    ("REFERENCE.md section 77: published", [77]),
    ("REFERENCE 2 / 55", [55]),
    ("(REFERENCE 5, 70M steps)", []),
    ("REFERENCE_LR = 0.05 (REFERENCE 1)", []),
])
def test_a_missing_reference_section_is_caught(text, expected):
    problems = unresolved_citations(text, "x.py", sections=set(range(1, 11)), decisions=set(range(1, 10)))
    assert [int(re.search(r"cites REFERENCE (\d+)", p).group(1)) for p in problems] == expected


def test_a_missing_design_decision_is_caught():
    problems = unresolved_citations("(DESIGN decision 12) and DESIGN decision 2", "x.py", set(range(1, 11)),
                                    set(range(1, 10)))
    assert len(problems) == 1 and "decision 12" in problems[0]


def test_bare_doc_names_are_caught():
    assert bare_doc_names("as DESIGN.md says", "x.py") and bare_doc_names("REFERENCE.md section 5", "x.py")
    assert not bare_doc_names("docs/REFERENCE.md section 5 and docs/DESIGN.md", "x.py")


def test_a_broken_link_or_path_is_caught():
    source = ROOT / "docs" / "DESIGN.md"
    text = ("[ok](ARCHITECTURE.md) [gone](NOPE.md) [web](https://example.org) [anchor](#decisions) "
            "`benchmarks/no_such_script.py`, `tests/test_docs.py::test_x`, `docs/RUN_DIR.md`, "
            "`results/<study>/x`, `tests/test_*.py`, `git show 805310c:benchmarks/update_floor.py`, "
            "`thu-ml/tianshou:examples/mujoco/README.md`")
    problems = broken_paths(text, source)
    assert len(problems) == 2, problems
    assert "NOPE.md" in problems[0] and "benchmarks/no_such_script.py" in problems[1]


def test_a_private_folder_mention_is_caught():
    assert private_folder_mentions("see " + PRIVATE_FOLDERS[1] + "/REFERENCE.md", "x.md")
    assert private_folder_mentions("(" + PRIVATE_FOLDERS[0] + " is for the team)", "x.md")
    assert not private_folder_mentions("a shared machine", "x.md")


# ------------------------------------------------------------------- README examples write where git looks away
def readme_outputs(text: str) -> list[tuple[str, str]]:
    """(command, path) for every `--out PATH` and `rap report PATH` of README.md's ```bash blocks."""
    outputs = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.DOTALL):
        for command in block.replace("\\\n", " ").splitlines():
            for part in command.split("&&"):
                words = part.split("#", 1)[0].split()
                if len(words) < 2 or words[0] != "rap":
                    continue
                outputs += [(words[1], words[i + 1]) for i, word in enumerate(words[:-1]) if word == "--out"]
                if words[1] == "report":
                    outputs.append(("report", words[2]))
    return outputs


def writes_into_tracked_places(outputs: list[tuple[str, str]], tracked, ignored) -> list[str]:
    """An example's output must hold no tracked file, and one that is not a study (`rap experiment`, `rap
    report`: results/<study> is where a study is committed, docs/STUDY_DIR.md) must be ignored by git."""
    problems = []
    for command, path in outputs:
        if tracked(path):
            problems.append(f"rap {command} writes into {path}, which holds tracked files")
        elif command not in ("experiment", "report") and not ignored(path):
            problems.append(f"rap {command} writes {path}, which git does not ignore (use runs/)")
    return problems


def _git(*args) -> subprocess.CompletedProcess:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_no_readme_example_writes_into_tracked_folders():
    try:
        if _git("rev-parse", "--is-inside-work-tree").stdout.strip() != "true":
            pytest.skip("not a git checkout")
    except (OSError, subprocess.SubprocessError):
        pytest.skip("no git")
    outputs = readme_outputs((ROOT / "README.md").read_text())
    assert {command for command, _ in outputs} >= {"train", "eval", "swap", "render", "experiment", "report"}
    problems = writes_into_tracked_places(outputs, lambda path: bool(_git("ls-files", "--", path).stdout.strip()),
                                          lambda path: _git("check-ignore", "-q", "--no-index", path).returncode == 0)
    assert not problems, "\n".join(problems)


def test_a_readme_example_writing_into_a_tracked_folder_is_caught():
    text = ("```bash\nrap eval --policy p.onnx --out results/my_agent   # anyone's\nrap render RUN --out hopper.gif\n"
            "rap experiment results/hopper-small.json --out results/hopper-small && rap report results/new\n```\n")
    outputs = readme_outputs(text)
    assert outputs == [("eval", "results/my_agent"), ("render", "hopper.gif"), ("experiment", "results/hopper-small"),
                       ("report", "results/new")]
    problems = writes_into_tracked_places(outputs, lambda path: path == "results/hopper-small",
                                          lambda path: path.startswith("runs/"))
    assert [p.split(" writes")[0] for p in problems] == ["rap eval", "rap render", "rap experiment"]


def test_results_readme_cites_the_previous_action_ablation():
    """results/README.md no longer blames the low nominal returns on the previous action in the observation:
    BENCHMARKS.md's ablation measured RAP-3 with it (1235) and without it (1279) alike."""
    text = (ROOT / "results" / "README.md").read_text()
    benchmarks = (ROOT / "BENCHMARKS.md").read_text()
    assert "1235 ± 1019" in benchmarks and "1279 ± 842" in benchmarks
    assert "1235 ± 1019" in text and "1279 ± 842" in text and "It is not the previous perturbed action" in text
    assert "They observe the previous perturbed action and meet" not in text


def headline_rows(text: str) -> list[dict[str, str]]:
    """The rows of the table under BENCHMARKS.md's first section, as column -> cell."""
    first = text.split("\n## ")[1]
    lines = [line for line in first.splitlines() if line.startswith("|")]
    header = [cell.strip() for cell in lines[0].strip("|").split("|")]
    return [dict(zip(header, (cell.strip() for cell in line.strip("|").split("|")))) for line in lines[2:]]


def test_benchmarks_open_with_the_headline_figures_each_with_command_commit_and_machine():
    text = (ROOT / "BENCHMARKS.md").read_text()
    assert text.split("\n## ")[1].startswith("Headline figures"), "BENCHMARKS.md's first section is the headline table"
    rows = headline_rows(text)
    assert len(rows) >= 8
    for row in rows:
        assert row["command"] and row["value"] and row["machine, date"], row
        commit = row["commit"]
        assert re.fullmatch(r"[0-9a-f]{7,40}", commit), row
        if (ROOT / ".git").exists():  # a checkout (not an unpacked source tree): the commit must be in it
            found = subprocess.run(["git", "-C", str(ROOT), "cat-file", "-e", f"{commit}^{{commit}}"],
                                   capture_output=True)
            assert found.returncode == 0, f"BENCHMARKS.md's headline names commit {commit}, which the repository lacks"
    figures = " ".join(row["figure"] for row in rows)
    for needed in ("training / physics", "1M-step", "learning", "install"):
        assert needed in figures, needed
