"""The same source without the compiler: ``NUMBA_DISABLE_JIT=1`` runs every block as plain
Python, and the closed loop gives the compiled loop's numbers."""

import os
import subprocess
import sys

import numpy as np
import pytest

from stepper_sim.config import load_run
from stepper_sim.graph.engine import run_columns

from conftest import CONFIG, ROOT

SETS = [
    "pi_baseline",
    "adaptive_learning_n15",
    "repetitive_pade_m7",
    "repetitive_delay",
    "adaptive_learning_n15_pi_current",
]
DURATION = 0.05

SCRIPT = """
import sys, numpy as np
from stepper_control import jit
from stepper_sim.config import load_run
from stepper_sim.graph.engine import run_columns
assert not jit.enabled
r = run_columns(load_run(sys.argv[1], sys.argv[2]), float(sys.argv[3]))
np.savez(sys.argv[4], **r)
"""


@pytest.mark.parametrize("name", SETS)
def test_plain_python_loop_matches_the_compiled_loop(tmp_path, name):
    cfg, motor = CONFIG / f"{name}.yaml", CONFIG / "motor.yaml"
    out = tmp_path / "plain.npz"
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run(
        [sys.executable, "-c", SCRIPT, str(cfg), str(motor), str(DURATION), str(out)],
        env=env,
        cwd=ROOT,
        check=True,
        timeout=300,
    )
    plain = np.load(out)
    fast = run_columns(load_run(cfg, motor), DURATION)
    assert set(plain.files) == set(fast)
    for key in fast:
        scale = max(np.max(np.abs(fast[key])), 1e-12)
        assert np.max(np.abs(plain[key] - fast[key])) <= 1e-9 * scale, key
