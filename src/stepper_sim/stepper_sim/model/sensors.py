r"""The sensors: the 1000 ppr encoder and the two Hall current sensors, with their errors
and seeded noise.

The encoder counts x4-decoded lines of a disc that may sit eccentric on the shaft (an
error e sin(theta + phase) once a revolution) and whose lines may each be off their
place (drawn once per plant from the seed). Each Hall channel has a gain error, an
offset and an offset drift as it warms up, white noise (:class:`SensorNoise`), a
full-scale range and an ADC step::

    theta_m = floor((theta + e(theta)) 4 ppr / 2 pi) 2 pi / (4 ppr)
    i_m = q_ADC(clip((1 + g) i + i_offset + i_drift (1 - exp(-t / tau)) + n))
"""

from __future__ import annotations

import math

import numpy as np

from stepper_control.jit import njit
from stepper_interfaces.contract import slots
from stepper_interfaces.params import ParamSpec

from .records import AUX, X

__all__ = [
    "SENSOR_PARAMS",
    "sensor_fields",
    "LINE_ERROR_STREAM",
    "line_errors",
    "plant_measure",
    "SensorNoise",
    "NOISE",
    "SENSORS",
]

NOISE = slots("HallNoise", ["i_a_A", "i_b_A"])
"""The slots of a sample of the Hall channels' noise (:class:`SensorNoise`)."""
SENSORS = slots("Sensors", ["theta_rad", "i_a_A", "i_b_A"])
"""What the sensors read at t_k: the encoder angle and the two Hall currents."""


def _per_phase(v):
    return None if len(v) == 2 else "needs 2 values (phase a, phase b)"


def _per_channel(name, text, lo, hi):
    return ParamSpec(name, [0.0, 0.0], text, lo, hi, check=_per_phase, tunable=True)


SENSOR_PARAMS = (
    ParamSpec(
        "encoder_ppr",
        1000,
        "encoder pulses per revolution [-] (paper: 1000 ppr, x4 decoding)",
        1,
        10**7,
    ),
    ParamSpec(
        "encoder_eccentricity_rad",
        0.0,
        "once-per-revolution angle error e sin(theta + phase) of an eccentric disc [rad] "
        "(0: none; 1000 ppr modular encoder class 1e-3, about 3 arc-min)",
        0.0,
        0.1,
    ),
    ParamSpec(
        "encoder_eccentricity_phase_rad", 0.0, "phase of the eccentricity error [rad]", -10.0, 10.0
    ),
    ParamSpec(
        "encoder_line_error_rad",
        0.0,
        "standard deviation of each line's position error, drawn once per plant from the "
        "seed [rad] (0: none; class 2e-4, 3 % of a line pitch)",
        0.0,
        0.01,
    ),
    ParamSpec(
        "current_noise_std_A",
        0.005,
        "Hall sensor white noise, standard deviation [A] (0: ideal)",
        0.0,
        10.0,
    ),
    _per_channel("current_offset_A", "Hall sensor offsets of phases a, b [A]", -10.0, 10.0),
    _per_channel(
        "current_gain_error",
        "relative gain errors of the Hall channels a, b [-] (0: none; class +/-0.01)",
        -0.5,
        0.5,
    ),
    _per_channel(
        "current_offset_drift_A",
        "offset drift of the Hall channels a, b as they warm up, reached with the drift "
        "time constant [A] (0: none; class +/-0.02)",
        -10.0,
        10.0,
    ),
    ParamSpec(
        "current_offset_drift_time_s",
        60.0,
        "time constant of the offset drift [s]",
        1e-3,
        1e6,
        tunable=True,
    ),
    ParamSpec(
        "current_adc_bits",
        12,
        "ADC resolution of the current channels [bit] (0: not quantised)",
        0,
        24,
    ),
    ParamSpec(
        "current_sensor_range_A",
        10.0,
        "full-scale range of the current channels, +/- [A]",
        1e-3,
        1000.0,
    ),
    ParamSpec("seed", 1, "seed of the sensor noise generator [-]", 0, 2**31 - 1),
)
"""The sensors' parameters, with unit and provenance."""


def sensor_fields(v: dict) -> dict:
    """The fields of :class:`~stepper_sim.model.records.PlantParams` of the sensors, from
    validated values ``v``."""
    bits = v["current_adc_bits"]
    rng = v["current_sensor_range_A"]
    return dict(
        counts_per_rad=4 * v["encoder_ppr"] / (2 * math.pi),
        adc_lsb=2 * rng / 2**bits if bits else 0.0,
        sensor_range=rng,
        offset_a=v["current_offset_A"][0],
        offset_b=v["current_offset_A"][1],
        ecc=v["encoder_eccentricity_rad"],
        ecc_phase=v["encoder_eccentricity_phase_rad"],
        line_err=line_errors(v),
        lines_per_rad=v["encoder_ppr"] / (2 * math.pi),
        gain_a=v["current_gain_error"][0],
        gain_b=v["current_gain_error"][1],
        drift_a=v["current_offset_drift_A"][0],
        drift_b=v["current_offset_drift_A"][1],
        tau_drift=v["current_offset_drift_time_s"],
    )


LINE_ERROR_STREAM = 7
"""The stream of numpy's generator, seeded ``(seed, LINE_ERROR_STREAM)``, that draws the
encoder's line errors: independent of the Hall noise's stream, the same for the same seed."""


def line_errors(v: dict) -> np.ndarray:
    """Each encoder line's position error [rad], ``encoder_ppr`` draws of a normal of
    standard deviation ``encoder_line_error_rad`` (empty when it is 0), seeded."""
    std = v["encoder_line_error_rad"]
    if std == 0.0:
        return np.zeros(0)
    rng = np.random.default_rng((v["seed"], LINE_ERROR_STREAM))
    return rng.standard_normal(v["encoder_ppr"]) * std


@njit(cache=True, inline="always")  # on the step's path: no call
def plant_measure(p, s, noise_a, noise_b):
    r"""What the sensors read at t_k: the encoder angle and the two Hall currents.

    .. math::

        \theta_m = \lfloor \theta \, 4 \mathrm{ppr} / 2\pi \rfloor \, 2\pi / (4 \mathrm{ppr}),
        \qquad i_m = q_{ADC}(\mathrm{clip}(i + i_{offset} + n))

    Parameters
    ----------
    p : PlantParams
        The record.
    s : PlantState
        The state (not changed).
    noise_a, noise_b : float
        This sample's white noise of each Hall channel [A].

    Returns
    -------
    theta_meas : float
        Encoder angle [rad].
    i_a, i_b : float
        Measured phase currents [A].

    Examples
    --------
    >>> from stepper_sim.model.plant import plant_at_start
    >>> p, s = plant_at_start()  # the default plant, at rest at theta = pi
    >>> th, i_a, i_b = plant_measure(p, s, 0.0, 0.0)
    >>> abs(th - np.pi) < 2 * np.pi / 4000, i_a, i_b  # within one count of pi
    (True, 0.0, 0.0)
    """
    x = s.x
    theta = x[X.theta_rad]
    err = p.ecc * math.sin(theta + p.ecc_phase) if p.ecc != 0.0 else 0.0
    if len(p.line_err):  # the error of the line the disc is at
        err += p.line_err[int(math.floor(theta * p.lines_per_rad)) % len(p.line_err)]
    counts = math.floor((theta + err) * p.counts_per_rad + 1e-9)
    i_a = (1.0 + p.gain_a) * x[X.i_a_A] + p.offset_a
    i_b = (1.0 + p.gain_b) * x[X.i_b_A] + p.offset_b
    if p.drift_a != 0.0 or p.drift_b != 0.0:  # the sensors warming up
        drift = 1.0 - math.exp(-s.aux[AUX.t_s] / p.tau_drift)
        i_a, i_b = i_a + p.drift_a * drift, i_b + p.drift_b * drift
    i_a, i_b = i_a + noise_a, i_b + noise_b
    i_a = max(-p.sensor_range, min(p.sensor_range, i_a))
    i_b = max(-p.sensor_range, min(p.sensor_range, i_b))
    if p.adc_lsb != 0.0:
        i_a = np.rint(i_a / p.adc_lsb) * p.adc_lsb
        i_b = np.rint(i_b / p.adc_lsb) * p.adc_lsb
    return counts / p.counts_per_rad, i_a, i_b


class SensorNoise:
    """The Hall sensors' white noise [A], seeded: one stream of samples of (a, b), drawn in
    blocks of 4096 one sample at a time (:meth:`next`) and straight into the rows in bulk.

    Parameters
    ----------
    std_A : float
        Standard deviation [A] (0: none).
    seed : int
        Seed of numpy's default generator.
    """

    BLOCK = 4096

    def __init__(self, std_A: float, seed: int):
        self.std = std_A
        self._rng = np.random.default_rng(seed)
        self._buf = np.empty((0, 2))
        self._pairs = None  # the rows of _buf as Python floats, for next()
        self._i = 0

    def _refill(self):
        self._buf = self._rng.standard_normal((self.BLOCK, 2)) * self.std
        self._pairs = None  # the rows as Python floats: made by next() only, which needs them
        self._i = 0

    def rows(self, n: int, out: np.ndarray | None = None) -> np.ndarray:
        """The next ``n`` samples, rows (a, b), in ``out`` (C-contiguous, n rows) or a new
        array: what :meth:`next` left of its block, then the rest drawn straight into the
        rows -- the same stream, whatever the blocks."""
        rows = np.empty((n, 2)) if out is None else out
        if self.std == 0.0:
            rows[:] = 0.0
            return rows
        m = min(n, len(self._buf) - self._i)
        rows[:m] = self._buf[self._i : self._i + m]
        self._i += m
        if m < n:
            rest = rows[m:]
            self._rng.standard_normal(out=rest)
            rest *= self.std
        return rows

    def next(self) -> list[float]:
        """The next sample [a, b]."""
        if self.std == 0.0:
            return [0.0, 0.0]
        if self._i >= len(self._buf):
            self._refill()
        if self._pairs is None:
            self._pairs = self._buf.tolist()
        self._i += 1
        return self._pairs[self._i - 1]
