"""What a real drive adds to the plant, each against its physics: H-bridge dead-time,
Coulomb and Stribeck friction with stick, encoder eccentricity and line errors, Hall gain
errors and offset drift, and the winding's temperature. Each is off in config/motor.yaml
and on in config/motor_bench.yaml."""

import math

import numpy as np
import pytest

from stepper_sim.model.mechanics import friction
from stepper_sim.model.plant import AUX, MotorPlant, X, plant_measure, plant_params, plant_state

from conftest import CONFIG, ideal_plant

SINUSOIDAL = dict(flux_harmonic_ratios=[1.0, 0.0, 0.0, 0.0], cogging_torques_Nm=[0.0])
LOCKED = dict(rotor_inertia_kg_m2=10.0, bar_mass_kg=0.0, ball_mass_kg=0.0)  # J huge, no load
FREE = dict(bar_mass_kg=0.0, ball_mass_kg=0.0, viscous_friction_Nm_s_rad=0.0, **SINUSOIDAL)


def _steady_current(u_a: float, steps: int = 4000, **over) -> float:
    plant = MotorPlant(ideal_plant(**LOCKED, **over))
    for _ in range(steps):  # 1 s, about 100 L/R
        plant.step(u_a, 0.0)
    return plant.x[X.i_a_A]


@pytest.mark.parametrize("pwm", ["averaged", "switched"])
def test_dead_time_lowers_the_voltage_by_its_analytic_average(pwm):
    """A locked rotor's steady current is (u - 2 t_d / Ts V_bus sign(i)) / R; with the
    drive's compensation it is u / R again (switched: within the PWM ripple at a sample)."""
    r, v, td, ts = 0.4, 80.0, 1.5e-6, 2.5e-4
    tol = 1e-6 if pwm == "averaged" else 1e-4
    for u in (2.0, -2.0):
        ideal = _steady_current(u, pwm_mode=pwm)
        assert ideal == pytest.approx(u / r, rel=tol)
        dead = _steady_current(u, pwm_mode=pwm, dead_time_s=td)
        expected = (u - math.copysign(2 * td / ts * v, u)) / r
        assert dead == pytest.approx(expected, rel=tol)
        assert abs(dead - ideal) == pytest.approx(2 * td / ts * v / r, rel=10 * tol)  # 2.4 A
        comp = _steady_current(u, pwm_mode=pwm, dead_time_s=td, dead_time_compensation=True)
        assert comp == pytest.approx(u / r, rel=tol)


def _torque_plant(**over):
    """At rest at theta = 0, sinusoidal flux, no load: a torque source for friction."""
    return MotorPlant(ideal_plant(initial_theta_rad=0.0, **FREE, **over))


def _apply(plant, torque_Nm: float):
    """One step with the currents oriented on the rotor (i_q = torque / K_m, i_d = 0), set
    at the step's start and held by u = R i: the motor torque is ``torque_Nm`` whatever
    the angle, as a field-oriented drive gives it."""
    i_q = torque_Nm / 0.31
    a = 50 * plant.x[X.theta_rad]
    i_a, i_b = -i_q * math.sin(a), i_q * math.cos(a)
    plant.s.x[X.i_a_A], plant.s.x[X.i_b_A] = i_a, i_b
    plant.step(0.4 * i_a, 0.4 * i_b)


def test_the_rotor_breaks_away_at_the_breakaway_torque_and_not_below():
    t_brk = 0.03
    fr = dict(coulomb_friction_Nm=0.02, stribeck_friction_Nm=0.01)
    below = _torque_plant(**fr)
    for _ in range(8000):  # 2 s at 98 % of breakaway
        _apply(below, 0.98 * t_brk)
    assert below.x[X.omega_rad_s] == 0.0 and below.x[X.theta_rad] == 0.0
    assert below.s.aux[AUX.stuck] == 1.0
    above = _torque_plant(**fr)
    for _ in range(8000):
        _apply(above, 1.02 * t_brk)
    assert above.s.aux[AUX.stuck] == 0.0
    assert above.x[X.omega_rad_s] > 1.0 and above.x[X.theta_rad] > 1.0  # it runs


def test_a_stick_slip_cycle_sticks_below_breakaway_and_never_chatters():
    """A slow sinusoidal torque of 1.5x breakaway (0.5 Hz): the rotor slips once the torque
    passes breakaway and sticks again when it has stopped under it, twice a period; no
    phase lasts only a few steps (no chattering)."""
    plant = _torque_plant(coulomb_friction_Nm=0.02, stribeck_friction_Nm=0.01)
    stuck, torque = [], []
    for k in range(16000):  # 4 s, two periods
        t_m = 0.045 * math.sin(2 * math.pi * 0.5 * k * 2.5e-4)
        _apply(plant, t_m)
        stuck.append(plant.s.aux[AUX.stuck])
        torque.append(t_m)
    stuck, torque = np.array(stuck), np.array(torque)
    edges = np.flatnonzero(np.diff(stuck) != 0)
    assert 7 <= len(edges) <= 8  # slip and stick, each way, each period
    assert np.diff(edges).min() > 100  # every phase lasts more than 25 ms: no chattering
    slips = edges[stuck[edges] == 1.0]  # the last stuck step before each slip
    assert np.all(np.abs(torque[slips + 1]) > 0.03)
    assert np.all(np.abs(torque[slips]) <= 0.03 + 0.045 * 2 * math.pi * 0.5 * 2.5e-4)


def test_the_energy_balance_closes_with_friction():
    """Electrical input = copper loss + viscous, Coulomb and Stribeck losses + stored
    energy, over 0.2 s of a rotating field that stops and starts the rotor."""
    h = 1e-5
    plant = MotorPlant(
        ideal_plant(coulomb_friction_Nm=0.02, stribeck_friction_Nm=0.01, **FREE), ts=h
    )
    p = plant.p
    e_in = copper = lost = 0.0

    def stored(x):
        return 0.5 * p.J * x[1] ** 2 + 0.5 * p.L0 * (x[2] ** 2 + x[3] ** 2)

    x0 = plant.x
    for k in range(20000):
        t = k * h
        amp = 4.0 * (1.0 + math.sin(2 * math.pi * 15 * t))  # the field pulses: stop and go
        ua, ub = amp * math.cos(2 * math.pi * 10 * t), amp * math.sin(2 * math.pi * 10 * t)
        a = plant.x
        plant.step(ua, ub)
        b = plant.x
        e_in += h * (ua * (a[2] + b[2]) + ub * (a[3] + b[3])) / 2
        copper += h * p.R * (a[2] ** 2 + a[3] ** 2 + b[2] ** 2 + b[3] ** 2) / 2
        fa, fb = (friction(p, x[1], 0.0, 0.0) * x[1] + p.D * x[1] ** 2 for x in (a, b))
        lost += h * (fa + fb) / 2
    assert lost > 1e-3  # friction took a real part
    assert copper + lost + stored(plant.x) - stored(x0) == pytest.approx(e_in, rel=1e-4)


def test_the_encoder_error_spectrum_is_its_eccentricity_and_line_errors():
    """Over one revolution the angle error before quantisation is e sin(theta + phase) at
    one cycle a revolution plus the lines' errors at the line rate; quantisation aside, the
    measured angle's error has exactly these components."""
    ecc, phase, std = 1e-3, 0.4, 2e-4
    v = ideal_plant(
        encoder_eccentricity_rad=ecc,
        encoder_eccentricity_phase_rad=phase,
        encoder_line_error_rad=std,
    )
    p = plant_params(v)
    s = plant_state(p, v)
    assert len(p.line_err) == 1000 and p.line_err.std() == pytest.approx(std, rel=0.1)
    assert np.array_equal(plant_params(v).line_err, p.line_err)  # seeded
    n = 4000 * 16
    theta = (np.arange(n) + 0.5) * 2 * math.pi / n
    err = np.empty(n)
    for i, th in enumerate(theta):
        s.x[X.theta_rad] = th
        err[i] = plant_measure(p, s, 0.0, 0.0)[0] - th
    quantum = 2 * math.pi / 4000
    spectrum = np.fft.rfft(err) / n * 2
    assert abs(spectrum[1]) == pytest.approx(ecc, rel=0.02)  # once per revolution
    assert np.angle(spectrum[1]) == pytest.approx(phase - math.pi / 2, abs=0.02)
    lines = err - ecc * np.sin(theta + phase) + quantum / 2  # quantisation's mean removed
    assert np.std(lines) == pytest.approx(math.sqrt(std**2 + quantum**2 / 12), rel=0.05)
    ideal = ideal_plant()
    q = plant_params(ideal)
    assert len(q.line_err) == 0 and q.ecc == 0.0


def test_hall_gain_errors_and_offset_drift():
    v = ideal_plant(
        current_gain_error=[0.01, -0.02],
        current_offset_drift_A=[0.02, -0.03],
        current_offset_drift_time_s=0.5,
        current_offset_A=[0.001, 0.0],
    )
    p = plant_params(v)
    s = plant_state(p, v)
    s.x[X.i_a_A], s.x[X.i_b_A] = 3.0, -2.0
    for t, k in ((0.0, 0.0), (0.5, 1 - math.exp(-1.0)), (5.0, 1 - math.exp(-10.0))):
        s.aux[AUX.t_s] = t
        _, i_a, i_b = plant_measure(p, s, 0.0, 0.0)
        assert i_a == pytest.approx(1.01 * 3.0 + 0.001 + 0.02 * k, abs=1e-12)
        assert i_b == pytest.approx(0.98 * -2.0 - 0.03 * k, abs=1e-12)


def test_the_winding_warms_with_its_time_constant_and_its_resistance_follows():
    """A locked rotor at a constant 5 A: dT reaches 63.2 % of R_th P at t = tau_th, and with
    alpha the resistance rises with it, so the current at a constant voltage falls."""
    tau, r_th = 0.5, 2.0
    plant = MotorPlant(
        ideal_plant(**LOCKED, thermal_time_constant_s=tau, thermal_resistance_K_W=r_th)
    )
    for _ in range(round(tau / 2.5e-4)):
        plant.step(2.0, 0.0)  # 5 A through 0.4 ohm: 10 W
    final = r_th * 0.4 * 5.0**2
    assert plant.s.aux[AUX.dT_K] == pytest.approx(final * (1 - math.exp(-1.0)), rel=0.02)
    hot = MotorPlant(
        ideal_plant(
            **LOCKED,
            thermal_time_constant_s=tau,
            thermal_resistance_K_W=r_th,
            resistance_temp_coeff_1_K=0.00393,
        )
    )
    for _ in range(4 * round(tau / 2.5e-4)):
        hot.step(2.0, 0.0)
    dT = hot.s.aux[AUX.dT_K]
    assert 10.0 < dT < final  # warmed, and less than at 0.4 ohm: the current fell
    assert hot.x[X.i_a_A] == pytest.approx(2.0 / (0.4 * (1 + 0.00393 * dT)), rel=1e-3)


def test_the_bench_file_turns_every_effect_on_and_the_default_none():
    from stepper_sim.config import load_param_file

    bench = load_param_file(CONFIG / "motor_bench.yaml")["motor_plant"]
    default = load_param_file(CONFIG / "motor.yaml")["motor_plant"]
    on = {
        "dead_time_s": 1.5e-6,
        "coulomb_friction_Nm": 0.02,
        "stribeck_friction_Nm": 0.01,
        "encoder_eccentricity_rad": 1e-3,
        "encoder_line_error_rad": 2e-4,
        "current_gain_error": [0.01, -0.01],
        "current_offset_drift_A": [0.02, -0.02],
        "resistance_temp_coeff_1_K": 0.00393,
    }
    for name, value in on.items():
        assert bench[name] == value, name
        assert not np.any(default[name]), name
    assert {k: v for k, v in bench.items() if k not in on} == {
        k: v for k, v in default.items() if k not in on
    }
