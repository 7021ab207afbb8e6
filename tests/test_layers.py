"""The layer rules of docs/ARCHITECTURE.md, checked by walking every module's imports (docs/DESIGN.md's table)."""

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
