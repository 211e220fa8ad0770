"""Compiled (numba) plant and the whole loop in one compiled function.

:class:`CompiledPlant` is :class:`~stepper_sim.plant.MotorPlant` with its hot
path -- sensors, true state, H-bridges and RK4 of (1) -- in compiled
functions that take every constant from the plain block. The nodes and the
engine build their plant with :func:`motor_plant`, and their controllers with
the factories of :mod:`stepper_control.compiled`, so every mode runs the same
machine code. :func:`run_kernel` calls those very functions for every step in
one compiled loop (engine mode, with or without a bag): the same numbers, bit
for bit, as the node graph; ``tests/test_modes_and_replay.py`` checks it.

The plain blocks are the oracle (``tests/test_kernel.py``): within 1e-6 of
each signal's range, not bit-identical (numpy's vectorised sin/cos and BLAS
products in the plain control laws sum in another order). The switched PWM
mode has no compiled version: :func:`motor_plant` gives the plain plant then,
and :func:`supported` says the compiled loop cannot run that configuration.
"""
from __future__ import annotations

import math

import numpy as np

from stepper_control import compiled as cc
from stepper_control.compiled import DLEARNING, I_D_REF, I_Q_REF, current_step, kalman_step, njit, position_step
from stepper_interfaces import contract as c
from stepper_sim.plant import Measurements, MotorPlant, PlantTrip

available = cc.available


def supported(params) -> bool:
    return available and params[c.PLANT]["pwm_mode"] == "averaged"


@njit(cache=True)
def _deriv(x, ua, ub, pf, eta, cog, cs, ss, out):
    """dx/dt of (1) into ``out`` (:meth:`MotorPlant.derivative`); returns (eta_q, eta_d)."""
    nr, R, inv_l, J, mgl, D = pf[0], pf[1], 1.0 / pf[2], pf[3], pf[4], pf[5]
    theta, omega, ia, ib = x[0], x[1], x[2], x[3]
    a = nr * theta
    c1, s1 = math.cos(a), math.sin(a)
    cs[0], ss[0], cs[1], ss[1] = 1.0, 0.0, c1, s1
    for j in range(2, len(cs)):            # Chebyshev recurrence of the harmonics
        cs[j] = cs[j - 1] * c1 - ss[j - 1] * s1
        ss[j] = ss[j - 1] * c1 + cs[j - 1] * s1
    eq = 0.0
    for j in range(len(eta)):
        eq += eta[j] * cs[j]               # eta_q (1)
    ed = 0.0
    for j in range(1, len(eta)):
        ed -= eta[j] * ss[j]               # eta_d (1)
    tcog = 0.0
    for j in range(len(cog)):
        tcog += cog[j] * ss[j + 4]         # cogging
    i_d = c1 * ia + s1 * ib
    i_q = -s1 * ia + c1 * ib
    torque = eq * i_q + ed * i_d
    out[0] = omega
    out[1] = (torque - tcog - mgl * math.sin(theta) - D * omega) / J          # (1)
    e_d, e_q = omega * ed, omega * eq
    out[2] = (ua - R * ia - (c1 * e_d - s1 * e_q)) * inv_l
    out[3] = (ub - R * ib - (s1 * e_d + c1 * e_q)) * inv_l
    return eq, ed


@njit(cache=True)
def plant_sense(x, pf, na, nb):
    """:meth:`MotorPlant.measure` with the noise samples (na, nb): (angle, i_a, i_b)."""
    cpr, lsb, rng_r = pf[10], pf[11], pf[12]
    counts = math.floor(x[0] * cpr + 1e-9)
    ima = max(-rng_r, min(rng_r, x[2] + pf[13] + na))
    imb = max(-rng_r, min(rng_r, x[3] + pf[14] + nb))
    if lsb != 0.0:
        ima = np.rint(ima / lsb) * lsb
        imb = np.rint(imb / lsb) * lsb
    return counts / cpr, ima, imb


@njit(cache=True)
def _scratch(work, nharm):
    """cos/sin harmonics (nharm + 1 each), four RK4 slopes and a state from ``work``."""
    h = nharm + 1
    return (work[:h], work[h:2 * h], work[2 * h:2 * h + 4], work[2 * h + 4:2 * h + 8],
            work[2 * h + 8:2 * h + 12], work[2 * h + 12:2 * h + 16], work[2 * h + 16:2 * h + 20])


@njit(cache=True)
def plant_true(x, bus, pf, eta, cog, nharm, work, out):
    """:meth:`MotorPlant.true_state` into ``out``; ``bus`` = (u_a, u_b applied, i_bus, v_bus,
    saturated, limited, pending u_a, u_b); ``work``: 2 nharm + 22 values of scratch."""
    cs, ss, k1, _, _, _, _ = _scratch(work, nharm)
    theta, omega, ia, ib = x[0], x[1], x[2], x[3]
    a = pf[0] * theta
    co, si = math.cos(a), math.sin(a)
    eq, ed = _deriv(x, 0.0, 0.0, pf, eta, cog, cs, ss, k1)
    out[0], out[1], out[2], out[3] = theta, omega, ia, ib
    out[4], out[5] = co * ia + si * ib, -si * ia + co * ib
    out[6], out[7] = bus[0], bus[1]
    out[8] = eq * (-si * ia + co * ib) + ed * (co * ia + si * ib)
    out[9], out[10], out[11], out[12] = bus[2], bus[3], bus[4], bus[5]


@njit(cache=True)
def plant_advance(x, bus, pf, eta, cog, nharm, work, u_a, u_b):
    """:meth:`MotorPlant.step` without the protection: H-bridges, then RK4 of (1) over Ts."""
    v_bus, i_lim, delay, substeps = pf[6], pf[7], pf[8], int(pf[9])
    if delay != 0.0:                       # the command of the previous sample
        u_a, u_b, bus[6], bus[7] = bus[6], bus[7], u_a, u_b
    ia, ib = x[2], x[3]
    v = v_bus
    if v <= 0.0:
        da, db, v, sat, lim = 0.0, 0.0, 0.0, True, False
    else:
        da, db = u_a / v, u_b / v
        sat = abs(da) > 1.0 or abs(db) > 1.0
        da, db = max(-1.0, min(1.0, da)), max(-1.0, min(1.0, db))
        i_bus = da * ia + db * ib
        lim = i_bus > i_lim
        if lim:
            v = v * i_lim / i_bus
    ua, ub = da * v, db * v
    bus[0], bus[1], bus[2], bus[3] = ua, ub, da * ia + db * ib, v
    bus[4] = 1.0 if sat else 0.0
    bus[5] = 1.0 if lim else 0.0
    cs, ss, k1, k2, k3, k4, xt = _scratch(work, nharm)
    h = pf[15] / substeps
    for _ in range(substeps):
        _deriv(x, ua, ub, pf, eta, cog, cs, ss, k1)
        for i in range(4):
            xt[i] = x[i] + 0.5 * h * k1[i]
        _deriv(xt, ua, ub, pf, eta, cog, cs, ss, k2)
        for i in range(4):
            xt[i] = x[i] + 0.5 * h * k2[i]
        _deriv(xt, ua, ub, pf, eta, cog, cs, ss, k3)
        for i in range(4):
            xt[i] = x[i] + h * k3[i]
        _deriv(xt, ua, ub, pf, eta, cog, cs, ss, k4)
        for i in range(4):
            x[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


class CompiledPlant(MotorPlant):
    """:class:`MotorPlant` (averaged PWM) with :func:`plant_sense`, :func:`plant_true` and
    :func:`plant_advance` as its hot path; noise and protection stay the plain block's."""

    def __init__(self, config: dict | None = None, ts: float = c.SAMPLE_TIME_S):
        self._x = np.zeros(4)
        self._bus = np.zeros(8)
        super().__init__(config, ts)
        if self.switched:
            raise ValueError("the compiled plant has no switched PWM mode")
        # pf: the constants the compiled functions read, in this order (run_kernel appends the trip limits)
        self.pf = np.array([self.nr, self.R, self.L0, self.J, self.mgl, self.D, self.bridges.v_bus,
                            self.bridges.i_lim, self.delay, self.substeps, self.counts_per_rad, self.lsb,
                            self.rng_range, self.offset[0], self.offset[1], self.ts], dtype=np.float64)
        self.eta = np.array(self._eta, dtype=np.float64)
        self.cog = np.array(self._cog, dtype=np.float64)
        self._out = np.empty(c.TRUE_STATE_LAYOUT.size - 2)
        self.work = np.empty(2 * self._nharm + 22)
        x, bus = self._x.copy(), self._bus.copy()        # load the compiled code now, not at step 0
        plant_sense(x, self.pf, 0.0, 0.0)
        plant_true(x, bus, self.pf, self.eta, self.cog, self._nharm, self.work, self._out.copy())
        plant_advance(x, bus, self.pf, self.eta, self.cog, self._nharm, self.work, 0.0, 0.0)

    # the state lives in arrays the compiled functions update in place
    x = property(lambda self: tuple(self._x.tolist()),
                 lambda self, v: self._x.__setitem__(slice(None), v))
    u_applied = property(lambda self: (self._bus[0], self._bus[1]),
                         lambda self, v: self._bus.__setitem__(slice(0, 2), v))
    bus = property(lambda self: (self._bus[2], self._bus[3], bool(self._bus[4]), bool(self._bus[5])),
                   lambda self, v: self._bus.__setitem__(slice(2, 6), [float(e) for e in v]))
    _pending = property(lambda self: (self._bus[6], self._bus[7]),
                        lambda self, v: self._bus.__setitem__(slice(6, 8), v))

    def measure(self) -> Measurements:
        na, nb = self._draw_noise()
        return Measurements(*plant_sense(self._x, self.pf, na, nb))

    def true_state(self) -> tuple:
        plant_true(self._x, self._bus, self.pf, self.eta, self.cog, self._nharm, self.work, self._out)
        return tuple(self._out.tolist())

    def step(self, u_a_cmd: float, u_b_cmd: float):
        if self.tripped:
            raise PlantTrip(self.tripped, self.k * self.ts, {})
        plant_advance(self._x, self._bus, self.pf, self.eta, self.cog, self._nharm, self.work, u_a_cmd, u_b_cmd)
        self.k += 1
        self._protect()


def motor_plant(config: dict | None = None) -> MotorPlant:
    """The plant the nodes and the engine run: compiled where it can be, else the plain block."""
    if available and (config or {}).get("pwm_mode", "averaged") == "averaged":
        return CompiledPlant(config)
    return MotorPlant(config)


# ---- the whole loop ------------------------------------------------------------------

@njit(cache=True)
def _loop(n, noise, x, bus, pf, eta, cog, nharm, work, kx, K, order, pos_g, rx, Phi, pos_algo, pp, rho,
          pA, pB, pC, pD, pbuf, ps, pwork, cur_g, cur_algo, cp, alpha, delta, dA, dB, dC, dD, qA, qB, qC, qD,
          dbuf, qbuf, cs_, cwork, M, P, C, T):
    """Steps 0..n-1 in the order of the node graph; returns (steps done, tripped?)."""
    ts = pos_g[0]
    trip_i, trip_w = pf[16], pf[17]
    po, co = np.empty(P.shape[1]), np.empty(C.shape[1])
    for k in range(n):
        th_m, ima, imb = plant_sense(x, pf, noise[k, 0], noise[k, 1])
        plant_true(x, bus, pf, eta, cog, nharm, work, T[k])
        th_hat, w_hat = kalman_step(kx, K, order, ts, th_m)
        position_step(k, th_m, w_hat, ima, imb, pos_g, rx, Phi, pos_algo, pp, rho, pA, pB, pC, pD,
                         pbuf, ps, pwork, po)
        current_step(k, th_m, w_hat, ima, imb, po[I_D_REF], po[I_Q_REF], po[DLEARNING], cur_g, cur_algo, cp, alpha, delta,
                        dA, dB, dC, dD, qA, qB, qC, qD, dbuf, qbuf, cs_, cwork, co)
        M[k, 0], M[k, 1], M[k, 2], M[k, 3], M[k, 4] = th_m, ima, imb, th_hat, w_hat
        P[k], C[k] = po, co
        if k == n - 1:
            break
        plant_advance(x, bus, pf, eta, cog, nharm, work, co[0], co[1])
        if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2]) and math.isfinite(x[3])):
            return k + 1, True
        if max(abs(x[2]), abs(x[3])) > trip_i or abs(x[1]) > trip_w:
            return k + 1, True
    return n, False


MEASUREMENTS = ("theta_rad", "i_a_A", "i_b_A", "theta_hat_rad", "omega_hat_rad_s")
"""Columns of the measurement array :func:`run_kernel` returns."""


def run_kernel(params: dict, duration_s: float):
    """Steps 0..n-1 (n = duration / Ts + 1) of the loop, compiled.

    Returns ``(M, P, C, T, trip)``: per-step rows of the measurements
    (:data:`MEASUREMENTS`), the position and current controller outputs and the
    true state, cut at the step the drive tripped, and the :class:`PlantTrip`
    it raised (the plant block's own, values included) or None.
    """
    plant = CompiledPlant(params[c.PLANT])
    filt = cc.speed_filter(params[c.SPEED_FILTER])
    pos = cc.position_controller(params[c.POSITION_CONTROLLER])
    cur = cc.current_controller(params[c.CURRENT_CONTROLLER])
    n = round(duration_s / c.SAMPLE_TIME_S) + 1
    M = np.zeros((n, len(MEASUREMENTS)))
    P, C, T = (np.zeros((n, lay.size - 2)) for lay in
               (c.POSITION_OUTPUT_LAYOUT, c.CURRENT_OUTPUT_LAYOUT, c.TRUE_STATE_LAYOUT))
    pf = np.concatenate([plant.pf, [plant.p["trip_current_A"], plant.p["trip_speed_rad_s"]]])
    done, tripped = _loop(n, plant.noise_rows(n), plant._x, plant._bus, pf, plant.eta, plant.cog, plant._nharm,
                          plant.work, filt.kx, filt.K, filt.order, *pos.args(), *cur.args(), M, P, C, T)
    trip = None
    if tripped:
        plant.k = done
        try:
            plant._protect()                  # the plant block's own fault and values
        except PlantTrip as exc:
            trip = exc
    return M[:done], P[:done], C[:done], T[:done], trip


def warm():
    """Compile every compiled function (or load it from its cache) with the types the nodes and
    the engine call it with; the install step runs it, so that nodes start without compiling.
    Building a compiled block loads its functions; the short run loads the loop."""
    if available:
        run_kernel(dict.fromkeys((c.PLANT, c.SPEED_FILTER, c.POSITION_CONTROLLER, c.CURRENT_CONTROLLER), {}),
                   0.001)


if __name__ == "__main__":
    warm()
