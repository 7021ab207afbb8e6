"""The layer rules of docs/ARCHITECTURE.md, checked by walking every module's imports (docs/DESIGN.md's table),
and no import circle between any two modules of src/rap (docs/ARCHITECTURE.md: one direction between files)."""

import ast
import pathlib
import subprocess
import sys

import pytest

import rap
from rap.envs.robots import ROBOTS

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "rap"
LAYERS = ["util", "envs", "sim", "nets", "ppo", "train", "eval", "experiments", "report", "cli"]

# which rap layers each layer may import (besides itself), and which outside packages it must never import
ALLOWED = {
    "util": set(),
    "envs": set(),
    "sim": {"envs"},
    "nets": set(),
    "ppo": {"nets"},
    "train": {"envs", "sim", "nets", "ppo"},
    "eval": {"envs", "sim", "nets", "train"},
    "experiments": {"envs", "sim", "nets", "ppo", "train", "eval", "report"},
    "report": set(),
    "cli": set(LAYERS),
}
FORBIDDEN = {
    "util": {"jax", "optax", "mujoco", "gymnasium"},
    "envs": {"jax", "optax"},
    "sim": {"jax", "optax"},
    "nets": {"gymnasium", "mujoco"},
    "ppo": {"gymnasium", "mujoco"},
    "train": {"ray"},
    "eval": {"ray"},
    "report": {"jax", "optax", "mujoco"},
}
# the learning core is JAX: nothing in the package may need PyTorch (a plain install must not pull CUDA)
EVERYWHERE = {"torch"}
# eval may use the training layer's checkpoints and exported policies, never its PPO internals
FORBIDDEN_MODULES = {"eval": {"rap.ppo"}}


def imports_of(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def module_name(path: pathlib.Path, root: pathlib.Path) -> str:
    """`rap.envs.robots` for root/rap/envs/robots.py; a package's `__init__.py` is the package (`rap.envs`)."""
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imported_module_names(path: pathlib.Path, module: str) -> set[str]:
    """Every module name an import statement of `path` names, at module level or inside a function (a deferred
    import is still a dependency: the issue 39 circle ran through two of them), relative imports resolved;
    `from a import b` names both `a` and `a.b`, whichever of them is a module. Imports under
    `if TYPE_CHECKING:` are left out: they are never executed (annotations are strings, `from __future__
    import annotations`), so they order nothing at run time."""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    names: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package[:len(package) - (node.level - 1)]
                base = ".".join(anchor + ([node.module] if node.module else []))
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text(), filename=str(path)))
    return names


def import_graph(package_dir: pathlib.Path) -> dict[str, set[str]]:
    """Module -> the modules of the same top-level package that it imports (itself left out)."""
    paths = {module_name(path, package_dir.parent): path for path in sorted(package_dir.rglob("*.py"))}
    return {module: {name for name in imported_module_names(path, module) if name in paths and name != module}
            for module, path in paths.items()}


def import_circles(graph: dict[str, set[str]]) -> list[tuple[list[str], list[str]]]:
    """Each strongly connected group of modules (Tarjan's algorithm) as (its modules, sorted; a shortest circle
    through the first of them, in import order); empty when the imports run one way only."""
    index: dict[str, int] = {}
    lowlink: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[set[str]] = []

    def connect(module: str) -> None:
        index[module] = lowlink[module] = len(index)
        stack.append(module)
        on_stack.add(module)
        for target in sorted(graph[module]):
            if target not in index:
                connect(target)
                lowlink[module] = min(lowlink[module], lowlink[target])
            elif target in on_stack:
                lowlink[module] = min(lowlink[module], index[target])
        if lowlink[module] == index[module]:
            group = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                group.add(member)
                if member == module:
                    break
            if len(group) > 1:
                groups.append(group)

    for module in sorted(graph):
        if module not in index:
            connect(module)
    circles = []
    for group in groups:
        start = min(group)
        # a shortest way from start back to itself inside the group (breadth first), to name in the message
        paths = {start: [start]}
        frontier = [start]
        circle = None
        while frontier and circle is None:
            following = []
            for module in frontier:
                for target in sorted(graph[module] & group):
                    if target == start:
                        circle = paths[module]
                        break
                    if target not in paths:
                        paths[target] = paths[module] + [target]
                        following.append(target)
                if circle is not None:
                    break
            frontier = following
        circles.append((sorted(group), circle))
    return sorted(circles)


def test_no_import_circle_between_modules():
    circles = import_circles(import_graph(SRC))
    assert not circles, "import circles: " + "; ".join(
        f"{', '.join(group)} import each other, e.g. {' -> '.join(circle + [circle[0]])}" for group, circle in circles)


def test_import_circles_are_found_through_deferred_and_relative_imports(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "from pkg.sub import a\n",
        "sub/__init__.py": "",
        "sub/a.py": "from . import b\n",
        "sub/b.py": "def later():\n    from pkg.sub.c import thing\n",
        "sub/c.py": "import pkg.sub.a\nthing = 1\n",
        "sub/typed.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.sub import typed_too\n",
        "sub/typed_too.py": "from pkg.sub import typed\n",
    }
    for name, text in files.items():
        (package / name).write_text(text)
    circle = ["pkg.sub.a", "pkg.sub.b", "pkg.sub.c"]
    assert import_circles(import_graph(package)) == [(circle, circle)]
    (package / "sub/c.py").write_text("thing = 1\n")
    assert import_circles(import_graph(package)) == []


def modules():
    for layer in LAYERS:
        for path in sorted((SRC / layer).rglob("*.py")):
            yield layer, path


@pytest.mark.parametrize("layer,path", list(modules()), ids=lambda v: str(v).split("src/")[-1])
def test_module_respects_layer_rules(layer, path):
    for name in imports_of(path):
        top = name.split(".")[0]
        assert top not in FORBIDDEN.get(layer, set()) | EVERYWHERE, f"{path.name} ({layer}) imports {name}"
        if top == "rap" and name != "rap":
            target = name.split(".")[1]
            assert target in (layer, "util") or target in ALLOWED[layer], f"{path.name} ({layer}) imports {name}"
            for forbidden in FORBIDDEN_MODULES.get(layer, ()):
                assert not name.startswith(forbidden), f"{path.name} ({layer}) imports {name}"


def test_every_layer_is_known():
    packages = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert packages == set(LAYERS)


def test_import_rap_loads_neither_mujoco_nor_jax():
    code = "import sys, rap, rap.report; print('mujoco' in sys.modules, 'jax' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False", "False"]


def test_gymnasium_ids_follow_the_robot_table():
    assert list(rap.GYMNASIUM_IDS.items()) == [(f"rap/{r.gymnasium_id}", r.name) for r in ROBOTS.values()]


def test_cli_robot_choices_follow_the_robot_table():
    from rap.cli.main import ROBOT_CHOICES

    assert ROBOT_CHOICES == tuple(ROBOTS)
