"""The compiled blocks against their oracle, the plain blocks; the compiled loop against
the compiled blocks stepped one by one (what the nodes do)."""
import numpy as np
import pytest

from stepper_sim import engine
from stepper_sim.config import load_run
from stepper_sim.kernel import supported

from conftest import CONFIG

pytestmark = pytest.mark.skipif(not supported(load_run(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml")),
                                reason="numba not installed")

SETS = ["pi_baseline", "adaptive_learning_n15", "repetitive_pade_m7", "repetitive_delay",
        "adaptive_learning_n15_pi_current"]


@pytest.mark.parametrize("name", SETS)
def test_compiled_blocks_match_the_plain_blocks(name):
    """Not bit-identical (numpy's vectorised sin/cos and BLAS sum in another order), but within
    1e-6 of each signal's range on every sample of a 2 s run."""
    params = load_run(CONFIG / f"{name}.yaml", CONFIG / "motor.yaml")
    plain, fast = engine.run_blocks(params, 2.0, plain=True), engine.run_blocks(params, 2.0)
    assert plain.keys() == fast.keys()
    for key in plain:
        scale = max(np.max(np.abs(plain[key])), 1e-9)
        assert np.max(np.abs(plain[key] - fast[key])) <= 1e-6 * scale, key


@pytest.mark.parametrize("name", SETS)
def test_compiled_loop_is_the_compiled_blocks_bit_for_bit(name):
    params = load_run(CONFIG / f"{name}.yaml", CONFIG / "motor.yaml")
    loop = engine.run_blocks(params, 0.5)
    stepwise = engine._run_stepwise(params, 0.5, None, True, None, plain=False)
    for key in loop:
        assert np.array_equal(loop[key], stepwise[key]), key
