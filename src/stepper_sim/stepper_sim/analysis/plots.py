"""The paper's figures, as PNG files, from a bag alone.

* ``e_theta.png``       -- rotor position tracking error (Figs. 5, 9, 11, 15)
* ``speed_learning.png`` -- omega, e_omega, the learning estimate, i_q* (Figs. 6, 12)
* ``phase_currents.png`` -- i_a, i_b (Figs. 7, 13)
* ``current_errors.png`` -- e_id, e_iq (Figs. 8, 10, 14, 16)
* ``trial_rms.png``      -- RMS of e_theta per trial (21)
* ``harmonics.png``      -- harmonics k/T* of the periodic part of e_theta, e_id, e_iq

The series are decimated for display as the run streams by (:class:`Trace`):
the figures of :mod:`.metrics` never are. matplotlib is imported when a figure
is drawn, not before.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["PLOTTED", "Trace", "write_plots"]

PLOTTED = (
    "pos.e_theta_rad",
    "true.omega_rad_s",
    "pos.e_omega_rad_s",
    "pos.learning_A",
    "pos.i_q_ref_A",
    "true.i_a_A",
    "true.i_b_A",
    "cur.e_id_A",
    "cur.e_iq_A",
)
"""The columns the figures plot."""


class Trace:
    """The plotted columns of a run decimated for display, chunk by chunk, in flat memory.

    Each bucket of ``every`` consecutive samples keeps its minimum and its maximum, in the
    order they occur, so the plot shows the envelope a plot of every sample shows, in at
    most 2 ``points`` points per series.

    Parameters
    ----------
    samples : int
        Samples of the run (an upper bound will do).
    points : int
        Buckets per series.
    """

    def __init__(self, samples: int, points: int = 4000, keys=PLOTTED):
        self.every = max(1, math.ceil(samples / points))
        self.keys = keys
        self._rest = None  # the columns of a bucket not yet full
        self._t: dict[str, list] = {k: [] for k in keys}
        self._y: dict[str, list] = {k: [] for k in keys}

    def add(self, cols):
        """The columns of the next steps."""
        part = {k: cols[k] for k in ("t", *self.keys)}
        if self._rest is not None:
            part = {k: np.concatenate([self._rest[k], v]) for k, v in part.items()}
        whole = len(part["t"]) // self.every * self.every
        self._bucket({k: v[:whole] for k, v in part.items()})
        self._rest = {k: v[whole:].copy() for k, v in part.items()}

    def _bucket(self, part):
        n, e = len(part["t"]), self.every
        if n == 0:
            return
        if e == 1:  # copies: a chunk's columns are valid during add() only
            for k in self.keys:
                self._t[k].append(part["t"].copy())
                self._y[k].append(part[k].copy())
            return
        rows = np.arange(n // e)[:, None] * e
        for k in self.keys:
            y = part[k].reshape(-1, e)
            i_lo, i_hi = np.argmin(y, axis=1)[:, None], np.argmax(y, axis=1)[:, None]
            idx = (rows + np.hstack([np.minimum(i_lo, i_hi), np.maximum(i_lo, i_hi)])).ravel()
            self._t[k].append(part["t"][idx])
            self._y[k].append(part[k][idx])

    def series(self, key) -> tuple[np.ndarray, np.ndarray]:
        """(t [s], values) of ``key`` for display, the partial last bucket included."""
        if self._rest is not None and len(self._rest["t"]):
            rest, self._rest, every = self._rest, None, self.every
            self.every = len(rest["t"])
            self._bucket(rest)
            self.every = every
        return np.concatenate(self._t[key]), np.concatenate(self._y[key])


def _figure(rows, title, sharex: bool = True):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.2 * rows + 0.8), sharex=sharex, squeeze=False)
    fig.suptitle(title)
    return fig, [a[0] for a in axes]


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def _mark_changes(axes, changes, label: bool = True):
    """A dashed vertical line at each parameter change, named on the first axes."""
    for ch in changes:
        text = ", ".join(
            f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
            for k, v in ch["values"].items()
        )
        for i, ax in enumerate(axes):
            ax.axvline(ch["t_s"], color="tab:red", ls="--", lw=0.8)
            if label and i == 0:
                ax.annotate(
                    text,
                    (ch["t_s"], 1.0),
                    xycoords=("data", "axes fraction"),
                    fontsize=7,
                    color="tab:red",
                    rotation=90,
                    va="top",
                    ha="right",
                )


def _unit_label(key: str) -> str:
    """``|e_theta| [rad]`` of ``e_theta_rad``: the magnitude of a named column, in its unit."""
    name, _, unit = key.rpartition("_")
    return f"|{name}| [{unit}]"


STACKS = (
    (
        "speed_learning.png",
        "speed, speed error, learning estimate, i_q*",
        [
            ("true.omega_rad_s", "omega [rad/s]"),
            ("pos.e_omega_rad_s", "e_omega [rad/s]"),
            ("pos.learning_A", "learning estimate [A]"),
            ("pos.i_q_ref_A", "i_q* [A]"),
        ],
    ),
    (
        "phase_currents.png",
        "stator phase currents",
        [("true.i_a_A", "i_a [A]"), ("true.i_b_A", "i_b [A]")],
    ),
    (
        "current_errors.png",
        "(d, q) stator current tracking errors",
        [("cur.e_id_A", "e_id [A]"), ("cur.e_iq_A", "e_iq [A]")],
    ),
)
"""The stacked figures of a run over time: (file, title, [(trace key, axis label)])."""


def write_plots(out_dir, trace: Trace, result: dict, name: str, motor: str = "") -> list[Path]:
    """Write the figures of a run (its :class:`Trace` and its figures of
    :class:`~.metrics.Figures`) into ``out_dir``; returns the files written. Each title
    names the controller set ``name`` and the ``motor`` file it ran on."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = f"{name} on {motor}" if motor else name
    changes = result.get("changes", [])
    files = [_e_theta_plot(out, trace, result, name, changes)]
    for fname, title, series in STACKS:
        fig, axes = _figure(len(series), f"{name}: {title}")
        for ax, (key, label) in zip(axes, series):
            ax.plot(*trace.series(key), lw=0.5)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        _mark_changes(axes, changes)
        axes[-1].set_xlabel("t [s]")
        files.append(_save(fig, out / fname))
    return files + _trial_plots(out, result, name)


def _e_theta_plot(out: Path, trace: Trace, result: dict, name: str, changes) -> Path:
    """The whole run, and the window of (21) zoomed: the steady error (about 1e-3 of the
    first trial's) is a flat line on the first."""
    w = result.get("window_s") or [0.0, 0.0]
    zoom = w[1] > w[0] and "rms_e_theta_rad" in result
    fig, axes = _figure(2 if zoom else 1, f"{name}: rotor position tracking error", False)
    t, e = trace.series("pos.e_theta_rad")
    axes[0].plot(t, e, lw=0.6)
    axes[0].set_ylabel("e_theta [rad]")
    if zoom:
        rms = result["rms_e_theta_rad"]
        axes[0].axvspan(w[0], w[1], color="0.9", zorder=0)
        inside = (t >= w[0]) & (t <= w[1])
        axes[1].plot(t[inside], e[inside], lw=0.6)
        for level in (rms, -rms):
            axes[1].axhline(level, color="tab:red", lw=0.8, ls="--")
        axes[1].set_ylabel("e_theta [rad]")
        axes[1].set_title(
            f"the window [{w[0]:g}, {w[1]:g}] s of (21), zoomed; dashed: +/- its RMS "
            f"{rms:.3e} rad",
            fontsize=9,
        )
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    _mark_changes(axes, changes)
    return _save(fig, out / "e_theta.png")


def _trial_plots(out: Path, result: dict, name: str) -> list[Path]:
    """The RMS of e_theta per trial, and the harmonics of the periodic part."""
    fig, (ax,) = _figure(1, f"{name}: RMS of e_theta per trial (21)")
    trials = result["trials"]
    ax.bar([tr["trial"] for tr in trials], [tr["rms_e_theta_rad"] for tr in trials])
    ax.set_xlabel("trial (period T*)")
    ax.set_ylabel("RMS e_theta [rad]")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3, axis="y")
    files = [_save(fig, out / "trial_rms.png")]
    per = result["periodic"]
    if not per:
        return files
    first = next(iter(per.values()))
    fig, axes = _figure(
        len(per), f"{name}: harmonics k/T* of the periodic part (last {first['periods']} periods)"
    )
    for ax, (key, p) in zip(axes, per.items()):
        h = p["harmonics"]
        ax.bar(range(len(h)), h)
        ax.set_ylabel(_unit_label(key))
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3, axis="y")
    axes[-1].set_xlabel("k (harmonic k / T*)")
    files.append(_save(fig, out / "harmonics.png"))
    return files
