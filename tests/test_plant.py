"""Physics of the plant block: torque, back-EMF, energy, integration, encoder."""
import math

import numpy as np
import pytest

from conftest import ideal_plant
from stepper_sim.plant import MotorPlant

SINUSOIDAL = dict(flux_harmonic_ratios=[1.0, 0.0, 0.0, 0.0], cogging_torques_Nm=[0.0])


def torque_curve(plant, i_a, i_b, n=2001):
    pitch = 2 * math.pi / plant.nr                       # one electrical period
    th = np.linspace(0.0, pitch, n)
    return np.array([plant.electrical_torque(t, i_a, i_b) for t in th])


def test_static_torque_one_phase_peak_is_km_i():
    p = MotorPlant(ideal_plant(**SINUSOIDAL))
    tq = torque_curve(p, 2.0, 0.0)
    assert np.max(np.abs(tq)) == pytest.approx(0.31 * 2.0, rel=1e-5)
    # torque = -K_m I sin(N_r theta) for phase a alone
    th = np.linspace(0.0, 2 * math.pi / 50, 2001)
    np.testing.assert_allclose(tq, -0.31 * 2.0 * np.sin(50 * th), atol=1e-12)


def test_stall_torque_both_phases_6A_near_2_6_Nm():
    ideal = MotorPlant(ideal_plant(**SINUSOIDAL))
    assert np.max(torque_curve(ideal, 6.0, 6.0)) == pytest.approx(math.sqrt(2) * 0.31 * 6.0, rel=1e-5)
    default = MotorPlant(ideal_plant())  # with the flux harmonics of config/motor.yaml
    peak = np.max(torque_curve(default, 6.0, 6.0))
    assert peak == pytest.approx(2.6, rel=0.05)


def test_back_emf_amplitude_is_km_omega():
    omega = 3.0
    p = MotorPlant(ideal_plant(**SINUSOIDAL))
    th = np.linspace(0.0, 2 * math.pi / 50, 997)
    # with zero current and zero voltage, L0 di_a/dt = -e_a
    e_a = np.array([-p.L0 * p.derivative((t, omega, 0.0, 0.0), 0.0, 0.0)[2] for t in th])
    e_b = np.array([-p.L0 * p.derivative((t, omega, 0.0, 0.0), 0.0, 0.0)[3] for t in th])
    assert np.max(np.abs(e_a)) == pytest.approx(0.31 * omega, rel=1e-4)
    np.testing.assert_allclose(np.hypot(e_a, e_b), 0.31 * omega, rtol=1e-9)


def test_energy_balance_of_a_driven_run():
    """Electrical input = copper loss + friction loss + change of kinetic, potential
    (gravity, cogging) and magnetic energy, within 1 %."""
    h = 1e-5
    p = MotorPlant(ideal_plant(substeps=1), ts=h)
    e0 = p.stored_energy()
    e_in = copper = friction = 0.0
    for k in range(20000):                           # 0.2 s, rotating field at 10 Hz electrical
        t = k * h
        ua, ub = 6 * math.cos(2 * math.pi * 10 * t), 6 * math.sin(2 * math.pi * 10 * t)
        _, w0, a0, b0 = p.x
        p.step(ua, ub)
        _, w1, a1, b1 = p.x
        e_in += h * (ua * (a0 + a1) + ub * (b0 + b1)) / 2          # trapezoid, u constant
        copper += h * p.R * (a0 * a0 + b0 * b0 + a1 * a1 + b1 * b1) / 2
        friction += h * p.D * (w0 * w0 + w1 * w1) / 2
    stored = p.stored_energy() - e0
    assert e_in > 0.5                                   # a real exchange of energy
    assert abs(p.x[0] - math.pi) > 0.05                 # the link really moved
    assert copper + friction + stored == pytest.approx(e_in, rel=0.01)


@pytest.mark.parametrize("electrical_hz", [5.0, 25.0, 100.0])
def test_convergence_justifies_the_configured_rk4_steps(electrical_hz):
    """The RK4 step count of config/motor.yaml is within 1e-3 of an encoder count and of an
    ADC LSB of the 64-step solution over 0.1 s of a driven run (up to 100 Hz electrical,
    2 rev/s, beyond anything the reference asks), and the error falls like h^4."""
    from stepper_sim.config import load_param_file

    from conftest import CONFIG

    n = load_param_file(CONFIG / "motor.yaml")["motor_plant"]["substeps"]

    def final(steps):
        p = MotorPlant(ideal_plant(substeps=steps))
        for k in range(400):
            t = k * 2.5e-4
            w = 2 * math.pi * electrical_hz * t
            p.step(8 * math.cos(w), 8 * math.sin(w))
        return np.array(p.x)

    ref = final(64)
    e1, e2 = np.abs(final(n) - ref), np.abs(final(2 * n) - ref)
    quantum, lsb = 2 * math.pi / 4000, 20.0 / 4096
    assert e1[0] < 1e-3 * quantum
    assert max(e1[2], e1[3]) < 1e-3 * lsb
    assert max(e1[2], e1[3]) / max(e2[2], e2[3], 1e-300) > 8      # 4th order: 16 in theory


def test_encoder_is_quantised_never_the_true_angle():
    p = MotorPlant(ideal_plant())
    q = 2 * math.pi / 4000
    for theta in np.linspace(2.0, 4.0, 257):
        p.x = (theta, 0.0, 0.0, 0.0)
        m = p.measure().theta_rad
        counts = m / q
        assert counts == pytest.approx(round(counts), abs=1e-9)   # a whole count
        assert 0.0 <= theta - m < q + 1e-12                        # floor of the true angle


def test_hall_sensors_noise_offset_adc():
    p = MotorPlant({"current_noise_std_A": 0.0, "current_adc_bits": 12, "current_offset_A": [0.1, -0.2]})
    p.x = (math.pi, 0.0, 1.0, 2.0)
    m = p.measure()
    lsb = 20.0 / 4096
    assert m.i_a_A == pytest.approx(round(1.1 / lsb) * lsb)
    assert m.i_b_A == pytest.approx(round(1.8 / lsb) * lsb)
    noisy = MotorPlant({"current_noise_std_A": 0.05, "current_adc_bits": 0, "seed": 3})
    noisy.x = (math.pi, 0.0, 1.0, 0.0)
    samples = np.array([noisy.measure().i_a_A for _ in range(4000)])
    assert samples.std() == pytest.approx(0.05, rel=0.05)
    again = MotorPlant({"current_noise_std_A": 0.05, "current_adc_bits": 0, "seed": 3})
    again.x = noisy.x = (math.pi, 0.0, 1.0, 0.0)
    assert again.measure().i_a_A == pytest.approx(samples[0], abs=0)  # seeded


def test_noise_rows_are_the_noise_measure_adds_next():
    """The compiled loop draws a run's noise in one call: the very samples of the steps."""
    cfg = {"current_noise_std_A": 0.05, "current_adc_bits": 0, "current_offset_A": [0.0, 0.0], "seed": 7}
    one, bulk = MotorPlant(cfg), MotorPlant(cfg)
    one.x = (math.pi, 0.0, 0.0, 0.0)
    stepped = np.array([(m.i_a_A, m.i_b_A) for m in (one.measure() for _ in range(9000))])
    rows = np.concatenate([bulk.noise_rows(100), bulk.noise_rows(8900)])   # across a 4096 block
    assert np.array_equal(rows, stepped)
    assert np.array_equal(MotorPlant({"current_noise_std_A": 0.0}).noise_rows(3), np.zeros((3, 2)))


def test_bus_saturation_and_supply_current_limit():
    p = MotorPlant(ideal_plant())
    p.step(200.0, 0.0)                                    # beyond the 80 V bus
    assert p.u_applied[0] == pytest.approx(80.0)
    assert p.true_state()[11] == 1.0                      # voltage_saturated
    p.x = (math.pi, 0.0, 12.0, 0.0)                       # 12 A drawn at full duty > 10 A limit
    p.step(80.0, 0.0)
    assert p.bus[3] is True
    assert p.u_applied[0] == pytest.approx(80.0 * 10.0 / 12.0)


def test_switched_pwm_averages_to_the_averaged_model():
    avg = MotorPlant(ideal_plant())
    sw = MotorPlant(ideal_plant(pwm_mode="switched", substeps=8))
    for _ in range(400):
        avg.step(6.0, -3.0)
        sw.step(6.0, -3.0)
    # same mean currents; PWM ripple at 4 kHz is small against L0 / R
    assert sw.x[2] == pytest.approx(avg.x[2], abs=0.02)
    assert sw.x[3] == pytest.approx(avg.x[3], abs=0.02)


def test_computation_delay_holds_the_command_one_sample():
    p = MotorPlant(ideal_plant(computation_delay_samples=1))
    p.step(5.0, 0.0)
    assert p.u_applied == (0.0, 0.0)
    p.step(0.0, 0.0)
    assert p.u_applied[0] == pytest.approx(5.0)


def test_drive_trips_on_overcurrent_and_stays_off():
    from stepper_sim.plant import PlantTrip

    p = MotorPlant(ideal_plant(trip_current_A=5.0))
    with pytest.raises(PlantTrip) as e:
        for _ in range(4000):
            p.step(40.0, 0.0)                            # 40 V on 0.4 ohm: far beyond 5 A
    assert e.value.fault == "overcurrent" and e.value.values["i_a_A"] > 5.0
    assert p.u_applied == (0.0, 0.0)
    with pytest.raises(PlantTrip):
        p.step(0.0, 0.0)                                 # a tripped drive stays tripped
