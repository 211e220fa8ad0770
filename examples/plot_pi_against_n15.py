"""
PI against adaptive learning, N = 15
====================================

The PI baseline and the adaptive learning set with N = 15 harmonics (paper section VI-B)
on the default plant, 36 s each in engine mode: the position error e_theta over time and
its RMS over [32, 36] s, the paper's figure of merit (21).
"""

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from stepper_sim.analysis.metrics import Figures
from stepper_sim.config import load_run
from stepper_sim.graph.engine import run_columns

# the repository: the example runs from it or from examples/ (as the docs build runs it)
ROOT = next(p for p in (Path.cwd(), *Path.cwd().parents) if (p / "config/motor.yaml").exists())
CONFIG = ROOT / "config"

fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
for name, label, colour in (
    ("pi_baseline", "PI baseline", "tab:grey"),
    ("adaptive_learning_n15", "adaptive learning, N = 15", "tab:blue"),
):
    params = load_run(CONFIG / f"{name}.yaml", CONFIG / "motor.yaml")
    figures = Figures((32.0, 36.0), 4.0)
    cols = run_columns(params, 36.0, sinks=(figures,))
    rms = figures.result()["rms_e_theta_rad"]
    print(f"{label}: RMS e_theta over [32, 36] s = {rms:.3e} rad")
    ax.plot(
        cols["t"], cols["pos.e_theta_rad"], lw=0.8, color=colour, label=f"{label}: {rms:.2e} rad"
    )
ax.axvspan(32.0, 36.0, color="0.9", zorder=0)
ax.set(xlabel="t [s]", ylabel="e_theta [rad]", title="position error, RMS over [32, 36] s (21)")
ax.set_ylim(-0.05, 0.05)
ax.legend(loc="upper right")
ax.grid(alpha=0.3)
(ROOT / "out").mkdir(exist_ok=True)  # shown below on a desktop; written for any machine
fig.savefig(ROOT / "out" / "pi_against_n15.png", dpi=120)
print(f"figure: {ROOT / 'out' / 'pi_against_n15.png'}")
plt.show()
assert np.isfinite(rms)
