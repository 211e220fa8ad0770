#!/usr/bin/env python3
"""Benchmark (not a test): the 36 s acceptance figures of the paper's sets.

Runs `stepper compare` (engine mode) into a temporary folder
and prints Tables II and III next to the paper's values, the current-error
RMS of every set and the findings of section VII with their numbers.
"""

import tempfile
from pathlib import Path

from stepper_sim.specs import StudySpec
from stepper_sim.studies.compare import compare

ROOT = Path(__file__).resolve().parents[1]


def main():
    with tempfile.TemporaryDirectory() as d:
        study = StudySpec(Path(d), ROOT / "config/motor.yaml")
        res = compare(study, config_dir=ROOT / "config")
    print(f"\n{'set':34s} {'RMS e_theta':>12s} {'RMS e_id':>10s} {'RMS e_iq':>10s}")
    for name, r in res.items():
        print(
            f"{name:34s} {r['rms_e_theta_rad']:12.3e} {r['rms_e_id_A']:10.3e} "
            f"{r['rms_e_iq_A']:10.3e}"
        )


if __name__ == "__main__":
    main()
