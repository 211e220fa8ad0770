"""A compiled (numba) kernel of the whole loop, for sweeps and comparisons.

It runs the same equations as the blocks -- plant (1) with RK4, Kalman
filter, reference (20), the position and current laws -- in one compiled
loop, with every constant taken from the plain blocks themselves, so that
it cannot drift from them. The plain blocks are its test oracle
(``tests/test_kernel.py``): the two agree to 1e-9 relative; they are not
bit-identical because numpy's vectorised sin/cos and BLAS products sum in
another order than the compiled loop. Bags are always written by the plain
blocks, which are bit-identical to the node graph.

Falls back (``available`` is False) when numba is missing, and
:func:`supported` says which configurations it covers (not the switched
PWM mode).
"""
from __future__ import annotations

import math

import numpy as np

from stepper_control.learning import phi_ramp, sat
from stepper_interfaces import contract as c
from stepper_sim.engine import columns

try:
    from numba import njit
    available = True
except ImportError:  # pragma: no cover
    available = False

    def njit(*a, **k):
        return (lambda f: f) if not (a and callable(a[0])) else a[0]

POS = {"pi": 0, "adaptive_learning": 1, "repetitive_pade": 2, "repetitive_delay": 3}
CUR = POS


def supported(params) -> bool:
    return available and params[c.PLANT]["pwm_mode"] == "averaged"


@njit(cache=True)
def _deriv(x, ua, ub, nr, eta, cog, nharm, R, inv_l, J, mgl, D, cs, ss, out):
    theta, omega, ia, ib = x[0], x[1], x[2], x[3]
    a = nr * theta
    c1, s1 = math.cos(a), math.sin(a)
    cs[0], ss[0], cs[1], ss[1] = 1.0, 0.0, c1, s1
    for j in range(2, nharm + 1):
        cs[j] = cs[j - 1] * c1 - ss[j - 1] * s1
        ss[j] = ss[j - 1] * c1 + cs[j - 1] * s1
    eq = 0.0
    for j in range(len(eta)):
        eq += eta[j] * cs[j]
    ed = 0.0
    for j in range(1, len(eta)):
        ed -= eta[j] * ss[j]
    tcog = 0.0
    for j in range(len(cog)):
        tcog += cog[j] * ss[j + 4]
    i_d = c1 * ia + s1 * ib
    i_q = -s1 * ia + c1 * ib
    torque = eq * i_q + ed * i_d
    out[0] = omega
    out[1] = (torque - tcog - mgl * math.sin(theta) - D * omega) / J
    e_d, e_q = omega * ed, omega * eq
    out[2] = (ua - R * ia - (c1 * e_d - s1 * e_q)) * inv_l
    out[3] = (ub - R * ib - (s1 * e_d + c1 * e_q)) * inv_l
    return eq, ed


@njit(cache=True)
def _project(xi, z, nu, bound, out):
    n2 = 0.0
    xz = 0.0
    for i in range(len(z)):
        n2 += z[i] * z[i]
        xz += xi[i] * z[i]
    if n2 <= bound * bound or xz <= 0.0:
        out[:] = xi
    else:
        cc = (n2 - bound * bound) / (nu * nu + 2.0 * nu * bound)
        for i in range(len(z)):
            out[i] = xi[i] - cc * xz / n2 * z[i]


@njit(cache=True)
def _basis(t, w, size, phi, dphi):
    phi[0], dphi[0] = 1.0, 0.0
    r2 = math.sqrt(2.0)
    for j in range(1, (size - 1) // 2 + 1):
        s, co = math.sin(j * (w * t)), math.cos(j * (w * t))
        phi[2 * j - 1], phi[2 * j] = r2 * s, r2 * co
        dphi[2 * j - 1], dphi[2 * j] = r2 * (j * w) * co, -r2 * (j * w) * s


# the blocks' own scalar functions, compiled as they are
_sat = njit(cache=True)(sat)
_phi_ramp = njit(cache=True)(phi_ramp)


@njit(cache=True)
def _delayed(buf, j, w, bound, delta):
    if j + w < 0:
        return 0.0
    size = len(buf)
    if w == 0:
        return _sat(buf[j % size], bound, delta)
    s = 0.0
    for i in range(j - w, j + w + 1):
        if i >= 0:
            s += buf[i % size]
    return _sat(s / (2 * w + 1), bound, delta)


@njit(cache=True)
def _ss_out(A_C, x, row):
    s = 0.0
    for i in range(len(x)):
        s += A_C[row, i] * x[i]
    return s


@njit(cache=True)
def _ss_advance(A, B, x, u, tmp):
    for i in range(len(x)):
        s = 0.0
        for j in range(len(x)):
            s += A[i, j] * x[j]
        tmp[i] = s + B[i] * u
    x[:] = tmp


@njit(cache=True)
def _loop(n, ts, pf, eta, cog, noise, x, K, Phi, rx, pos_algo, pp, rho, pA, pB, pC, pD, pbuf,
          cur_algo, cp, alpha, delta, dA, dB, dC, dD, qA, qB, qC, qD, dbuf, qbuf, P, C, T):
    (nr, R, L0, J, mgl, D, v_bus, i_lim, delay, substeps, cpr, lsb, rng_r, off_a, off_b,
     trip_i, trip_w, kal_order, ref_gain, ref_off, k_theta, k_omega, k_v, nr_c, L0_c, gd, gq) = (
        pf[0], pf[1], pf[2], pf[3], pf[4], pf[5], pf[6], pf[7], int(pf[8]), int(pf[9]), pf[10], pf[11],
        pf[12], pf[13], pf[14], pf[15], pf[16], int(pf[17]), pf[18], pf[19], pf[20], pf[21], pf[22],
        pf[23], pf[24], pf[25], pf[26])
    nharm = max(len(eta), 4 + len(cog))
    cs, ss = np.empty(nharm + 1), np.empty(nharm + 1)
    k1, k2, k3, k4, xt = np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    inv_l = 1.0 / L0
    kx = np.zeros(3)
    first = True
    u_app_a = u_app_b = 0.0
    bus_i, bus_v, bus_sat, bus_lim = 0.0, v_bus, 0.0, 0.0
    pend_a = pend_b = 0.0
    rtmp = np.empty(5)
    q_pi = 0.0
    qd_pi = qq_pi = 0.0
    tmp = np.empty(max(len(pA), len(dA), len(qA), 1))
    phi, dphi = np.empty(max(len(rho), 1)), np.empty(max(len(rho), 1))
    xi, rdot = np.empty(max(len(rho), 1)), np.empty(max(len(rho), 1))
    phd, dphd = np.empty(max(len(alpha), 1)), np.empty(max(len(alpha), 1))
    phq, dphq = np.empty(max(len(delta), 1)), np.empty(max(len(delta), 1))
    xa, da = np.empty(max(len(alpha), 1)), np.empty(max(len(alpha), 1))
    xd, dd = np.empty(max(len(delta), 1)), np.empty(max(len(delta), 1))
    id_hat = iq_hat = 0.0
    n_line = int(pp[6]) if pos_algo == 3 else (int(cp[10]) if cur_algo == 3 else 0)
    h = ts / substeps
    for k in range(n):
        t = k * ts
        theta, omega, ia, ib = x[0], x[1], x[2], x[3]
        # ---- sensors at t_k
        counts = math.floor(theta * cpr + 1e-9)
        th_m = counts / cpr
        na, nb = noise[k, 0], noise[k, 1]
        ima = max(-rng_r, min(rng_r, ia + off_a + na))
        imb = max(-rng_r, min(rng_r, ib + off_b + nb))
        if lsb != 0.0:
            ima = np.rint(ima / lsb) * lsb
            imb = np.rint(imb / lsb) * lsb
        # ---- true state at t_k
        a = nr * theta
        co, si = math.cos(a), math.sin(a)
        xt[:] = x
        eq, ed = _deriv(xt, 0.0, 0.0, nr, eta, cog, nharm, R, inv_l, J, mgl, D, cs, ss, k1)
        T[k, 0], T[k, 1], T[k, 2], T[k, 3] = theta, omega, ia, ib
        T[k, 4], T[k, 5] = co * ia + si * ib, -si * ia + co * ib
        T[k, 6], T[k, 7] = u_app_a, u_app_b
        T[k, 8] = eq * (-si * ia + co * ib) + ed * (co * ia + si * ib)
        T[k, 9], T[k, 10], T[k, 11], T[k, 12] = bus_i, bus_v, bus_sat, bus_lim
        # ---- Kalman speed filter
        if first:
            kx[0], kx[1], kx[2] = th_m, 0.0, 0.0
            first = False
        elif kal_order == 2:
            p0, p1 = kx[0] + ts * kx[1], kx[1]
            inn = th_m - p0
            kx[0], kx[1] = p0 + K[0] * inn, p1 + K[1] * inn
        else:
            p0 = kx[0] + ts * kx[1] + 0.5 * ts * ts * kx[2]
            p1 = kx[1] + ts * kx[2]
            p2 = kx[2]
            inn = th_m - p0
            kx[0], kx[1], kx[2] = p0 + K[0] * inn, p1 + K[1] * inn, p2 + K[2] * inn
        w_hat = kx[1]
        # ---- reference (20), exact discretisation
        th_ref, dth_ref = ref_off + ref_gain * rx[0], ref_gain * rx[1]
        for i in range(5):
            s = 0.0
            for j in range(5):
                s += Phi[i, j] * rx[j]
            rtmp[i] = s
        rx[:] = rtmp
        # ---- position controller (2), (3), (10)
        e_theta = th_m - th_ref
        omega_ref = -k_theta * e_theta + dth_ref
        e_omega = w_hat - omega_ref
        am = nr_c * th_m
        cm, sm = math.cos(am), math.sin(am)
        i_q = -sm * ima + cm * imb
        base = -k_omega * e_omega - k_v * e_theta
        if pos_algo == 0:
            learn, dlearn = q_pi, -pp[0] * e_omega
            q_pi = learn + ts * dlearn
        elif pos_algo == 1:
            N = len(rho)
            _basis(t, pp[1], N, phi, dphi)
            for i in range(N):
                xi[i] = -pp[0] * phi[i] * e_omega
            _project(xi, rho, pp[3], pp[2], rdot)
            learn = 0.0
            dl1 = 0.0
            dl2 = 0.0
            for i in range(N):
                learn += rho[i] * phi[i]
                dl1 += rdot[i] * phi[i]
                dl2 += rho[i] * dphi[i]
            dlearn = dl1 + dl2
            for i in range(N):
                rho[i] = rho[i] + ts * rdot[i]
        elif pos_algo == 2:
            rs = pp[0]
            c0, c1o = _ss_out(pC, pbuf, 0), _ss_out(pC, pbuf, 1)
            d0, d1 = pD[0], pD[1]
            learn = (c0 + d0 * (e_omega + rs * (i_q - base))) / (1.0 + d0 * rs)
            f_q = e_omega + rs * (i_q - base - learn)
            dlearn = c1o + d1 * f_q
            _ss_advance(pA, pB, pbuf, f_q, tmp)
        else:
            kk = k
            w = int(pp[5])
            learn = _delayed(pbuf, kk - n_line, w, pp[1], pp[2])
            dlearn = (_delayed(pbuf, kk - n_line + 1, w, pp[1], pp[2])
                      - _delayed(pbuf, kk - n_line - 1, w, pp[1], pp[2])) / (2 * ts)
            f_q = e_omega + pp[3] * (i_q - base - learn)
            pbuf[kk % len(pbuf)] = learn - pp[0] * _phi_ramp(t, pp[4]) * f_q
        i_q_ref = base + learn
        P[k, 0], P[k, 1], P[k, 2], P[k, 3], P[k, 4] = th_ref, dth_ref, th_m, e_theta, omega_ref
        P[k, 5], P[k, 6], P[k, 7], P[k, 8], P[k, 9], P[k, 10] = w_hat, e_omega, learn, dlearn, 0.0, i_q_ref
        # ---- current controller (11)
        i_d = cm * ima + sm * imb
        e_id, e_iq = i_d - 0.0, i_q - i_q_ref
        nw = nr_c * w_hat
        v_d = L0_c * (-nw * i_q - gd * e_id)
        v_q = L0_c * (nw * i_d - gq * e_iq + dlearn)
        if cur_algo == 0:
            qd, qq = qd_pi, qq_pi
            qd_pi = qd - ts * cp[0] * e_id
            qq_pi = qq - ts * cp[1] * e_iq
        elif cur_algo == 1:
            Md, Mq = len(alpha), len(delta)
            _basis(t, cp[10], Md, phd, dphd)
            _basis(t, cp[10], Mq, phq, dphq)
            qd = 0.0
            for i in range(Md):
                qd += alpha[i] * phd[i]
            qq = 0.0
            for i in range(Mq):
                qq += delta[i] * phq[i]
            e_ed, e_eq = i_d - id_hat, i_q - iq_hat
            u_d, u_q = v_d + qd, v_q + qq
            did = nw * i_q + u_d / L0_c - qd / L0_c + cp[8] * e_ed
            diq = -nw * i_d + u_q / L0_c - qq / L0_c + cp[9] * e_eq
            for i in range(Md):
                xa[i] = -cp[0] * phd[i] / L0_c * e_ed
            for i in range(Mq):
                xd[i] = -cp[1] * phq[i] / L0_c * e_eq
            _project(xa, alpha, cp[4], cp[2], da)
            _project(xd, delta, cp[5], cp[3], dd)
            id_hat += ts * did
            iq_hat += ts * diq
            for i in range(Md):
                alpha[i] = alpha[i] + ts * da[i]
            for i in range(Mq):
                delta[i] = delta[i] + ts * dd[i]
        elif cur_algo == 2:
            qd = _ss_out(dC, dbuf, 0) + dD[0] * e_id
            qq = _ss_out(qC, qbuf, 0) + qD[0] * e_iq
            _ss_advance(dA, dB, dbuf, e_id, tmp)
            _ss_advance(qA, qB, qbuf, e_iq, tmp)
        else:
            w = int(cp[5])
            nl = int(cp[10])
            qd = _delayed(dbuf, k - nl, w, cp[2], cp[4]) - cp[0] * _phi_ramp(t, cp[6]) * e_id
            dbuf[k % len(dbuf)] = qd
            qq = _delayed(qbuf, k - nl, w, cp[3], cp[4]) - cp[1] * _phi_ramp(t, cp[6]) * e_iq
            qbuf[k % len(qbuf)] = qq
        u_d, u_q = v_d + qd, v_q + qq
        u_a = cm * u_d - sm * u_q
        u_b = sm * u_d + cm * u_q
        C[k, 0], C[k, 1], C[k, 2], C[k, 3], C[k, 4] = u_a, u_b, u_d, u_q, i_d
        C[k, 5], C[k, 6], C[k, 7], C[k, 8], C[k, 9] = i_q, e_id, e_iq, qd, qq
        if k == n - 1:
            break
        # ---- plant over [t_k, t_k+1)
        if delay:
            u_a, u_b, pend_a, pend_b = pend_a, pend_b, u_a, u_b
        v = v_bus
        if v <= 0.0:
            dA_, dB_, v, sat, lim = 0.0, 0.0, 0.0, True, False
        else:
            dA_, dB_ = u_a / v, u_b / v
            sat = abs(dA_) > 1.0 or abs(dB_) > 1.0
            dA_, dB_ = max(-1.0, min(1.0, dA_)), max(-1.0, min(1.0, dB_))
            ib_ = dA_ * ia + dB_ * ib
            lim = ib_ > i_lim
            if lim:
                v = v * i_lim / ib_
        u_app_a, u_app_b = dA_ * v, dB_ * v
        bus_i, bus_v = dA_ * ia + dB_ * ib, v
        bus_sat = 1.0 if sat else 0.0
        bus_lim = 1.0 if lim else 0.0
        for _ in range(substeps):
            _deriv(x, u_app_a, u_app_b, nr, eta, cog, nharm, R, inv_l, J, mgl, D, cs, ss, k1)
            for i in range(4):
                xt[i] = x[i] + 0.5 * h * k1[i]
            _deriv(xt, u_app_a, u_app_b, nr, eta, cog, nharm, R, inv_l, J, mgl, D, cs, ss, k2)
            for i in range(4):
                xt[i] = x[i] + 0.5 * h * k2[i]
            _deriv(xt, u_app_a, u_app_b, nr, eta, cog, nharm, R, inv_l, J, mgl, D, cs, ss, k3)
            for i in range(4):
                xt[i] = x[i] + h * k3[i]
            _deriv(xt, u_app_a, u_app_b, nr, eta, cog, nharm, R, inv_l, J, mgl, D, cs, ss, k4)
            for i in range(4):
                x[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2]) and math.isfinite(x[3])):
            return k + 1, 1
        if max(abs(x[2]), abs(x[3])) > trip_i:
            return k + 1, 2
        if abs(x[1]) > trip_w:
            return k + 1, 3
    return n, 0


FAULTS = {1: "non-finite state", 2: "overcurrent", 3: "overspeed"}


def _pade_mats(est):
    return (np.ascontiguousarray(est.A), np.ascontiguousarray(est.B), np.ascontiguousarray(est.C),
            np.ascontiguousarray(est.D), np.zeros(len(est.x)))


def run_kernel(params: dict, duration_s: float) -> dict[str, np.ndarray]:
    """Same result as :func:`stepper_sim.engine.run_blocks` without a bag (to 1e-9 relative)."""
    from stepper_control.controllers import CurrentController, PositionController
    from stepper_control.kalman import SpeedFilter
    from stepper_sim.plant import MotorPlant, PlantTrip

    ts = c.SAMPLE_TIME_S
    plant, filt = MotorPlant(params[c.PLANT]), SpeedFilter(params[c.SPEED_FILTER])
    pos, cur = PositionController(params[c.POSITION_CONTROLLER]), CurrentController(params[c.CURRENT_CONTROLLER])
    n = round(duration_s / ts) + 1
    noise = np.zeros((n, 2))
    if plant.noise != 0.0:                         # the plant's generator, block by block, same order
        rng, filled = np.random.default_rng(plant.p["seed"]), 0
        while filled < n:
            blk = rng.standard_normal((4096, 2)) * plant.noise
            m = min(4096, n - filled)
            noise[filled:filled + m] = blk[:m]
            filled += m
    pp_ = pos.p
    pf = np.array([plant.nr, plant.R, plant.L0, plant.J, plant.mgl, plant.D, plant.bridges.v_bus,
                   plant.bridges.i_lim, plant.delay, plant.substeps, plant.counts_per_rad, plant.lsb,
                   plant.rng_range, plant.offset[0], plant.offset[1], plant.p["trip_current_A"],
                   plant.p["trip_speed_rad_s"], filt.order, pos.ref.gain, pos.ref.offset,
                   pos.k_theta, pos.k_omega, pos.k_v, pos.nr, cur.L0, cur.gd, cur.gq], dtype=np.float64)
    empty2, empty1 = np.zeros((1, 1)), np.zeros(1)
    pA = pB = pC = pD = None
    rho, pbuf = np.zeros(0), np.zeros(1)
    law = pos.law
    algo = pp_["algorithm"]
    if algo == "pi":
        pp = np.array([law.ki])
    elif algo == "adaptive_learning":
        pp = np.array([law.mu, law.basis.w, law.B, law.nu])
        rho = np.zeros(len(law.rho))
    elif algo == "repetitive_pade":
        pp = np.array([law.rs])
        pA, pB, pC, pD, pbuf = _pade_mats(law.est)
    else:
        ln = law.line
        pp = np.array([law.mu, ln.bound, ln.delta, law.rs, ln.period, ln.w, ln.n])
        pbuf = np.zeros(ln.size)
    claw, calgo = cur.law, cur.p["algorithm"]
    alpha = delta = np.zeros(0)
    dA = dB = dC = dD = qA = qB = qC = qD = None
    dbuf = qbuf = np.zeros(1)
    if calgo == "pi":
        cp = np.array([claw.ki_d, claw.ki_q])
    elif calgo == "adaptive_learning":
        q = claw.p
        cp = np.array([q["mu_alpha"], q["mu_delta"], q["bound_qd"], q["bound_qq"], q["nu_alpha"],
                       q["nu_delta"], 0.0, 0.0, q["k_ed"], q["k_eq"], claw.bd.w])
        alpha, delta = np.zeros(len(claw.alpha)), np.zeros(len(claw.delta))
    elif calgo == "repetitive_pade":
        cp = np.zeros(1)
        dA, dB, dC, dD, dbuf = _pade_mats(claw.ed)
        qA, qB, qC, qD, qbuf = _pade_mats(claw.eq)
    else:
        cp = np.array([claw.mu_a, claw.mu_d, claw.d.bound, claw.q.bound, claw.d.delta, claw.d.w,
                       claw.d.period, 0.0, 0.0, 0.0, claw.d.n])
        dbuf, qbuf = np.zeros(claw.d.size), np.zeros(claw.q.size)
    pA, pB, pC, pD = (empty2 if pA is None else pA), (empty1 if pB is None else pB), \
        (empty2 if pC is None else pC), (empty1 if pD is None else pD)
    dA, dB, dC, dD = (empty2 if dA is None else dA), (empty1 if dB is None else dB), \
        (empty2 if dC is None else dC), (empty1 if dD is None else dD)
    qA, qB, qC, qD = (empty2 if qA is None else qA), (empty1 if qB is None else qB), \
        (empty2 if qC is None else qC), (empty1 if qD is None else qD)
    P, C, T = (np.zeros((n, lay.size - 2)) for lay in
               (c.POSITION_OUTPUT_LAYOUT, c.CURRENT_OUTPUT_LAYOUT, c.TRUE_STATE_LAYOUT))
    K = np.zeros(3)
    K[:filt.order] = filt.K[:, 0]
    x = np.array(plant.x, dtype=np.float64)
    k_end, code = _loop(n, ts, pf, np.array(plant._eta), np.array(plant._cog, dtype=np.float64), noise, x, K,
                        np.ascontiguousarray(pos.ref.Phi), pos.ref.x.copy(), POS[algo], pp, rho, pA, pB, pC,
                        pD, pbuf, CUR[calgo], cp, alpha, delta, dA, dB, dC, dD, qA, qB, qC, qD, dbuf, qbuf,
                        P, C, T)
    if code:
        raise PlantTrip(FAULTS[code], k_end * ts, {"theta_rad": x[0], "omega_rad_s": x[1], "i_a_A": x[2],
                                                   "i_b_A": x[3]})
    return columns(P, C, T)
