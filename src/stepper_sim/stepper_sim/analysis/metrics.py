"""Offline analysis of a recorded run, from the bag alone.

The performance index of the paper is (21)::

    RMS_e_theta,[32,36] s = sqrt( 1/4 int_32^36 e_theta(t)^2 dt )

evaluated on the samples t_k in the window (rectangle rule, t_k in
[t0, t1)). Per-trial RMS uses the same formula over each period
[j T*, (j + 1) T*).

The periodic part of an error is its synchronous average over the last K
whole periods, ē(tau) = 1/K sum_j e(tau + j T*), tau in [0, T*): what a
learning law can remove, since the reference repeats with T*. The rest,
e - ē, is non-periodic (encoder-count steps of i_q*, sensor noise, what is
not yet learnt). Both RMS values and the amplitudes of the harmonics k/T*,
k = 0..20, of ē are reported for e_theta, e_id and e_iq.

Only the topics an analysis needs are read, and arrays
are decoded straight from their CDR bytes with numpy
(:mod:`stepper_sim.bags.reader`).
"""

from __future__ import annotations

import math

import numpy as np

from stepper_interfaces import contract as c

from ..bags.reader import load_columns, run_info
from ..errors import BagError

__all__ = ["rms", "periodic_part", "analyze", "analyze_arrays", "HARMONICS"]

HARMONICS = 20
"""Harmonics k/T* reported, k = 0..HARMONICS."""


def rms(t, x, t0, t1) -> float:
    """Discrete (21): sqrt(mean x^2) over the samples with t0 <= t < t1."""
    sel = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    if not sel.any():
        return math.nan
    return float(np.sqrt(np.mean(x[sel] ** 2)))


def periodic_part(t, x, period_s: float, periods: int) -> dict:
    """Synchronous average of ``x`` over the last ``periods`` whole periods of ``t``.

    Returns the window used, K, the RMS of ``x`` there, of its periodic part
    (the average), of the rest, and of the periodic part's harmonics k <= 20 alone
    (``rms_harmonics``, the band a learning law can represent), and the amplitudes of
    the average's harmonics
    k / T*, k = 0..:data:`HARMONICS` (k = 0: the mean; else the amplitude of the
    sinusoid at k / T*, in the unit of ``x``); None for a run shorter than a period.
    """
    ts = float(t[1] - t[0])
    n = round(period_s / ts)
    whole = int((len(t) - 1) // n)  # periods that end at or before the last sample
    k = min(periods, whole)
    if k < 1:
        return None  # shorter than one period: no periodic part
    i1 = whole * n
    rows = x[i1 - k * n : i1].reshape(k, n)
    avg = rows.mean(axis=0)
    spec = np.abs(np.fft.rfft(avg)) / n
    amps = np.concatenate([spec[:1], 2 * spec[1 : HARMONICS + 1]])
    return {
        "periods": k,
        "window_s": [float(t[i1 - k * n]), float(t[i1 - k * n]) + k * period_s],
        "rms_total": float(np.sqrt(np.mean(rows**2))),
        "rms_periodic": float(np.sqrt(np.mean(avg**2))),
        "rms_rest": float(np.sqrt(np.mean((rows - avg) ** 2))),
        "rms_harmonics": float(np.sqrt(amps[0] ** 2 + np.sum(amps[1:] ** 2) / 2)),
        "harmonics": [float(a) for a in amps],
    }


PERIODIC = {"e_theta_rad": "pos.e_theta_rad", "e_id_A": "cur.e_id_A", "e_iq_A": "cur.e_iq_A"}
"""The errors whose periodic part is reported, by name, and their columns."""


def analyze(path, window=(32.0, 36.0), period_s: float | None = None, periods: int = 4) -> dict:
    """Performance figures of a recorded run. Raises :class:`BagError` for a bag it cannot use."""
    info = run_info(path)
    if period_s is None:
        period_s = info.get("params", {}).get(c.POSITION_CONTROLLER, {}).get("period_s", 4.0)
    r = analyze_arrays(load_columns(path), window, period_s, label=str(path), periods=periods)
    r["controller_set"] = info.get("stepper.controller_set", "?")
    return r


def analyze_arrays(
    cols, window=(32.0, 36.0), period_s: float = 4.0, label: str = "", periods: int = 4
) -> dict:
    """The figures of :func:`analyze` from columns (a bag's or an in-memory run's); the
    periodic parts over the last ``periods`` whole periods."""
    t = cols["t"]
    end = float(t[-1])
    t0, t1 = window
    if t1 > end + 1e-9 or t0 >= t1 or t0 < 0:
        raise BagError(
            f"{label}: run covers [0, {end:g}] s, too short for the window [{t0:g}, {t1:g}] s"
        )
    e_theta = cols["pos.e_theta_rad"]
    e_theta_true = cols["true.theta_rad"] - cols["pos.theta_ref_rad"]
    n_trials = int(math.floor(end / period_s + 1e-9))
    trials = [
        {
            "trial": j + 1,
            "t0_s": j * period_s,
            "t1_s": (j + 1) * period_s,
            "rms_e_theta_rad": rms(t, e_theta, j * period_s, (j + 1) * period_s),
        }
        for j in range(n_trials)
    ]
    ia, ib = cols["true.i_a_A"], cols["true.i_b_A"]
    return {
        "bag": label,
        "simulated_s": end,
        "samples": int(len(t)),
        "window_s": [t0, t1],
        "rms_e_theta_rad": rms(t, e_theta, t0, t1),
        "rms_e_theta_true_rad": rms(t, e_theta_true, t0, t1),
        "rms_e_id_A": rms(t, cols["cur.e_id_A"], t0, t1),
        "rms_e_iq_A": rms(t, cols["cur.e_iq_A"], t0, t1),
        "max_abs_e_theta_rad": float(np.max(np.abs(e_theta))),
        "peak_phase_current_A": float(np.max(np.maximum(np.abs(ia), np.abs(ib)))),
        "peak_current_vector_A": float(np.max(np.hypot(ia, ib))),
        "peak_phase_voltage_V": float(
            np.max(np.maximum(np.abs(cols["true.u_a_V"]), np.abs(cols["true.u_b_V"])))
        ),
        "bus_voltage_limit_hit": bool(np.any(cols["true.voltage_saturated"] > 0.5)),
        "supply_current_limit_hit": bool(np.any(cols["true.supply_current_limited"] > 0.5)),
        "period_s": period_s,
        "trials": trials,
        "periodic": {
            name: p
            for name, p in (
                (n, periodic_part(t, cols[col], period_s, periods)) for n, col in PERIODIC.items()
            )
            if p is not None
        },
    }
