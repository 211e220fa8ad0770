"""``stepper loops``: the loops linearised in discrete time, against what the loops are.

The linear models are checked against the physics (the current loop's crossover is
L0 k_iq / r_q over 2 pi L0, its phase margin what the sample-and-hold takes; the speed
loop's crossover is k_omega K_m / J), against python-control's own margins where those are
finite, and each law's linear model against the law's compiled step itself.
"""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stepper_interfaces import contract as c
from stepper_sim.config import load_run, with_overrides
from stepper_sim.studies.loops import analyse, loop_systems, margins

from conftest import CONFIG, ROOT

TS = c.SAMPLE_TIME_S
PI = CONFIG / "pi_baseline.yaml"
MOTOR = CONFIG / "motor.yaml"


@pytest.fixture(scope="module")
def report():
    return analyse(PI, MOTOR)


def test_the_current_loop_crosses_over_where_its_p_gain_meets_the_inductance(report):
    """|L| = (L0 k_iq / r_q) / (w L0) near the crossover: 409 Hz for the paper's gains; the
    zero-order hold's half sample takes 180 f_c Ts degrees of the 90 of an integrator."""
    params = load_run(PI, MOTOR)
    cur, plant = params[c.CURRENT_CONTROLLER], params[c.PLANT]
    kp = cur["inductance_H"] * cur["k_iq"] / cur["r_q"]
    f_c = kp / (2 * math.pi * plant["inductance_H"])
    got = report["loops"]["current"]
    assert got["crossover_hz"] == pytest.approx(f_c, rel=0.02)
    assert got["phase_margin_deg"] == pytest.approx(90 - 180 * got["crossover_hz"] * TS, abs=2.0)


def test_a_sample_of_computation_delay_takes_its_phase_at_the_crossover():
    """One sample more between the controller and the bridges: 360 f_c Ts degrees less."""
    params = load_run(PI, MOTOR)
    late = with_overrides(params, {f"{c.PLANT}.computation_delay_samples": 1})
    now = margins(loop_systems(params)["current"][0])
    then = margins(loop_systems(late)["current"][0])
    lost = now["phase_margin_deg"] - then["phase_margin_deg"]
    assert lost == pytest.approx(360 * now["crossover_hz"] * TS, abs=3.0)


def test_the_speed_loop_crosses_over_near_k_omega_k_m_over_j(report):
    """The figure `stepper plant check` gives (13.98 Hz), within what the current loop and
    the filter's resonance move it; python-control's margins agree where finite."""
    from stepper_sim.studies.plantcheck import check_plant

    params = load_run(PI, MOTOR)
    rows, _ = check_plant(params[c.PLANT], 3.0, params)
    rough = next(v for name, v, *_ in rows if name == "speed-loop crossover")
    got = report["loops"]["speed"]
    assert got["crossover_hz"] == pytest.approx(rough, rel=0.10)
    theirs = got["python_control"]
    assert theirs["crossover_hz"] == pytest.approx(got["crossover_hz"], rel=0.005)
    assert theirs["phase_margin_deg"] == pytest.approx(got["phase_margin_deg"], abs=0.5)
    assert theirs["gain_margin_db"] == pytest.approx(got["gain_margin_db"], abs=0.2)
    assert report["closed_loop_stable"] and 0 < report["loops"]["position"]["ms"] < 2.0


def _law_outputs(step, p, s, e):
    """The compiled law's (q, dq) for the error sequence ``e`` on e_omega."""
    out = []
    for k, x in enumerate(e):
        out.append(step(p, s, k, k * TS, 0.0, float(x), 0.0, 0.0))
    return np.array(out)


@pytest.mark.parametrize("config", ["pi_baseline", "adaptive_learning_n5_pi_current"])
def test_a_laws_linear_model_is_its_compiled_step(config):
    """The linear model (its terms, realised as one system of two outputs) driven by the
    same e_omega as the law's own step gives the same estimate and derivative, to
    rounding, with the projection's bound far away."""
    import control as ct

    from stepper_control.controllers import position_params
    from stepper_control.laws.registry import _BY_RECORD, linear_of
    from stepper_sim.studies.loops import _law

    values = dict(load_run(CONFIG / f"{config}.yaml", MOTOR)[c.POSITION_CONTROLLER])
    if "bound_q" in values:
        values["bound_q"] = 1e6
    p, s = position_params(values, TS)
    e = 1e-3 * np.random.default_rng(4).standard_normal(400)
    step = _BY_RECORD[type(p.law)].step
    want = _law_outputs(step, p.law, s.law, e)
    p2, s2 = position_params(values, TS)
    sys = _law(*linear_of(p2.law, s2.law, "test"), TS)
    got = ct.forced_response(sys, T=np.arange(len(e)) * TS, U=e).outputs.T
    assert np.allclose(got, want, rtol=1e-9, atol=1e-12), np.abs(got - want).max()


def test_the_adaptive_laws_internal_model_sits_at_the_harmonics():
    """N = 5: poles on the unit circle at DC and at 1/T* and 2/T*, nowhere else."""
    from stepper_control.controllers import position_params
    from stepper_control.laws.registry import linear_of
    from stepper_sim.studies.loops import _law

    values = load_run(CONFIG / "adaptive_learning_n5.yaml", MOTOR)[c.POSITION_CONTROLLER]
    p, s = position_params(values, TS)
    poles = _law(*linear_of(p.law, s.law, "test"), TS).poles()
    assert np.allclose(np.abs(poles), 1.0)
    freqs = sorted({round(abs(np.angle(z)) / (2 * math.pi * TS), 9) for z in poles})
    period = values["period_s"]
    assert freqs == pytest.approx([0.0, 1 / period, 2 / period], abs=1e-9)


def test_stepper_loops_writes_its_report_and_refuses_a_law_without_a_model(tmp_path):
    exe = Path(sys.executable).parent / "stepper"
    r = subprocess.run(
        [str(exe), "loops", "--config", str(PI), "--out", str(tmp_path / "pi")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "| current | 4" in r.stdout and "linearised graph is stable" in r.stdout
    for f in ("loops.json", "loops.md", "bode.png"):
        assert (tmp_path / "pi" / f).stat().st_size > 0
    r = subprocess.run(
        [str(exe), "loops", "--config", str(CONFIG / "adaptive_learning_n15.yaml")]
        + ["--out", str(tmp_path / "n15")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "current_controller: adaptive_learning: this law has no linear model" in r.stderr
    assert not (tmp_path / "n15").exists()


def test_the_how_tos_table_is_the_reports(report):
    """docs/howto/loops.md quotes the report of the PI baseline, row for row."""
    from stepper_sim.studies.loops import format_report

    page = (ROOT / "docs" / "howto" / "loops.md").read_text().splitlines()
    rows = [x for x in format_report(report).splitlines() if x.startswith("| ")]
    assert all(row in page for row in rows), rows
