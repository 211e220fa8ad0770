"""Pacing a graph run to the wall clock, and what it measures: the deadline of every step.

With a real-time factor r > 0 the plant starts step k (publishes its measurements) no
earlier than t0 + k Ts / r of wall time, t0 being when it published step 0, as a DSP
driven by its 4 kHz timer would. The last output of step k is the current controller's
voltages; their lateness is the wall time they reached the plant minus the deadline
t0 + (k + 1) Ts / r. A step whose voltages come after its deadline is a miss. The run
stays a lockstep run: the plant still waits for every step's voltages, so a paced run
records the same bag as a free-running one.
"""

from __future__ import annotations

import time

import numpy as np

from stepper_interfaces.contract import SAMPLE_TIME_S

__all__ = ["Pacer", "lateness_figures"]


class Pacer:
    """The wall-clock schedule of a paced run and the lateness of each step.

    Parameters
    ----------
    factor : float
        The real-time factor r: 1 is the wall clock, 0.5 half its speed.
    clock : callable
        Monotonic seconds (``time.monotonic``).
    sleep : callable
        ``time.sleep``.
    """

    def __init__(self, factor: float, clock=time.monotonic, sleep=time.sleep):
        self.period = SAMPLE_TIME_S / factor
        self.clock, self.sleep = clock, sleep
        self.t0 = None
        self.late: list[float] = []  # lateness of each step's voltages [s]

    def start(self, k: int):
        """Before step ``k`` is published: wait until its start, t0 + k Ts / r."""
        now = self.clock()
        if self.t0 is None:
            self.t0 = now - k * self.period
            return
        wait = self.t0 + k * self.period - now
        if wait > 0:
            self.sleep(wait)

    def done(self, k: int):
        """Step ``k``'s voltages came now: keep their lateness against t0 + (k + 1) Ts / r."""
        if self.t0 is not None:
            self.late.append(self.clock() - (self.t0 + (k + 1) * self.period))

    def figures(self) -> dict:
        """:func:`lateness_figures` of the steps so far."""
        return lateness_figures(self.late, self.period)


def lateness_figures(late_s, period_s: float) -> dict:
    """Deadline misses (count and share), lateness p50, p99 and max [us], and the longest
    run of consecutive misses, of the lateness [s] of each step."""
    late = np.asarray(late_s, dtype=float)
    miss = late > 0.0
    longest, run = 0, 0
    for m in miss:
        run = run + 1 if m else 0
        longest = max(longest, run)
    n = len(late)
    return {
        "steps": n,
        "step_period_us": period_s * 1e6,
        "deadline_misses": int(miss.sum()),
        "miss_share": float(miss.mean()) if n else 0.0,
        "lateness_p50_us": float(np.percentile(late, 50) * 1e6) if n else 0.0,
        "lateness_p99_us": float(np.percentile(late, 99) * 1e6) if n else 0.0,
        "lateness_max_us": float(late.max() * 1e6) if n else 0.0,
        "longest_miss_run": longest,
    }
