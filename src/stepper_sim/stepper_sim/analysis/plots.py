"""The paper's figures, as PNG files, from a bag alone.

* ``e_theta.png``       -- rotor position tracking error (Figs. 5, 9, 11, 15)
* ``speed_learning.png`` -- omega, e_omega, the learning estimate, i_q* (Figs. 6, 12)
* ``phase_currents.png`` -- i_a, i_b (Figs. 7, 13)
* ``current_errors.png`` -- e_id, e_iq (Figs. 8, 10, 14, 16)
* ``trial_rms.png``      -- RMS of e_theta per trial (21)
* ``harmonics.png``      -- harmonics k/T* of the periodic part of e_theta, e_id, e_iq

matplotlib is imported when a figure is drawn (0.9 s).
"""

from __future__ import annotations

from pathlib import Path

from ..bags.reader import load_columns
from .metrics import analyze


def _figure(rows, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.2 * rows + 0.8), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, [a[0] for a in axes]


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def write_plots(bag, out_dir, cols=None, result=None) -> list[Path]:
    """Write the figures of ``bag`` into ``out_dir``; returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols = cols if cols is not None else load_columns(bag)
    result = result if result is not None else analyze(bag, (0.0, float(cols["t"][-1])))
    name = result.get("controller_set", Path(bag).name)
    t = cols["t"]
    files = []

    fig, (ax,) = _figure(1, f"{name}: rotor position tracking error")
    ax.plot(t, cols["pos.e_theta_rad"], lw=0.6)
    ax.set_ylabel("e_theta [rad]")
    ax.set_xlabel("t [s]")
    ax.grid(True, alpha=0.3)
    files.append(_save(fig, out / "e_theta.png"))

    stacks = (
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
    for fname, title, series in stacks:
        fig, axes = _figure(len(series), f"{name}: {title}")
        for ax, (key, label) in zip(axes, series):
            ax.plot(t, cols[key], lw=0.5)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("t [s]")
        files.append(_save(fig, out / fname))

    fig, (ax,) = _figure(1, f"{name}: RMS of e_theta per trial (21)")
    trials = result["trials"]
    ax.bar([tr["trial"] for tr in trials], [tr["rms_e_theta_rad"] for tr in trials])
    ax.set_xlabel("trial (period T*)")
    ax.set_ylabel("RMS e_theta [rad]")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3, axis="y")
    files.append(_save(fig, out / "trial_rms.png"))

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
        ax.set_ylabel(f"|{key}|")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3, axis="y")
    axes[-1].set_xlabel("k (harmonic k / T*)")
    files.append(_save(fig, out / "harmonics.png"))
    return files
