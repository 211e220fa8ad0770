"""
A small robustness study
========================

Eight plants drawn from ``config/robustness/uniform_30.yaml`` (every uncertain
parameter within +/-30 %) and the nominal one, driven by the unchanged PI baseline for
8 s each, on a Dask cluster of one worker: the RMS of e_theta of each plant against
its nominal value. ``stepper robustness --variants ... --samples 10000`` is the same at
scale.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from stepper_sim.specs import StudySpec
from stepper_sim.studies.plants import Variants
from stepper_sim.studies.robustness import robustness

# the repository: the example runs from it or from examples/ (as the docs build runs it)
ROOT = next(p for p in (Path.cwd(), *Path.cwd().parents) if (p / "config/motor.yaml").exists())
CONFIG = ROOT / "config"

if __name__ == "__main__":  # the Dask workers import this file: the study runs once
    variants = Variants(CONFIG / "robustness/uniform_30.yaml", samples=8, seed=1)
    with tempfile.TemporaryDirectory(prefix="gallery-robustness-") as out:  # the report
        study = StudySpec(Path(out), CONFIG / "motor.yaml", 8.0, workers=1, echo=None)
        doc = robustness(study, configs=[CONFIG / "pi_baseline.yaml"], variants=variants)
    results = doc["results"]["pi_baseline"]
    nominal = results["nominal"]["rms_e_theta_rad"]
    names = list(results)
    ratio = [results[n]["rms_e_theta_rad"] / nominal for n in names]
    for n, r in zip(names, ratio):
        print(f"{n:12s} RMS / nominal = {r:.2f}")
    fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
    ax.bar(names, ratio, color=["tab:grey"] + ["tab:blue"] * (len(names) - 1))
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set(ylabel="RMS e_theta / nominal", title="PI baseline on drawn plants, 8 s each")
    ax.tick_params(axis="x", rotation=45)
    (ROOT / "out").mkdir(exist_ok=True)  # shown below on a desktop; written for any machine
    fig.savefig(ROOT / "out" / "small_robustness_study.png", dpi=120)
    print(f"figure: {ROOT / 'out' / 'small_robustness_study.png'}")
    plt.show()
