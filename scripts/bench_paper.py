#!/usr/bin/env python3
"""Benchmark (not a test): the 36 s acceptance figures of the paper's sets.

Runs each set with the blocks in lockstep (no DDS) and prints the RMS of
e_theta over [32, 36] s (21) next to the paper's Tables II and III, plus the
RMS of e_iq over the same window with learning and with PI current loops.
"""
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER = {  # Tables II and III, RMS e_theta over [32, 36] s [rad]
    "adaptive_learning_n5": 2.4e-3, "adaptive_learning_n15": 0.795e-3,
    "repetitive_pade_m3": 14.6e-3, "repetitive_pade_m7": 5e-3,
}
SETS = list(PAPER) + ["repetitive_delay", "pi_baseline", "adaptive_learning_n15_pi_current",
                      "repetitive_pade_m7_pi_current"]


def one(name, duration=36.0):
    from stepper_sim.analysis import rms
    from stepper_sim.config import load_run
    from stepper_sim.engine import run_blocks

    t0 = time.monotonic()
    r = run_blocks(load_run(ROOT / f"config/{name}.yaml", ROOT / "config/motor.yaml"), duration)
    t = r["t"]
    return name, {"rms_e_theta": rms(t, r["pos.e_theta_rad"], 32, 36), "rms_e_iq": rms(t, r["cur.e_iq_A"], 32, 36),
                  "rms_e_id": rms(t, r["cur.e_id_A"], 32, 36), "trial1": rms(t, r["pos.e_theta_rad"], 0, 4),
                  "wall_s": time.monotonic() - t0}


def main():
    with ProcessPoolExecutor(2) as ex:
        res = dict(ex.map(one, SETS))
    print(f"{'set':34s} {'RMS e_theta [32,36] s':>22s} {'paper':>10s} {'ratio':>6s} "
          f"{'trial 1':>10s} {'RMS e_id':>10s} {'RMS e_iq':>10s} {'wall s':>7s}")
    for name in SETS:
        r = res[name]
        paper = PAPER.get(name)
        ps = f"{paper:10.3e}" if paper else f"{'-':>10s}"
        ratio = f"{r['rms_e_theta'] / paper:6.2f}" if paper else f"{'-':>6s}"
        print(f"{name:34s} {r['rms_e_theta']:22.3e} {ps} {ratio} {r['trial1']:10.3e} "
              f"{r['rms_e_id']:10.3e} {r['rms_e_iq']:10.3e} {r['wall_s']:7.1f}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
