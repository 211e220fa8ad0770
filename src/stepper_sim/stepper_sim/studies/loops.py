"""``stepper loops``: a set's loops linearised in discrete time, with their margins.

The loops of the graph at Ts = 250 us, as python-control systems, each broken at its
input with every other loop closed (what a sine injected there on the rig measures):

- **current loop**, at u_q, the plant's input: the P action L0 k_iq / r_q of (11) and
  the law's term (:data:`~stepper_control.laws.registry.LINEAR`), the plant's
  computation delay (``computation_delay_samples``), the plant's electrical part
  (:func:`~stepper_sim.model.linear.plant_linear`, back-EMF through the mechanics);
- **speed loop**, at i_q*, with k_omega alone in the outer controller (the position
  feedback and the learning term open, so that the inner loop of the cascade is seen on
  its own): k_omega, K_m and J, the gravity stiffness m g l cos(theta) at the operating
  point, and the Kalman filter's own transfer function from the encoder angle to
  omega_hat (:func:`~stepper_control.kalman.speed_filter_ss`);
- **position loop**, at i_q*, with the whole of (10): k_theta, k_v and the law's
  learning term.

Margins come from each loop's frequency response on a grid of 4000 frequencies from
0.01 Hz to the Nyquist frequency (python-control's ``frequency_response``): the gain
crossover is the highest frequency where |L| falls through 1, the phase margin is
180 deg + arg L there, the gain margin 1 / |L| where arg L crosses -180 deg above it,
and Ms the peak of |1 / (1 + L)|. A grid, not ``stability_margins`` alone, because the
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

__all__ = ["LOOPS", "FREQS_HZ", "loop_systems", "margins", "analyse", "write_outputs"]

LOOPS = ("current", "speed", "position")
"""The loops analysed, each broken at its input."""

FREQS_HZ = np.geomspace(0.01, 0.5 / SAMPLE_TIME_S, 4000)
"""The frequency grid of the margins and the Bode figures [Hz], up to Nyquist."""


def _law(q_terms, dq_terms, ts):
    """A law's linear model (its terms of q and of dq, :data:`LINEAR`) as one system of one
    input (its error) and two outputs (q, dq): each denominator realised once, in
    controllable canonical form, for both outputs, so that a resonator that the estimate
    and its derivative share is one mode, not two (a copy of it would stay on the unit
    circle, cut off from the loop, and read as instability)."""
    import control as ct

    groups: dict[tuple, list] = {}
    D = np.zeros((2, 1))
    for row, terms in enumerate((q_terms, dq_terms)):
        for num, den in terms:
            den = tuple(float(x) / den[0] for x in den)
            num = np.asarray(num, float) / float(den[0] if den[0] else 1.0)
            if len(den) == 1:  # a gain
                D[row, 0] += num[-1] / den[0]
                continue
            groups.setdefault(den, [np.zeros(len(den) - 1), np.zeros(len(den) - 1)])
            b = np.zeros(len(den) - 1)
            b[len(b) - len(num) :] = num  # strictly proper: deg num < deg den
            groups[den][row] += b
    blocks_a, blocks_b, blocks_c = [], [], []
    for den, (bq, bdq) in groups.items():
        n = len(den) - 1
        A = np.zeros((n, n))
        A[0, :] = -np.asarray(den[1:])
        A[1:, :-1] = np.eye(n - 1)
        blocks_a.append(A)
        blocks_b.append(np.eye(n)[:, :1])
        blocks_c.append(np.vstack([bq, bdq]))
    if not blocks_a:
        return ct.ss([], [], [], D, ts)
    n = sum(len(a) for a in blocks_a)
    A, at = np.zeros((n, n)), 0
    for a in blocks_a:  # block diagonal
        A[at : at + len(a), at : at + len(a)] = a
        at += len(a)
    return ct.ss(A, np.vstack(blocks_b), np.hstack(blocks_c), D, ts)


def _blocks(params: dict, theta_rad: float, ts: float):
    """The discrete blocks of the graph at ``theta_rad``: plant, filter, current and
    position controllers (python-control systems with named signals)."""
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
    (q_i, _) = linear_of(cur.law, cur_s.law, f"{c.CURRENT_CONTROLLER}: {cv['algorithm']}")
    kp = cur.L0 * cur.k_iq / cur.r_q
    # u_q = kp (i_q* - i_q) + Q(z) (i_q - i_q*) + L0 dlearning, e_iq = i_q - i_q*   (11)
    Ci = ct.tf([kp], [1.0], ts) - ct.ss(_law(q_i, [], ts)[0, 0])
    Ci = ct.ss(Ci, inputs=["ei"], outputs=["uc"], name="current")
    pos, pos_s = position_params(pv, ts)
    (q_p, dq_p) = linear_of(pos.law, pos_s.law, f"{c.POSITION_CONTROLLER}: {pv['algorithm']}")
    return P, F, Ci, cur, pos, _law(q_p, dq_p, ts)


def loop_systems(params: dict, theta_rad: float | None = None, ts: float = SAMPLE_TIME_S):
    """{loop: (L(z), closed system)} of a set's validated ``params`` at the angle
    ``theta_rad`` (default: the reference's offset, its mean angle)."""
    import control as ct

    if theta_rad is None:
        theta_rad = params[c.POSITION_CONTROLLER]["reference_offset_rad"]
    P, F, Ci, cur, pos, law_p = _blocks(params, theta_rad, ts)
    out = {}
    for loop in LOOPS:
        full = loop != "speed"  # the speed loop: k_omega alone, the position feedback open
        k_th = pos.k_theta if full else 0.0
        k_v = pos.k_v if full else 0.0
        # e_omega = omega_hat - omega* = omega_hat + k_theta theta (reference at rest)
        e_w = ct.summing_junction(["wh", "thk"], "ew", name="e_omega")
        thk = ct.ss(ct.tf([k_th], [1.0], ts), inputs=["th"], outputs=["thk"], name="kth")
        # i_q* = -k_omega e_omega - k_v theta + q, q = Q(z) e_omega (10)
        law = ct.ss(law_p if full else 0 * law_p, inputs=["ew"], outputs=["q", "dq"], name="law")
        kw = ct.ss(ct.tf([-pos.k_omega], [1.0], ts), inputs=["ew"], outputs=["fw"], name="kw")
        kv = ct.ss(ct.tf([-k_v], [1.0], ts), inputs=["th"], outputs=["fv"], name="kv")
        iq_ref = ct.summing_junction(["fw", "fv", "q"], "iqc", name="i_q_ref")
        l0 = ct.ss(ct.tf([cur.L0], [1.0], ts), inputs=["dq"], outputs=["ud"], name="L0")
        parts = [P, F, Ci, e_w, thk, law, kw, kv, iq_ref, l0]
        if loop == "current":  # broken at u_q: the plant takes the injection "u"
            parts += [
                ct.summing_junction(["uc", "ud"], "uctl", name="u_q"),
                ct.summing_junction(["iqc", "-iq"], "ei", name="e_iq"),
            ]
            sys = _connect(parts, "u", "uctl")
        else:  # broken at i_q*: the current loop takes the injection "r"
            parts += [
                ct.summing_junction(["uc", "ud"], "u", name="u_q"),
                ct.summing_junction(["r", "-iq"], "ei", name="e_iq"),
            ]
            sys = _connect(parts, "r", "iqc")
        L = -ct.ss(sys)  # the loop gain: what comes back, with the sign of the feedback
        out[loop] = (L, ct.feedback(L, 1, sign=-1))
    return out


def _connect(parts, inp: str, out: str):
    """The blocks joined by their signal names, from ``inp`` to ``out`` (the filter's
    angle estimate is not used by the loops: python-control's note of it is not shown)."""
    import warnings

    import control as ct

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Unused output")
        return ct.interconnect(parts, inplist=[inp], outlist=[out])


def margins(L, freqs_hz=FREQS_HZ) -> dict:
    """Gain and phase margins, crossovers and Ms of the loop ``L`` on the grid
    ``freqs_hz`` (the module docstring); python-control's ``stability_margins`` beside
    them where finite."""
    import control as ct

    w = 2 * math.pi * np.asarray(freqs_hz)
    resp = L(np.exp(1j * w * L.dt))
    resp = np.asarray(resp).reshape(-1)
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
    report = {
        "config": str(config),
        "motor": str(motor),
        "ts_s": SAMPLE_TIME_S,
        "gravity_stiffness_Nm_rad": [gravity_stiffness(params[c.PLANT], th) for th in angles],
        "loops": {},
    }
    radius = float(np.abs(at[mid]["position"][1].poles()).max())
    report["closed_loop_stable"] = radius < 1.0  # every loop closed: the graph as it runs
    report["max_pole_radius"] = radius
    for loop in LOOPS:
        entry = margins(at[mid][loop][0])
        entry["phase_margin_over_swing_deg"] = [
            margins(at[th][loop][0]).get("phase_margin_deg") for th in angles
        ]
        report["loops"][loop] = entry
    return report


def write_outputs(report: dict, out: Path) -> list[Path]:
    """``loops.json``, ``loops.md`` and ``bode.png`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "loops.json").write_text(json.dumps(report, indent=2))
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
    lines += [
        "",
        f"Every loop closed, the linearised graph is {stable} (largest pole radius "
        f"{report['max_pole_radius']:.6f}).",
    ]
    return "\n".join(lines)


def _bode(report: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = load_run(report["config"], report["motor"])
    systems = loop_systems(params)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    w = 2 * math.pi * FREQS_HZ
    for loop, (L, _) in systems.items():
        resp = np.asarray(L(np.exp(1j * w * L.dt))).reshape(-1)
        axes[0].semilogx(FREQS_HZ, 20 * np.log10(np.abs(resp)), label=f"{loop} loop")
        phase = np.degrees(np.unwrap(np.angle(resp)))
        fc = report["loops"][loop].get("crossover_hz")
        if fc:  # the branch where arg L at the crossover lies in (-360, 0]: -180 + PM there
            at = np.interp(math.log(fc), np.log(FREQS_HZ), phase)
            phase -= 360.0 * math.ceil(at / 360.0)
            axes[0].axvline(fc, lw=0.6, ls=":", color="0.4")
            axes[1].axvline(fc, lw=0.6, ls=":", color="0.4")
        axes[1].semilogx(FREQS_HZ, phase)
    axes[0].axhline(0.0, color="k", lw=0.6)
    axes[1].axhline(-180.0, color="k", lw=0.6)
    axes[0].set_ylabel("|L| [dB]")
    axes[1].set_ylabel("arg L [deg]")
    axes[1].set_xlabel("frequency [Hz] (Nyquist 2 kHz)")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"loops of {Path(report['config']).stem}, each broken at its input")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
