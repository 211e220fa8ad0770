"""The speed filters' responses omega_hat / omega: docs/speed_filter.png.

Usage: plot_speed_filter.py [OUT.png]   (default docs/speed_filter.png)

Magnitude, phase lag and group delay from 0.1 to 1000 Hz of the 2-state
(constant velocity) filter at the paper's 20 Hz and of the 3-state (constant
acceleration) filter of ref. [21] at 20 Hz and at the paper sets' default (the
``bandwidth_hz`` of config/adaptive_learning_n15.yaml), and the lag of each at the
reference's harmonics 0.25, 1 and 1.75 Hz. :func:`numbers` gives what the figure
plots at a few frequencies (docs/figures.json, tests/test_figures.py).
"""

import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stepper_control.kalman import speed_filter_params, speed_response  # noqa: E402
from stepper_sim.config import load_param_file  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_HZ = load_param_file(ROOT / "config/adaptive_learning_n15.yaml")["speed_filter"][
    "bandwidth_hz"
]
"""The paper sets' cut-off [Hz]."""

FILTERS = [
    ("constant_velocity", 20.0),
    ("constant_acceleration", 20.0),
    ("constant_acceleration", DEFAULT_HZ),
]
CHECKED_HZ = (0.25, 1.0, 10.0, 20.0, 80.0, 160.0)
"""The frequencies [Hz] at which :func:`numbers` reads each response."""


def _response(model, fc, f):
    p = speed_filter_params({"model": model, "bandwidth_hz": fc, "encoder_ppr": 1000})
    return speed_response(p.K[: p.order, None], f)


def numbers() -> dict:
    """{curve label: [|omega_hat / omega| at each of :data:`CHECKED_HZ`]}."""
    f = np.array(CHECKED_HZ)
    return {
        f"{m.replace('_', ' ')}, {fc:g} Hz": np.abs(_response(m, fc, f)).round(6).tolist()
        for m, fc in FILTERS
    }


def main(out: Path):
    f = np.logspace(-1, 3, 800)
    fig, (mag, ph, gd) = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for model, fc in FILTERS:
        h = _response(model, fc, f)
        phase = np.unwrap(np.angle(h))
        delay = -np.gradient(phase, 2 * math.pi * f)
        label = f"{model.replace('_', ' ')}, {fc:g} Hz"
        mag.semilogx(f, 20 * np.log10(np.abs(h)), label=label)
        ph.semilogx(f, np.degrees(phase), label=label)
        gd.semilogx(f, delay * 1e3, label=label)
        lags = [
            -np.angle(_response(model, fc, x)[0]) / (2 * math.pi * x) for x in (0.25, 1.0, 1.75)
        ]
        print(
            f"{label:34s} lag at 0.25, 1, 1.75 Hz: " + ", ".join(f"{x * 1e3:.3f} ms" for x in lags)
        )
    for ax, label in (
        (mag, "|omega_hat / omega| [dB]"),
        (ph, "phase [deg]"),
        (gd, "group delay [ms]"),
    ):
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.axvspan(0.25, 1.75, color="0.9")
    mag.axhline(-3, color="0.5", lw=0.8)
    mag.legend(fontsize=8)
    gd.set_xlabel("f [Hz] (shaded: the reference's harmonics 0.25-1.75 Hz)")
    fig.suptitle("Speed filters on the 1000 ppr encoder, Ts = 250 us")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(f"plot: {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/speed_filter.png"))
