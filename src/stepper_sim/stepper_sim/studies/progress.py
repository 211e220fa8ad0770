"""Progress of a run or a study as terminals show it.

On a terminal: one line updated in place by tqdm, with what is done, its
rate (for a run: the real-time factor) and the ETA. When the stream is not a
terminal (a log, CI, a pipe): a plain line every few seconds (5, or
``STEPPER_PROGRESS_INTERVAL_S``). Progress goes to stderr, so that stdout holds
the results alone.
"""

from __future__ import annotations

import os
import shutil
import sys
import time

__all__ = ["Progress"]


class Progress:
    """Progress towards ``total``, updated with :meth:`update_to`.

    Parameters
    ----------
    total : float
        What is to be done (simulated seconds, points).
    unit : str
        Its unit in the text, as in ``"s simulated"`` or ``"points"``.
    desc : str
        What is running.
    rate : str
        The name of done per wall second: ``"real-time factor"`` for a run.
    stream : file
        Where to write (stderr).
    every_s : float
        Seconds between two plain lines when ``stream`` is not a terminal (default:
        ``STEPPER_PROGRESS_INTERVAL_S`` or 5).
    """

    def __init__(
        self,
        total: float,
        unit: str = "s simulated",
        desc: str = "",
        rate: str = "real-time factor",
        stream=None,
        every_s: float | None = None,
    ):
        self.total, self.unit, self.desc, self.rate = total, unit, desc, rate
        self.stream = stream if stream is not None else sys.stderr
        if every_s is None:
            every_s = float(os.environ.get("STEPPER_PROGRESS_INTERVAL_S", "5"))
        self.every_s = every_s
        self.t0 = time.monotonic()
        self.last = self.t0
        self.done = 0.0
        self.first = None  # (wall time, done) of the first progress past 0: the rate's start
        self.bar = None
        if getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm

            tqdm.monitor_interval = 0  # no monitor thread: a run forks its nodes (one thread)
            size = shutil.get_terminal_size((100, 24))  # a pty may report 0 x 0: tqdm then hides
            whole = float(total).is_integer()
            n = "{n:.0f}" if whole else "{n:.1f}"
            self.bar = tqdm(
                total=total,
                file=self.stream,
                mininterval=0.25,
                ncols=size.columns,
                nrows=size.lines,
                bar_format=f"{desc}{{percentage:3.0f}}%|{{bar}}| {n}/{{total:g}} {unit} "
                "[{elapsed}<{remaining}{postfix}]",
            )

    def update_to(self, done: float, note: str = ""):
        """``done`` of ``total`` so far; ``note`` is added to the line (failures, say)."""
        self.done = done = min(done, self.total)  # the last sample's stamp is the total
        if self.first is None and done > 0:
            self.first = (time.monotonic(), done)
        if self.bar is not None:
            wall = time.monotonic() - self.t0
            rate = f"{self.rate} {done / wall:.2f}" if wall > 0 else ""
            self.bar.set_postfix_str(rate + (f", {note}" if note else ""), refresh=False)
            self.bar.update(done - self.bar.n)
            return
        now = time.monotonic()
        if now - self.last >= self.every_s:
            self.last = now
            print(self.line(note), file=self.stream, flush=True)

    def write(self, text: str):
        """``text`` on stdout, above the bar when there is one."""
        if self.bar is not None:
            self.bar.write(text, file=sys.stdout)
        else:
            print(text, flush=True)

    RATE_AFTER_S = 1.0
    """Wall time from the first progress after which a rate, and so an ETA, is given [s]."""

    def line(self, note: str = "") -> str:
        """The plain line: done, rate, ETA. The rate counts from the first progress, not
        from the start: the start-up (the graph's discovery, a cluster's workers) would
        make the first ETA many times too long; until it is measured, both read ``?``."""
        now = time.monotonic()
        wall = now - self.t0
        rate = eta = "?"
        if self.first is not None and now - self.first[0] >= self.RATE_AFTER_S:
            r = (self.done - self.first[1]) / (now - self.first[0])
            if r > 0:
                rate, eta = f"{r:.2f}", f"{(self.total - self.done) / r:.0f} s"
        return (
            f"{self.desc}{self.done:g}/{self.total:g} {self.unit}, {wall:.0f} s wall, "
            f"{self.rate} {rate}, ETA {eta}" + (f", {note}" if note else "")
        )

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
