"""The compiled kernel against its oracle, the plain blocks."""
import numpy as np
import pytest

from stepper_sim.config import load_run
from stepper_sim.engine import run_blocks
from stepper_sim.kernel import run_kernel, supported

from conftest import CONFIG

pytestmark = pytest.mark.skipif(not supported(load_run(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml")),
                                reason="numba not installed")


@pytest.mark.parametrize("name", ["pi_baseline", "adaptive_learning_n15", "repetitive_pade_m7",
                                  "repetitive_delay", "adaptive_learning_n15_pi_current"])
def test_kernel_matches_the_blocks(name):
    """Not bit-identical (numpy's vectorised sin/cos and BLAS sum in another order), but within
    1e-6 of each signal's range on every sample of a 2 s run."""
    params = load_run(CONFIG / f"{name}.yaml", CONFIG / "motor.yaml")
    plain, fast = run_blocks(params, 2.0), run_kernel(params, 2.0)
    assert plain.keys() == fast.keys()
    for key in plain:
        scale = max(np.max(np.abs(plain[key])), 1e-9)
        assert np.max(np.abs(plain[key] - fast[key])) <= 1e-6 * scale, key
