"""Closed loop on the default plant, blocks in lockstep (3 periods of 4 s per set)."""

import pytest

from stepper_sim.analysis.metrics import rms
from stepper_sim.config import load_run
from stepper_sim.graph.engine import run_columns

from conftest import CONFIG

SETS = [
    "adaptive_learning_n15",
    "adaptive_learning_n5",
    "repetitive_pade_m7",
    "repetitive_pade_m3",
    "repetitive_delay",
    "adaptive_learning_n15_pi_current",
    "repetitive_pade_m7_pi_current",
    "repetitive_delay_pi_current",
    "adaptive_learning_n5_pi_current",
    "repetitive_pade_m3_pi_current",
]
DURATION = 12.0


def trials(name):
    r = run_columns(load_run(CONFIG / f"{name}.yaml", CONFIG / "motor.yaml"), DURATION)
    return [rms(r["t"], r["pos.e_theta_rad"], 4 * j, 4 * j + 4) for j in range(3)]


@pytest.fixture(scope="module")
def baseline():
    return trials("pi_baseline")


@pytest.mark.parametrize("name", SETS)
def test_learning_set_learns_and_beats_the_pi_baseline(name, baseline):
    r = trials(name)
    assert r[2] < 0.7 * r[0], r  # per-trial RMS falls from trial 1 to trial 3
    assert r[2] < baseline[2], (r, baseline)  # and beats the PI baseline by the last trial
    assert r[2] < 0.02


def test_the_inferred_rig_is_the_lightest_load_on_which_the_paper_sets_run_at_20_hz():
    """With the paper's 20 Hz speed filter Padé m = 7 trips on the default load; on the load
    masses x INFERRED_RIG_LOAD every paper set runs 36 s without a trip: the lower bound
    on the rig's load that docs/results.md reports."""
    from stepper_sim.specs import StudySpec
    from stepper_sim.studies.compare import INFERRED_RIG_HZ, PAPER, inferred_rig
    from stepper_sim.studies.jobs import make_job, run_one

    study = StudySpec(None, CONFIG / "motor.yaml", 36.0, "engine")

    def run(name, overrides):
        return run_one(make_job(name, study, CONFIG / f"{name}.yaml", None, overrides), True)[1]

    default_load = run("repetitive_pade_m7", {"speed_filter.bandwidth_hz": INFERRED_RIG_HZ})
    assert default_load.get("trip"), default_load
    for name in PAPER:
        r = run(name, inferred_rig(CONFIG / "motor.yaml"))
        assert "error" not in r and r["rms_e_theta_rad"] < 1e-2, (name, r.get("error"))
