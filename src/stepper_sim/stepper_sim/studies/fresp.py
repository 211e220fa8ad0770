"""``stepper loops --measure``: the loops measured on the nonlinear simulation by injection.

A sine-stream frequency-response estimate, as a servo drive's Bode tool or Simulink's
``frestimate`` makes one: for each frequency f, one engine run with the controllers'
excitation on (:data:`~stepper_control.controllers.EXCITATION_POINTS`): a sine d = A
sin(2 pi f t) added to u_q in the current controller (the current loop), or to i_q* in
the position controller (the speed and the position loops, from the same run). With the
sent signal u = r + d, where r is what the controller returned, the loop gain at f is

    L = -R / U,

R and U the phasors at f of r = u - d and u (u_q, or i_q*); for the speed loop R is the
k_omega term alone, -k_omega omega_hat (the loop the linear analysis calls the speed
loop, :mod:`~stepper_sim.studies.loops`).

The runs follow the set's own reference. The estimate drops the first period T* (the
settling) and takes the next two, 2 T*: f is snapped to an odd multiple of 1 / (2 T*),
so that the window holds whole periods of f and of its odd harmonics, and the
reference's own harmonics k / T* fall between them (orthogonal over the window). Each
point says how linear it is: the share of the returned signal in the odd harmonics 3f,
5f, 7f (below Nyquist) against its part at f, and its part at f against the noise at the
neighbouring odd multiples f +/- 1/T*, f +/- 2/T*. A point where the drive trips, whose
response is mostly in other harmonics (share above 1), or below three times the noise is
reported as such, never as a number.
"""

from __future__ import annotations

import math

import numpy as np

from stepper_interfaces import contract as c
from stepper_interfaces.contract import SAMPLE_TIME_S

__all__ = [
    "MEASURED",
    "INJECTION",
    "default_freqs",
    "snap",
    "check_amplitude",
    "SineStream",
    "measure_point",
    "estimate",
    "measure",
    "crossing",
]

MEASURED = {"current": "u_q", "speed": "i_q_ref", "position": "i_q_ref"}
"""The excitation point each loop is measured from."""

INJECTION = {
    "u_q": (c.CURRENT_CONTROLLER, "cur.u_q_V", 2.0, "V"),
    "i_q_ref": (c.POSITION_CONTROLLER, "pos.i_q_ref_A", 1.0, "A"),
}
"""Per excitation point: its controller, the bag column of the sent signal, the default
amplitude and its unit."""

HARMONICS = (3, 5, 7)
"""The odd harmonics of f whose share says how linear a point is."""

MOSTLY_OTHER = 1.0
"""A share of the other harmonics above this: the response is mostly not at f."""

NOISE_RATIO = 3.0
"""A part at f below this many times the neighbouring noise: not measured."""


def default_freqs(n: int = 30) -> np.ndarray:
    """``n`` frequencies log-spaced over 1 Hz .. 1 kHz [Hz] (before :func:`snap`)."""
    return np.geomspace(1.0, 1000.0, n)


def snap(freqs_hz, period_s: float) -> list[float]:
    """Each frequency moved to the nearest odd multiple of 1 / (2 T*), at least 1/(2 T*),
    duplicates dropped, in order."""
    base = 1.0 / (2.0 * period_s)
    out = []
    for f in freqs_hz:
        j = max(0, round((f / base - 1.0) / 2.0))
        g = (2 * j + 1) * base
        if g not in out:
            out.append(g)
    return sorted(out)


def check_amplitude(point: str, amplitude: float, plant: dict) -> str | None:
    """Why ``amplitude`` cannot be injected at ``point`` on ``plant``, or None: not
    positive, or above what the drive takes (the bus voltage for u_q, the trip current
    for i_q*)."""
    unit = INJECTION[point][3]
    if not amplitude > 0.0:
        return f"the amplitude at {point} must be positive (got {amplitude:g} {unit})"
    limit, what = (
        (plant["bus_voltage_V"], "the bus voltage")
        if point == "u_q"
        else (plant["trip_current_A"], "the drive's trip current")
    )
    if amplitude >= limit:
        return (
            f"the amplitude at {point}, {amplitude:g} {unit}, is not below {what} "
            f"({limit:g} {unit})"
        )
    return None


class SineStream:
    """A sink of the engine's columns (``add(cols)``): the phasors over the window ``[t0,
    t1)`` of the columns ``names`` and of the excitation d = A sin(w t), at f, its odd
    :data:`HARMONICS` below Nyquist and the neighbouring odd multiples f +/- 1/T*, f +/-
    2/T* (the noise)."""

    def __init__(self, f_hz: float, amplitude: float, window, names, period_s: float):
        self.w = 2.0 * math.pi * f_hz
        self.amplitude, self.window, self.names = amplitude, tuple(window), tuple(names)
        nyquist = 0.5 / SAMPLE_TIME_S
        self.harmonics = [h for h in HARMONICS if h * f_hz < nyquist]
        self.noise = [f_hz + d / period_s for d in (-2, -1, 1, 2) if 0 < f_hz + d / period_s]
        self.freqs = [f_hz] + [h * f_hz for h in self.harmonics] + self.noise
        self.sums = {n: np.zeros(len(self.freqs), complex) for n in self.names + ("d",)}
        self.count = 0

    def add(self, cols):
        t = cols["t"]
        sel = (t >= self.window[0] - 1e-9) & (t < self.window[1] - 1e-9)
        if not sel.any():
            return
        t = t[sel]
        basis = np.exp(-2j * math.pi * np.outer(self.freqs, t))
        d = self.amplitude * np.sin(self.w * t)  # what the controller added, as it did
        for n in self.names:
            self.sums[n] += basis @ cols[n][sel]
        self.sums["d"] += basis @ d
        self.count += len(t)

    def phasors(self) -> dict:
        """{column: complex phasors (2 / N) sum x e^{-j w t} at :attr:`freqs`}."""
        return {n: 2.0 * s / max(self.count, 1) for n, s in self.sums.items()}


def _job_params(config, motor, point: str, f_hz: float, amplitude: float, overrides=None):
    from ..config import load_run, with_overrides

    node = INJECTION[point][0]
    over = dict(overrides or {})
    over.update(
        {
            f"{node}.excitation": point,
            f"{node}.excitation_amplitude": amplitude,
            f"{node}.excitation_frequency_hz": f_hz,
        }
    )
    return with_overrides(load_run(config, motor), over)


def measure_point(job) -> dict:
    """One frequency at one excitation point: its engine run and the loops' estimates,
    ``{"f_hz", "point", "loops": {loop: {"L": [re, im] | None, "share", "snr", "status"}}}``
    or ``{"f_hz", "point", "error", "trip"}``; runs in a Dask worker."""
    from ..errors import RunError
    from ..graph.engine import run_engine, warm

    config, motor, point, f_hz, amplitude, overrides = job
    params = _job_params(config, motor, point, f_hz, amplitude, overrides)
    period = params[c.POSITION_CONTROLLER]["period_s"]
    sent = INJECTION[point][1]
    names = (sent, "pos.omega_hat_rad_s") if point == "i_q_ref" else (sent,)
    sink = SineStream(f_hz, amplitude, (period, 3 * period), names, period)
    head = {"f_hz": f_hz, "point": point}
    warm(params)
    try:
        run_engine(params, 3 * period, sinks=(sink,))
    except RunError as exc:
        text = " ".join(str(exc).split())
        return {**head, "error": text, "trip": "trip" in text}
    ph = sink.phasors()
    u = ph[sent]
    returned = {"current" if point == "u_q" else "position": u - ph["d"]}
    if point == "i_q_ref":
        k_omega = params[c.POSITION_CONTROLLER]["k_omega"]
        returned["speed"] = -k_omega * ph["pos.omega_hat_rad_s"]
    n_h = len(sink.harmonics)
    return {**head, "loops": {loop: estimate(r, u[0], n_h) for loop, r in returned.items()}}


def estimate(returned: np.ndarray, sent: complex, n_harmonics: int) -> dict:
    """A point's estimate from the phasors of the returned signal (at f, its odd harmonics,
    then the noise bins, as :class:`SineStream` orders them) and of the sent signal at f:
    ``{"L": [re, im] or None, "share", "snr", "status"}``, the status ``ok``, ``not
    linear`` (:data:`MOSTLY_OTHER`) or ``below the noise`` (:data:`NOISE_RATIO`)."""
    at_f = abs(returned[0])
    others = returned[1 : 1 + n_harmonics]
    share = float(np.sqrt(np.sum(np.abs(others) ** 2)) / at_f) if at_f else math.inf
    noise_bins = returned[1 + n_harmonics :]
    noise = float(np.mean(np.abs(noise_bins))) if len(noise_bins) else 0.0
    snr = float(at_f / noise) if noise else math.inf
    status = "ok"
    if share > MOSTLY_OTHER:
        status = "not linear"
    elif snr < NOISE_RATIO:
        status = "below the noise"
    value = -returned[0] / sent
    return {
        "L": [float(value.real), float(value.imag)] if status == "ok" else None,
        "share": share,
        "snr": snr,
        "status": status,
    }


def measure(config, motor, loops, freqs_hz, amplitudes: dict, workers=None, scheduler=None):
    """The measured points of ``loops`` at ``freqs_hz`` (snapped, :func:`snap`), one engine
    run a frequency and excitation point on the Dask cluster (:func:`~stepper_sim.studies.
    jobs.cluster`): ``[point dict of measure_point]`` in order of frequency."""
    from pathlib import Path

    from .jobs import cluster

    points = sorted({MEASURED[x] for x in loops})
    jobs = [
        (str(Path(config).resolve()), str(Path(motor).resolve()), pt, f, amplitudes[pt], None)
        for pt in points
        for f in freqs_hz
    ]
    with cluster(workers, scheduler) as client:
        futures = client.map(measure_point, jobs, pure=False)
        out = client.gather(futures)
    return sorted(out, key=lambda r: (r["point"], r["f_hz"]))


def crossing(freqs_hz, values) -> tuple[float | None, float | None]:
    """(crossover [Hz], phase margin [deg]) of measured loop gains ``values`` (complex, or
    None where not measured) at ``freqs_hz``: the highest pair of neighbouring measured
    points between which ``|L|`` falls through 1, interpolated in log f (the phase through
    the wrapped difference of the two)."""
    pts = [(f, v) for f, v in zip(freqs_hz, values) if v is not None]
    found = None
    for (f0, v0), (f1, v1) in zip(pts, pts[1:]):
        if abs(v0) >= 1.0 > abs(v1):
            found = (f0, v0, f1, v1)
    if found is None:
        return None, None
    f0, v0, f1, v1 = found
    a = math.log(abs(v0)) / (math.log(abs(v0)) - math.log(abs(v1)))
    fc = math.exp(math.log(f0) + a * (math.log(f1) - math.log(f0)))
    p0 = math.atan2(v0.imag, v0.real)
    dp = (math.atan2(v1.imag, v1.real) - p0 + math.pi) % (2 * math.pi) - math.pi
    phase = math.degrees(p0 + a * dp)
    return fc, (phase + 180.0 + 180.0) % 360.0 - 180.0
