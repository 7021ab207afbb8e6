"""The compiled PPO update against an independent reference: the previous PyTorch implementation's numbers.

tests/fixtures/make_ppo_reference.py ran the previous learning core (commit 805310c: eager PyTorch, hand-derived
gradients pinned to autograd) on two captured batches with recorded shuffles and saved its start and final
weights. The compiled update, given the same batch, start weights and shuffles, must end at the same weights
after one full update (all epochs, all minibatches): 1e-5 of the step each weight took, in float64 so that
the comparison measures the mathematics, not float32 rounding at a clipping boundary.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

CHECK = Path(__file__).parent / "ppo_reference_check.py"


@pytest.fixture(scope="module")
def reference_errors():
    env = {**os.environ, "JAX_ENABLE_X64": "1"}
    out = subprocess.run([sys.executable, str(CHECK)], capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow  # a float64 subprocess compiles its own update: about 9 s on an idle 2-core machine
@pytest.mark.parametrize("case", ["fast_agent", "population"])
def test_compiled_update_equals_the_previous_implementation(reference_errors, case):
    result = reference_errors[case]
    assert result["dtype"] == "float64"
    # relative to each tensor's own change, so a wrong step shows even where the weights are large
    assert result["max_relative_to_step"] < 1e-5, result
    assert result["max_relative_to_weight"] < 1e-5, result
    for name, error in result["diagnostics"].items():
        assert error < 1e-5, (name, result)
