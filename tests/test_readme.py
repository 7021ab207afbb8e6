"""The README a new maintainer reads first (issue 39, item 3), and docs/USAGE.md, where its option reference went:

- the README opens with the two commands, `make demo` and `make test`, both real targets of the Makefile, and the
  second is what CI runs (`.ci/run`);
- it stays short (at most about 150 lines);
- every relative link and every cited path of README.md and docs/USAGE.md exists: the folders
  tests/test_docs.py checks, and also results/, .ci/, the top-level documents (BENCHMARKS.md) and the packages
  named as `python -m PACKAGE`;
- nothing a user could do before is lost: every `rap` command, every one of its options and every make target is
  documented in docs/USAGE.md, which the README points to.

Each checker returns the problems it finds, and the tests at the bottom show that they catch them.
"""

from __future__ import annotations

import re
from pathlib import Path

from rap.cli.main import cli
from test_docs import broken_paths

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
USAGE = ROOT / "docs" / "USAGE.md"
MAX_README_LINES = 150

# paths test_docs.py does not look at: the studies' folders, CI, the top-level documents, `python -m` packages
MORE_PATHS = re.compile(r"(?<![\w./-])((?:results|\.ci)/[^\s`'\"()\[\]|,;]*|[A-Z][A-Z_]+\.md)")
PYTHON_MODULE = re.compile(r"python -m ([a-z_][a-z0-9_.]*[a-z0-9_])")
PLACEHOLDER = re.compile(r"[<>*?{}$]")
OPTION = r"(?<![\w-]){}(?![\w-])"


def first_commands(text: str) -> list[str]:
    """The commands of the README's first code block, without their comments."""
    block = re.search(r"```bash\n(.*?)```", text, re.DOTALL)
    return [line.split("#", 1)[0].strip() for line in block.group(1).splitlines() if line.strip()] if block else []


def missing_paths(text: str, source: Path) -> list[str]:
    """test_docs.py's broken links and paths, and those of the places it does not look at."""
    where = source.relative_to(ROOT)
    problems = broken_paths(text, source)
    for match in MORE_PATHS.finditer(text):
        path = match.group(1).rstrip(".:")
        before = text[:match.start()]
        if PLACEHOLDER.search(path) or before.endswith(":") or re.search(r"(--out|rap report)\s+$", before):
            continue  # a placeholder, <commit>:<path>, or what a command writes
        if path.endswith(".md") and "/" not in path:  # a top-level document: at the root, or next to the source
            if not (ROOT / path).exists() and not (source.parent / path).exists():
                problems.append(f"{where}: document {path} does not exist")
        elif not (ROOT / path).exists():
            problems.append(f"{where}: path {path} does not exist")
    for module in PYTHON_MODULE.findall(text):
        place = ROOT / "src" / module.replace(".", "/")
        if not ((place / "__main__.py").exists() or place.with_suffix(".py").exists()):
            problems.append(f"{where}: `python -m {module}` names no runnable module of src/")
    return problems


def undocumented(text: str, commands: dict, make_targets: list[str]) -> list[str]:
    """Every command (`rap NAME`), each of its long options and each make target must appear in `text`."""
    problems = []
    for name, command in sorted(commands.items()):
        if f"rap {name}" not in text:
            problems.append(f"command `rap {name}` is not documented")
        for param in command.params:
            for option in [*param.opts, *getattr(param, "secondary_opts", [])]:
                if option.startswith("--") and option != "--help" and not re.search(OPTION.format(re.escape(option)),
                                                                                     text):
                    problems.append(f"option `rap {name} {option}` is not documented")
    problems += [f"make target `make {target}` is not documented" for target in make_targets
                 if f"make {target}" not in text]
    return problems


def phony_targets(makefile: str) -> list[str]:
    match = re.search(r"^\.PHONY:(.*)$", makefile, re.MULTILINE)
    return match.group(1).split() if match else []


# ---------------------------------------------------------------------------------------------------- the tests
def test_the_readme_opens_with_the_two_commands_and_ci_runs_the_second():
    text = README.read_text()
    assert text.split("```bash", 1)[0].count("\n") <= 3, "the two commands come right after the title"
    assert first_commands(text) == ["make demo", "make test"]
    makefile = (ROOT / "Makefile").read_text()
    for target in ("demo", "test"):
        assert re.search(rf"^{target}:", makefile, re.MULTILINE), f"the Makefile has no {target} target"
    assert "make test" in [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]


def test_the_readme_is_short():
    lines = len(README.read_text().splitlines())
    assert lines <= MAX_README_LINES, f"README.md has {lines} lines; the reference belongs in docs/USAGE.md"


def test_the_readme_points_at_the_usage_reference():
    assert "(docs/USAGE.md)" in README.read_text()


def test_every_link_and_path_of_the_readme_and_usage_exists():
    problems = []
    for path in (README, USAGE):
        problems += missing_paths(path.read_text(), path)
    assert not problems, "\n".join(problems)


def test_every_command_option_and_make_target_is_documented_in_usage():
    makefile = (ROOT / "Makefile").read_text()
    problems = undocumented(USAGE.read_text(), cli.commands, phony_targets(makefile))
    assert not problems, "\n".join(problems)


# ------------------------------------------------------------------------------- the checkers catch what is broken
def test_a_missing_path_document_or_package_is_caught():
    text = ("see `results/no-such-study/README.md`, `results/hopper-small.json`, NOPE.md, BENCHMARKS.md, "
            "`python -m no_such_tool --help`, `python -m rap.cli.main --help`, `python -m rap --help`, `results/<study>`, `.ci/run`, `.ci/gone`, "
            "`rap experiment hopper-main --out results/new-study && rap report results/new-study`")
    problems = missing_paths(text, README)
    assert len(problems) == 5, problems
    assert ["no-such-study" in problems[0], "NOPE.md" in problems[1], ".ci/gone" in problems[2],
            "`python -m no_such_tool`" in problems[3], "`python -m rap`" in problems[4]] == [True] * 5, problems


def test_an_undocumented_command_option_or_target_is_caught():
    commands = {name: cli.commands[name] for name in ("report", "simulate")}
    text = "rap report DIR; rap simulate --env hopper --num-envs 64 --steps 500 --no-adversary; make test"
    problems = undocumented(text, commands, ["test", "demo"])
    assert sorted(problems) == sorted(["option `rap simulate --physics-threads` is not documented",
                                       "option `rap simulate --adversary` is not documented",
                                       "option `rap simulate --seed` is not documented",
                                       "make target `make demo` is not documented"]), problems
    assert not undocumented("rap report DIR", {"report": cli.commands["report"]}, [])
    # an option is a whole word: --seed is not documented by --seeds
    assert undocumented("rap x --seeds", {"x": cli.commands["simulate"]}, []) != []


def test_the_first_commands_are_read_without_their_comments():
    assert first_commands("# t\n\n```bash\nmake demo   # sets up\nmake test\n```\n") == ["make demo", "make test"]
