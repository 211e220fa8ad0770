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

Only the topics an analysis needs are read, chunk by chunk, and arrays are
decoded straight from their CDR bytes with numpy
(:mod:`stepper_sim.bags.reader`); :class:`Figures` accumulates the figures
over the chunks, so a run of any length is analysed in flat memory.
"""

from __future__ import annotations

import collections
import json
import math

import numpy as np

from stepper_control.jit import bind, njit
from stepper_interfaces import contract as c

from ..bags.reader import bag_changes, bag_end_s, iter_columns, run_info
from ..errors import BagError

__all__ = [
    "rms",
    "default_window",
    "change_record",
    "periodic_part",
    "Figures",
    "analyze",
    "analyze_arrays",
    "HARMONICS",
    "PAPER_WINDOW_S",
]

HARMONICS = 20
"""Harmonics k/T* reported, k = 0..HARMONICS."""

PAPER_WINDOW_S = (32.0, 36.0)
"""The window of (21) in the paper: the ninth trial."""


def rms(t, x, t0, t1) -> float:
    """Discrete (21): sqrt(mean x^2) over the samples with t0 <= t < t1."""
    sel = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    if not sel.any():
        return math.nan
    return float(np.sqrt(np.mean(x[sel] ** 2)))


def default_window(end_s: float, period_s: float) -> tuple[tuple[float, float], str]:
    """The window of (21) for a run of [0, ``end_s``]: the paper's [32, 36] s when the run
    covers it, else its last full period, else the whole run; and a note saying which."""
    if end_s >= PAPER_WINDOW_S[1] - 1e-9:
        return PAPER_WINDOW_S, ""
    k = math.floor(end_s / period_s + 1e-9)
    if k >= 1:
        w = ((k - 1) * period_s, k * period_s)
        what = "its last full period"
    else:
        w = (0.0, end_s)
        what = "the whole run (shorter than a period)"
    return w, (
        f"the run covers [0, {end_s:g}] s, shorter than the paper's window [32, 36] s: "
        f"the window is {what}, [{w[0]:g}, {w[1]:g}] s"
    )


def _periodic_figures(rows, t_start: float, period_s: float) -> dict:
    """The figures of :func:`periodic_part` from ``rows`` (K, n): K whole periods, the first
    starting at ``t_start``."""
    k, n = rows.shape
    avg = rows.mean(axis=0)
    spec = np.abs(np.fft.rfft(avg)) / n
    amps = np.concatenate([spec[:1], 2 * spec[1 : HARMONICS + 1]])
    return {
        "periods": k,
        "window_s": [float(t_start), float(t_start) + k * period_s],
        "rms_total": float(np.sqrt(np.mean(rows**2))),
        "rms_periodic": float(np.sqrt(np.mean(avg**2))),
        "rms_rest": float(np.sqrt(np.mean((rows - avg) ** 2))),
        "rms_harmonics": float(np.sqrt(amps[0] ** 2 + np.sum(amps[1:] ** 2) / 2)),
        "harmonics": [float(a) for a in amps],
    }


def periodic_part(t, x, period_s: float, periods: int) -> dict:
    """Synchronous average of ``x`` over the last ``periods`` whole periods of ``t``.

    Returns the window used, K, the RMS of ``x`` there, of its periodic part
    (the average), of the rest, and of the periodic part's harmonics k <= 20 alone
    (``rms_harmonics``, the band a learning law can represent), and the amplitudes of
    the average's harmonics
    k / T*, k = 0..:data:`HARMONICS` (k = 0: the mean; else the amplitude of the
    sinusoid at k / T*, in the unit of ``x``); None for a run shorter than a period.
    """
    n = round(period_s / float(t[1] - t[0]))
    whole = int((len(t) - 1) // n)  # periods that end at or before the last sample
    k = min(periods, whole)
    if k < 1:
        return None  # shorter than one period: no periodic part
    i1 = whole * n
    return _periodic_figures(x[i1 - k * n : i1].reshape(k, n), t[i1 - k * n], period_s)


PERIODIC = {"e_theta_rad": "pos.e_theta_rad", "e_id_A": "cur.e_id_A", "e_iq_A": "cur.e_iq_A"}
"""The errors whose periodic part is reported, by name, and their columns (which
:func:`accumulate` copies, in this order)."""

WINDOWED = {
    "rms_e_theta_rad": "pos.e_theta_rad",
    "rms_e_theta_true_rad": None,  # true angle - reference
    "rms_e_id_A": "cur.e_id_A",
    "rms_e_iq_A": "cur.e_iq_A",
}
"""The RMS values (21) over the window, by name, and their columns."""

KERNEL_COLUMNS = (
    "pos.e_theta_rad",
    "true.theta_rad",
    "pos.theta_ref_rad",
    "cur.e_id_A",
    "cur.e_iq_A",
    "true.i_a_A",
    "true.i_b_A",
    "true.u_a_V",
    "true.u_b_V",
    "true.voltage_saturated",
    "true.supply_current_limited",
)
"""The columns :func:`accumulate` reads, in the order of its arguments after ``t``."""

SUMS = 4
"""The slots of the accumulator :func:`accumulate` fills: the four squared sums of
:data:`WINDOWED` over the window (slots 0..3, in its order), the samples in the window,
the four peaks (|e_theta|, the larger phase current's magnitude, the current vector's
squared magnitude, the larger phase voltage's magnitude) and the two limit flags."""
IN_WINDOW = SUMS
PEAKS = IN_WINDOW + 1
FLAGS = PEAKS + 4
ACCUMULATED = FLAGS + 2


@njit(cache=True, inline="always")
def _larger(peak, x):
    """The larger of ``peak`` and ``x``, NaN once either is (as numpy's max)."""
    return peak if peak != peak or x <= peak else x


@njit(cache=True, nogil=True)
def accumulate(
    acc, trial_sq, trial_n, errors, t0, t1, period_s, t, e_theta, theta, theta_ref, e_id,
    e_iq, i_a, i_b, u_a, u_b, v_sat, i_lim,
):  # fmt: skip
    """One pass over a chunk's samples: ``acc`` (:data:`ACCUMULATED` slots, see
    :data:`SUMS`) and each trial's squared sum of e_theta and its samples (``trial_sq``,
    ``trial_n``, indexed by trial from 0, long enough for the chunk) updated in place, and
    the three errors of :data:`PERIODIC` copied into ``errors`` (n, 3), for the periodic
    part.

    The window of (21) holds the samples with t0 - 1e-9 <= t < t1 - 1e-9; trial j those
    with j T* <= t + 1e-9 < (j + 1) T*. A trial's sum adds the chunk's samples in their
    order, then joins the sum of the chunks before; so do the window's sums. The columns
    are the chunk's views (strided rows of the tables), read once each, a sample at a time.
    """
    lo, hi = t0 - 1e-9, t1 - 1e-9
    s_th = s_true = s_id = s_iq = 0.0  # the window's squared sums in this chunk
    inside = 0.0
    p_th, p_phase, p_vec, p_volt = acc[PEAKS], acc[PEAKS + 1], acc[PEAKS + 2], acc[PEAKS + 3]
    f_volt, f_supply = acc[FLAGS], acc[FLAGS + 1]
    j_now, s_j, n_j = -1, 0.0, 0.0  # the trial being summed, its squared sum, its samples
    inner_lo, inner_hi = 0.0, -1.0  # where a sample is surely in trial j_now: no division
    for k in range(len(t)):
        tk, e, ed, eq = t[k], e_theta[k], e_id[k], e_iq[k]
        errors[k, 0], errors[k, 1], errors[k, 2] = e, ed, eq
        e2 = e * e
        if lo <= tk < hi:  # (21)'s window
            d = theta[k] - theta_ref[k]
            s_th += e2
            s_true += d * d
            s_id += ed * ed
            s_iq += eq * eq
            inside += 1.0
        if not inner_lo <= tk < inner_hi:  # near an edge of trial j_now, or past it
            j = int(math.floor((tk + 1e-9) / period_s))  # [j T*, (j + 1) T*)
            if j != j_now:
                if j_now >= 0:
                    trial_sq[j_now] += s_j
                    trial_n[j_now] += n_j
                j_now, s_j, n_j = j, 0.0, 0.0
                inner_lo, inner_hi = j * period_s + 1e-6, (j + 1) * period_s - 1e-6
        s_j += e2
        n_j += 1.0
        a, b = i_a[k], i_b[k]
        p_th = _larger(p_th, abs(e))
        p_phase = _larger(_larger(p_phase, abs(a)), abs(b))
        p_vec = _larger(p_vec, a * a + b * b)  # squared: the root of the largest at the end
        p_volt = _larger(_larger(p_volt, abs(u_a[k])), abs(u_b[k]))
        if v_sat[k] > 0.5:
            f_volt = 1.0
        if i_lim[k] > 0.5:
            f_supply = 1.0
    if j_now >= 0:
        trial_sq[j_now] += s_j
        trial_n[j_now] += n_j
    acc[0] += s_th
    acc[1] += s_true
    acc[2] += s_id
    acc[3] += s_iq
    acc[IN_WINDOW] += inside
    acc[PEAKS], acc[PEAKS + 1], acc[PEAKS + 2], acc[PEAKS + 3] = p_th, p_phase, p_vec, p_volt
    acc[FLAGS], acc[FLAGS + 1] = f_volt, f_supply


def _kernel_args(acc, trial_sq, trial_n, errors, window, period_s, t, cols) -> tuple:
    """The arguments of :func:`accumulate` for a chunk's columns, of one of two sets of
    types: the columns as they come when each is a strided view of its table (the engine's
    chunks and a bag's), else every one a contiguous float64 copy (a chunk of one row,
    whose views numpy calls contiguous, or a caller's own arrays)."""
    xs = [cols[name] for name in KERNEL_COLUMNS]
    strided = all(
        x.dtype == np.float64 and not x.flags.c_contiguous and x.flags.writeable
        and x.flags.aligned
        for x in xs
    )  # fmt: skip
    if not strided:
        xs = [np.require(x, np.float64, ("C", "W", "A")) for x in xs]
    t = np.require(t, np.float64, ("C", "W", "A"))
    w0, w1 = float(window[0]), float(window[1])
    return (acc, trial_sq, trial_n, errors, w0, w1, float(period_s), t, *xs)


_KERNELS: dict = {}
""":func:`accumulate` bound (:func:`~stepper_control.jit.bind`) for each of the two sets of
argument types of :func:`_kernel_args`, by whether its columns are strided."""


def _accumulate_fn(args):
    strided = not args[8].flags.c_contiguous
    fn = _KERNELS.get(strided)
    if fn is None:
        fn = _KERNELS[strided] = bind(accumulate, *args)
    return fn


def kernel_examples() -> list:
    """``(accumulate, arguments)`` for each of its two sets of argument types: what the
    install step compiles ahead of time."""
    table = np.zeros((2, len(KERNEL_COLUMNS)))
    out = []
    for cols in (
        {name: table[:, j] for j, name in enumerate(KERNEL_COLUMNS)},  # strided views
        {name: np.zeros(1) for name in KERNEL_COLUMNS},  # one row: contiguous
    ):
        zeros = np.zeros(ACCUMULATED), np.zeros(1), np.zeros(1), np.zeros((2, 3))
        args = _kernel_args(*zeros, (0.0, 1.0), 1.0, np.zeros(2), cols)
        out.append((accumulate, args))
    return out


class Figures:
    """The figures of a run, accumulated chunk by chunk of its columns in flat memory.

    Feed :meth:`add` the named columns (:func:`stepper_sim.graph.engine.columns`, or a
    bag's, :func:`stepper_sim.bags.reader.iter_columns`) of consecutive steps from step 0,
    then read :meth:`result`. Memory: the last ``periods`` + 1 periods of the three
    errors of :data:`PERIODIC`, whatever the run's length.

    Parameters
    ----------
    window : (float, float)
        [t0, t1) of the RMS (21) [s].
    period_s : float
        T* [s]: the trials and the periodic part.
    periods : int
        Whole periods averaged for the periodic part (the last ones).
    label : str
        Names the run in errors.
    sample_time_s : float
        Ts [s].
    """

    def __init__(self, window, period_s=4.0, periods=4, label="", sample_time_s=c.SAMPLE_TIME_S):
        self.window, self.period_s, self.periods, self.label = (
            tuple(window),
            period_s,
            periods,
            label,
        )
        self.n_per = round(period_s / sample_time_s)
        self.samples, self.end = 0, 0.0
        self.acc = np.zeros(ACCUMULATED)  # the window's sums, the peaks, the flags
        self.errors = np.empty((0, len(PERIODIC)))  # a chunk's errors of PERIODIC, by row
        self.trial_sq, self.trial_n = np.zeros(0), np.zeros(0)
        self.done = {name: collections.deque(maxlen=periods + 1) for name in PERIODIC}
        self.part = dict.fromkeys(PERIODIC)  # the period being filled, and how far
        self.have = dict.fromkeys(PERIODIC, 0)

    def add(self, cols):
        """The columns of the next steps."""
        t = cols["t"]
        m = len(t)
        if m == 0:
            return
        size = int(math.floor((float(t[-1]) + 1e-9) / self.period_s)) + 1  # trials so far
        if size > len(self.trial_sq):
            self.trial_sq = np.concatenate([self.trial_sq, np.zeros(size - len(self.trial_sq))])
            self.trial_n = np.concatenate([self.trial_n, np.zeros(size - len(self.trial_n))])
        if len(self.errors) < m:
            self.errors = np.empty((m, len(PERIODIC)))
        errors = self.errors[:m]
        args = _kernel_args(
            self.acc, self.trial_sq, self.trial_n, errors, self.window, self.period_s, t, cols
        )
        _accumulate_fn(args)(*args)
        for j, name in enumerate(PERIODIC):  # whole periods, by index from step 0
            x, i = errors[:, j], 0
            while i < m:  # each period copied once, into an array of its own
                if self.part[name] is None:  # the period that falls out of the average's
                    done = self.done[name]
                    spare = done.popleft() if len(done) == done.maxlen else np.empty(self.n_per)
                    self.part[name], self.have[name] = spare, 0
                part, have = self.part[name], self.have[name]
                take = min(m - i, self.n_per - have)
                part[have : have + take] = x[i : i + take]
                self.have[name], i = have + take, i + take
                if have + take == self.n_per:
                    self.done[name].append(part)
                    self.part[name] = None
        self.samples += m
        self.end = float(t[-1])

    def result(self) -> dict:
        """The figures of the columns added: the keys of :func:`analyze`."""
        end, (t0, t1) = self.end, self.window
        if self.samples == 0 or t1 > end + 1e-9 or t0 >= t1 or t0 < 0:
            raise BagError(
                f"{self.label}: run covers [0, {end:g}] s, too short for the window "
                f"[{t0:g}, {t1:g}] s"
            )
        n_trials = int(math.floor(end / self.period_s + 1e-9))
        trials = [
            {
                "trial": j + 1,
                "t0_s": j * self.period_s,
                "t1_s": (j + 1) * self.period_s,
                "rms_e_theta_rad": float(np.sqrt(self.trial_sq[j] / self.trial_n[j]))
                if self.trial_n[j]
                else math.nan,
            }
            for j in range(n_trials)
        ]
        whole = (self.samples - 1) // self.n_per  # periods that end at or before the last sample
        k = min(self.periods, whole)
        periodic = {}
        for name, done in self.done.items():
            if k < 1:
                break
            last = len(done) - (self.samples // self.n_per - whole)  # one past the last whole
            rows = np.stack(list(done)[last - k : last])
            periodic[name] = _periodic_figures(rows, (whole - k) * self.period_s, self.period_s)
        acc = self.acc
        w = int(acc[IN_WINDOW])
        sums = dict(zip(WINDOWED, acc[:SUMS].tolist()))
        out = {
            "bag": self.label,
            "simulated_s": end,
            "samples": self.samples,
            "window_s": [t0, t1],
        }
        out.update({name: float(np.sqrt(s / w)) if w else math.nan for name, s in sums.items()})
        out.update(
            {
                "max_abs_e_theta_rad": float(acc[PEAKS]),
                "peak_phase_current_A": float(acc[PEAKS + 1]),
                "peak_current_vector_A": math.sqrt(acc[PEAKS + 2]),
                "peak_phase_voltage_V": float(acc[PEAKS + 3]),
                "bus_voltage_limit_hit": bool(acc[FLAGS]),
                "supply_current_limit_hit": bool(acc[FLAGS + 1]),
                "period_s": self.period_s,
                "trials": trials,
                "periodic": periodic,
            }
        )
        return out


def analyze(path, window=None, period_s: float | None = None, periods: int = 4, sinks=()) -> dict:
    """Performance figures of a recorded run, streamed from its bag in flat memory.

    ``window`` None: :func:`default_window` of the bag's length (the note it gives is in
    ``"note"``); ``period_s`` None: the run's own T*. ``sinks``: more objects whose
    ``add(cols)`` is fed the same chunks (the plots' :class:`~.plots.Trace`). Raises
    :class:`BagError` for a bag it cannot use.
    """
    end = bag_end_s(path)
    info = run_info(path, checked=True)
    if period_s is None:
        period_s = info.get("params", {}).get(c.POSITION_CONTROLLER, {}).get("period_s", 4.0)
    note = ""
    if window is None:
        window, note = default_window(end, period_s)
    elif window[1] > end + 1e-9 or not 0 <= window[0] < window[1]:
        raise BagError(  # refused before the bag is read, with the bag's own length
            f"{path}: run covers [0, {end:g}] s, too short for the window [{window[0]:g}, "
            f"{window[1]:g}] s (a window lies inside it: 0 <= T0 < T1 <= {end:g})"
        )
    fig = Figures(window, period_s, periods, str(path))
    for cols in iter_columns(path):
        fig.add(cols)
        for s in sinks:
            s.add(cols)
    r = fig.result()
    r["controller_set"] = info.get("stepper.controller_set", "?")
    r["motor_file"] = info.get("stepper.motor_file", "")
    r["changes"] = [change_record(ch) for ch in bag_changes(path)]
    if "stepper.realtime" in info:
        r["realtime"] = json.loads(info["stepper.realtime"])
    if note:
        r["note"] = note
    return r


def change_record(change) -> dict:
    """A parameter change (:class:`~stepper_interfaces.live.Change`) as the figures list it:
    its simulated time [s], step, node and values."""
    return {
        "t_s": change.t_ns * 1e-9,
        "step": change.step,
        "node": change.node,
        "values": dict(change.values),
    }


def analyze_arrays(
    cols, window=PAPER_WINDOW_S, period_s: float = 4.0, label: str = "", periods: int = 4
) -> dict:
    """The figures of :func:`analyze` from in-memory columns, in one chunk."""
    fig = Figures(window, period_s, periods, label)
    fig.add(cols)
    return fig.result()
