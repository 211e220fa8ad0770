"""``stepper robustness``: controller sets on perturbed plants, controller files unchanged.

The controllers know only N_r, L0 and T* (section II); the plant they drive
may differ from the nominal ``config/motor.yaml``. Each case changes the
plant alone. By default: R, K_m, the load masses (bar and ball together, so J
and m g l together), the rotor inertia, D, the cogging torque and the
flux-harmonic ratios, each by -30 % and +30 % on its own, and the 8 corners of
+/-30 % on R, K_m and the load masses together (:func:`cases`). With a
variants file: N plants drawn, seeded, from the distributions it gives
(:func:`load_variants`, ``config/robustness/uniform_30.yaml``). A case passes
when the run completes without a drive trip and its RMS of e_theta (21) is
within 2x of the same set's nominal value.

The results go to ``OUT/robustness.md``, ``.csv``, ``.json`` and
``robustness.png`` (each case's ratio to nominal against each varied factor,
failures marked). ``robustness.json`` holds the figures of :data:`KEPT` of each
case, so that a study of 10,000 plants holds a few numbers a plant in memory;
``OUT/points.jsonl`` has every figure of every case.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml

from stepper_interfaces import contract as c

from ..config import (
    KNOWN_MOTOR_VALUES,
    load_param_file,
    load_run,
    validate_section,
    with_overrides,
)
from ..errors import ConfigError
from ..specs import StudySpec
from . import compare
from .jobs import make_job, run_jobs
from .results import plot_against, short_error, write_csv

__all__ = [
    "SETS",
    "LIMIT",
    "SCALED",
    "KEPT",
    "Variants",
    "cases",
    "load_variants",
    "draw",
    "plant_cases",
    "robustness",
]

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


SCALED = {
    "R": ("resistance_ohm",),
    "K_m": ("torque_constant_Nm_A",),
    "load masses": ("bar_mass_kg", "ball_mass_kg"),
    "rotor inertia": ("rotor_inertia_kg_m2",),
    "D": ("viscous_friction_Nm_s_rad",),
    "cogging": ("cogging_torques_Nm",),
    "flux harmonics": ("flux_harmonic_ratios",),
}
"""Each varied quantity of the default cases and the plant parameters it scales."""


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


def _overrides(nominal: dict, vary: dict, factors: dict) -> dict:
    out = {}
    for label, f in factors.items():
        out.update(_scaled(nominal, vary[label], f))
    return out


def _default_factors(change: float) -> dict[str, dict]:
    out = {"nominal": {}}
    for label in SCALED:
        for sign in (-1, 1):
            out[f"{label} {sign * change:+.0%}"] = {label: 1 + sign * change}
    for signs in itertools.product((-1, 1), repeat=3):
        name = ", ".join(f"{lab} {s * change:+.0%}" for lab, s in zip(("R", "K_m", "load"), signs))
        out["corner " + name] = {
            lab: 1 + s * change for lab, s in zip(("R", "K_m", "load masses"), signs)
        }
    return out


def cases(nominal: dict, change: float = 0.3) -> dict[str, dict]:
    """Case name -> plant overrides (``motor_plant.NAME`` keys) of the default study, the
    nominal case first."""
    return {name: _overrides(nominal, SCALED, f) for name, f in _default_factors(change).items()}


DISTRIBUTIONS = ("uniform", "normal")


def read_study_file(path):
    """The YAML document of a study's input file (a variants file, a tuning space), or
    :class:`ConfigError` in one line for a file that cannot be read or is not YAML."""
    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not YAML ({' '.join(str(exc).split())})") from None


def load_variants(path) -> dict:
    """A variants file, checked: ``samples``, ``seed`` and ``vary``, a map of labels to
    ``{parameters: [plant parameter, ...], uniform: [low, high]}`` or ``normal: [mean,
    std]``: the relative change x of the factor 1 + x that scales every parameter of the
    label at once (a normal draw is clipped to mean +/- 3 std). A bad entry raises
    :class:`ConfigError` naming it."""
    doc = read_study_file(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("vary"), dict) or not doc["vary"]:
        raise ConfigError(f"{path}: expected a map with 'vary' (labels to distributions)")
    samples, seed = doc.get("samples", 32), doc.get("seed", 0)
    if not isinstance(samples, int) or isinstance(samples, bool) or not 1 <= samples <= 100000:
        raise ConfigError(f"{path}: samples = {samples!r}, expected an integer in 1..100000")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"{path}: seed = {seed!r}, expected an integer >= 0")
    defaults = validate_section(c.PLANT)
    vary = {}
    for label, entry in doc["vary"].items():
        where = f"{path}: vary.{label}"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: expected a map with 'parameters' and a distribution")
        params = entry.get("parameters")
        if not isinstance(params, list) or not params:
            raise ConfigError(f"{where}.parameters: expected a list of plant parameters")
        for name in params:
            v = defaults.get(name) if isinstance(name, str) else None
            if isinstance(v, bool) or not isinstance(v, (int, float, list)):
                raise ConfigError(f"{where}.parameters: {name!r} is not a numeric plant parameter")
        dists = [d for d in DISTRIBUTIONS if d in entry]
        extra = set(entry) - {"parameters", *DISTRIBUTIONS}
        if len(dists) != 1 or extra:
            raise ConfigError(
                f"{where}: expected exactly one of {', '.join(DISTRIBUTIONS)}"
                + (f" (unknown key {sorted(extra)[0]!r})" if extra else "")
            )
        d = dists[0]
        v = entry[d]
        if (
            not isinstance(v, list)
            or len(v) != 2
            or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)
        ):
            raise ConfigError(f"{where}.{d}: expected two finite numbers, got {v!r}")
        lo, hi = (v[0], v[1]) if d == "uniform" else (v[0] - 3 * v[1], v[0] + 3 * v[1])
        if d == "uniform" and not lo < hi:
            raise ConfigError(f"{where}.uniform: low {lo:g} must be below high {hi:g}")
        if d == "normal" and not v[1] > 0:
            raise ConfigError(f"{where}.normal: std {v[1]:g} must be positive")
        if lo <= -1.0:
            raise ConfigError(
                f"{where}.{d}: a relative change down to {lo:g} makes the factor 1 + x "
                f"reach {1 + lo:g}; it must stay above 0"
            )
        vary[str(label)] = {"parameters": tuple(params), d: [float(x) for x in v]}
    return {"samples": samples, "seed": seed, "vary": vary}


def draw(spec: dict) -> dict[str, dict]:
    """The factors of ``spec``'s (:func:`load_variants`) plants: case name -> {label:
    factor}, ``nominal`` first, then ``variant000`` .. drawn with numpy's default
    generator seeded ``spec["seed"]``, one label after the other."""
    rng = np.random.default_rng(spec["seed"])
    out = {"nominal": {}}
    for i in range(spec["samples"]):
        f = {}
        for label, entry in spec["vary"].items():
            if "uniform" in entry:
                x = rng.uniform(*entry["uniform"])
            else:
                mean, std = entry["normal"]
                x = float(np.clip(rng.normal(mean, std), mean - 3 * std, mean + 3 * std))
            f[label] = 1.0 + float(x)
        out[f"variant{i:03d}"] = f
    return out


def _cell(r, nominal):
    if "error" in r:
        return short_error(r["error"]), False
    ratio = r["rms_e_theta_rad"] / nominal if nominal else math.nan
    return f"{r['rms_e_theta_rad']:.2e} ({ratio:.2f})", ratio <= LIMIT


class Variants(NamedTuple):
    """A variants file and what the command line overrides of it (None: the file's)."""

    path: Path
    samples: int | None = None
    seed: int | None = None


def plant_cases(study: StudySpec, variants: Variants | None = None):
    """``(vary, factors, cases, spec)``: the varied labels and the plant parameters each
    scales, the factors of every case by label, the overrides of every case, and the
    variants file's checked contents (None for the default cases)."""
    nominal = load_param_file(study.motor, (c.PLANT,))[c.PLANT]
    spec = None
    if variants is not None:
        spec = load_variants(variants.path)
        if variants.samples is not None:
            spec["samples"] = variants.samples
        if variants.seed is not None:
            spec["seed"] = variants.seed
        vary = {k: v["parameters"] for k, v in spec["vary"].items()}
        factors = draw(spec)
    else:
        vary, factors = SCALED, _default_factors(0.3)
    overrides = {name: _overrides(nominal, vary, f) for name, f in factors.items()}
    return vary, factors, overrides, spec


def _check_cases(files: dict, motor, cases: dict) -> None:
    """Every plant case refused here, before any run, if it is bad."""
    for path in files.values():
        base = load_run(path, motor)
        for name, ov in cases.items():
            try:
                with_overrides(base, ov)
            except ConfigError as exc:
                raise ConfigError(f"plant case {name}: {exc}") from None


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
    _check_cases(files, study.motor, cases)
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
