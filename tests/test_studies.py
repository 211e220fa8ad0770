"""The robustness study's plants, a failing point recorded as such, the periodic analysis."""

import math

import numpy as np
import pytest

from stepper_interfaces import contract as c
from stepper_sim.analysis.metrics import HARMONICS, periodic_part
from stepper_sim.config import load_param_file
from stepper_sim.studies.jobs import run_jobs
from stepper_sim.studies.robustness import cases, robustness

from conftest import CONFIG


def test_robustness_cases_change_one_quantity_or_a_corner():
    nominal = load_param_file(CONFIG / "motor.yaml")[c.PLANT]
    cs = cases(nominal)
    assert len(cs) == 1 + 7 * 2 + 8 and cs["nominal"] == {}
    assert cs["R +30%"] == {"motor_plant.resistance_ohm": pytest.approx(0.52)}
    assert cs["load masses -30%"] == {
        "motor_plant.bar_mass_kg": pytest.approx(0.1155),
        "motor_plant.ball_mass_kg": pytest.approx(0.1995),
    }
    flux = cs["flux harmonics +30%"]["motor_plant.flux_harmonic_ratios"]
    assert flux == pytest.approx([1.0, 0.0, 0.039, 0.0, 0.013])  # L_m1 stays the unit
    corner = cs["corner R -30%, K_m +30%, load -30%"]
    assert corner["motor_plant.torque_constant_Nm_A"] == pytest.approx(0.403)
    assert len(corner) == 4


def test_a_run_that_trips_is_recorded_and_the_others_go_on():
    job = lambda name, ov: (
        name,
        str(CONFIG / "pi_baseline.yaml"),
        str(CONFIG / "motor.yaml"),
        "engine",
        1.0,
        None,
        ov,
    )
    res = run_jobs(
        [job("ok", {}), job("trips", {"motor_plant.trip_current_A": 0.5})],
        1,
        "engine",
        keep_going=True,
    )
    assert res["ok"]["rms_e_theta_rad"] > 0
    assert "overcurrent" in res["trips"]["error"]


def test_robustness_table_of_a_short_study(tmp_path):
    doc = robustness(tmp_path, sets=["pi_baseline"], duration=2.0, jobs=2, echo=None)
    assert len(doc["results"]["pi_baseline"]) == 23
    text = (tmp_path / "robustness.md").read_text()
    assert "| corner R +30%, K_m +30%, load +30% |" in text and "(1.00)" in text


def test_periodic_part_of_a_known_signal():
    """x = a + b sin(w t) + 3 c sin(5 w t) + noise over 6 periods, the last 4 averaged:
    the mean and harmonics come back, the noise goes to the rest."""
    ts, T = 2.5e-4, 4.0
    t = np.arange(round(24.0 / ts) + 1) * ts
    w = 2 * math.pi / T
    rng = np.random.default_rng(0)
    clean = 0.2 + 0.5 * np.sin(w * t) + 0.3 * np.cos(5 * w * t)
    p = periodic_part(t, clean + 0.1 * rng.standard_normal(len(t)), T, 4)
    assert p["periods"] == 4 and p["window_s"] == [8.0, 24.0]
    h = p["harmonics"]
    assert len(h) == HARMONICS + 1
    assert h[0] == pytest.approx(0.2, abs=2e-3) and h[1] == pytest.approx(0.5, abs=2e-3)
    assert h[5] == pytest.approx(0.3, abs=2e-3) and max(h[2:5] + h[6:]) < 3e-3
    assert p["rms_harmonics"] == pytest.approx(math.sqrt(0.04 + 0.125 + 0.045), rel=0.01)
    assert p["rms_rest"] == pytest.approx(0.1 * math.sqrt(3 / 4), rel=0.02)  # K - 1 of K
    assert p["rms_total"] ** 2 == pytest.approx(p["rms_periodic"] ** 2 + p["rms_rest"] ** 2)
