"""Compiled (numba) step functions of the control blocks: the hot path of every mode.

The plain blocks (:mod:`.kalman`, :mod:`.controllers`, :mod:`.laws`) define
the equations readably and are the test oracle of this module
(``tests/test_kernel.py``: within 1e-6 of each signal's range; not
bit-identical because numpy's vectorised sin/cos and BLAS products sum in
another order than these loops). Each class here wraps one plain block, takes
every constant from it, and steps the same equations with compiled code. The
nodes and the engine build their blocks with :func:`speed_filter`,
:func:`position_controller` and :func:`current_controller`, so that every mode
runs the same machine code and writes the same bag, bit for bit.

Without numba (``available`` False) the factories return the plain blocks.
The functions are compiled once and cached beside this file
(``make venv`` does it at install).
"""
from __future__ import annotations

import math

import numpy as np

from stepper_interfaces.contract import POSITION_OUTPUT_LAYOUT

from .controllers import CurrentController, PositionController
from .kalman import SpeedFilter
from .learning import phi_ramp, sat

try:
    from numba import njit
    available = True
except ImportError:  # pragma: no cover
    available = False

    def njit(*a, **k):
        return (lambda f: f) if not (a and callable(a[0])) else a[0]

I_D_REF, I_Q_REF, DLEARNING = (POSITION_OUTPUT_LAYOUT.index[k] - 2 for k in
                                ("i_d_ref_A", "i_q_ref_A", "dlearning_A_s"))
"""Where the current loop's inputs sit among a position controller's output values."""

POSITION_ALGORITHMS = {"pi": 0, "adaptive_learning": 1, "repetitive_pade": 2, "repetitive_delay": 3}
CURRENT_ALGORITHMS = POSITION_ALGORITHMS

# ---- shared pieces of the laws ---------------------------------------------------


@njit(cache=True)
def _project(xi, z, nu, bound, out):
    """:func:`stepper_control.learning.project` into ``out``."""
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
    """Phi_M(t) and dPhi_M/dt of :class:`stepper_control.learning.FourierBasis`."""
    phi[0], dphi[0] = 1.0, 0.0
    r2 = math.sqrt(2.0)
    for j in range(1, (size - 1) // 2 + 1):
        s, co = math.sin(j * (w * t)), math.cos(j * (w * t))
        phi[2 * j - 1], phi[2 * j] = r2 * s, r2 * co
        dphi[2 * j - 1], dphi[2 * j] = r2 * (j * w) * co, -r2 * (j * w) * s


_sat = njit(cache=True)(sat)              # the blocks' own scalar functions, compiled as they are
_phi_ramp = njit(cache=True)(phi_ramp)


@njit(cache=True)
def _delayed(buf, j, w, bound, delta):
    """``_DelayLine.delayed(j)``: sat_B of the (moving-averaged) stored q at step j."""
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
def _ss_out(C, x, row):
    s = 0.0
    for i in range(len(x)):
        s += C[row, i] * x[i]
    return s


@njit(cache=True)
def _ss_advance(A, B, x, u, tmp):
    """x <- A x + B u of :class:`stepper_control.learning.PadeEstimator` (``tmp``: len(x) scratch)."""
    for i in range(len(x)):
        s = 0.0
        for j in range(len(x)):
            s += A[i, j] * x[j]
        tmp[i] = s + B[i] * u
    x[:] = tmp


# ---- the blocks --------------------------------------------------------------------


@njit(cache=True)
def kalman_step(kx, K, order, ts, th_m):
    """:meth:`SpeedFilter.step`; ``kx`` = (state[3], started flag). Returns (angle, speed)."""
    if kx[3] == 0.0:                       # first sample: at rest where the encoder says
        kx[0], kx[1], kx[2], kx[3] = th_m, 0.0, 0.0, 1.0
    elif order == 2:
        p0, p1 = kx[0] + ts * kx[1], kx[1]                    # predict
        inn = th_m - p0
        kx[0], kx[1] = p0 + K[0] * inn, p1 + K[1] * inn       # correct
    else:
        p0 = kx[0] + ts * kx[1] + 0.5 * ts * ts * kx[2]
        p1 = kx[1] + ts * kx[2]
        p2 = kx[2]
        inn = th_m - p0
        kx[0], kx[1], kx[2] = p0 + K[0] * inn, p1 + K[1] * inn, p2 + K[2] * inn
    return kx[0], kx[1]


@njit(cache=True)
def position_step(k, th_m, w_hat, ima, imb, g, rx, Phi, algo, pp, rho, pA, pB, pC, pD, pbuf, s, work, out):
    """:meth:`PositionController.step` at step k into ``out`` (POSITION_OUTPUT_LAYOUT values).

    ``g`` = (Ts, reference gain, reference offset, k_theta, k_omega, k_v, N_r);
    ``rx``, ``Phi``: reference filter (20) state and transition; ``algo``, ``pp``:
    the law and its constants; ``rho`` / ``pbuf`` / ``s``: its state; ``work``: scratch of
    at least len(rx) + max(4 N, len(pbuf)) values.
    """
    ts, ref_gain, ref_off, k_theta, k_omega, k_v, nr = g[0], g[1], g[2], g[3], g[4], g[5], g[6]
    t = k * ts
    th_ref, dth_ref = ref_off + ref_gain * rx[0], ref_gain * rx[1]
    nx = len(rx)
    rtmp = work[:nx]
    for i in range(len(rx)):               # reference (20), exact discretisation
        acc = 0.0
        for j in range(len(rx)):
            acc += Phi[i, j] * rx[j]
        rtmp[i] = acc
    rx[:] = rtmp
    e_theta = th_m - th_ref                                   # (3)
    omega_ref = -k_theta * e_theta + dth_ref                  # (2)
    e_omega = w_hat - omega_ref                               # (3)
    am = nr * th_m
    i_q = -math.sin(am) * ima + math.cos(am) * imb
    base = -k_omega * e_omega - k_v * e_theta
    if algo == 0:                          # PI: integral of e_omega
        learn, dlearn = s[0], -pp[0] * e_omega
        s[0] = learn + ts * dlearn
    elif algo == 1:                        # adaptive learning (14)
        N = len(rho)
        phi, dphi, xi, rdot = work[nx:nx + N], work[nx + N:nx + 2 * N], work[nx + 2 * N:nx + 3 * N], \
            work[nx + 3 * N:nx + 4 * N]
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
    elif algo == 2:                        # Padé (16), algebraic loop solved
        rs = pp[0]
        c0, c1 = _ss_out(pC, pbuf, 0), _ss_out(pC, pbuf, 1)
        d0, d1 = pD[0], pD[1]
        learn = (c0 + d0 * (e_omega + rs * (i_q - base))) / (1.0 + d0 * rs)
        f_q = e_omega + rs * (i_q - base - learn)             # (12)
        dlearn = c1 + d1 * f_q
        _ss_advance(pA, pB, pbuf, f_q, work[nx:nx + len(pbuf)])
    else:                                  # delay line (12)
        w, n_line = int(pp[5]), int(pp[6])
        learn = _delayed(pbuf, k - n_line, w, pp[1], pp[2])
        dlearn = (_delayed(pbuf, k - n_line + 1, w, pp[1], pp[2])
                  - _delayed(pbuf, k - n_line - 1, w, pp[1], pp[2])) / (2 * ts)
        f_q = e_omega + pp[3] * (i_q - base - learn)
        pbuf[k % len(pbuf)] = learn - pp[0] * _phi_ramp(t, pp[4]) * f_q
    i_q_ref = base + learn                                    # (10)
    out[0], out[1], out[2], out[3], out[4] = th_ref, dth_ref, th_m, e_theta, omega_ref
    out[5], out[6], out[7], out[8], out[9], out[10] = w_hat, e_omega, learn, dlearn, 0.0, i_q_ref


@njit(cache=True)
def current_step(k, th_m, w_hat, ima, imb, i_d_ref, i_q_ref, dlearn, g, algo, cp, alpha, delta,
                 dA, dB, dC, dD, qA, qB, qC, qD, dbuf, qbuf, s, work, out):
    """:meth:`CurrentController.step` at step k into ``out`` (CURRENT_OUTPUT_LAYOUT values).

    ``g`` = (Ts, N_r, L0, k_id / r_d, k_iq / r_q); ``algo``, ``cp``: the law and
    its constants; ``alpha``, ``delta``, the Padé matrices, ``dbuf``, ``qbuf``
    and ``s`` (PI integrals, observer currents): its state; ``work``: scratch of
    at least max(4 (M_d + M_q), len(dbuf), len(qbuf)) values.
    """
    ts, nr, L0, gd, gq = g[0], g[1], g[2], g[3], g[4]
    t = k * ts
    am = nr * th_m
    cm, sm = math.cos(am), math.sin(am)
    i_d = cm * ima + sm * imb                                 # Park transform
    i_q = -sm * ima + cm * imb
    e_id, e_iq = i_d - i_d_ref, i_q - i_q_ref
    nw = nr * w_hat
    v_d = L0 * (-nw * i_q - gd * e_id)                        # (11) without learning terms
    v_q = L0 * (nw * i_d - gq * e_iq + dlearn)
    if algo == 0:                          # PI current loops
        qd, qq = s[0], s[1]
        s[0] = qd - ts * cp[0] * e_id
        s[1] = qq - ts * cp[1] * e_iq
    elif algo == 1:                        # adaptive learning (15) with the current observer
        Md, Mq = len(alpha), len(delta)
        phd, dphd, xa, da = work[:Md], work[Md:2 * Md], work[2 * Md:3 * Md], work[3 * Md:4 * Md]
        o = 4 * Md
        phq, dphq, xd, dd = work[o:o + Mq], work[o + Mq:o + 2 * Mq], work[o + 2 * Mq:o + 3 * Mq], \
            work[o + 3 * Mq:o + 4 * Mq]
        _basis(t, cp[10], Md, phd, dphd)
        _basis(t, cp[10], Mq, phq, dphq)
        qd = 0.0
        for i in range(Md):
            qd += alpha[i] * phd[i]
        qq = 0.0
        for i in range(Mq):
            qq += delta[i] * phq[i]
        e_ed, e_eq = i_d - s[2], i_q - s[3]
        u_d, u_q = v_d + qd, v_q + qq
        did = nw * i_q + u_d / L0 - qd / L0 + cp[8] * e_ed
        diq = -nw * i_d + u_q / L0 - qq / L0 + cp[9] * e_eq
        for i in range(Md):
            xa[i] = -cp[0] * phd[i] / L0 * e_ed
        for i in range(Mq):
            xd[i] = -cp[1] * phq[i] / L0 * e_eq
        _project(xa, alpha, cp[4], cp[2], da)
        _project(xd, delta, cp[5], cp[3], dd)
        s[2] += ts * did
        s[3] += ts * diq
        for i in range(Md):
            alpha[i] = alpha[i] + ts * da[i]
        for i in range(Mq):
            delta[i] = delta[i] + ts * dd[i]
    elif algo == 2:                        # Padé (17)
        qd = _ss_out(dC, dbuf, 0) + dD[0] * e_id
        qq = _ss_out(qC, qbuf, 0) + qD[0] * e_iq
        _ss_advance(dA, dB, dbuf, e_id, work[:len(dbuf)])
        _ss_advance(qA, qB, qbuf, e_iq, work[:len(qbuf)])
    else:                                  # delay lines (13)
        w, nl = int(cp[5]), int(cp[10])
        qd = _delayed(dbuf, k - nl, w, cp[2], cp[4]) - cp[0] * _phi_ramp(t, cp[6]) * e_id
        dbuf[k % len(dbuf)] = qd
        qq = _delayed(qbuf, k - nl, w, cp[3], cp[4]) - cp[1] * _phi_ramp(t, cp[6]) * e_iq
        qbuf[k % len(qbuf)] = qq
    u_d, u_q = v_d + qd, v_q + qq                             # (11)
    u_a = cm * u_d - sm * u_q                                 # inverse Park transform
    u_b = sm * u_d + cm * u_q
    out[0], out[1], out[2], out[3], out[4] = u_a, u_b, u_d, u_q, i_d
    out[5], out[6], out[7], out[8], out[9] = i_q, e_id, e_iq, qd, qq


# ---- wrappers with the plain blocks' interface --------------------------------------

_EMPTY2, _EMPTY1 = np.zeros((1, 1)), np.zeros(1)


def _copies(args):
    """Arguments with every array copied: a call that leaves the block's state as it is."""
    return tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args)


def _ss(est):
    """(A, B, C, D, x) of a PadeEstimator as contiguous arrays (x a fresh zero state)."""
    return (np.ascontiguousarray(est.A), np.ascontiguousarray(est.B), np.ascontiguousarray(est.C),
            np.ascontiguousarray(est.D), np.zeros(len(est.x)))


class CompiledSpeedFilter:
    """:class:`SpeedFilter` stepped by :func:`kalman_step` (same ``step``)."""

    def __init__(self, plain: SpeedFilter):
        self.plain = plain
        self.order, self.ts = plain.order, plain.ts
        self.K = np.zeros(3)
        self.K[:plain.order] = plain.K[:, 0]
        self.kx = np.zeros(4)
        kalman_step(self.kx.copy(), self.K, self.order, self.ts, 0.0)   # load the code now, not at step 0

    def step(self, theta_meas: float) -> tuple[float, float]:
        return kalman_step(self.kx, self.K, self.order, self.ts, theta_meas)


class CompiledPositionController:
    """:class:`PositionController` stepped by :func:`position_step` (same ``step``)."""

    def __init__(self, plain: PositionController):
        self.plain = plain
        law, algo = plain.law, plain.p["algorithm"]
        self.k = 0
        self.g = np.array([plain.ts, plain.ref.gain, plain.ref.offset, plain.k_theta, plain.k_omega,
                           plain.k_v, plain.nr], dtype=np.float64)
        self.rx, self.Phi = np.array(plain.ref.x, dtype=np.float64), np.ascontiguousarray(plain.ref.Phi)
        self.algo = POSITION_ALGORITHMS[algo]
        self.rho, self.buf, self.s = np.zeros(0), np.zeros(1), np.zeros(1)
        self.A = self.C = _EMPTY2
        self.B = self.D = _EMPTY1
        if algo == "pi":
            self.pp = np.array([law.ki])
        elif algo == "adaptive_learning":
            self.pp = np.array([law.mu, law.basis.w, law.B, law.nu])
            self.rho = np.zeros(len(law.rho))
        elif algo == "repetitive_pade":
            self.pp = np.array([law.rs])
            self.A, self.B, self.C, self.D, self.buf = _ss(law.est)
        else:
            ln = law.line
            self.pp = np.array([law.mu, ln.bound, ln.delta, law.rs, ln.period, ln.w, ln.n], dtype=np.float64)
            self.buf = np.zeros(ln.size)
        self.work = np.empty(len(self.rx) + max(4 * len(self.rho), len(self.buf)))
        self.out = np.empty(11)
        position_step(0, 0.0, 0.0, 0.0, 0.0, *_copies(self.args()), self.out)  # load the code now

    def step(self, theta_meas, omega_hat, i_a, i_b):
        position_step(self.k, theta_meas, omega_hat, i_a, i_b, *self.args(), self.out)
        self.k += 1
        return tuple(self.out.tolist())

    def args(self):
        """The state and constants :func:`position_step` takes after the inputs."""
        return (self.g, self.rx, self.Phi, self.algo, self.pp, self.rho, self.A, self.B, self.C, self.D,
                self.buf, self.s, self.work)


class CompiledCurrentController:
    """:class:`CurrentController` stepped by :func:`current_step` (same ``step``)."""

    def __init__(self, plain: CurrentController):
        self.plain = plain
        law, algo = plain.law, plain.p["algorithm"]
        self.k = 0
        self.g = np.array([plain.ts, plain.nr, plain.L0, plain.gd, plain.gq], dtype=np.float64)
        self.algo = CURRENT_ALGORITHMS[algo]
        self.alpha = self.delta = np.zeros(0)
        self.dbuf, self.qbuf, self.s = np.zeros(1), np.zeros(1), np.zeros(4)
        self.dA = self.dC = self.qA = self.qC = _EMPTY2
        self.dB = self.dD = self.qB = self.qD = _EMPTY1
        if algo == "pi":
            self.cp = np.array([law.ki_d, law.ki_q])
        elif algo == "adaptive_learning":
            q = law.p
            self.cp = np.array([q["mu_alpha"], q["mu_delta"], q["bound_qd"], q["bound_qq"], q["nu_alpha"],
                                q["nu_delta"], 0.0, 0.0, q["k_ed"], q["k_eq"], law.bd.w])
            self.alpha, self.delta = np.zeros(len(law.alpha)), np.zeros(len(law.delta))
        elif algo == "repetitive_pade":
            self.cp = np.zeros(1)
            self.dA, self.dB, self.dC, self.dD, self.dbuf = _ss(law.ed)
            self.qA, self.qB, self.qC, self.qD, self.qbuf = _ss(law.eq)
        else:
            d = law.d
            self.cp = np.array([law.mu_a, law.mu_d, d.bound, law.q.bound, d.delta, d.w, d.period,
                                0.0, 0.0, 0.0, d.n], dtype=np.float64)
            self.dbuf, self.qbuf = np.zeros(d.size), np.zeros(law.q.size)
        self.work = np.empty(max(4 * (len(self.alpha) + len(self.delta)), len(self.dbuf), len(self.qbuf)))
        self.out = np.empty(10)
        current_step(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *_copies(self.args()), self.out)  # load the code now

    def step(self, theta_meas, omega_hat, i_a, i_b, i_d_ref, i_q_ref, dlearning):
        current_step(self.k, theta_meas, omega_hat, i_a, i_b, i_d_ref, i_q_ref, dlearning, *self.args(),
                     self.out)
        self.k += 1
        return tuple(self.out.tolist())

    def args(self):
        """The state and constants :func:`current_step` takes after the inputs."""
        return (self.g, self.algo, self.cp, self.alpha, self.delta, self.dA, self.dB, self.dC, self.dD,
                self.qA, self.qB, self.qC, self.qD, self.dbuf, self.qbuf, self.s, self.work)


# ---- factories: what the nodes and the engine build ----------------------------------

def speed_filter(config=None):
    plain = SpeedFilter(config)
    return CompiledSpeedFilter(plain) if available else plain


def position_controller(config=None, validated=False):
    plain = PositionController(config, validated=validated)
    return CompiledPositionController(plain) if available else plain


def current_controller(config=None, validated=False):
    plain = CurrentController(config, validated=validated)
    return CompiledCurrentController(plain) if available else plain
