"""``stepper loops --harmonics``: the learning laws at the harmonics k / T* of the trial.

The paper's argument is in the frequency domain: a learning law works by its gain at the
harmonics of the period T* (the internal model), and the Padé law by how well its
approximant P[m, m](s T*) = n_p / d_p matches e^{-s T*} there. For each set in ``config/``
this gives, at f_k = k / T*, k = 1 .. 20, on one motor file:

- the gain of the position law's learning term from e_omega, ``|q / e_omega|`` [A s/rad],
  and of the current law's (q axis) from e_iq, ``|q_q / e_iq|`` [V/A], from the laws' linear
  models (:data:`~stepper_control.laws.registry.LINEAR`), infinite (the internal model)
  where the law has a pole on the unit circle there;
- the error of the Padé approximant, ``|P[m, m](j 2 pi k) - e^{-j 2 pi k}|``, m = 3, 7;
- the sensitivity ``|S| = |1 / (1 + L)|`` of the current loop broken at u_q
  (:mod:`~stepper_sim.studies.loops`), the share of a periodic voltage disturbance that
  the loop leaves in i_q, at the harmonics and over 0.1 to 200 Hz (0 where an internal
  model holds the harmonic).

The adaptive current law (15) reads its observer's error, not e_iq: it has no gain from
e_iq, and only its internal model (the harmonics it holds) is given.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from stepper_control.controllers import current_params, position_params
from stepper_control.laws.registry import linear_of
from stepper_control.learning import pade_polynomials
from stepper_interfaces import contract as c
from stepper_interfaces.contract import SAMPLE_TIME_S

from ..config import load_run
from .loops import evaluate_mimo, loop_systems

__all__ = ["HARMONICS", "SETS", "INFINITE", "law_gain", "pade_error", "analyse", "write_outputs"]

HARMONICS = np.arange(1, 21)
"""k of the harmonics k / T* given."""

SETS = (
    "pi_baseline",
    "adaptive_learning_n5",
    "adaptive_learning_n15",
    "repetitive_pade_m3",
    "repetitive_pade_m7",
    "repetitive_delay",
)
"""The sets whose laws are compared (each with its own current law)."""

INFINITE = 1e12
"""A gain above this is a pole on the unit circle: the law's internal model."""

POLE_DISTANCE = 1e-9
"""A point of the unit circle nearer than this to an eigenvalue of a law's realisation is
at its pole (an offset of 1e-9 rad a sample, 6e-7 Hz at 4 kHz): its gain is infinite."""

S_FREQS_HZ = np.geomspace(0.1, 200.0, 1500)
"""The grid of the sensitivity's curve [Hz]."""


def law_gain(lin, z: np.ndarray, inp: str) -> np.ndarray:
    """``|term / input|`` of a law's linear model ``lin`` at the points ``z`` of the unit
    circle, from its input ``inp``; ``inf`` at a pole (its internal model), NaN where it
    does not read ``inp``."""
    if inp not in lin.inputs:
        return np.full(len(z), math.nan)
    j = lin.inputs.index(inp)
    if lin.ss is None:
        gain = np.abs(lin.response(z)[:, 0, j])
    else:
        gain = np.abs(evaluate_mimo(lin.ss, z)[:, 0, j])
        lam = np.linalg.eigvals(lin.ss[0]) if len(lin.ss[0]) else np.zeros(0)
        if len(lam):  # at a pole: the eigenvalues' rounding leaves a large finite gain
            gain[np.abs(z[:, None] - lam[None, :]).min(axis=1) < POLE_DISTANCE] = math.inf
    return np.where(~np.isfinite(gain) | (gain > INFINITE), math.inf, gain)


def pade_error(m: int, k=HARMONICS) -> np.ndarray:
    """``|P[m, m](j 2 pi k) - e^{-j 2 pi k}|``, n_p / d_p against e^{-x}, at the harmonics
    (18)."""
    n, d, _ = pade_polynomials(m, 0.5)
    x = 2j * math.pi * np.asarray(k, float)
    return np.abs(np.polyval(n, x) / np.polyval(d, x) - np.exp(-x))


def analyse(motor, config_dir=Path("config"), ts: float = SAMPLE_TIME_S) -> dict:
    """The gains, the Padé errors and the current loops' sensitivity of :data:`SETS`."""
    report = {"motor": str(motor), "harmonics": HARMONICS.tolist(), "sets": {}}
    for name in SETS:
        params = load_run(config_dir / f"{name}.yaml", motor)
        pv, cv = params[c.POSITION_CONTROLLER], params[c.CURRENT_CONTROLLER]
        period = pv["period_s"]
        z = np.exp(2j * math.pi * HARMONICS / period * ts)
        pos, pos_s = position_params(pv, ts)
        cur, cur_s = current_params(cv, ts)
        lin_p = linear_of(pos.law, pos_s.law, f"{c.POSITION_CONTROLLER}: {pv['algorithm']}")
        lin_c = linear_of(cur.law, cur_s.law, f"{c.CURRENT_CONTROLLER}: {cv['algorithm']}")
        held = law_gain(lin_c, z, lin_c.inputs[0])  # any input: a pole shows in each
        loop = loop_systems(params, freqs_hz=S_FREQS_HZ, loops=("current",))["current"]
        s = np.abs(1.0 / (1.0 + loop.response(S_FREQS_HZ)))
        f_k = HARMONICS / period
        at_k = loop_systems(params, freqs_hz=f_k, loops=("current",))["current"]
        s_k = np.abs(1.0 / (1.0 + at_k.response(f_k)))
        report["sets"][name] = {
            "period_s": period,
            "position_law": pv["algorithm"],
            "current_law": cv["algorithm"],
            "position_gain_A_s_rad": _list(law_gain(lin_p, z, "e_omega")),
            "current_gain_V_A": _list(law_gain(lin_c, z, "e_iq")),
            "current_internal_model": [int(k) for k, g in zip(HARMONICS, held) if g == math.inf],
            "current_sensitivity": s.tolist(),
            "current_s_at_harmonics": [0.0 if not np.isfinite(x) else float(x) for x in s_k],
        }
    report["s_freqs_hz"] = S_FREQS_HZ.tolist()
    report["pade_error"] = {m: pade_error(m).tolist() for m in (3, 7)}
    return report


def _list(a) -> list:
    """JSON's values: ``"inf"`` for the internal model, None where not read."""
    return ["inf" if x == math.inf else (None if math.isnan(x) else float(x)) for x in a]


def _num(x) -> float:
    return math.inf if x == "inf" else (math.nan if x is None else x)


def format_report(report: dict) -> str:
    """The gains at the harmonics as markdown tables."""
    sets = report["sets"]
    lines = [
        f"# The learning laws at the harmonics k / T* on {report['motor']}",
        "",
        "Gain of the position law's learning term from e_omega [A s/rad] (inf: its internal "
        "model; PI: the integral's k_i / w):",
        "",
        "| k | " + " | ".join(sets) + " |",
        "|---|" + "---|" * len(sets),
    ]
    for i, k in enumerate(report["harmonics"]):
        row = [_g(sets[s]["position_gain_A_s_rad"][i]) for s in sets]
        lines.append(f"| {k} | " + " | ".join(row) + " |")
    lines += [
        "",
        "Gain of the current law's q-axis term from e_iq [V/A] (the adaptive law reads its "
        "observer's error: its internal model's harmonics are given):",
        "",
        "| k | " + " | ".join(sets) + " | Padé error m = 3 | m = 7 |",
        "|---|" + "---|" * (len(sets) + 2),
    ]
    for i, k in enumerate(report["harmonics"]):
        row = []
        for s in sets:
            e = sets[s]
            held = k in e["current_internal_model"]
            row.append("inf" if held else _g(e["current_gain_V_A"][i]))
        err = report["pade_error"]
        lines.append(
            f"| {k} | "
            + " | ".join(row)
            + f" | {_num(err[3][i] if 3 in err else err['3'][i]):.3g}"
            + f" | {_num(err[7][i] if 7 in err else err['7'][i]):.3g} |"
        )
    return "\n".join(lines)


def _g(x) -> str:
    return "-" if x is None else ("inf" if x == "inf" else f"{x:.3g}")


def write_outputs(report: dict, out: Path) -> list[Path]:
    """``harmonics.json``, ``harmonics.md`` and ``harmonics.png`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "harmonics.json").write_text(json.dumps(report, indent=2))
    (out / "harmonics.md").write_text(format_report(report) + "\n")
    return [out / "harmonics.json", out / "harmonics.md", _figure(report, out / "harmonics.png")]


def _figure(report: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = np.asarray(report["harmonics"])
    sets = report["sets"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    colours = dict(zip(sets, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    for ax, key, unit in (
        (axes[0, 0], "position_gain_A_s_rad", "|q / e_omega| [A s/rad]"),
        (axes[0, 1], "current_gain_V_A", "|q_q / e_iq| [V/A]"),
    ):
        finite = [
            _num(x)
            for e in sets.values()
            for x in e[key]
            if x is not None and x != "inf" and x > 0
        ]
        top, drawn = 10 ** math.ceil(math.log10(max(finite))) * 3, 0
        for name, e in sets.items():
            g = np.array([_num(x) for x in e[key]])
            if key == "current_gain_V_A":
                held = np.isin(k, e["current_internal_model"])
                g = np.where(held, math.inf, g)
            if np.all(np.isnan(g)):
                continue
            ok = np.isfinite(g)
            ax.semilogy(k[ok], g[ok], "o-", ms=3, color=colours[name], label=name)
            if (~ok & ~np.isnan(g)).any():  # the internal model, drawn at the top
                at, level = k[np.isinf(g)], top * 2.0**drawn
                ax.plot(at, np.full(len(at), level), "^", color=colours[name], ms=6)
                drawn += 1
        ax.set_ylim(top=top * 2.0 ** max(drawn, 1) * 1.2)
        ax.set_xlabel("harmonic k of 1 / T*")
        ax.set_ylabel(unit)
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_title("position law's learning term (triangles: internal model, infinite)")
    axes[0, 1].set_title("current law's q-axis term")
    axes[0, 0].legend(fontsize=7)
    ax = axes[1, 0]
    for m, err in report["pade_error"].items():
        ax.semilogy(k, err, "o-", ms=3, label=f"m = {m}")
    ax.set_title("error of the Padé approximant |P[m,m](j 2 pi k) - e^(-j 2 pi k)|")
    ax.set_xlabel("harmonic k of 1 / T*")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    f = np.asarray(report["s_freqs_hz"])
    for name, e in sets.items():
        ax.loglog(f, e["current_sensitivity"], color=colours[name], lw=1, label=name)
    period = next(iter(sets.values()))["period_s"]
    for kk in k:
        ax.axvline(kk / period, color="0.85", lw=0.5, zorder=0)
    ax.set_title("current loop's sensitivity |S| (colours as above; grey: k / T*)")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("|1 / (1 + L)|")
    ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"the learning laws at the harmonics, on {Path(report['motor']).name}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
