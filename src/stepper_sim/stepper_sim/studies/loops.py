"""``stepper loops``: a set's loops linearised in discrete time, with their margins.

The loops of the graph at Ts = 250 us, as python-control systems, each broken at its
input with every other loop closed (what a sine injected there on the rig measures):

- **current loop**, at u_q, the plant's input: the P action L0 k_iq / r_q of (11) and
  the law's term (:data:`~stepper_control.laws.registry.LINEAR`), the plant's
  computation delay (``computation_delay_samples``), the plant's electrical part
  (:func:`~stepper_sim.model.linear.plant_linear`, back-EMF through the mechanics);
- **speed loop**, at i_q*, the k_omega term of (10) alone as the return, -k_omega
  omega_hat (what an injection at i_q* measures of the inner loop of the cascade): k_omega,
  the current loop, K_m and J, the gravity stiffness m g l cos(theta) at the operating
  point, and the Kalman filter's own transfer function from the encoder angle to
  omega_hat (:func:`~stepper_control.kalman.speed_filter_ss`);
- **position loop**, at i_q*, with the whole of (10): k_theta, k_v and the law's
  learning term.

Margins come from each loop's frequency response on a grid of 4000 frequencies from
0.01 Hz to the Nyquist frequency (python-control's ``frequency_response``): the gain
crossover is the highest frequency where ``|L|`` falls through 1, the phase margin is
180 deg + arg L there, the gain margin ``1 / |L|`` where arg L crosses -180 deg above
it, and Ms the peak of ``|1 / (1 + L)|``. A grid, not ``stability_margins`` alone, because the
laws' internal models (the integral's pole at z = 1, the learning laws' poles at the
harmonics) sit on the unit circle, where that function gives NaN or a crossing near
zero frequency; the report names the method, and gives python-control's figures (of
every crossing it finds, the one nearest the grid's) beside it where they are finite. The closed
graph (every loop closed) is checked for stability by its poles (all inside the unit
circle).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from stepper_control.controllers import current_params, position_params
from stepper_control.kalman import speed_filter_params, speed_filter_ss
from stepper_control.laws.registry import linear_of
from stepper_interfaces import contract as c
from stepper_interfaces.contract import SAMPLE_TIME_S

from ..config import load_run
from ..model.linear import gravity_stiffness, plant_linear

__all__ = [
    "LOOPS",
    "FREQS_HZ",
    "Loop",
    "loop_systems",
    "stability",
    "predict",
    "margins",
    "analyse",
    "add_measured",
    "write_outputs",
]

LOOPS = ("current", "speed", "position")
"""The loops analysed, each broken at its input."""

FREQS_HZ = np.geomspace(0.01, 0.5 / SAMPLE_TIME_S, 4000)
"""The frequency grid of the margins and the Bode figures [Hz], up to Nyquist."""


_POSITION_SIGNALS = {"e_omega": "ew", "i_q_base": "eb"}
_CURRENT_SIGNALS = {"e_iq": "eiq", "i_q": "iq", "v_q": "vq"}
"""The graph's names of the signals a law's linear model reads (:data:`POSITION_INPUTS`,
:data:`CURRENT_INPUTS` of the registry)."""


_USED = ("q", "dq", "qq")
"""The laws' outputs the graph reads (a current law's derivative it does not)."""


class _Law:
    """A law's linear model in the graph: its python-control system where it has one, else
    its frequency response, with the graph's names of its inputs and outputs."""

    def __init__(self, lin, signals: dict, outputs: list, name: str, ts: float):
        import control as ct

        self.lin, self.name = lin, name
        self.inputs = [signals[x] for x in lin.inputs]
        self.outputs = outputs
        self.sys = None
        if lin.ss is not None:
            self.sys = ct.ss(*lin.ss, ts, inputs=self.inputs, outputs=outputs, name=name)

    def response(self, z) -> np.ndarray:
        """(len(z), 2, inputs) on the unit circle."""
        if self.sys is not None:
            return evaluate_mimo(self.sys, z)
        return self.lin.response(z)


def _blocks(params: dict, theta_rad: float, ts: float):
    """The discrete blocks of the graph at ``theta_rad``: plant, filter, the controllers'
    records and their laws' linear models (:class:`_Law`)."""
    import control as ct

    plant = params[c.PLANT]
    A, B, C, D = plant_linear(plant, theta_rad)
    P = ct.c2d(ct.ss(A, B, C, D), ts, "zoh")
    delay = int(plant["computation_delay_samples"])
    if delay:
        P = P * ct.tf([1.0], [1.0] + [0.0] * delay, ts)
    P = ct.ss(P, inputs=["u"], outputs=["iq", "th"], name="plant")
    F = ct.ss(*speed_filter_ss(speed_filter_params(params[c.SPEED_FILTER], ts)), ts)
    F = ct.ss(F, inputs=["th"], outputs=["thh", "wh"], name="filter")
    cv, pv = params[c.CURRENT_CONTROLLER], params[c.POSITION_CONTROLLER]
    cur, cur_s = current_params(cv, ts)
    lin = linear_of(cur.law, cur_s.law, f"{c.CURRENT_CONTROLLER}: {cv['algorithm']}")
    law_c = _Law(lin, _CURRENT_SIGNALS, ["qq", "dqq"], "current_law", ts)
    pos, pos_s = position_params(pv, ts)
    lin = linear_of(pos.law, pos_s.law, f"{c.POSITION_CONTROLLER}: {pv['algorithm']}")
    law_p = _Law(lin, _POSITION_SIGNALS, ["q", "dq"], "position_law", ts)
    return P, F, cur, pos, law_p, law_c


def _gain(k, inp, out, name, ts):
    import control as ct

    return ct.ss(ct.tf([k], [1.0], ts), inputs=[inp], outputs=[out], name=name)


def _graph(blocks, loop: str, ts: float):
    """The graph's blocks with ``loop`` broken at its input, as python-control systems, the
    laws given apart: ``(parts, injection, return, laws)``. Signals: e_omega (ew) =
    omega_hat + k_theta theta (the reference at rest), base = -k_omega e_omega - k_v theta,
    i_q* = base + q of (10); e_iq = i_q - i_q*, v_q = -(L0 k_iq / r_q) e_iq + L0 dq and
    u_q = v_q + q_q of (11)."""
    import control as ct

    P, F, cur, pos, law_p, law_c = blocks
    kp = cur.L0 * cur.k_iq / cur.r_q
    parts = [
        P,
        F,
        _gain(pos.k_theta, "th", "thk", "k_theta", ts),
        ct.summing_junction(["wh", "thk"], "ew", name="e_omega"),
        _gain(-pos.k_omega, "ew", "fw", "k_omega", ts),
        _gain(-pos.k_omega, "wh", "fws", "k_omega_speed", ts),  # the speed loop's return
        _gain(-pos.k_v, "th", "fv", "k_v", ts),
        ct.summing_junction(["fw", "fv"], "base", name="base"),
        ct.summing_junction(["iq", "-base"], "eb", name="i_q_base"),
        ct.summing_junction(["base", "q"], "iqc", name="i_q_ref"),
        _gain(-kp, "eiq", "vp", "k_iq", ts),
        _gain(cur.L0, "dq", "ud", "L0", ts),
        ct.summing_junction(["vp", "ud"], "vq", name="v_q"),
    ]
    laws = [law_c, law_p]
    if loop == "current":  # broken at u_q: the plant takes the injection "u"
        parts += [
            ct.summing_junction(["vq", "qq"], "uctl", name="u_q"),
            ct.summing_junction(["iq", "-iqc"], "eiq", name="e_iq"),
        ]
        return parts, "u", "uctl", laws
    parts += [  # broken at i_q*: the current loop takes the injection "r"
        ct.summing_junction(["vq", "qq"], "u", name="u_q"),
        ct.summing_junction(["iq", "-r"], "eiq", name="e_iq"),
    ]
    return parts, "r", "fws" if loop == "speed" else "iqc", laws


class Loop:
    """One loop broken at its input: its loop gain ``L`` (a python-control system, or its
    frequency response on :data:`FREQS_HZ` where a law has no realisation), the closed
    loop where ``L`` is a system, and how the closed graph's stability was decided."""

    def __init__(self, L, closed=None, period_gain=None):
        self.L, self.closed, self.period_gain = L, closed, period_gain

    def __getitem__(self, i):  # (L, closed), as a pair
        return (self.L, self.closed)[i]

    def response(self, freqs_hz=FREQS_HZ) -> np.ndarray:
        """L at ``freqs_hz`` (those of the grid, for a frequency response)."""
        import control as ct

        if isinstance(self.L, ct.FrequencyResponseData):
            return np.asarray(self.L.eval(2 * math.pi * np.asarray(freqs_hz))).reshape(-1)
        z = np.exp(2j * math.pi * np.asarray(freqs_hz) * self.L.dt)
        return evaluate(self.L, z)


def evaluate(sys, z) -> np.ndarray:
    """C (zI - A)^-1 B + D of a SISO state-space ``sys`` at the points ``z``
    (:func:`evaluate_mimo`)."""
    return evaluate_mimo(sys, z)[:, 0, 0]


def evaluate_mimo(sys, z) -> np.ndarray:
    """C (zI - A)^-1 B + D of a state-space ``sys`` (or its matrices ``(A, B, C, D)``) at
    the points ``z``, shape (len(z), outputs, inputs): through the eigenvectors of A where
    they are well conditioned (one decomposition for every point), else by a solve at each
    point in blocks; the same values as python-control's own evaluation (``sys(z)``), at a
    fraction of its cost on a grid of thousands. At a pole of A the value is not finite."""
    mats = (sys.A, sys.B, sys.C, sys.D) if hasattr(sys, "A") else sys
    A, B, C, D = (np.atleast_2d(np.asarray(x, float)) for x in mats)
    z = np.asarray(z, complex).reshape(-1)
    if not A.size:
        return np.broadcast_to(D.astype(complex), (len(z), *D.shape)).copy()
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e8:
        left, right = C @ V, np.linalg.solve(V, B)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = 1.0 / (z[:, None] - lam[None, :])
            return np.einsum("pn,kn,nm->kpm", left, r, right) + D
    out = np.empty((len(z), *D.shape), complex)
    eye = np.eye(len(A))
    for i in range(0, len(z), 256):
        zz = z[i : i + 256]
        x = np.linalg.solve(zz[:, None, None] * eye - A, np.broadcast_to(B, (len(zz), *B.shape)))
        out[i : i + 256] = C @ x + D
    return out


def loop_systems(
    params: dict,
    theta_rad: float | None = None,
    ts: float = SAMPLE_TIME_S,
    freqs_hz: np.ndarray = FREQS_HZ,
    loops=LOOPS,
):
    """{loop: :class:`Loop`} of ``loops`` of a set's validated ``params`` at the angle
    ``theta_rad`` (default: the reference's offset, its mean angle); a loop with an
    unrealised law is its response on ``freqs_hz``."""
    import control as ct

    if theta_rad is None:
        theta_rad = params[c.POSITION_CONTROLLER]["reference_offset_rad"]
    blocks = _blocks(params, theta_rad, ts)
    out = {}
    for loop in loops:
        parts, inp, ret, laws = _graph(blocks, loop, ts)
        realised, apart = _realised_or_apart(laws)
        if not apart:
            L = -ct.ss(_connect(parts + [x.sys for x in realised], [inp], [ret]))
            out[loop] = Loop(L, ct.feedback(L, 1, sign=-1))
            continue
        out[loop] = _lft_loop(parts + [x.sys for x in realised], inp, ret, apart, ts, freqs_hz)
    return out


def _lft_loop(parts, inp: str, ret: str, laws: list, ts: float, freqs_hz) -> Loop:
    """The loop gain on the grid where laws have a frequency response only: the rest of
    the graph G from (injection, the laws' outputs) to (return, the laws' inputs), closed
    through the laws' responses K: L = -(G11 + G12 (I - K G22)^-1 K G21). Its stability by
    the period gain of each law (:class:`~stepper_control.laws.registry.LinearLaw`)."""
    import control as ct

    used, outs, ins = _laws_signals(laws)
    G = _connect(parts, [inp] + outs, [ret] + ins)
    z = np.exp(2j * math.pi * freqs_hz * ts)
    g = evaluate_mimo(G, z)
    K, _ = _laws_response(laws, used, z)
    g11, g12, g21, g22 = g[:, :1, :1], g[:, :1, 1:], g[:, 1:, :1], g[:, 1:, 1:]
    eye = np.eye(len(outs))
    inner = np.linalg.solve(eye - K @ g22, K @ g21)
    T = (g11 + g12 @ inner).reshape(-1)
    return Loop(ct.frd(-T, 2 * math.pi * freqs_hz))


def _realised_or_apart(laws):
    return [x for x in laws if x.sys is not None], [x for x in laws if x.sys is None]


def _laws_signals(laws):
    """The outputs of ``laws`` the graph reads, as (law, its output's index), their names,
    and the names of the laws' inputs, law after law."""
    used = [(x, j) for x in laws for j, o in enumerate(x.outputs) if o in _USED]
    return used, [x.outputs[j] for x, j in used], [i for x in laws for i in x.inputs]


def _laws_response(laws, used, z):
    """K: the laws' responses at ``z`` from their inputs to their ``used`` outputs
    (:func:`_laws_signals`), block-diagonal, shape (len(z), outputs, inputs); and each law's
    columns in it, by name."""
    cols, at = {}, 0
    for x in laws:
        cols[x.name] = list(range(at, at + len(x.inputs)))
        at += len(x.inputs)
    K = np.zeros((len(z), len(used), at), complex)
    resp = {x.name: x.response(z) for x in laws}
    for r, (x, j) in enumerate(used):
        K[:, r, cols[x.name]] = resp[x.name][:, j]
    return K, cols


def stability(params: dict, theta_rad: float, ts: float = SAMPLE_TIME_S) -> dict:
    """Whether the graph with every loop closed is stable at ``theta_rad``, and how that
    was decided: by its poles where every law is realised; else by the poles of the graph
    with the unrealised laws (delay lines) open, and each such law's period gain
    (:class:`~stepper_control.laws.registry.LinearLaw`) on the grid, the other laws closed
    through their responses."""
    import control as ct

    blocks = _blocks(params, theta_rad, ts)
    parts, inp, ret, laws = _graph(blocks, "position", ts)
    parts = parts + [ct.summing_junction(["iqc", "d"], "r", name="closed")]
    realised, apart = _realised_or_apart(laws)
    parts += [x.sys for x in realised]
    used, outs, ins = _laws_signals(apart)
    G = _connect(parts, ["d"] + outs, [ret] + ins)
    radius = float(np.abs(G.poles()).max()) if G.nstates else 0.0
    if not apart:
        return {"method": "poles", "stable": radius < 1.0, "max_pole_radius": radius}
    z = np.exp(2j * math.pi * FREQS_HZ * ts)
    g22 = evaluate_mimo(G, z)[:, 1:, 1:]  # from the laws' outputs to their inputs, the rest closed
    rows = {x.name: [r for r, (y, _) in enumerate(used) if y is x] for x in apart}
    K, cols = _laws_response(apart, used, z)
    gains = {}
    for x in apart:  # m = g22 of this law's outputs to inputs, the other laws closed
        ri, ci = rows[x.name], cols[x.name]
        ro = [r for r in range(len(outs)) if r not in ri]
        co = [q for q in range(len(ins)) if q not in ci]
        m = g22[:, ci][:, :, ri]
        if ro:
            ko = K[:, ro][:, :, co]
            a, b = g22[:, ci][:, :, ro], g22[:, co][:, :, ri]
            goo = g22[:, co][:, :, ro]
            m = m + a @ np.linalg.solve(np.eye(len(ro)) - ko @ goo, ko @ b)
        gains[x.name] = float(np.max(x.lin.period_gain(z, m)))
    stable = radius < 1.0 and all(v < 1.0 for v in gains.values())
    return {
        "method": "poles of the graph with the delay lines open, and each delay line's "
        "period gain max |z^-n c(k+1) / c(k)| on the grid (below 1: the learning converges)",
        "stable": stable,
        "max_pole_radius": radius,
        "period_gain": gains,
    }


def _connect(parts, inp: list, out: list):
    """The blocks joined by their signal names, from ``inp`` to ``out`` (the filter's
    angle estimate is not used by the loops: python-control's note of it is not shown)."""
    import warnings

    import control as ct

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Unused output")
        return ct.interconnect(parts, inplist=inp, outlist=out)


def margins(L, freqs_hz=FREQS_HZ, theirs: bool = False) -> dict:
    """Gain and phase margins, crossovers and Ms of the loop ``L`` on the grid
    ``freqs_hz`` (the module docstring); with ``theirs``, python-control's
    ``stability_margins`` beside them where finite (for the report: the slow part)."""
    import control as ct

    loop = L if isinstance(L, Loop) else Loop(L)
    resp = loop.response(freqs_hz)
    L = loop.L
    mag, phase = np.abs(resp), np.unwrap(np.angle(resp))
    down = np.nonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))[0]
    out = {"method": "frequency grid (4000 points, 0.01 Hz to Nyquist)"}
    if len(down):
        i = down[-1]
        f_c = _cross(freqs_hz, np.log(mag), i, 0.0)
        ph = np.interp(math.log(f_c), np.log(freqs_hz[i : i + 2]), phase[i : i + 2])
        out["crossover_hz"] = f_c
        out["phase_margin_deg"] = float((math.degrees(ph) + 180.0 + 180.0) % 360.0 - 180.0)
        # arg L through -180 deg (mod 360) above the crossover: the gain margin
        turns = (phase + math.pi) / (2 * math.pi)
        k = np.nonzero(np.floor(turns[:-1]) != np.floor(turns[1:]))[0]
        k = k[k >= i]
        if len(k):
            f_p = float(freqs_hz[k[0]])
            out["phase_crossover_hz"] = f_p
            out["gain_margin_db"] = float(-20 * math.log10(mag[k[0]]))
    out["ms"] = float(np.max(np.abs(1.0 / (1.0 + resp))))
    if not theirs:
        return out
    import warnings

    with warnings.catch_warnings():  # its fallback to 'frd' is said by its NaNs and ours
        warnings.simplefilter("ignore")
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(L, returnall=True)
    # of every gain crossover python-control finds, the one nearest the grid's
    theirs = {"crossover_hz": None, "phase_margin_deg": None, "gain_margin_db": None}
    f_gc = np.asarray(wgc, float) / (2 * math.pi)
    if "crossover_hz" in out and len(f_gc) and np.isfinite(f_gc).any():
        j = int(np.nanargmin(np.abs(np.log(f_gc / out["crossover_hz"]))))
        theirs["crossover_hz"], theirs["phase_margin_deg"] = _finite(f_gc[j]), _finite(pm[j])
    f_pc = np.asarray(wpc, float) / (2 * math.pi)
    if "phase_crossover_hz" in out and len(f_pc) and np.isfinite(f_pc).any():
        j = int(np.nanargmin(np.abs(np.log(f_pc / out["phase_crossover_hz"]))))
        theirs["gain_margin_db"] = _finite(20 * math.log10(gm[j]) if gm[j] > 0 else math.nan)
    out["python_control"] = theirs
    return out


def _cross(f, y, i, level) -> float:
    """The frequency where ``y`` passes ``level`` between grid points i and i + 1 (log f)."""
    x0, x1 = math.log(f[i]), math.log(f[i + 1])
    return math.exp(x0 + (level - y[i]) * (x1 - x0) / (y[i + 1] - y[i]))


def _finite(x):
    return float(x) if x is not None and math.isfinite(x) else None


def analyse(config, motor) -> dict:
    """The report of a set on a motor file: for each loop its margins at the reference's
    mean angle, the phase margin over the reference's swing (the gravity stiffness
    m g l cos(theta) there), and whether its closed loop is stable."""
    params = load_run(config, motor)
    pos = params[c.POSITION_CONTROLLER]
    mid, amp = pos["reference_offset_rad"], pos["reference_amplitude_rad"]
    angles = (mid - amp, mid, mid + amp)
    at = {th: loop_systems(params, th) for th in angles}
    responses = {loop: at[mid][loop].response(FREQS_HZ) for loop in LOOPS}
    report = {
        "config": str(config),
        "motor": str(motor),
        "ts_s": SAMPLE_TIME_S,
        "gravity_stiffness_Nm_rad": [gravity_stiffness(params[c.PLANT], th) for th in angles],
        "loops": {},
        "_responses": responses,  # for the Bode figure, not written
    }
    st = stability(params, mid)  # every loop closed: the graph as it runs
    report["closed_loop_stable"] = st["stable"]
    report["max_pole_radius"] = st["max_pole_radius"]
    report["stability"] = st
    for loop in LOOPS:
        entry = margins(at[mid][loop], theirs=True)
        entry["phase_margin_over_swing_deg"] = [
            (entry if th == mid else margins(at[th][loop])).get("phase_margin_deg")
            for th in angles
        ]
        report["loops"][loop] = entry
    return report


def predict(params: dict) -> dict:
    """The speed loop's crossover and phase margin and the closed graph's stability of a
    set's validated ``params`` at the reference's mean angle: what predicts a trip
    (``stepper robustness --filter-map`` sets it against each cell's outcome)."""
    theta = params[c.POSITION_CONTROLLER]["reference_offset_rad"]
    m = margins(loop_systems(params, theta, loops=("speed",))["speed"])
    return {
        "speed_crossover_hz": m.get("crossover_hz"),
        "speed_phase_margin_deg": m.get("phase_margin_deg"),
        "stable": stability(params, theta)["stable"],
    }


def add_measured(report: dict, settings: dict, points: list) -> dict:
    """``report`` with the measured points (:func:`~stepper_sim.studies.fresp.measure`)
    beside the linearised loops: for each measured loop, each point's L measured and
    linearised, and the crossover and phase margin of both with their differences."""
    from .fresp import MEASURED, crossing

    params = load_run(report["config"], report["motor"])
    plant = params[c.PLANT]
    loops = {}
    for loop in settings["loops"]:
        rows = [r for r in points if r["point"] == MEASURED[loop]]
        f = np.array([r["f_hz"] for r in rows])
        lin = loop_systems(params, freqs_hz=f)[loop].response(f) if len(f) else []
        table, values = [], []
        for r, g in zip(rows, lin):
            m = r.get("loops", {}).get(loop)
            if m is None:
                status = "tripped" if r.get("trip") else "failed: " + r.get("error", "?")
                value = None
            else:
                status, value = m["status"], complex(*m["L"]) if m["L"] else None
            values.append(value)
            table.append(
                {
                    "f_hz": r["f_hz"],
                    "status": status,
                    "measured": None if value is None else [value.real, value.imag],
                    "linear": [float(g.real), float(g.imag)],
                    "share": None if m is None else m["share"],
                    "snr": None if m is None else m["snr"],
                }
            )
        fc, pm = crossing(f, values)
        grid = report["loops"][loop]
        entry = {"points": table, "crossover_hz": fc, "phase_margin_deg": pm}
        if fc is not None and grid.get("crossover_hz"):
            entry["crossover_rel_diff"] = fc / grid["crossover_hz"] - 1.0
            entry["phase_margin_diff_deg"] = pm - grid["phase_margin_deg"]
        loops[loop] = entry
    report["measured"] = {
        "method": "sine-stream estimate (stepper_sim.studies.fresp): one engine run a "
        "frequency, the first period dropped, the next two taken",
        "amplitudes": settings["amplitudes"],
        "loops": loops,
        "not_modelled": _not_modelled(plant),
    }
    return report


def _not_modelled(plant: dict) -> list[str]:
    """What the simulation has and the linear model leaves out, on this plant file."""
    out = [
        "the flux and cogging harmonics (torque ripple at 4 N_r theta)",
        "the encoder's and the ADC's quantisation and the Hall sensors' noise",
        "the d-axis loop and its coupling N_r omega L0",
    ]
    if plant["pwm_mode"] == "switched":
        out.append("the switched PWM (the model takes the averaged voltage)")
    if plant["dead_time_s"] > 0.0:
        out.append(f"the dead time {plant['dead_time_s'] * 1e6:g} us a switching edge")
    if plant["coulomb_friction_Nm"] > 0.0 or plant["stribeck_friction_Nm"] > 0.0:
        out.append("the Coulomb and Stribeck friction")
    return out


def write_outputs(report: dict, out: Path) -> list[Path]:
    """``loops.json``, ``loops.md`` and ``bode.png`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    kept = {k: v for k, v in report.items() if not k.startswith("_")}
    (out / "loops.json").write_text(json.dumps(kept, indent=2))
    (out / "loops.md").write_text(format_report(report) + "\n")
    return [out / "loops.json", out / "loops.md", _bode(report, out / "bode.png")]


def _fmt(x, spec=".3g") -> str:
    return "-" if x is None else format(x, spec)


def format_report(report: dict) -> str:
    """The report as text (a markdown table)."""
    lines = [
        f"# Loops of {Path(report['config']).stem} on {report['motor']}",
        "",
        "Linearised in discrete time at Ts = 250 us, each loop broken at its input with the "
        "others closed; margins on a frequency grid (see `stepper_sim.studies.loops`). Gravity "
        "stiffness m g l cos(theta) over the reference's swing: "
        + ", ".join(f"{k:.3g}" for k in report["gravity_stiffness_Nm_rad"])
        + " N m/rad.",
        "",
        "| loop | crossover [Hz] | phase margin [deg] | gain margin [dB] | Ms | "
        "phase margin over the swing [deg] |",
        "|---|---|---|---|---|---|",
    ]
    for loop, e in report["loops"].items():
        swing = ", ".join(_fmt(x, ".1f") for x in e["phase_margin_over_swing_deg"])
        lines.append(
            f"| {loop} | {_fmt(e.get('crossover_hz'))} | {_fmt(e.get('phase_margin_deg'), '.1f')}"
            f" | {_fmt(e.get('gain_margin_db'), '.1f')} | {e['ms']:.2f} | {swing} |"
        )
    stable = "stable" if report["closed_loop_stable"] else "UNSTABLE"
    st = report["stability"]
    how = f"largest pole radius {report['max_pole_radius']:.6f}"
    if "period_gain" in st:
        how += (
            " with the delay lines open; period gain of "
            + ", ".join(f"the {k.replace('_', ' ')} {v:.3f}" for k, v in st["period_gain"].items())
            + ", below 1 where the learning converges"
        )
    lines += ["", f"Every loop closed, the linearised graph is {stable} ({how})."]
    if "measured" in report:
        lines += ["", *_format_measured(report["measured"], report["loops"])]
    return "\n".join(lines)


def _format_measured(measured: dict, grid: dict) -> list[str]:
    """The measured loops against the linearised ones, as markdown."""
    amps = ", ".join(f"{k} {v:g}" for k, v in measured["amplitudes"].items())
    lines = [
        f"Measured by injection on the nonlinear simulation ({amps}; {measured['method']}):",
        "",
        "| loop | crossover [Hz] measured | linearised | difference | phase margin [deg] "
        "measured | linearised | difference |",
        "|---|---|---|---|---|---|---|",
    ]
    for loop, e in measured["loops"].items():
        g = grid[loop]
        rel = e.get("crossover_rel_diff")
        dpm = e.get("phase_margin_diff_deg")
        lines.append(
            f"| {loop} | {_fmt(e['crossover_hz'])} | {_fmt(g.get('crossover_hz'))} | "
            f"{'-' if rel is None else format(100 * rel, '+.1f') + ' %'} | "
            f"{_fmt(e['phase_margin_deg'], '.1f')} | {_fmt(g.get('phase_margin_deg'), '.1f')} | "
            f"{'-' if dpm is None else format(dpm, '+.1f')} |"
        )
    lines += [
        "",
        "The linear model leaves out: " + "; ".join(measured["not_modelled"]) + ".",
        "",
        "| loop | f [Hz] | |L| measured | |L| linearised | arg L measured [deg] | "
        "linearised | other harmonics | point |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for loop, e in measured["loops"].items():
        for r in e["points"]:
            lin = complex(*r["linear"])
            m = None if r["measured"] is None else complex(*r["measured"])
            share = "-" if r["share"] is None else f"{100 * r['share']:.1f} %"
            lines.append(
                f"| {loop} | {r['f_hz']:g} | {'-' if m is None else format(abs(m), '.3g')} | "
                f"{abs(lin):.3g} | "
                f"{'-' if m is None else format(math.degrees(np.angle(m)), '.1f')} | "
                f"{math.degrees(np.angle(lin)):.1f} | {share} | {r['status']} |"
            )
    return lines


def _overlay(axes, measured: dict, freqs, phase, colour):
    """The measured points on the Bode axes, each phase on the branch of the curve."""
    pts = [(r["f_hz"], complex(*r["measured"])) for r in measured["points"] if r["measured"]]
    if not pts:
        return
    f = np.array([x for x, _ in pts])
    v = np.array([y for _, y in pts])
    ph = np.degrees(np.angle(v))
    near = np.interp(np.log(f), np.log(freqs), phase)
    ph += 360.0 * np.round((near - ph) / 360.0)
    axes[0].semilogx(f, 20 * np.log10(np.abs(v)), "o", mfc="none", color=colour, ms=5)
    axes[1].semilogx(f, ph, "o", mfc="none", color=colour, ms=5)


def _bode(report: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    responses = report.get("_responses")
    if responses is None:
        params = load_run(report["config"], report["motor"])
        responses = {k: v.response(FREQS_HZ) for k, v in loop_systems(params).items()}
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for loop, resp in responses.items():
        (line,) = axes[0].semilogx(FREQS_HZ, 20 * np.log10(np.abs(resp)), label=f"{loop} loop")
        phase = np.degrees(np.unwrap(np.angle(resp)))
        fc = report["loops"][loop].get("crossover_hz")
        if fc:  # the branch where arg L at the crossover lies in (-360, 0]: -180 + PM there
            at = np.interp(math.log(fc), np.log(FREQS_HZ), phase)
            phase -= 360.0 * math.ceil(at / 360.0)
            axes[0].axvline(fc, lw=0.6, ls=":", color="0.4")
            axes[1].axvline(fc, lw=0.6, ls=":", color="0.4")
        axes[1].semilogx(FREQS_HZ, phase, color=line.get_color())
        measured = report.get("measured", {}).get("loops", {}).get(loop)
        if measured:
            _overlay(axes, measured, FREQS_HZ, phase, line.get_color())
    axes[0].axhline(0.0, color="k", lw=0.6)
    axes[1].axhline(-180.0, color="k", lw=0.6)
    axes[0].set_ylabel("|L| [dB]")
    axes[1].set_ylabel("arg L [deg]")
    axes[1].set_xlabel("frequency [Hz] (Nyquist 2 kHz)")
    axes[0].legend(fontsize=8)
    title = f"loops of {Path(report['config']).stem}, each broken at its input"
    if "measured" in report:
        title += " (circles: measured by injection)"
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
