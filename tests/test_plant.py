"""Physics of the plant block: torque, back-EMF, energy, integration, encoder, sensors, drive."""

import math

import numpy as np
import pytest

from stepper_sim.errors import PlantTrip
from stepper_sim.model.plant import G, MotorPlant, SensorNoise, derivative, plant_params

from conftest import CONFIG, ideal_plant, plant_values

SINUSOIDAL = dict(flux_harmonic_ratios=[1.0, 0.0, 0.0, 0.0], cogging_torques_Nm=[0.0])
TRUE = {
    n: i - 2
    for i, n in enumerate(
        __import__("stepper_interfaces.contract", fromlist=["x"]).TRUE_STATE_LAYOUT.fields
    )
}


def f(p, x, u_a=0.0, u_b=0.0):
    """dx/dt of the block at state x (tuple) for voltages u_a, u_b."""
    h = max(len(p.eta), 4 + len(p.cog)) + 1
    out = np.zeros(4)
    derivative(p, np.array(x, float), u_a, u_b, np.zeros(h), np.zeros(h), out, p.R, 0.0)
    return out


def torque(p, theta, i_a, i_b):
    """The motor torque from the block: J domega/dt with gravity, friction and cogging removed."""
    q = p._replace(mgl=0.0, D=0.0, cog=np.zeros(1))
    return q.J * f(q, (theta, 0.0, i_a, i_b))[1]


def torque_curve(p, i_a, i_b, n=2001):
    th = np.linspace(0.0, 2 * math.pi / p.N_r, n)  # one electrical period
    return np.array([torque(p, t, i_a, i_b) for t in th])


def test_static_torque_one_phase_is_minus_km_i_sin():
    p = plant_params(ideal_plant(**SINUSOIDAL))
    th = np.linspace(0.0, 2 * math.pi / 50, 2001)
    np.testing.assert_allclose(
        torque_curve(p, 2.0, 0.0), -0.31 * 2.0 * np.sin(50 * th), atol=1e-12
    )


def test_stall_torque_both_phases_6A_near_2_6_Nm():
    ideal = plant_params(ideal_plant(**SINUSOIDAL))
    assert np.max(torque_curve(ideal, 6.0, 6.0)) == pytest.approx(
        math.sqrt(2) * 0.31 * 6.0, rel=1e-5
    )
    default = plant_params(ideal_plant())  # with the flux harmonics of config/motor.yaml
    assert np.max(torque_curve(default, 6.0, 6.0)) == pytest.approx(2.6, rel=0.05)


def test_flux_harmonics_enter_eta_q_and_eta_d_as_in_1():
    """eta_q = K_m sum j r_j cos((j-1) N_r th), eta_d = -K_m sum j r_j sin((j-1) N_r th) (1):
    with i_q alone (i_d = 0) the torque is eta_q i_q, with i_d alone eta_d i_d."""
    r = [1.0, 0.0, 0.03, 0.0, 0.01]
    p = plant_params(ideal_plant(flux_harmonic_ratios=r, cogging_torques_Nm=[0.0]))
    for th in np.linspace(0.1, 0.2, 7):
        a = 50 * th
        eta_q = 0.31 * sum(j * rj * math.cos((j - 1) * a) for j, rj in enumerate(r, 1))
        eta_d = -0.31 * sum(j * rj * math.sin((j - 1) * a) for j, rj in enumerate(r, 1))
        i_q, i_d = 1.5, 0.7  # phase currents of these d, q currents (inverse Park)
        ia_q, ib_q = -math.sin(a) * i_q, math.cos(a) * i_q
        ia_d, ib_d = math.cos(a) * i_d, math.sin(a) * i_d
        assert torque(p, th, ia_q, ib_q) == pytest.approx(eta_q * i_q, rel=1e-12)
        assert torque(p, th, ia_d, ib_d) == pytest.approx(eta_d * i_d, rel=1e-12, abs=1e-15)


def test_cogging_and_load_torque_and_the_masses():
    """T_cog = C_4 sin(4 N_r theta); T_L = m g l sin(theta) with m g l and J of the bar
    (thin rod about its end) and the ball (point mass) of config/motor.yaml."""
    v = ideal_plant()
    p = plant_params(v)
    bar, ball, lb, arm = 0.165, 0.285, 0.21, 0.23
    assert p.J == pytest.approx(1.4e-4 + bar * lb**2 / 3 + ball * arm**2, rel=1e-14)
    assert p.mgl == pytest.approx(G * (bar * lb / 2 + ball * arm), rel=1e-14)
    assert p.J == pytest.approx(1.78e-2, rel=0.01) and p.mgl == pytest.approx(0.81, rel=0.01)
    for th in (0.3, 1.0, 2.5):
        acc = f(p, (th, 0.0, 0.0, 0.0))[1]  # no current, at rest
        expected = -(0.08 * math.sin(4 * 50 * th) + p.mgl * math.sin(th)) / p.J
        assert acc == pytest.approx(expected, rel=1e-12)
    assert f(p, (1.0, 2.0, 0.0, 0.0))[1] - f(p, (1.0, 0.0, 0.0, 0.0))[1] == pytest.approx(
        -2e-3 * 2.0 / p.J, rel=1e-9
    )  # viscous friction D omega


def test_back_emf_amplitude_is_km_omega():
    omega = 3.0
    p = plant_params(ideal_plant(**SINUSOIDAL))
    th = np.linspace(0.0, 2 * math.pi / 50, 997)
    e = np.array([-p.L0 * f(p, (t, omega, 0.0, 0.0))[2:] for t in th])  # L0 di/dt = -e
    assert np.max(np.abs(e[:, 0])) == pytest.approx(0.31 * omega, rel=1e-4)
    np.testing.assert_allclose(np.hypot(e[:, 0], e[:, 1]), 0.31 * omega, rtol=1e-9)
    np.testing.assert_allclose(e[:, 0], -0.31 * omega * np.sin(50 * th), atol=1e-12)


def stored_energy(p, x):
    """Kinetic + gravity + cogging + magnetic energy [J] (zero level arbitrary)."""
    theta, omega, ia, ib = x
    cog = -sum(cj * math.cos(j * p.N_r * theta) / (j * p.N_r) for j, cj in enumerate(p.cog, 4))
    return 0.5 * p.J * omega**2 - p.mgl * math.cos(theta) + cog + 0.5 * p.L0 * (ia * ia + ib * ib)


def test_energy_balance_of_a_driven_run():
    """Electrical input = copper loss + friction loss + change of stored energy to 1e-5, and the
    mechanics alone: int T omega dt = change of kinetic + gravity + cogging energy + friction.
    The copper loss is most of the input, so the mechanical balance is checked on its own."""
    h = 1e-5
    plant = MotorPlant(ideal_plant(substeps=1), ts=h)
    p = plant.p
    x0 = plant.x
    e_in = copper = friction = work = 0.0
    for k in range(20000):  # 0.2 s, rotating field at 10 Hz electrical
        t = k * h
        ua, ub = 6 * math.cos(2 * math.pi * 10 * t), 6 * math.sin(2 * math.pi * 10 * t)
        a = plant.x
        ta = torque(p, a[0], a[2], a[3])
        plant.step(ua, ub)
        b = plant.x
        tb = torque(p, b[0], b[2], b[3])
        e_in += h * (ua * (a[2] + b[2]) + ub * (a[3] + b[3])) / 2  # trapezoid, u constant
        copper += h * p.R * (a[2] ** 2 + a[3] ** 2 + b[2] ** 2 + b[3] ** 2) / 2
        friction += h * p.D * (a[1] ** 2 + b[1] ** 2) / 2
        work += h * (ta * a[1] + tb * b[1]) / 2
    x1 = plant.x
    assert e_in > 0.5 and abs(x1[0] - math.pi) > 0.05  # a real exchange; the link moved
    stored = stored_energy(p, x1) - stored_energy(p, x0)
    assert copper + friction + stored == pytest.approx(e_in, rel=1e-5)
    mech = stored_energy(p, (*x1[:2], 0, 0)) - stored_energy(p, (*x0[:2], 0, 0))
    assert abs(work) > 5e-3
    assert mech + friction == pytest.approx(work, rel=1e-4)


@pytest.mark.parametrize("electrical_hz", [5.0, 25.0, 100.0])
def test_convergence_justifies_the_configured_rk4_steps(electrical_hz):
    """The RK4 step count of config/motor.yaml is within 1e-3 of an encoder count and of an
    ADC LSB of the 64-step solution over 0.1 s of a driven run (up to 100 Hz electrical,
    2 rev/s, beyond anything the reference asks), and the error falls like h^4."""
    from stepper_sim.config import load_param_file

    n = load_param_file(CONFIG / "motor.yaml")["motor_plant"]["substeps"]

    def final(steps):
        p = MotorPlant(ideal_plant(substeps=steps))
        for k in range(400):
            w = 2 * math.pi * electrical_hz * k * 2.5e-4
            p.step(8 * math.cos(w), 8 * math.sin(w))
        return np.array(p.x)

    ref = final(64)
    e1, e2 = np.abs(final(n) - ref), np.abs(final(2 * n) - ref)
    quantum, lsb = 2 * math.pi / 4000, 20.0 / 4096
    assert e1[0] < 1e-3 * quantum
    assert max(e1[2], e1[3]) < 1e-3 * lsb
    assert max(e1[2], e1[3]) / max(e2[2], e2[3], 1e-300) > 8  # 4th order: 16 in theory


def test_encoder_is_quantised_never_the_true_angle():
    p = MotorPlant(ideal_plant())
    q = 2 * math.pi / 4000
    for theta in np.linspace(2.0, 4.0, 257):
        p.x = (theta, 0.0, 0.0, 0.0)
        m = p.measure()[0]
        assert m / q == pytest.approx(round(m / q), abs=1e-9)  # a whole count
        assert 0.0 <= theta - m < q + 1e-12  # floor of the true angle


def test_hall_sensors_offset_adc_and_noise():
    lsb = 20.0 / 4096
    p = MotorPlant(plant_values(current_noise_std_A=0.0, current_offset_A=[0.1, -0.2]))
    p.x = (math.pi, 0.0, 1.0, 2.0)
    _, ia, ib = p.measure()
    assert ia == pytest.approx(round(1.1 / lsb) * lsb, abs=1e-15)
    assert ib == pytest.approx(round(1.8 / lsb) * lsb, abs=1e-15)
    p.x = (math.pi, 0.0, 30.0, -30.0)  # clipped to the +/- 10 A range
    assert p.measure()[1:] == pytest.approx((10.0, -10.0), abs=lsb)
    noisy = MotorPlant(plant_values(current_noise_std_A=0.05, current_adc_bits=0, seed=3))
    noisy.x = (math.pi, 0.0, 1.0, -0.5)
    s = np.array([noisy.measure()[1:] for _ in range(8000)])
    assert s.mean(axis=0) == pytest.approx([1.0, -0.5], abs=4 * 0.05 / math.sqrt(8000))
    assert s.std(axis=0) == pytest.approx([0.05, 0.05], rel=0.05)
    assert abs(np.corrcoef(s[:, 0], s[:, 1])[0, 1]) < 0.05  # independent channels
    again = MotorPlant(plant_values(current_noise_std_A=0.05, current_adc_bits=0, seed=3))
    again.x = (math.pi, 0.0, 1.0, -0.5)
    assert again.measure()[1:] == tuple(s[0])  # seeded


def test_noise_rows_are_the_samples_next_gives():
    """The engine draws a run's noise in one call: the very samples the node draws one by one."""
    one, bulk = SensorNoise(0.05, 7), SensorNoise(0.05, 7)
    stepped = np.array([one.next() for _ in range(9000)])
    rows = np.concatenate([bulk.rows(100), bulk.rows(8900)])  # across a 4096 block
    assert np.array_equal(rows, stepped)
    mixed = SensorNoise(0.05, 7)  # one by one, in bulk past next()'s block, one by one
    parts = [
        [mixed.next() for _ in range(10)],
        mixed.rows(5000),
        [mixed.next() for _ in range(3990)],
    ]
    assert np.array_equal(np.concatenate(parts), stepped)
    assert np.array_equal(SensorNoise(0.0, 1).rows(3), np.zeros((3, 2)))


def test_two_sensor_offsets_no_more_no_fewer():
    from stepper_interfaces.params import ParameterError

    assert ideal_plant(current_offset_A=[0.1, -0.2])["current_offset_A"] == [0.1, -0.2]
    for bad in ([0.1], [0.1, 0.2, 0.3]):
        with pytest.raises(ParameterError, match="current_offset_A.*needs 2 values"):
            ideal_plant(current_offset_A=bad)


def test_bus_saturation_and_supply_current_limit():
    p = MotorPlant(ideal_plant())
    p.step(200.0, 0.0)  # beyond the 80 V bus
    assert p.s.u[0] == pytest.approx(80.0)
    assert p.true_state()[TRUE["voltage_saturated"]] == 1.0
    p.x = (math.pi, 0.0, 12.0, 0.0)  # 12 A drawn at full duty > 10 A limit
    p.step(80.0, 0.0)
    assert p.true_state()[TRUE["supply_current_limited"]] == 1.0
    assert p.s.u[0] == pytest.approx(80.0 * 10.0 / 12.0)


def test_switched_pwm_averages_to_the_averaged_model():
    avg = MotorPlant(ideal_plant())
    sw = MotorPlant(ideal_plant(pwm_mode="switched", substeps=8))
    for _ in range(400):
        avg.step(6.0, -3.0)
        sw.step(6.0, -3.0)
    # same mean currents; PWM ripple at 4 kHz is small against L0 / R
    assert sw.x[2] == pytest.approx(avg.x[2], abs=0.02)
    assert sw.x[3] == pytest.approx(avg.x[3], abs=0.02)
    assert sw.x[2] != avg.x[2]


def test_switched_pwm_segments_converge_with_their_substeps():
    """Each constant-voltage segment of a switched period gets RK4 sub-steps in proportion to
    its length: 8 per sample agree with 256 to 1e-10 A, where one per segment is 3e-9 A off."""
    runs = {}
    for sub in (1, 8, 256):
        sw = MotorPlant(ideal_plant(pwm_mode="switched", substeps=sub))
        for _ in range(400):
            sw.step(6.0, -3.0)
        runs[sub] = np.array(sw.x)
    assert np.max(abs(runs[8] - runs[256])[2:]) < 1e-10
    assert np.max(abs(runs[1] - runs[256])[2:]) > 1e-9


def test_computation_delay_holds_the_command_one_sample():
    p = MotorPlant(ideal_plant(computation_delay_samples=1))
    p.step(5.0, 0.0)
    assert tuple(p.s.u) == (0.0, 0.0)
    p.step(0.0, 0.0)
    assert p.s.u[0] == pytest.approx(5.0)


def test_the_protection_flags_any_non_finite_state_overcurrent_and_overspeed():
    from stepper_sim.model.plant import FAULTS, plant_fault

    p = MotorPlant(ideal_plant(trip_current_A=5.0, trip_speed_rad_s=100.0))
    fault = lambda *x: FAULTS[plant_fault(p.p, p.s._replace(x=np.array(x, float)))]  # noqa: E731
    assert plant_fault(p.p, p.s._replace(x=np.array([1.0, 99.9, 4.99, -4.99]))) == 0
    for i in range(4):
        x = [1.0, 0.0, 0.0, 0.0]
        x[i] = math.nan
        assert fault(*x) == "non-finite state", i
        x[i] = math.inf
        assert fault(*x) == "non-finite state", i
    assert fault(0.0, 0.0, 5.01, 0.0) == fault(0.0, 0.0, 0.0, -5.01) == "overcurrent"
    assert fault(0.0, 100.1, 0.0, 0.0) == fault(0.0, -100.1, 0.0, 0.0) == "overspeed"
    assert plant_fault(p.p, p.s._replace(x=np.array([0.0, 100.0, 5.0, 5.0]))) == 0  # at the level


@pytest.mark.parametrize("how", ["step", "step_measured"])
def test_drive_trips_on_overcurrent_and_stays_off(how):
    """40 V on R = 0.4 ohm, L0 = 3.5 mH: i_a = V/R (1 - exp(-t R/L0)) crosses 5 A at
    t = -(L0/R) ln(1 - 5 R/V) = 0.449 ms, so the trip is at the end of sample 2 (0.5 ms).
    The same with the node's one-call sample."""
    p = MotorPlant(ideal_plant(trip_current_A=5.0))
    steps, before = 0, []
    with pytest.raises(PlantTrip) as e:
        for _ in range(4000):
            before.append(p.x[2])
            steps += 1
            getattr(p, how)(40.0, 0.0)  # 40 V on 0.4 ohm: far beyond 5 A
    assert e.value.fault == "overcurrent" and e.value.values["i_a_A"] > 5.0
    assert max(before) <= 5.0  # the first sample past the trip level
    assert e.value.t_s == pytest.approx(steps * 2.5e-4, abs=1e-15)
    t_cross = -(3.5e-3 / 0.4) * math.log(1 - 5.0 * 0.4 / 40.0)
    assert steps == math.ceil(t_cross / 2.5e-4) == 2
    assert tuple(p.s.u) == (0.0, 0.0)
    with pytest.raises(PlantTrip):
        getattr(p, how)(0.0, 0.0)  # a tripped drive stays tripped


def test_the_nodes_one_call_sample_is_step_then_measure_and_true_state():
    """MotorPlant.step_measured (one compiled call per sample, the plant node's) gives bit for
    bit what step, measure and true_state give one after another, noise and all."""
    values = plant_values(current_noise_std_A=0.02, pwm_mode="switched")
    one, three = MotorPlant(values), MotorPlant(values)
    assert one.measure() == three.measure()
    rng = np.random.default_rng(3)
    for k in range(600):
        u_a, u_b = rng.uniform(-3.0, 3.0, 2)
        sample = one.step_measured(u_a, u_b)
        three.step(u_a, u_b)
        assert sample == three.measure() + three.true_state(), k
    assert one.k == three.k == 600 and one.x == three.x


def eta(p, theta):
    """(eta_q, eta_d) of (1) at theta, from the record's coefficients."""
    a = p.N_r * theta
    eta_q = sum(e * math.cos(j * a) for j, e in enumerate(p.eta))
    eta_d = -sum(e * math.sin(j * a) for j, e in enumerate(p.eta))
    return eta_q, eta_d


def test_a_current_fed_plant_gives_eta_q_times_the_held_reference():
    """electrical: ideal_current: with i_q* held constant (i_d* = 0), i_d = 0, i_q = i_q* and
    the torque is eta_q(theta) i_q* (1) at every sample, flux harmonics and all, whatever
    voltages come; none is applied and no bus current is drawn."""
    r = [1.0, 0.0, 0.03, 0.0, 0.01]
    plant = MotorPlant(ideal_plant(electrical="ideal_current", flux_harmonic_ratios=r))
    p, i_q_ref = plant.p, 1.5
    thetas = []
    for k in range(4000):  # 1 s: the link swings through many electrical periods
        plant.step(80.0 * (-1) ** k, -40.0, 0.0, i_q_ref)  # voltages that are not applied
        ts = plant.true_state()
        theta = ts[TRUE["theta_rad"]]
        thetas.append(theta)
        assert ts[TRUE["i_d_A"]] == pytest.approx(0.0, abs=1e-12)
        assert ts[TRUE["i_q_A"]] == pytest.approx(i_q_ref, rel=1e-12)
        assert ts[TRUE["torque_Nm"]] == pytest.approx(eta(p, theta)[0] * i_q_ref, rel=1e-9)
        assert ts[TRUE["u_a_V"]] == ts[TRUE["u_b_V"]] == 0.0
        assert ts[TRUE["bus_current_A"]] == 0.0
    assert max(thetas) - min(thetas) > 4 * 2 * math.pi / 50  # through 4 electrical periods


def test_energy_balance_of_a_current_fed_run():
    """Without the electrical part the balance is the mechanics': the work of
    T_e = eta_q i_q* + eta_d i_d* over the run equals the change of kinetic, gravity and
    cogging energy plus the viscous loss, to 1e-4."""
    h = 1e-5
    plant = MotorPlant(ideal_plant(electrical="ideal_current", substeps=1), ts=h)
    p = plant.p
    x0 = plant.x
    friction = work = 0.0
    for k in range(20000):  # 0.2 s of references that sweep the field
        t = k * h
        i_d, i_q = 0.5, 3.0 * math.sin(2 * math.pi * 5 * t)
        a = plant.x
        plant.step(0.0, 0.0, i_d, i_q)
        b = plant.x
        ta, tb = (sum(e * i for e, i in zip(eta(p, x[0]), (i_q, i_d))) for x in (a, b))
        friction += h * p.D * (a[1] ** 2 + b[1] ** 2) / 2
        work += h * (ta * a[1] + tb * b[1]) / 2
    x1 = plant.x
    assert abs(x1[0] - math.pi) > 0.05 and abs(work) > 5e-3  # the link moved
    mech = stored_energy(p, (*x1[:2], 0, 0)) - stored_energy(p, (*x0[:2], 0, 0))
    assert mech + friction == pytest.approx(work, rel=1e-4)


def test_a_current_fed_plant_holds_its_references_back_with_the_computation_delay():
    plant = MotorPlant(ideal_plant(electrical="ideal_current", computation_delay_samples=1))
    plant.step(0.0, 0.0, 0.0, 2.0)
    assert plant.true_state()[TRUE["i_q_A"]] == 0.0  # the reference of the sample before
    plant.step(0.0, 0.0, 0.0, 0.0)
    assert plant.true_state()[TRUE["i_q_A"]] == pytest.approx(2.0, rel=1e-12)
