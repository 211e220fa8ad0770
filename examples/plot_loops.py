"""
The loops in the frequency domain
=================================

The PI baseline's three loops and adaptive learning's (N = 15), linearised in discrete
time at the reference's mean angle with python-control, each broken at its input with the
others closed (``stepper loops``, the guide's "The loops in the frequency domain"): their
loop gains on one Bode figure, and the margins that decide, on the default plant. Then the
speed loop of the NEMA 17 motor file with the paper's gains, which trips: its phase margin
is gone. About 10 s.
"""

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from stepper_sim.config import load_run
from stepper_sim.studies.loops import FREQS_HZ, loop_systems, margins, stability

# the repository: the example runs from it or from examples/ (as the docs build runs it)
ROOT = next(p for p in (Path.cwd(), *Path.cwd().parents) if (p / "config/motor.yaml").exists())
CONFIG = ROOT / "config"

fig, (mag, ph) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
for name, style in (("pi_baseline", "-"), ("adaptive_learning_n15", "--")):
    params = load_run(CONFIG / f"{name}.yaml", CONFIG / "motor.yaml")
    for loop, sys in loop_systems(params).items():
        resp = sys.response(FREQS_HZ)
        m = margins(sys)
        print(
            f"{name:>22} {loop:>8}: crossover {m['crossover_hz']:6.1f} Hz, "
            f"phase margin {m['phase_margin_deg']:5.1f} deg, Ms {m['ms']:.2f}"
        )
        mag.semilogx(FREQS_HZ, 20 * np.log10(np.abs(resp)), style, label=f"{name}: {loop}")
        ph.semilogx(FREQS_HZ, np.degrees(np.unwrap(np.angle(resp))), style)
mag.axhline(0.0, color="k", lw=0.6)
mag.set_ylabel("|L| [dB]")
ph.set_ylabel("arg L [deg]")
ph.set_xlabel("frequency [Hz]")
mag.legend(fontsize=7)
for ax in (mag, ph):
    ax.grid(True, which="both", alpha=0.3)
fig.tight_layout()

# %%
# On the NEMA 17 file the paper's k_omega = 5 A s/rad puts the speed loop's crossover past
# 100 Hz, where the 80 Hz speed filter and the sample-and-hold have taken its phase: the
# linearised graph is unstable, and the run trips (docs/howto/your-motor.md).
params = load_run(CONFIG / "adaptive_learning_n15.yaml", CONFIG / "motor_nema17.yaml")
theta = params["position_controller"]["reference_offset_rad"]
speed = margins(loop_systems(params, theta, loops=("speed",))["speed"])
print(
    f"NEMA 17, paper's gains: speed loop crossover {speed['crossover_hz']:.0f} Hz, phase "
    f"margin {speed['phase_margin_deg']:.1f} deg; graph stable: "
    f"{stability(params, theta)['stable']} (theta = {theta / math.pi:g} pi)"
)
