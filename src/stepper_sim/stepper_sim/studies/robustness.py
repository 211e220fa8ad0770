"""``stepper robustness``: the paper's sets on perturbed plants, controller files unchanged.

The controllers know only N_r, L0 and T* (section II); the plant they drive
may differ from the nominal ``config/motor.yaml``. Each case changes the
plant alone: R, K_m, the load masses (bar and ball together, so J and m g l
together), the rotor inertia, D, the cogging torque and the flux-harmonic
ratios, each by -30 % and +30 % on its own, and the 8 corners of +/-30 % on
R, K_m and the load masses together. A case passes when the run completes
36 s without a drive trip and its RMS of e_theta over [32, 36] s (21) is
within 2x of the same set's nominal value.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

from stepper_interfaces import contract as c

from ..config import load_param_file
from . import compare
from .jobs import run_jobs

__all__ = ["SETS", "LIMIT", "cases", "robustness"]

SETS = [s for s in compare.SETS if not s.endswith("_pi_current")]
"""The paper's four sets, the delay-line set and the PI baseline."""
LIMIT = 2.0
"""A case passes when its RMS is at most LIMIT x the nominal one."""

SCALED = {
    "R": ("resistance_ohm",),
    "K_m": ("torque_constant_Nm_A",),
    "load masses": ("bar_mass_kg", "ball_mass_kg"),
    "rotor inertia": ("rotor_inertia_kg_m2",),
    "D": ("viscous_friction_Nm_s_rad",),
    "cogging": ("cogging_torques_Nm",),
    "flux harmonics": ("flux_harmonic_ratios",),
}
"""Each varied quantity and the plant parameters it scales."""


def _scaled(nominal: dict, names, factor: float) -> dict:
    out = {}
    for n in names:
        v = nominal[n]
        if n == "flux_harmonic_ratios":  # L_m1 / L_m1 = 1 stays; the harmonics scale
            out[f"{c.PLANT}.{n}"] = [v[0]] + [x * factor for x in v[1:]]
        elif isinstance(v, list):
            out[f"{c.PLANT}.{n}"] = [x * factor for x in v]
        else:
            out[f"{c.PLANT}.{n}"] = v * factor
    return out


def cases(nominal: dict, change: float = 0.3) -> dict[str, dict]:
    """Case name -> plant overrides (``motor_plant.NAME`` keys), the nominal case first."""
    out = {"nominal": {}}
    for label, names in SCALED.items():
        for sign in (-1, 1):
            out[f"{label} {sign * change:+.0%}"] = _scaled(nominal, names, 1 + sign * change)
    for signs in itertools.product((-1, 1), repeat=3):
        ov = {}
        for label, sign in zip(("R", "K_m", "load masses"), signs):
            ov.update(_scaled(nominal, SCALED[label], 1 + sign * change))
        name = ", ".join(f"{lab} {s * change:+.0%}" for lab, s in zip(("R", "K_m", "load"), signs))
        out["corner " + name] = ov
    return out


def _cell(r, nominal):
    if "error" in r:
        t = r["error"].split(" at t = ")[1].split(" s")[0] if " at t = " in r["error"] else "?"
        return f"TRIP {float(t):.2f} s" if t != "?" else "FAILED", False
    ratio = r["rms_e_theta_rad"] / nominal if nominal else math.nan
    return f"{r['rms_e_theta_rad']:.2e} ({ratio:.2f})", ratio <= LIMIT


def robustness(
    out: Path,
    sets=SETS,
    config_dir=Path("config"),
    motor="config/motor.yaml",
    duration: float = 36.0,
    jobs: int = 2,
    echo=print,
) -> dict:
    """Run every set on every case; ``out/robustness.md`` and ``.json``. Returns
    ``{"cases": [...], "results": {set: {case: figures}}, "passed": bool}``."""
    nominal = load_param_file(motor, (c.PLANT,))[c.PLANT]
    plant_cases = cases(nominal)
    job_list = [
        (f"{s}|{case}", str(config_dir / f"{s}.yaml"), str(motor), "engine", duration, None, ov)
        for s in sets
        for case, ov in plant_cases.items()
    ]
    res = run_jobs(job_list, jobs, "engine", keep_going=True)
    table = {s: {case: res[f"{s}|{case}"] for case in plant_cases} for s in sets}
    lines = ["| plant case | " + " | ".join(sets) + " |", "|---" * (len(sets) + 1) + "|"]
    passed = True
    for case in plant_cases:
        cells = []
        for s in sets:
            nom = table[s]["nominal"].get("rms_e_theta_rad", math.nan)
            text, ok = _cell(table[s][case], nom)
            passed &= ok
            cells.append(text if ok else f"**{text}**")
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    head = [
        f"# Robustness: {len(plant_cases)} plants x {len(sets)} sets, {duration:g} s each",
        "",
        f"RMS of e_theta over [32, 36] s (21) and, in brackets, its ratio to the set's "
        f"nominal value; a case passes without a trip and within {LIMIT:g}x. The "
        f"controller files are unchanged; only the plant differs.",
        "",
    ]
    verdict = ["", "All cases pass." if passed else "Cases in bold fail."]
    out.mkdir(parents=True, exist_ok=True)
    (out / "robustness.md").write_text("\n".join(head + lines + verdict) + "\n")
    doc = {"cases": plant_cases, "results": table, "passed": passed}
    (out / "robustness.json").write_text(json.dumps(doc, indent=2))
    if echo:
        echo("\n".join(lines + verdict))
        echo(f"table: {out / 'robustness.md'}")
    return doc
