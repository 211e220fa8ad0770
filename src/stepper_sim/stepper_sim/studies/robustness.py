"""``stepper robustness``: controller sets on perturbed plants, controller files unchanged.

The controllers know only N_r, L0 and T* (section II); the plant they drive
may differ from the nominal ``config/motor.yaml``. Each case changes the
plant alone. By default: R, K_m, the load masses (bar and ball together, so J
and m g l together), the rotor inertia, D, the cogging torque and the
flux-harmonic ratios, each by -30 % and +30 % on its own, and the 8 corners of
+/-30 % on R, K_m and the load masses together (:func:`~.plants.cases`). With a
variants file: N plants drawn, seeded, from the distributions it gives
(:func:`~.plants.load_variants`, ``config/robustness/uniform_30.yaml``). A case passes
when the run completes without a drive trip and its RMS of e_theta (21) is
within 2x of the same set's nominal value.

The results go to ``OUT/robustness.md``, ``.csv``, ``.json`` and
``robustness.png`` (each case's ratio to nominal against each varied factor,
failures marked). ``robustness.json`` holds the figures of :data:`KEPT` of each
case, so that a study of 10,000 plants holds a few numbers a plant in memory;
``OUT/points.jsonl`` has every figure of every case.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

from ..config import KNOWN_MOTOR_VALUES
from ..specs import StudySpec
from . import compare
from .jobs import make_job, run_jobs
from .plants import Variants, check_cases, plant_cases
from .results import plot_against, short_error, write_csv

__all__ = ["SETS", "LIMIT", "KEPT", "robustness"]

SETS = [s for s in compare.SETS if not s.endswith("_pi_current")]
"""The paper's four sets, the delay-line set and the PI baseline."""
LIMIT = 2.0
"""A case passes when its RMS is at most LIMIT x the nominal one."""

KEPT = (
    "rms_e_theta_rad",
    "max_abs_e_theta_rad",
    "rms_e_iq_A",
    "peak_phase_current_A",
    "error",
    "trip",
)
"""The figures of a case kept for the report (all of them are in ``points.jsonl``)."""


def _kept(r: dict) -> dict:
    return {k: r[k] for k in KEPT if k in r}


def _cell(r, nominal):
    if "error" in r:
        return short_error(r["error"]), False
    ratio = r["rms_e_theta_rad"] / nominal if nominal else math.nan
    return f"{r['rms_e_theta_rad']:.2e} ({ratio:.2f})", ratio <= LIMIT


def _table(table: dict, names, cases: dict, factors: dict):
    """The markdown rows, one CSV row per (set, case), and whether every case passed."""
    lines = ["| plant case | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    passed, rows = True, []
    for case in cases:
        cells = []
        for s in names:
            r = table[s][case]
            nom = table[s]["nominal"].get("rms_e_theta_rad", math.nan)
            text, ok = _cell(r, nom)
            passed &= ok
            cells.append(text if ok else f"**{text}**")
            ratio = r["rms_e_theta_rad"] / nom if "error" not in r and nom else None
            row = {"set": s, "case": case, **factors[case]}
            row.update(
                {
                    "rms_e_theta_rad": r.get("rms_e_theta_rad"),
                    "ratio_to_nominal": ratio,
                    "passed": ok,
                }
            )
            if "error" in r:
                row["error"] = r["error"]
            rows.append(row)
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return lines, rows, passed


def robustness(
    study: StudySpec,
    configs=None,
    variants: Variants | None = None,
    sets=SETS,
    config_dir=Path("config"),
) -> dict:
    """Run every set on every plant case; ``study.out/robustness.*``. Returns ``{"cases":
    {name: overrides}, "factors": {name: {label: factor}}, "results": {set: {case:
    figures}}, "passed": bool}``.

    ``variants``: a variants file (:func:`load_variants`) and its overrides, else the
    default cases; ``configs``: controller files to run instead of the paper's ``sets``
    from ``config_dir``.
    """
    out, echo = study.out, study.echo
    study = replace(study, mode="engine")  # every case in engine mode
    vary, factors, cases, spec = plant_cases(study, variants)
    files = (
        {Path(f).stem: Path(f) for f in configs}
        if configs
        else {s: Path(config_dir) / f"{s}.yaml" for s in sets}
    )
    check_cases(files, study.motor, cases)
    job_list = [
        make_job(f"{s}|{case}", study, path, None, ov)
        for s, path in files.items()
        for case, ov in cases.items()
    ]
    res = run_jobs(job_list, study, keep_going=True, desc="stepper robustness: ", keep=_kept)
    names = list(files)
    table = {s: {case: res[f"{s}|{case}"] for case in cases} for s in names}
    lines, rows, passed = _table(table, names, cases, factors)
    what = (
        f"{len(cases) - 1} plants drawn from {variants.path} (seed {spec['seed']}) and the "
        "nominal one"
        if variants is not None
        else f"{len(cases)} plants"
    )
    head = [
        f"# Robustness: {what} x {len(names)} sets, {study.duration_s:g} s each",
        "",
        f"RMS of e_theta (21) and, in brackets, its ratio to the set's "
        f"nominal value; a case passes without a trip and within {LIMIT:g}x. The "
        f"controller files are unchanged; only the plant differs: the controllers keep "
        f"the nominal motor's known values ({', '.join(KNOWN_MOTOR_VALUES)}) where a case "
        f"changes the motor's, a model mismatch on purpose.",
        "",
    ]
    verdict = ["", "All cases pass." if passed else "Cases in bold fail."]
    out.mkdir(parents=True, exist_ok=True)
    (out / "robustness.md").write_text("\n".join(head + lines + verdict) + "\n")
    plot = _write_rows(out, rows, list(vary), len(cases))
    doc = {"cases": cases, "factors": factors, "results": table, "passed": passed}
    (out / "robustness.json").write_text(json.dumps(doc, indent=2))
    if echo:
        echo("\n".join(lines + verdict))
        echo(
            f"table: {out / 'robustness.md'}, {out / 'robustness.csv'}"
            + (f", plot: {plot}" if plot else "")
        )
    return doc


def _write_rows(out: Path, rows: list, labels: list, n_cases: int):
    """``robustness.csv`` and ``robustness.png``; returns the plot's path or None."""
    for row in rows:  # a factor is 1 where the case leaves it nominal
        for label in labels:
            row.setdefault(label, 1.0)
    write_csv(
        out / "robustness.csv",
        rows,
        ["set", "case", *labels, "rms_e_theta_rad", "ratio_to_nominal", "passed", "error"],
    )
    return plot_against(
        out / "robustness.png",
        f"robustness: RMS e_theta (21) / nominal, {n_cases} plants",
        rows,
        labels,
        "ratio_to_nominal",
        "RMS of e_theta (21) / nominal [-]",
        group="set",
        xlabel="factor on {} [-]",
        nominal=dict.fromkeys(labels, 1.0),
        colours=compare.COLOURS,
        hline=(LIMIT, f"pass limit {LIMIT:g}x"),
    )
