"""`tests/mutation_map.toml` stays true to the code it describes (docs/MUTATION.md): every module and test it
names exists, and every mutant it records as equivalent is still a mutant cosmic-ray makes of a line that is
still there, so that a stale entry cannot silently count a mutant as equivalent."""

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load_tool():
    spec = importlib.util.spec_from_file_location("rap_mutate_tool", ROOT / "tools" / "mutate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


mutate = _load_tool()
_, MODULES = mutate.load_map()


@pytest.mark.parametrize("module", MODULES, ids=lambda m: m.path)
def test_each_module_and_test_file_of_the_map_exists(module):
    assert (ROOT / module.path).is_file()
    for test in module.tests:
        path, _, name = test.partition("::")
        assert (ROOT / path).is_file(), test
        if name:
            assert f"def {name.partition('[')[0]}(" in (ROOT / path).read_text(), test


@pytest.mark.slow  # cosmic-ray parses the module once per mutant: some 20 s for the map's operators
@pytest.mark.parametrize("module", [m for m in MODULES if m.equivalent], ids=lambda m: m.path)
def test_each_equivalent_entry_names_a_mutant_made_of_a_line_still_there(module):
    from cosmic_ray.plugins import get_operator

    source = (ROOT / module.path).read_text()
    lines = {line.strip() for line in source.splitlines()}
    made = {}  # operator -> the (line, mutated line) pairs of every mutant it makes of the module
    for entry in module.equivalent:
        assert entry["line"] in lines, f"{module.path}: no line {entry['line']!r} any more"
        if entry["operator"] not in made:
            pairs = made[entry["operator"]] = set()
            for occurrence in range(10_000):  # until cosmic-ray has no mutant left
                mutated = mutate.mutate_code(source, get_operator(entry["operator"])(), occurrence)
                if mutated is None:
                    break
                pairs.update((a.strip(), b.strip()) for a, b in zip(source.splitlines(), mutated.splitlines())
                             if a != b)
        assert (entry["line"], entry["mutated"]) in made[entry["operator"]], \
            f"{module.path}: {entry['operator']} no longer turns {entry['line']!r} into {entry['mutated']!r}"


def test_changed_lines_reads_a_unified_diff():
    diff = "--- a/x.py\n+++ b/x.py\n@@ -1,3 +1,3 @@\n keep\n-    old = 1\n+    new = 2\n"
    assert mutate._changed_lines(diff) == (["old = 1"], ["new = 2"])
