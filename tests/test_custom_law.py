"""A control law defined here, in the test module, registered and run in every mode.

This is the recipe of docs/howto/add-a-law.md: one file with the law's parameters, its
record and state, a compiled step function and a register call; a controller set that
names its module in ``law_modules``.
"""

from typing import NamedTuple

import numpy as np
import pytest
import yaml

from stepper_control.jit import njit
from stepper_control.laws import register_position_law
from stepper_interfaces import contract as c
from stepper_interfaces.params import ParamSpec
from stepper_sim.config import load_run
from stepper_sim.graph.modes import execute
from stepper_sim.specs import RunSpec

from conftest import CONFIG
from test_modes_and_replay import payloads


class Proportional(NamedTuple):
    """A proportional-only learning term: q = -k_p e_omega."""

    k_p: float  # Gain [A s/rad]
    ts: float  # Sample time [s]


class ProportionalState(NamedTuple):
    """The last estimate, for its backward-difference derivative."""

    last: np.ndarray


@njit(cache=True)
def proportional_step(p, s, k, t, e_theta, e_omega, i_q, base):
    """(q, dq/dt) with dq/dt by a backward difference (0 at step 0)."""
    q = -p.k_p * e_omega
    dq = 0.0 if k == 0 else (q - s.last[0]) / p.ts
    s.last[0] = q
    return q, dq


register_position_law(
    "proportional_test_law",
    (ParamSpec("k_p", 1.0, "gain of the proportional learning term [A s/rad]", 0.0, 100.0),),
    lambda v, ts: (Proportional(v["k_p"], ts), ProportionalState(np.zeros(1))),
    Proportional,
    proportional_step,
)


@pytest.fixture
def custom_set(tmp_path, monkeypatch):
    """pi_baseline with the position law replaced by the one above, by its module's name."""
    monkeypatch.setenv("PYTHONPATH", str(CONFIG.parent / "tests"))  # for the node processes
    doc = yaml.safe_load((CONFIG / "pi_baseline.yaml").read_text())
    pos = doc[c.POSITION_CONTROLLER]["ros__parameters"]
    del pos["ki_omega"]
    pos.update(algorithm="proportional_test_law", law_modules=[__name__], k_p=0.5)
    path = tmp_path / "custom.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_law_from_one_file_runs_bit_identically_in_every_mode(tmp_path, custom_set):
    motor = CONFIG / "motor.yaml"
    params = load_run(custom_set, motor)
    assert params[c.POSITION_CONTROLLER]["algorithm"] == "proportional_test_law"
    bags = {}
    for mode in ("engine", "composed", "processes"):
        bags[mode] = tmp_path / mode
        execute(RunSpec(custom_set, motor, 1.0, mode, bags[mode], params=params))
    ref = payloads(bags["engine"])
    assert {len(m) for m in ref.values()} == {4001}
    for mode in ("composed", "processes"):
        assert payloads(bags[mode]) == ref, mode
    from stepper_sim.bags.reader import load_columns

    cols = load_columns(bags["processes"])
    np.testing.assert_array_equal(cols["pos.learning_A"], -0.5 * cols["pos.e_omega_rad_s"])


def test_a_law_of_another_module_says_once_that_it_compiles_at_start(custom_set):
    """The docs promise one warning line (a start a few seconds longer); it never came."""
    import subprocess
    import sys
    from pathlib import Path

    stepper = Path(sys.executable).parent / "stepper"
    args = ["run", "--mode", "engine", "--no-bag", "--duration", "0.01"]
    runs = {
        cfg: subprocess.run(
            [str(stepper), *args, "--config", str(cfg)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        for cfg in (custom_set, CONFIG / "pi_baseline.yaml")
    }
    custom, builtin = runs.values()
    assert custom.returncode == 0 and builtin.returncode == 0, custom.stderr + builtin.stderr
    lines = [x for x in custom.stderr.splitlines() if "not built ahead of time" in x]
    assert lines == [
        "stepper: warning: law 'proportional_test_law' (test_custom_law) is not built ahead "
        "of time; its controllers and loop compile just in time at each start (a few "
        "seconds, then as fast as the built-in laws)"
    ], custom.stderr
    assert "warning" not in builtin.stderr, builtin.stderr


def test_stepper_loops_refuses_a_law_without_a_linear_model(custom_set, tmp_path):
    """One line naming the controller and the law, exit status 2, nothing written."""
    import subprocess
    import sys
    from pathlib import Path

    stepper = Path(sys.executable).parent / "stepper"
    out = tmp_path / "loops"
    r = subprocess.run(
        [str(stepper), "loops", "--config", str(custom_set), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert (
        "position_controller: proportional_test_law: this law has no linear model" in r.stderr
    ), r.stderr
    assert not out.exists()
