"""The plants a study runs on: the nominal plant of a motor file and its perturbations.

One idea, in one place, for every study: the quantities a study varies (:data:`SCALED`)
and how a factor scales them (:func:`scaled`), the default cases of ``stepper
robustness`` (each quantity by -/+30 % and the 8 corners, :func:`cases`), the default
envelope of ``stepper tune`` (:func:`default_envelope`), plants drawn from a variants
file (:func:`load_variants`, :func:`draw`, :func:`plant_cases`) and the study files
themselves (:func:`read_study_file`). compare's inferred rig, robustness, the envelope,
the filter map, sweep and tune take their plants from here. Every plant is a dict of
``motor_plant.NAME`` overrides of the motor file's values.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml

from stepper_interfaces import contract as c

from ..config import load_param_file, load_run, validate_section, with_overrides
from ..errors import ConfigError
from ..specs import StudySpec

__all__ = [
    "SCALED",
    "DISTRIBUTIONS",
    "scaled",
    "overrides",
    "default_factors",
    "cases",
    "default_envelope",
    "read_study_file",
    "load_variants",
    "draw",
    "Variants",
    "plant_cases",
    "check_cases",
]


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


def scaled(nominal: dict, names, factor: float) -> dict:
    """The ``motor_plant.NAME`` overrides that scale the plant values ``names`` of
    ``nominal`` by ``factor`` (a list element by element; of the flux-harmonic ratios, the
    harmonics, not the fundamental's 1)."""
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


def overrides(nominal: dict, vary: dict, factors: dict) -> dict:
    """The overrides of one plant: each label of ``factors`` scales the plant values
    ``vary`` gives it by its factor (:func:`scaled`)."""
    out = {}
    for label, f in factors.items():
        out.update(scaled(nominal, vary[label], f))
    return out


def default_factors(change: float) -> dict[str, dict]:
    """The factors of robustness's default cases by label: nominal, each quantity of
    :data:`SCALED` by -/+``change`` on its own, and the 8 corners on R, K_m and the load."""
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
    return {name: overrides(nominal, SCALED, f) for name, f in default_factors(change).items()}


DISTRIBUTIONS = ("uniform", "normal")
"""The distributions of a variants file's labels."""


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
        vary, factors = SCALED, default_factors(0.3)
    per_case = {name: overrides(nominal, vary, f) for name, f in factors.items()}
    return vary, factors, per_case, spec


def check_cases(files: dict, motor, cases: dict) -> None:
    """Every plant case refused here, before any run, if it is bad."""
    for path in files.values():
        base = load_run(path, motor)
        for name, ov in cases.items():
            try:
                with_overrides(base, ov)
            except ConfigError as exc:
                raise ConfigError(f"plant case {name}: {exc}") from None


def default_envelope(nominal: dict, change: float = 0.3) -> dict[str, dict]:
    """The default plants: nominal, the 8 corners of +/-``change`` on R, K_m and the load
    masses, and the load masses at 0.5x and 2x (``motor_plant.NAME`` overrides)."""
    factors = {"nominal": {}}
    labels = ("R", "K_m", "load masses")
    for signs in itertools.product((-1, 1), repeat=3):
        name = "corner " + ", ".join(f"{lab} {s * change:+.0%}" for lab, s in zip(labels, signs))
        factors[name] = {lab: 1 + s * change for lab, s in zip(labels, signs)}
    for f in (0.5, 2.0):
        factors[f"load masses x{f:g}"] = {"load masses": f}
    return {name: overrides(nominal, SCALED, f) for name, f in factors.items()}
