"""Full-order voltage-fed hybrid step motor with drive, sensors and load.

The motor is model (1) of the paper, written in the fixed (a, b) phase
frame, where the H-bridges act and the Hall sensors measure:

    dtheta/dt = omega
    J domega/dt = eta_q(theta) i_q + eta_d(theta) i_d - T_cog(theta)
                  - T_L(theta) - D omega
    L0 di_a/dt = u_a - R i_a - e_a,   L0 di_b/dt = u_b - R i_b - e_b

with (i_d, i_q) the Park transform of (i_a, i_b) at angle N_r theta and the
back-EMF (e_a, e_b) the inverse Park transform of (omega eta_d, omega eta_q).
Dividing the torque equation by eta_q ... gives exactly the normalised form
(1) of the paper: ``h_p = J / (i_f N_r sum j L_mj cos((1-j) N_r theta))``,
``c_p h_p^-1 J = eta_d``, and the (d, q) current equations of (1) follow from
differentiating the Park transform. With ``K_m = N_r i_f L_m1`` and
``r_j = L_mj / L_m1``:

    eta_q(theta) =  K_m sum_{j=1..n} j r_j cos((j-1) N_r theta)      (1)
    eta_d(theta) = -K_m sum_{j=2..n} j r_j sin((j-1) N_r theta)      (1)
    T_cog(theta) = sum_{j>=4} C_j sin(j N_r theta),  C_j = N_r i_f^2 j L_fj / 2
    T_L(theta)   = m g l sin(theta)

Every parameter has its unit and provenance in :data:`PLANT_PARAMS` and in
``config/motor.yaml``. The plant is deterministic for a given ``seed``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stepper_interfaces.contract import SAMPLE_TIME_S
from stepper_interfaces.params import ParamSpec, validate

G = 9.80665  # standard gravity, m/s^2

PLANT_PARAMS = (
    # motor (Aerotech 310SMB3 class, NEMA 34; values of ../shared/DESIGN.md)
    ParamSpec("rotor_teeth", 50, "N_r, number of rotor teeth [-]; 1.8 deg hybrid stepper", 1, 1000),
    ParamSpec("torque_constant_Nm_A", 0.31, "K_m = N_r i_f L_m1 [N m/A]; 2.6 N m stall = sqrt(2) K_m 6 A", 1e-6, 100.0),
    ParamSpec("flux_harmonic_ratios", [1.0, 0.0, 0.03, 0.0, 0.01],
              "L_mj / L_m1 for j = 1..n [-] (n >= 4; first element 1); assumed non-sinusoidal flux", -1.0, 1.0,
              check=lambda v: None if len(v) >= 4 and v[0] == 1.0 else "needs n >= 4 values, the first 1.0"),
    ParamSpec("cogging_torques_Nm", [0.08, 0.0],
              "C_j = N_r i_f^2 j L_fj / 2 for j = 4, 5, ... [N m]; detent ~3 % of stall (assumed)", -10.0, 10.0),
    ParamSpec("resistance_ohm", 0.4, "R, phase resistance [ohm]; NEMA 34 5.5 A datasheet class", 1e-6, 100.0),
    ParamSpec("inductance_H", 3.5e-3, "L0, phase self inductance [H]; NEMA 34 5.5 A datasheet class", 1e-6, 1.0),
    ParamSpec("rotor_inertia_kg_m2", 1.4e-4, "J_rotor [kg m^2]; datasheet class", 1e-9, 10.0),
    ParamSpec("viscous_friction_Nm_s_rad", 2e-3, "D, viscous friction [N m s/rad] (assumed)", 0.0, 10.0),
    # single-link load: 21 cm bar with a brass ball at the end
    ParamSpec("bar_mass_kg", 0.165, "mass of the 21 cm link bar [kg]: steel 20 x 5 mm (assumed, see config/motor.yaml)", 0.0, 100.0),
    ParamSpec("bar_length_m", 0.21, "length of the link bar [m] (paper section VI)", 0.0, 10.0),
    ParamSpec("ball_mass_kg", 0.285, "mass of the brass ball [kg]: 40 mm diameter (assumed)", 0.0, 100.0),
    ParamSpec("ball_arm_m", 0.23, "distance of the ball centre from the shaft [m]: bar + ball radius", 0.0, 10.0),
    # drive: two H-bridges on the bench supply
    ParamSpec("bus_voltage_V", 80.0, "DC bus voltage [V] (paper: GEN-300-11 set to 80 V)", 0.0, 1000.0),
    ParamSpec("supply_current_limit_A", 10.0, "bench supply current limit [A] (paper: 10 A)", 1e-3, 1000.0),
    ParamSpec("pwm_mode", "averaged", "H-bridge model: 'averaged' duty cycle or 'switched' 4 kHz unipolar PWM",
              choices=("averaged", "switched")),
    ParamSpec("computation_delay_samples", 0, "0: voltages of step k applied over [t_k, t_k+1); "
              "1: over [t_k+1, t_k+2), like a DSP that writes the PWM registers one sample late", 0, 1),
    # sensors
    ParamSpec("encoder_ppr", 1000, "encoder pulses per revolution [-] (paper: 1000 ppr, x4 decoding)", 1, 10**7),
    ParamSpec("current_noise_std_A", 0.005, "Hall sensor white noise, standard deviation [A] (0: ideal)", 0.0, 10.0),
    ParamSpec("current_offset_A", [0.0, 0.0], "Hall sensor offsets of phases a, b [A]", -10.0, 10.0,
              check=lambda v: None if len(v) == 2 else "needs 2 values (phase a, phase b)"),
    ParamSpec("current_adc_bits", 12, "ADC resolution of the current channels [bit] (0: not quantised)", 0, 24),
    ParamSpec("current_sensor_range_A", 10.0, "full-scale range of the current channels, +/- [A]", 1e-3, 1000.0),
    ParamSpec("seed", 1, "seed of the sensor noise generator [-]", 0, 2**31 - 1),
    # drive protection (trips like a real drive)
    ParamSpec("trip_current_A", 12.0, "phase current trip level of the drive [A] (2x rated 6 A, assumed)",
              1e-3, 1e308),
    ParamSpec("trip_speed_rad_s", 60.0, "overspeed trip level [rad/s] (~570 rpm, assumed)", 1e-3, 1e308),
    # integration and initial state
    ParamSpec("substeps", 1, "RK4 steps per sample Ts [-] (justified by tests/test_plant.py::test_convergence*)", 1, 1000),
    ParamSpec("initial_theta_rad", math.pi, "theta(0) [rad] (paper: pi, link vertical)", -1e6, 1e6),
    ParamSpec("initial_omega_rad_s", 0.0, "omega(0) [rad/s] (paper: at rest)", -1e6, 1e6),
)


def plant_config(values: dict | None = None, where: str = "motor_plant: ") -> dict:
    """Validated plant parameters (defaults for what ``values`` leaves out)."""
    return validate(PLANT_PARAMS, values or {}, where)


class PlantTrip(RuntimeError):
    """The drive tripped: ``fault`` ('non-finite state', 'overcurrent', 'overspeed'),
    ``t_s`` the simulated time, ``values`` the state that tripped it."""

    def __init__(self, fault: str, t_s: float, values: dict):
        self.fault, self.t_s, self.values = fault, t_s, values
        vals = ", ".join(f"{k} = {v:.6g}" for k, v in values.items())
        super().__init__(f"drive trip: {fault} at t = {t_s:.6f} s ({vals})")


@dataclass
class Measurements:
    theta_rad: float  # encoder angle, quantised
    i_a_A: float
    i_b_A: float


class HBridges:
    """Two H-bridges on a current-limited bench supply (averaged model).

    A commanded phase voltage u becomes the duty cycle d = u / V_bus clipped
    to [-1, 1]. When the supply current sum d_j i_j exceeds the supply
    limit, the supply leaves constant-voltage mode: the bus voltage is scaled
    by I_lim / i_bus for that sample (the supply's constant-current mode).
    Regenerated current is absorbed by the supply's output RC filter.
    """

    def __init__(self, bus_voltage_V, supply_current_limit_A):
        self.v_bus = bus_voltage_V
        self.i_lim = supply_current_limit_A

    def duties(self, u_a, u_b, i_a, i_b):
        """(d_a, d_b, effective bus voltage, saturated?, current-limited?)."""
        v = self.v_bus
        if v <= 0.0:
            return 0.0, 0.0, 0.0, True, False
        da, db = u_a / v, u_b / v
        sat = abs(da) > 1.0 or abs(db) > 1.0
        da, db = max(-1.0, min(1.0, da)), max(-1.0, min(1.0, db))
        i_bus = da * i_a + db * i_b
        limited = i_bus > self.i_lim
        if limited:
            v = v * self.i_lim / i_bus
        return da, db, v, sat, limited


class MotorPlant:
    """The plant block: motor (1), H-bridges, encoder, Hall sensors, load.

    State ``x = (theta [rad], omega [rad/s], i_a [A], i_b [A])``. At step k
    call :meth:`measure` (sensors at t_k), then :meth:`step` with the phase
    voltages commanded for step k; it integrates over [t_k, t_k+1) with
    ``substeps`` RK4 steps per sample and returns nothing.
    """

    def __init__(self, config: dict | None = None, ts: float = SAMPLE_TIME_S):
        p = plant_config(config)
        self.p = p
        self.ts = ts
        self.nr = p["rotor_teeth"]
        self.km = p["torque_constant_Nm_A"]
        ratios = p["flux_harmonic_ratios"]
        # K_m j r_j for j = 1..n, the coefficients of eta_q and eta_d (1)
        self._eta = [self.km * j * r for j, r in enumerate(ratios, start=1)]
        self._cog = list(p["cogging_torques_Nm"])  # C_j for j = 4, 5, ...
        self._nharm = max(len(self._eta), 4 + len(self._cog))
        self.R = p["resistance_ohm"]
        self.L0 = p["inductance_H"]
        bar, ball = p["bar_mass_kg"], p["ball_mass_kg"]
        lbar, arm = p["bar_length_m"], p["ball_arm_m"]
        self.J_load = bar * lbar ** 2 / 3.0 + ball * arm ** 2  # point-mass ball, thin bar
        self.J = p["rotor_inertia_kg_m2"] + self.J_load
        self.mgl = G * (bar * lbar / 2.0 + ball * arm)  # T_L = m g l sin(theta)
        self.D = p["viscous_friction_Nm_s_rad"]
        self.bridges = HBridges(p["bus_voltage_V"], p["supply_current_limit_A"])
        self.switched = p["pwm_mode"] == "switched"
        self.delay = p["computation_delay_samples"]
        self.substeps = p["substeps"]
        self.counts_per_rad = 4 * p["encoder_ppr"] / (2 * math.pi)
        self.noise = p["current_noise_std_A"]
        self.offset = tuple(p["current_offset_A"])
        bits = p["current_adc_bits"]
        self.rng_range = p["current_sensor_range_A"]
        self.lsb = 2 * self.rng_range / 2 ** bits if bits else 0.0
        self._rng = np.random.default_rng(p["seed"])
        self._noise_buf = np.empty((0, 2))
        self._noise_i = 0
        self.x = (p["initial_theta_rad"], p["initial_omega_rad_s"], 0.0, 0.0)
        self.k = 0
        self._pending = (0.0, 0.0)  # command held back by the computation delay
        self.u_applied = (0.0, 0.0)
        self.bus = (0.0, self.bridges.v_bus, False, False)  # i_bus, v_bus, saturated, limited
        self.tripped = None

    # ---- physics -----------------------------------------------------------
    def _harmonics(self, x):
        """cos(j x), sin(j x) for j = 0.._nharm by the Chebyshev recurrence."""
        c1, s1 = math.cos(x), math.sin(x)
        cs, ss = [1.0, c1], [0.0, s1]
        for _ in range(self._nharm - 1):
            c, s = cs[-1], ss[-1]
            cs.append(c * c1 - s * s1)
            ss.append(s * c1 + c * s1)
        return cs, ss

    def _flux(self, cs, ss):
        """(eta_d, eta_q, T_cog) from the harmonics of N_r theta."""
        eta = self._eta
        eq = 0.0
        for j in range(len(eta)):
            eq += eta[j] * cs[j]      # eta_q (1), cos((j-1) N_r theta)
        ed = 0.0
        for j in range(1, len(eta)):
            ed -= eta[j] * ss[j]      # eta_d (1), sin((j-1) N_r theta)
        tcog = 0.0
        for j, cj in enumerate(self._cog, start=4):
            tcog += cj * ss[j]        # cogging, sin(j N_r theta)
        return ed, eq, tcog

    def flux_functions(self, theta):
        """(eta_d, eta_q) of (1) at rotor angle theta [V s/rad = N m/A]."""
        return self._flux(*self._harmonics(self.nr * theta))[:2]

    def cogging_torque(self, theta):
        """T_cog(theta) [N m], the L_fj terms of alpha_p in (1)."""
        return self._flux(*self._harmonics(self.nr * theta))[2]

    def load_torque(self, theta):
        """T_L(theta) = m g l sin(theta) [N m]."""
        return self.mgl * math.sin(theta)

    def electrical_torque(self, theta, i_a, i_b):
        """Motor torque eta_q i_q + eta_d i_d [N m] at phase currents (i_a, i_b)."""
        x = self.nr * theta
        c, s = math.cos(x), math.sin(x)
        ed, eq = self.flux_functions(theta)
        return eq * (-s * i_a + c * i_b) + ed * (c * i_a + s * i_b)

    def derivative(self, x, u_a, u_b):
        """dx/dt of (theta, omega, i_a, i_b) for applied phase voltages [V]."""
        theta, omega, ia, ib = x
        cs, ss = self._harmonics(self.nr * theta)
        c, s = cs[1], ss[1]
        ed, eq, tcog = self._flux(cs, ss)
        i_d = c * ia + s * ib          # Park transform at N_r theta
        i_q = -s * ia + c * ib
        torque = eq * i_q + ed * i_d
        domega = (torque - tcog - self.mgl * math.sin(theta) - self.D * omega) / self.J   # (1)
        e_d, e_q = omega * ed, omega * eq
        e_a = c * e_d - s * e_q        # inverse Park of the back-EMF
        e_b = s * e_d + c * e_q
        inv_l = 1.0 / self.L0
        return (omega, domega, (u_a - self.R * ia - e_a) * inv_l, (u_b - self.R * ib - e_b) * inv_l)

    def _rk4(self, x, u_a, u_b, h, n):
        f = self.derivative
        for _ in range(n):
            k1 = f(x, u_a, u_b)
            x2 = tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1))
            k2 = f(x2, u_a, u_b)
            x3 = tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2))
            k3 = f(x3, u_a, u_b)
            x4 = tuple(xi + h * ki for xi, ki in zip(x, k3))
            k4 = f(x4, u_a, u_b)
            x = tuple(xi + h / 6.0 * (a + 2.0 * b + 2.0 * cc + d)
                      for xi, a, b, cc, d in zip(x, k1, k2, k3, k4))
        return x

    # ---- sample-level interface ---------------------------------------------
    def _draw_noise(self):
        if self.noise == 0.0:
            return 0.0, 0.0
        if self._noise_i >= len(self._noise_buf):
            self._refill_noise()
        n = self._noise_buf[self._noise_i]
        self._noise_i += 1
        return float(n[0]), float(n[1])

    def _refill_noise(self):
        self._noise_buf = self._rng.standard_normal((4096, 2)) * self.noise   # blocks of 4096 samples
        self._noise_i = 0

    def noise_rows(self, n: int) -> np.ndarray:
        """The Hall sensor noise [A] (rows i_a, i_b) the next ``n`` :meth:`measure` calls add."""
        rows = np.zeros((n, 2))
        filled = 0
        while self.noise != 0.0 and filled < n:
            if self._noise_i >= len(self._noise_buf):
                self._refill_noise()
            m = min(n - filled, len(self._noise_buf) - self._noise_i)
            rows[filled:filled + m] = self._noise_buf[self._noise_i:self._noise_i + m]
            self._noise_i += m
            filled += m
        return rows

    def _adc(self, i):
        r = self.rng_range
        i = max(-r, min(r, i))
        return round(i / self.lsb) * self.lsb if self.lsb else i

    def measure(self) -> Measurements:
        """Sensor readings at t_k: encoder angle (quantised) and Hall currents."""
        theta, _, ia, ib = self.x
        counts = math.floor(theta * self.counts_per_rad + 1e-9)
        na, nb = self._draw_noise()
        return Measurements(counts / self.counts_per_rad,
                            self._adc(ia + self.offset[0] + na), self._adc(ib + self.offset[1] + nb))

    def true_state(self) -> tuple:
        """Values of the contract's TRUE_STATE layout at t_k (voltages and bus: last interval)."""
        theta, omega, ia, ib = self.x
        x = self.nr * theta
        c, s = math.cos(x), math.sin(x)
        i_bus, v_bus, sat, lim = self.bus
        return (theta, omega, ia, ib, c * ia + s * ib, -s * ia + c * ib,
                self.u_applied[0], self.u_applied[1], self.electrical_torque(theta, ia, ib),
                i_bus, v_bus, float(sat), float(lim))

    def step(self, u_a_cmd: float, u_b_cmd: float):
        """Apply the commanded phase voltages [V] over one sample and advance to t_k+1."""
        if self.tripped:
            raise PlantTrip(self.tripped, self.k * self.ts, {})
        if self.delay:
            (u_a_cmd, u_b_cmd), self._pending = self._pending, (u_a_cmd, u_b_cmd)
        theta, omega, ia, ib = self.x
        da, db, v, sat, lim = self.bridges.duties(u_a_cmd, u_b_cmd, ia, ib)
        self.u_applied = (da * v, db * v)
        self.bus = (da * ia + db * ib, v, sat, lim)
        if self.switched:
            self.x = self._switched_interval(self.x, da, db, v)
        else:
            self.x = self._rk4(self.x, da * v, db * v, self.ts / self.substeps, self.substeps)
        self.k += 1
        self._protect()

    def _protect(self):
        """Trip like a real drive: bridges off (voltages zero), then raise :class:`PlantTrip`."""
        theta, omega, ia, ib = self.x
        values = {"theta_rad": theta, "omega_rad_s": omega, "i_a_A": ia, "i_b_A": ib}
        fault = None
        if not all(math.isfinite(v) for v in self.x):
            fault = "non-finite state"
        elif max(abs(ia), abs(ib)) > self.p["trip_current_A"]:
            fault = "overcurrent"
            values["trip_current_A"] = self.p["trip_current_A"]
        elif abs(omega) > self.p["trip_speed_rad_s"]:
            fault = "overspeed"
            values["trip_speed_rad_s"] = self.p["trip_speed_rad_s"]
        if fault:
            self.tripped = fault
            self.u_applied = (0.0, 0.0)
            self._pending = (0.0, 0.0)
            raise PlantTrip(fault, self.k * self.ts, values)

    def _switched_interval(self, x, da, db, v):
        """Unipolar centre-aligned PWM: a symmetric triangular carrier compared with
        |d| gives +/-V over the centred fraction |d| of the period and 0 outside;
        the comparison instants are solved exactly and each constant-voltage
        segment is integrated with RK4 (sub-steps in proportion to its length)."""
        ts = self.ts
        edges = sorted({0.0, ts, (1 - abs(da)) * ts / 2, (1 + abs(da)) * ts / 2,
                        (1 - abs(db)) * ts / 2, (1 + abs(db)) * ts / 2})
        for t0, t1 in zip(edges[:-1], edges[1:]):
            if t1 - t0 <= 0.0:
                continue
            mid = 0.5 * (t0 + t1)
            on_a = abs(mid - ts / 2) < abs(da) * ts / 2
            on_b = abs(mid - ts / 2) < abs(db) * ts / 2
            ua = math.copysign(v, da) if on_a else 0.0
            ub = math.copysign(v, db) if on_b else 0.0
            n = max(1, math.ceil(self.substeps * (t1 - t0) / ts))
            x = self._rk4(x, ua, ub, (t1 - t0) / n, n)
        return x

    # ---- energy bookkeeping (for tests and analysis) ---------------------------
    def stored_energy(self, x=None) -> float:
        """Kinetic + gravity + cogging + magnetic energy [J] (zero-level arbitrary)."""
        theta, omega, ia, ib = self.x if x is None else x
        cog = -sum(c * math.cos(j * self.nr * theta) / (j * self.nr)
                   for j, c in enumerate(self._cog, start=4))
        return (0.5 * self.J * omega ** 2 - self.mgl * math.cos(theta) + cog
                + 0.5 * self.L0 * (ia ** 2 + ib ** 2))
