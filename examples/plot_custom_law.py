"""
A law of your own, in one file
==============================

A proportional-only learning term q = -k_p e_omega, registered as a position law and
run instead of the PI baseline's: its parameters (``ParamSpec`` rows with range and
unit), its record and state as NamedTuples, a compiled step function, one register call
(the guide's "Add your own control law"). 8 s in engine mode.
"""

from pathlib import Path
from typing import NamedTuple

import matplotlib.pyplot as plt
import numpy as np

from stepper_control.jit import njit
from stepper_control.laws import register_position_law
from stepper_interfaces import contract as c
from stepper_interfaces.params import ParamSpec
from stepper_sim.config import load_run, with_overrides
from stepper_sim.graph.engine import run_columns

# the repository: the example runs from it or from examples/ (as the docs build runs it)
ROOT = next(p for p in (Path.cwd(), *Path.cwd().parents) if (p / "config/motor.yaml").exists())
CONFIG = ROOT / "config"


class Proportional(NamedTuple):
    """The record: immutable, named, SI units."""

    k_p: float  # gain [A s/rad]
    ts: float  # sample time [s]


class ProportionalState(NamedTuple):
    """The state: arrays, updated in place."""

    last: np.ndarray


@njit
def step(p, s, k, t, e_theta, e_omega, i_q, base):
    """(q, dq/dt): the learning term of (10) [A] and its derivative for (11) [A/s]."""
    q = -p.k_p * e_omega
    dq = 0.0 if k == 0 else (q - s.last[0]) / p.ts
    s.last[0] = q
    return q, dq


register_position_law(
    "proportional_gallery",
    (ParamSpec("k_p", 1.0, "gain of the proportional learning term [A s/rad]", 0.0, 100.0),),
    lambda v, ts: (Proportional(v["k_p"], ts), ProportionalState(np.zeros(1))),
    Proportional,
    step,
)

base = load_run(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml")
pos = dict(base[c.POSITION_CONTROLLER])
pos.pop("ki_omega")
pos.update(algorithm="proportional_gallery", k_p=0.5)
params = {**base, c.POSITION_CONTROLLER: pos}
params = with_overrides(params, {})  # validated as the node validates it
cols = run_columns(params, 8.0)
learning, e_omega = cols["pos.learning_A"], cols["pos.e_omega_rad_s"]
print(f"q = -0.5 e_omega on every step: {np.array_equal(learning, -0.5 * e_omega)}")

fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
ax.plot(cols["t"], cols["pos.e_theta_rad"], lw=0.8, color="tab:purple")
ax.set(xlabel="t [s]", ylabel="e_theta [rad]", title="the proportional law's position error")
ax.grid(alpha=0.3)
(ROOT / "out").mkdir(exist_ok=True)  # shown below on a desktop; written for any machine
fig.savefig(ROOT / "out" / "custom_law.png", dpi=120)
print(f"figure: {ROOT / 'out' / 'custom_law.png'}")
plt.show()
