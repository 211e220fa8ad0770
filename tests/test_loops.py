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


def _law(kind: str, config: str):
    """The law of a set's controller (``kind`` position or current), its bounds far away
    (the projection and the saturation inactive): (step, record, state, linear model)."""
    from stepper_control.controllers import current_params, position_params
    from stepper_control.laws.registry import _BY_RECORD, linear_of

    section = c.POSITION_CONTROLLER if kind == "position" else c.CURRENT_CONTROLLER
    values = dict(load_run(CONFIG / f"{config}.yaml", MOTOR)[section])
    for bound in ("bound_q", "bound_qd", "bound_qq"):
        if bound in values:
            values[bound] = 1e6
    build = position_params if kind == "position" else current_params
    p, s = build(values, TS)
    p2, s2 = build(values, TS)
    return _BY_RECORD[type(p.law)].step, p.law, s.law, linear_of(p2.law, s2.law, "test")


def _drive(kind, step, p, s, inputs):
    """The compiled law's (q, dq) for the input rows ``inputs`` (e_omega, i_q - base) of a
    position law, (e_iq, i_q, v_q) of a current law."""
    out = []
    for k, x in enumerate(inputs):
        t = k * TS
        if kind == "position":
            out.append(step(p, s, k, t, 0.0, float(x[0]), float(x[1]), 0.0))
        else:
            q = step(p, s, k, t, 0.0, float(x[0]), 0.0, 0.0, float(x[1]), 0.0, float(x[2]))
            out.append((q[1], 0.0))
    return np.array(out)


_ALL = {"position": ("e_omega", "i_q_base"), "current": ("e_iq", "i_q", "v_q")}

REALISED = [
    ("position", "pi_baseline"),
    ("position", "adaptive_learning_n5"),
    ("position", "repetitive_pade_m3"),
    ("current", "pi_baseline"),
    ("current", "adaptive_learning_n5"),
    ("current", "repetitive_pade_m7"),
]


@pytest.mark.parametrize("kind, config", REALISED)
def test_a_laws_linear_model_is_its_compiled_step(kind, config):
    """The linear model driven by the same signals as the law's own step gives the same
    term and derivative, to rounding: the integral actions, the Fourier estimates of (14)
    and (15) (with the current observer), and the Padé estimators (16), (17) with the
    algebraic loop of (16) solved."""
    import control as ct

    step, p, s, lin = _law(kind, config)
    x = 1e-3 * np.random.default_rng(4).standard_normal((400, len(_ALL[kind])))
    want = _drive(kind, step, p, s, x)
    u = x[:, [_ALL[kind].index(name) for name in lin.inputs]]
    got = ct.forced_response(ct.ss(*lin.ss, TS), T=np.arange(len(x)) * TS, U=u.T).outputs.T
    assert np.allclose(got, want, rtol=1e-8, atol=1e-12), np.abs(got - want).max()


@pytest.mark.parametrize("kind", ["position", "current"])
def test_the_delay_lines_response_is_its_compiled_step(kind):
    """A sine at the 80th harmonic (20 Hz) through the law's own step for eight periods:
    over the last period, the term's part at 20 Hz is the frequency response's to 1e-4,
    what the start's transient leaves (the Q filter takes it by Qf(20 Hz) = 0.23 a period,
    the other harmonics are orthogonal over a period)."""
    step, p, s, lin = _law(kind, "repetitive_delay")
    f, n = 20.0, 8 * round(4.0 / TS)
    k = np.arange(n)
    amp = {"position": (1e-2, 3e-3j), "current": (1e-2, 0, 0)}[kind]
    phasors = np.array(amp, complex)
    x = np.real(phasors[None, :] * np.exp(2j * math.pi * f * k * TS)[:, None])
    got = _drive(kind, step, p, s, x)[-n // 8 :]
    basis = np.exp(-2j * math.pi * f * k[-n // 8 :] * TS)
    measured = 2 * (basis @ got) / len(basis)  # the phasors of (q, dq) at f
    z = np.exp(2j * math.pi * f * TS)
    resp = lin.response(np.array([z]))[0]
    want = resp @ phasors[[_ALL[kind].index(name) for name in lin.inputs]]
    rows = 2 if kind == "position" else 1
    assert np.allclose(measured[:rows], want[:rows], rtol=1e-4), (measured, want)


def test_the_delay_lines_q_filter_decides_whether_it_learns():
    """The period gain |Qf (1 - mu_q M)|: above 1 without the Q filter (the paper's scheme,
    which re-learns noise and diverges here after some trials, the set's comment), below
    1 with the set's 161-sample filter."""
    from stepper_sim.studies.loops import stability

    params = load_run(CONFIG / "repetitive_delay_pi_current.yaml", MOTOR)
    gains = {}
    for w in (0, 80):
        varied = with_overrides(params, {f"{c.POSITION_CONTROLLER}.q_filter_half_width": w})
        st = stability(varied, math.pi)
        gains[w] = st["period_gain"]["position_law"]
        assert st["max_pole_radius"] < 1.0
    assert gains[0] == pytest.approx(1.21, abs=0.02) and gains[80] == pytest.approx(0.50, abs=0.02)


def test_the_adaptive_laws_internal_model_sits_at_the_harmonics():
    """N = 5: poles on the unit circle at DC and at 1/T* and 2/T*, nowhere else."""
    import control as ct

    *_, lin = _law("position", "adaptive_learning_n5")
    poles = ct.ss(*lin.ss, TS).poles()
    assert np.allclose(np.abs(poles), 1.0)
    freqs = sorted({round(abs(np.angle(z)) / (2 * math.pi * TS), 9) for z in poles})
    assert freqs == pytest.approx([0.0, 1 / 4.0, 2 / 4.0], abs=1e-9)


def test_the_loops_explain_the_trips():
    """The trips the filter map and the NEMA 17 file found, in the loops' margins: Padé
    m = 7 with the paper's 20 Hz filter has a position loop with no phase margin left (an
    unstable graph), m = 3 keeps a few degrees; the paper's gains on the NEMA 17 file put
    the speed loop's crossover past 100 Hz with a negative phase margin."""
    from stepper_sim.studies.loops import stability

    def at(config, motor="motor.yaml", **over):
        params = with_overrides(load_run(CONFIG / f"{config}.yaml", CONFIG / motor), over)
        th = params[c.POSITION_CONTROLLER]["reference_offset_rad"]
        loops = loop_systems(params, th)
        return {k: margins(v) for k, v in loops.items()}, stability(params, th)["stable"]

    slow = {f"{c.SPEED_FILTER}.bandwidth_hz": 20.0}
    m7, m7_stable = at("repetitive_pade_m7", **slow)
    m3, m3_stable = at("repetitive_pade_m3", **slow)
    assert m7["position"]["phase_margin_deg"] < 1.0 and not m7_stable
    assert 3.0 < m3["position"]["phase_margin_deg"] < 12.0 and m3_stable
    nema, nema_stable = at("adaptive_learning_n15", "motor_nema17.yaml")
    assert nema["speed"]["crossover_hz"] > 100.0 and nema["speed"]["phase_margin_deg"] < 0.0
    assert not nema_stable


def test_stepper_loops_writes_its_report(tmp_path):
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


def test_the_how_tos_table_is_the_reports(report):
    """docs/howto/loops.md quotes the report of the PI baseline, row for row."""
    from stepper_sim.studies.loops import format_report

    page = (ROOT / "docs" / "howto" / "loops.md").read_text().splitlines()
    rows = [x for x in format_report(report).splitlines() if x.startswith("| ")]
    assert all(row in page for row in rows), rows


@pytest.fixture(scope="module")
def harmonics():
    from stepper_sim.studies.harmonics import analyse

    return analyse(MOTOR, CONFIG)


def test_the_laws_at_the_harmonics_are_what_their_equations_give(harmonics):
    """At f_k = k / T*: the PI integral's k_i / w (to the discrete integrator's 1e-3), the
    adaptive law's internal model at h <= (N - 1) / 2 and a finite gain above, the Padé
    current law's mu_delta / (1 - beta) where its approximant holds (k = 1 for m = 7),
    and the delay line's mu_delta / (1 - Qf(f_k))."""
    sets = harmonics["sets"]
    k = np.arange(1, 21)
    w = 2 * math.pi * k / 4.0
    pos_pi = np.array(sets["pi_baseline"]["position_gain_A_s_rad"])
    assert np.allclose(pos_pi, 20.0 / w, rtol=1e-3)
    cur_pi = np.array(sets["pi_baseline"]["current_gain_V_A"])
    assert np.allclose(cur_pi, 1000.0 / w, rtol=1e-3)
    n15 = sets["adaptive_learning_n15"]["position_gain_A_s_rad"]
    assert n15[:7] == ["inf"] * 7 and all(isinstance(x, float) for x in n15[7:])
    assert sets["adaptive_learning_n5"]["current_internal_model"] == [1, 2]
    assert sets["repetitive_pade_m7"]["current_gain_V_A"][0] == pytest.approx(60.0, rel=1e-3)
    wq = 80  # the set's Q-filter half width
    qf = (1 + 2 * np.cos(np.outer(w * TS, np.arange(1, wq + 1))).sum(1)) / (2 * wq + 1)
    assert np.allclose(sets["repetitive_delay"]["current_gain_V_A"], 3.0 / (1 - qf), rtol=1e-9)


def test_the_pade_error_is_scipys_approximant(harmonics):
    """|P[m, m](j 2 pi k) - e^{-j 2 pi k}| against scipy's Padé approximant of the Taylor
    series of e^{-x}."""
    from scipy.interpolate import pade

    k = np.arange(1, 21)
    x = 2j * math.pi * k
    for m in (3, 7):
        taylor = [(-1.0) ** i / math.factorial(i) for i in range(2 * m + 1)]
        p, q = pade(taylor, m, m)
        want = np.abs(p(x) / q(x) - np.exp(-x))
        assert np.allclose(harmonics["pade_error"][m], want, rtol=1e-6), m


def test_the_excitation_adds_its_sine_where_it_is_set():
    """u_q, i_q* and omega* each get A sin(2 pi f k Ts) added and nothing else moves (the
    PI laws read e_iq and e_omega, which the sine at u_q and at i_q* does not enter);
    off, the step is the one without it, bit for bit."""
    from stepper_control.controllers import (
        CO,
        PO,
        current_params,
        current_step,
        position_params,
        position_step,
    )

    params = load_run(PI, MOTOR)
    amp, f = 0.7, 37.0
    k = np.arange(50)
    d = amp * np.sin(2 * math.pi * f * (k * TS))

    def rows(section, point, build, step, args):
        values = dict(params[section])
        if point != "off":
            values.update(excitation=point, excitation_amplitude=amp, excitation_frequency_hz=f)
        p, s = build(values, TS)
        out, got = np.zeros(len(PO) if section == c.POSITION_CONTROLLER else len(CO)), []
        for _ in k:
            step(p, s, *args, out)
            got.append(out.copy())
        return np.array(got)

    cur_args = (math.pi, 0.3, 0.5, -0.2, 0.0, 0.4, 0.0)
    off = rows(c.CURRENT_CONTROLLER, "off", current_params, current_step, cur_args)
    on = rows(c.CURRENT_CONTROLLER, "u_q", current_params, current_step, cur_args)
    assert np.allclose(on[:, CO.u_q_V] - off[:, CO.u_q_V], d, atol=1e-12)
    assert np.array_equal(on[:, CO.u_d_V], off[:, CO.u_d_V])
    pos_args = (math.pi + 0.01, 0.2, 0.5, -0.2)
    off = rows(c.POSITION_CONTROLLER, "off", position_params, position_step, pos_args)
    on = rows(c.POSITION_CONTROLLER, "i_q_ref", position_params, position_step, pos_args)
    assert np.allclose(on[:, PO.i_q_ref_A] - off[:, PO.i_q_ref_A], d, atol=1e-12)
    assert np.array_equal(on[:, PO.learning_A], off[:, PO.learning_A])
    on = rows(c.POSITION_CONTROLLER, "omega_ref", position_params, position_step, pos_args)
    assert np.allclose(on[:, PO.omega_ref_rad_s] - off[:, PO.omega_ref_rad_s], d, atol=1e-12)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--loops", "current,torque"], "unknown loop 'torque' (loops: current, speed, position)"),
        (["--freqs", "0,10"], "'0,10': every value must be positive and finite"),
        (["--freqs", "10,2000"], "--freqs 2000 Hz: must be above 0 and below the Nyquist"),
        (["--amplitude-u-q", "0"], "the amplitude at u_q must be positive (got 0 V)"),
        (["--amplitude-i-q", "12.5"], "12.5 A, is not below the drive's trip current (12 A)"),
        (["--freqs", "10", "--no-measure"], None),
    ],
)
def test_stepper_loops_measure_refuses_bad_input_in_one_line(args, message, tmp_path):
    exe = Path(sys.executable).parent / "stepper"
    cmd = [str(exe), "loops", "--config", str(PI), "--out", str(tmp_path / "x")]
    if message is None:  # a --measure option without --measure
        cmd += args[:2]
        message = "--freqs is an option of --measure"
    else:
        cmd += ["--measure", *args]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert message in r.stderr, r.stderr
    assert not (tmp_path / "x").exists()


def test_a_point_that_trips_or_drowns_is_said_so_never_a_number():
    """2.9 A at i_q* at 100 Hz (above the crossover, where the loop does not take it out)
    on top of the reference's current trips a drive of 3 A: the point says so; at 1 kHz
    the speed and position loops' return is below the noise; a return mostly at 3f is
    not linear."""
    from stepper_sim.studies.fresp import estimate, measure_point

    low_trip = {f"{c.PLANT}.trip_current_A": 3.0}
    pt = measure_point((str(PI), str(MOTOR), "i_q_ref", 100.125, 2.9, low_trip))
    assert pt["trip"] and "overcurrent" in pt["error"] and "loops" not in pt, pt
    pt = measure_point((str(PI), str(MOTOR), "i_q_ref", 1000.125, 1.0, None))
    for loop in ("speed", "position"):
        assert pt["loops"][loop]["status"] == "below the noise" and pt["loops"][loop]["L"] is None
    e = estimate(np.array([0.1, 0.3, 0.0, 0.0, 0.01, 0.01]), 1.0, 3)
    assert e["status"] == "not linear" and e["L"] is None and e["share"] == pytest.approx(3.0)


def test_the_measured_loops_agree_with_the_linearised_ones(tmp_path):
    """PI baseline on the default plant, by injection on Dask (2 workers) near each
    crossover: the current and the speed loop's crossovers within 10 % and phase margins
    within 5 degrees of the linearised ones (measured: within 2 % and 0.5 degrees)."""
    exe = Path(sys.executable).parent / "stepper"
    out = tmp_path / "m"
    r = subprocess.run(
        [str(exe), "loops", "--config", str(PI), "--measure", "--loops", "current,speed"]
        + ["--freqs", "10,14,20,300,400,500", "--jobs", "2", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    import json

    measured = json.loads((out / "loops.json").read_text())["measured"]["loops"]
    for loop in ("current", "speed"):
        m = measured[loop]
        assert abs(m["crossover_rel_diff"]) < 0.10, (loop, m["crossover_rel_diff"])
        assert abs(m["phase_margin_diff_deg"]) < 5.0, (loop, m["phase_margin_diff_deg"])
        near = [p for p in m["points"] if 0.5 < p["f_hz"] / m["crossover_hz"] < 2.0]
        assert len(near) == 3 and all(p["status"] == "ok" for p in near), m["points"]
    assert "| current | 41" in r.stdout and "circles" not in r.stdout
