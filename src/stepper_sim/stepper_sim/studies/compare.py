"""The paper's comparison: Tables II and III and the findings of section VII.

``stepper compare`` runs the paper's four sets, the delay-line set and the PI
baseline (plus the learning-position/PI-current variants that isolate the
effect of learning in the current loops) for 36 s each, analyses every bag
and writes ``report.md``: Tables II and III side by side with the paper,
the per-trial convergence of every set, current-error RMS, and each
qualitative finding of section VII with the numbers that confirm or
contradict it. Its section "What a bench adds" runs the paper's four sets again
with each effect of ``config/motor_bench.yaml`` alone (dead-time, friction,
encoder errors, Hall sensor errors, winding temperature) and all together, and
says how much of the gap between this simulation and the paper's rig each one
explains. Its section "From current-fed to full-order" runs the position law of each
paper set on the current-fed plant of refs. [10], [19] (``electrical: ideal_current``)
beside the full-order plant with PI current loops and with the paper's learning current
loops: the three steps of the paper's argument on one motor.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from stepper_interfaces import contract as c

from ..config import load_param_file
from ..specs import StudySpec
from .jobs import make_job, run_jobs
from .plants import SCALED, scaled

__all__ = [
    "PAPER",
    "SETS",
    "RIG",
    "BENCH_EFFECTS",
    "bench_overrides",
    "findings",
    "targets",
    "compare",
]

CONFIG_DIR = Path("config")
PAPER = {  # Tables II and III: RMS of e_theta over [32, 36] s [rad]
    "adaptive_learning_n5": 2.4e-3,
    "adaptive_learning_n15": 0.795e-3,
    "repetitive_pade_m3": 14.6e-3,
    "repetitive_pade_m7": 5e-3,
}
SETS = [
    "adaptive_learning_n5",
    "adaptive_learning_n15",
    "repetitive_pade_m3",
    "repetitive_pade_m7",
    "repetitive_delay",
    "pi_baseline",
    "adaptive_learning_n15_pi_current",
    "repetitive_pade_m7_pi_current",
    "repetitive_delay_pi_current",
    "adaptive_learning_n5_pi_current",
    "repetitive_pade_m3_pi_current",
]


RIG = {"motor_plant.pwm_mode": "switched", "motor_plant.computation_delay_samples": 1}
"""The rig-like variant: switched 4 kHz PWM and a one-sample computation delay (a DSP that
loads its PWM registers at the next period)."""
RIG_SETS = [
    "adaptive_learning_n5",
    "adaptive_learning_n15",
    "repetitive_pade_m3",
    "repetitive_pade_m7",
]
PI_CURRENT = {
    "adaptive_learning_n15": "adaptive_learning_n15_pi_current",
    "repetitive_pade_m7": "repetitive_pade_m7_pi_current",
    "repetitive_delay": "repetitive_delay_pi_current",
    "adaptive_learning_n5": "adaptive_learning_n5_pi_current",
    "repetitive_pade_m3": "repetitive_pade_m3_pi_current",
}
"""Each learning set and its twin with PI current loops."""

CURRENT_FED = {f"{c.PLANT}.electrical": "ideal_current"}
"""The current-fed variant of a set: its position law on the ideal-current plant of refs.
[10], [19], whose currents are the position loop's references."""


def _fed_name(set_name: str) -> str:
    return f"{set_name}@current_fed"


INFERRED_RIG_HZ = 20.0
"""The paper's speed-filter cut-off [Hz], with which its rig ran stably."""
INFERRED_RIG_LOAD = 1.01
"""The load-mass factor of the inferred rig: the lowest at which every paper set runs
without a trip with the paper's 20 Hz filter, on the default plant (Padé m = 7 trips at
1.00 at 4.64 s; ``stepper robustness --filter-map --cutoffs 20 --loads
1,1.01,1.02,...,1.1`` with the paper's sets, and runs without a trip up to 3x). A lower
bound on the rig's load that the paper's own filter implies, not a fit: the default
plant keeps its load."""


INFERRED = "@inferred_rig"
"""The suffix of a set's run on the inferred rig (not the default plant, nor its filter:
left out of the targets on the default plant)."""


def inferred_rig(motor) -> dict:
    """The overrides of the inferred rig on the plant of the file ``motor``: its load
    masses times :data:`INFERRED_RIG_LOAD`, the speed filter at :data:`INFERRED_RIG_HZ`."""
    nominal = load_param_file(motor, (c.PLANT,))[c.PLANT]
    loads = scaled(nominal, SCALED["load masses"], INFERRED_RIG_LOAD)
    return {**loads, f"{c.SPEED_FILTER}.bandwidth_hz": INFERRED_RIG_HZ}


def _fmt(x):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3e}"


def _verdict(ok: bool) -> str:
    return "**confirmed**" if ok else "**not confirmed**"


def _get(res, name, key="rms_e_theta_rad"):
    return res[name][key] if name in res and key in res[name] else math.nan


def _per(res, name, error, key="rms_harmonics"):
    """A periodic-part figure of ``error`` (e_theta_rad, e_id_A, e_iq_A) of a set."""
    return res.get(name, {}).get("periodic", {}).get(error, {}).get(key, math.nan)


def findings(res: dict) -> list[str]:
    """Section VII's findings, each with the total and the periodic-part figures.

    The current-loop findings are about what learning can remove: the periodic
    part of e_id, e_iq within the harmonics k <= 20 (``rms_harmonics``); the
    total periodic part and the total RMS are given too.
    """
    out = []
    a5, a15, p3, p7 = (_get(res, n) for n in PAPER)
    pa5, pa15, pp3, pp7 = (_per(res, n, "e_theta_rad", "rms_periodic") for n in PAPER)
    out.append(
        f"More Fourier terms give a smaller residual error: N = 15 {a15:.3e} rad "
        f"(periodic part {pa15:.3e}) vs N = 5 {a5:.3e} rad ({pa5:.3e}), ratio "
        f"{a15 / a5:.2f} (paper 0.33) -- {_verdict(a15 < a5)}."
    )
    out.append(
        f"A higher Padé order gives a smaller residual error: m = 7 {p7:.3e} rad "
        f"(periodic part {pp7:.3e}) vs m = 3 {p3:.3e} rad ({pp3:.3e}), ratio "
        f"{p7 / p3:.2f} (paper 0.34) -- {_verdict(p7 < p3)}."
    )
    for err, label in (("e_iq_A", "e_iq"), ("e_id_A", "e_id")):
        x5, x15, y3, y7 = (_per(res, n, err) for n in PAPER)
        t5, t15, u3, u7 = (_get(res, n, "rms_" + err) for n in PAPER)
        out.append(
            f"Larger N or m give smaller current tracking errors ({label}, periodic "
            f"part k <= 20 [total RMS]): N = 5 {x5:.3e} [{t5:.3e}] A, N = 15 {x15:.3e} "
            f"[{t15:.3e}] A; m = 3 {y3:.3e} [{u3:.3e}] A, m = 7 {y7:.3e} [{u7:.3e}] A "
            f"-- {_verdict(x15 < x5 and y7 < y3)}."
        )
    for err, label in (("e_iq_A", "e_iq"), ("e_id_A", "e_id")):
        parts, ok = [], True
        for learn, pi in PI_CURRENT.items():
            if learn in res and pi in res:
                a, b = _per(res, learn, err), _per(res, pi, err)
                ta, tb = (_per(res, n, err, "rms_periodic") for n in (learn, pi))
                parts.append(
                    f"{learn} {a:.3e} A vs PI current loops {b:.3e} A (whole periodic "
                    f"part {ta:.3e} vs {tb:.3e})"
                )
                ok = ok and a < b
        out.append(
            f"Learning in the current loops shrinks the current errors ({label}, "
            "periodic part k <= 20): " + "; ".join(parts) + f" -- {_verdict(ok)}."
        )
    if "repetitive_pade_m7" in res:
        tr = [t["rms_e_theta_rad"] for t in res["repetitive_pade_m7"]["trials"]]
        firsts = {
            n: res[n]["trials"][0]["rms_e_theta_rad"]
            for n in ("repetitive_delay", "adaptive_learning_n15", "adaptive_learning_n5")
            if n in res
        }
        out.append(
            "The Padé controller's first trial (t <= 4 s) is no longer the worst of the "
            f"compared controllers: Padé m = 7 {tr[0]:.3e} rad, "
            + ", ".join(f"{n} {v:.3e} rad" for n, v in firsts.items())
            + f" -- {_verdict(all(tr[0] < v for v in firsts.values()))}."
        )
    if "repetitive_delay" in res:
        tr = [t["rms_e_theta_rad"] for t in res["repetitive_delay"]["trials"]]
        out.append(
            f"(For contrast, the delay-line scheme learns nothing in its first trial: "
            f"trial 1 {tr[0]:.3e} rad is its worst: {max(tr) == tr[0]}.)"
        )
    ratio = a15 / p7 if p7 else math.nan
    out.append(
        f"Both learning controllers reach similar steady-state errors for large N and m: "
        f"adaptive N = 15 {a15:.3e} rad, Padé m = 7 {p7:.3e} rad, ratio {ratio:.2f} -- "
        f"{_verdict(0.5 <= ratio <= 2.0)} (similar taken as within a factor 2; the paper's own "
        "Tables give 0.795e-3 / 5e-3 = 0.16)."
    )
    return out


BENCH_EFFECTS = {
    "dead-time": ("dead_time_s",),
    "friction": ("coulomb_friction_Nm", "stribeck_friction_Nm"),
    "encoder errors": ("encoder_eccentricity_rad", "encoder_line_error_rad"),
    "Hall sensor errors": ("current_gain_error", "current_offset_drift_A"),
    "winding temperature": ("resistance_temp_coeff_1_K",),
}
"""Each effect of a bench and the plant parameters that switch it on."""


def bench_overrides(bench_file: Path) -> dict[str, dict]:
    """Effect -> plant overrides (``motor_plant.NAME``) with ``bench_file``'s values: each
    effect of :data:`BENCH_EFFECTS` alone, then ``"all together"``."""
    bench = load_param_file(bench_file, (c.PLANT,))[c.PLANT]
    out = {
        effect: {f"{c.PLANT}.{n}": bench[n] for n in names}
        for effect, names in BENCH_EFFECTS.items()
    }
    out["all together"] = {k: v for ov in list(out.values()) for k, v in ov.items()}
    return out


def _bench_name(set_name: str, effect: str) -> str:
    return f"{set_name}@{effect.replace(' ', '_')}"


def _bench_section(res: dict, effects) -> list[str]:
    """For each bench effect: Tables II and III, the ratio to the paper, the share of the
    gap to the paper it closes, and the per-trial convergence."""
    lines = [
        "",
        "## What a bench adds",
        "",
        "The paper's four sets on the default plant with each effect of "
        "`config/motor_bench.yaml` alone, at its datasheet-class value, then all together "
        "(never tuned to the paper's figures). *Gap closed*: (RMS with the effect - RMS "
        "without) / (paper - RMS without), the share of the difference to the paper's rig "
        "this effect explains; negative: it moves away from the rig.",
        "",
        "| effect | set | RMS e_theta [rad] | / paper | / without | gap closed | per-trial rise |",
        "|---|---|---|---|---|---|---|",
    ]
    for effect in effects:
        for n, paper in PAPER.items():
            r, base = res.get(_bench_name(n, effect)), res.get(n)
            if r is None or base is None or "rms_e_theta_rad" not in r:
                lines.append(f"| {effect} | {n} | {r.get('error', '--') if r else '--'} | | | | |")
                continue
            m, m0 = r["rms_e_theta_rad"], base["rms_e_theta_rad"]
            gap = (m - m0) / (paper - m0) if paper != m0 else math.nan
            rise = rising([t["rms_e_theta_rad"] for t in r["trials"]])
            lines.append(
                f"| {effect} | {n} | {m:.3e} | {m / paper:.2f} | {m / m0:.3f} | "
                f"{gap:+.1%} | {rise:.1%} |"
            )
    together = {n: res.get(_bench_name(n, "all together")) for n in PAPER}
    lines += ["", "Per-trial RMS of e_theta [rad] with every effect together:", ""]
    return lines + _trial_table({n: r for n, r in together.items() if r and "trials" in r})


def _current_fed_section(res: dict) -> list[str]:
    """From current-fed to full-order: each paper set's position law on the current-fed
    plant, on the full-order plant with PI current loops, and with the paper's learning
    current loops; RMS of e_theta and e_iq, the commands, and what the table shows."""
    cols = {n: (res.get(_fed_name(n)), res.get(PI_CURRENT[n]), res.get(n)) for n in PAPER}
    cols = {n: r for n, r in cols.items() if all(x and "rms_e_theta_rad" in x for x in r)}
    lines = [
        "",
        "## From current-fed to full-order",
        "",
        "The paper's argument in three steps, on one motor: a position law designed on a "
        "current-fed model (refs. [10], [19]) with the ideal currents it assumes "
        "(`electrical: ideal_current`: i_d = i_d*, i_q = i_q* at every instant); the same "
        "law on the full-order voltage-fed plant with PI current loops; and with the "
        "paper's learning current loops. RMS of e_theta over [32, 36] s (21), and of the "
        "current error e_iq (total, and its periodic part k <= 20 in brackets: the part "
        "learning can remove). On the current-fed plant the true e_iq is 0; its column "
        "shows what the current controller measures there: the Hall noise and the "
        "one-sample step of the reference.",
        "",
        "| position law | e_theta, current-fed [rad] | e_theta, PI current loops [rad] "
        "| e_theta, learning current loops [rad] | e_iq, current-fed [A] "
        "| e_iq, PI current loops [A] | e_iq, learning current loops [A] |",
        "|---|---|---|---|---|---|---|",
    ]
    for n, (fed, pi, learn) in cols.items():
        e_iq = [
            f"{_fmt(r['rms_e_iq_A'])} [{_fmt(_per(res, k, 'e_iq_A'))}]"
            for r, k in zip((fed, pi, learn), (_fed_name(n), PI_CURRENT[n], n))
        ]
        lines.append(
            f"| {n} | {fed['rms_e_theta_rad']:.3e} | {pi['rms_e_theta_rad']:.3e} | "
            f"{learn['rms_e_theta_rad']:.3e} | " + " | ".join(e_iq) + " |"
        )
    lines += ["", "Each column's command (engine mode, 36 s):", ""]
    for n in cols:
        lines += [
            f"- {n}: `stepper run --config config/{n}.yaml --set "
            f"{c.PLANT}.electrical=ideal_current`; `stepper run --config "
            f"config/{PI_CURRENT[n]}.yaml`; `stepper run --config config/{n}.yaml`"
        ]
    return (
        lines + ["", "What it shows:", ""] + [f"- {x}" for x in _current_fed_findings(res, cols)]
    )


MATERIAL = 0.05
"""A change of e_theta counts in the current-fed comparison above this share (5 %): the
runs are deterministic, but a smaller one is not a difference a rig would show."""


def _current_fed_findings(res: dict, cols: dict) -> list[str]:
    """The steps of the paper's argument, each set's figures and the verdicts (a change
    of e_theta counts above :data:`MATERIAL`)."""
    out, pi_costs, learning_helps, smaller, larger = [], [], [], [], []
    for n, (fed, pi, learn) in cols.items():
        f, p, m = (r["rms_e_theta_rad"] for r in (fed, pi, learn))
        ip, il = _per(res, PI_CURRENT[n], "e_iq_A"), _per(res, n, "e_iq_A")
        pi_costs.append(p > (1 + MATERIAL) * f)
        learning_helps.append(m < p / (1 + MATERIAL))
        (smaller if il < ip else larger).append(n)
        out.append(
            f"{n}: e_theta with PI current loops {p / f:.3f}x the current-fed plant's, with "
            f"the learning current loops {m / f:.3f}x; periodic e_iq (k <= 20) {il:.3e} A "
            f"with learning against {ip:.3e} A with PI ({il / ip:.2f}x)."
        )
    out.append(
        "Step 1, a current-fed design loses accuracy on the full-order plant with PI "
        f"current loops (e_theta more than {MATERIAL:.0%} above the current-fed plant's): "
        f"{sum(pi_costs)} of {len(cols)} sets -- {_verdict(any(pi_costs))}."
    )
    out.append(
        "Step 2, learning current loops win that accuracy back (e_theta more than "
        f"{MATERIAL:.0%} below PI's): {sum(learning_helps)} of {len(cols)} sets -- "
        f"{_verdict(any(learning_helps))}."
    )
    if not any(pi_costs):
        out.append(
            "On this plant the PI current loops of the `*_pi_current` sets follow i_q* "
            "closely enough that the current-fed assumption holds: the position error is "
            "the position law's (its Fourier terms or Padé order) and the encoder's, not "
            "the current loops'. What learning in the current loops changes is the "
            f"periodic e_iq: smaller than with PI for {', '.join(smaller) or 'no set'}, "
            f"larger for {', '.join(larger) or 'no set'} (for the Padé loops, their gain "
            "mu / (1 - beta) at the harmonics: the section on beta in docs/results.md)."
        )
    return out


def _trial_table(rows: dict) -> list[str]:
    """The markdown table of the per-trial RMS of e_theta of ``rows`` (label -> figures)."""
    n_tr = max((len(r["trials"]) for r in rows.values()), default=0)
    lines = [
        "| set | " + " | ".join(f"trial {i + 1}" for i in range(n_tr)) + " |",
        "|---|" + "---|" * n_tr,
    ]
    for n, r in rows.items():
        lines.append(
            f"| {n} | " + " | ".join(_fmt(t["rms_e_theta_rad"]) for t in r["trials"]) + " |"
        )
    return lines


def rising(trials: list[float]) -> float:
    """How far the per-trial RMS rises after its minimum, relative to it (0: never)."""
    k = min(range(len(trials)), key=lambda i: trials[i])
    return max(trials[k:]) / trials[k] - 1.0


def targets(res: dict) -> list[tuple[str, str, bool]]:
    """The targets on the default plant: (target, measured, met)."""
    a5, a15 = _get(res, "adaptive_learning_n5"), _get(res, "adaptive_learning_n15")
    p3, p7 = _get(res, "repetitive_pade_m3"), _get(res, "repetitive_pade_m7")
    rows = [
        ("adaptive N = 15 at most 1.0e-3 rad", f"{a15:.3e} rad", a15 <= 1.0e-3),
        ("N = 15 / N = 5 at most 0.5", f"{a15 / a5:.2f}", a15 / a5 <= 0.5),
        ("m = 7 / m = 3 at most 0.5", f"{p7 / p3:.2f}", p7 / p3 <= 0.5),
    ]
    learning = [
        n
        for n in res
        if not n.startswith("pi_baseline") and "trials" in res[n] and not n.endswith(INFERRED)
    ]
    rises = {n: rising([t["rms_e_theta_rad"] for t in res[n]["trials"]]) for n in learning}
    worst = max(rises, key=rises.get)
    pi = ""
    if "pi_baseline" in res:
        pi_rise = rising([t["rms_e_theta_rad"] for t in res["pi_baseline"]["trials"]])
        pi = (
            f"; the PI baseline, which does not learn, rises {pi_rise:.1%} after trial 1, "
            "whose reference starts from rest"
        )
    rows.append(
        (
            "no learning set's per-trial RMS rises more than 10 % above its minimum after it",
            f"largest rise {rises[worst]:.1%} ({worst}){pi}",
            rises[worst] <= 0.10,
        )
    )
    for learn, pi in PI_CURRENT.items():
        if learn in res and pi in res:
            a, b = _per(res, learn, "e_iq_A"), _per(res, pi, "e_iq_A")
            rows.append(
                (
                    f"{learn}: learning current loops below PI current loops on the "
                    "periodic e_iq (k <= 20)",
                    f"{a:.3e} vs {b:.3e} A",
                    a < b,
                )
            )
    return rows


def compare(
    study: StudySpec,
    sets=SETS,
    config_dir: Path = CONFIG_DIR,
    bags: bool = False,
    rig=True,
    bench=True,
    current_fed=True,
) -> dict:
    """Run ``sets`` for ``study.duration_s`` each (and, with ``rig``, the rig-like variant
    of the paper's sets; with ``bench``, the paper's sets with each effect of
    ``config_dir/motor_bench.yaml`` and all together; with ``current_fed``, the paper's
    sets on the current-fed plant); Tables II and III, the findings, the targets, what a
    bench adds and the step from current-fed to full-order in ``study.out/report.md``,
    the figures in ``study.out/results.json``."""
    out, mode, duration, echo = study.out, study.mode, study.duration_s, study.echo
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    bags = bags or mode != "engine"  # the node graph always records
    bench_file = Path(config_dir) / "motor_bench.yaml"
    effects = bench_overrides(bench_file) if bench and bench_file.exists() else {}
    variants = _variants(sets, study.motor, rig, effects, current_fed)
    job_list = [
        make_job(name, study, config_dir / f"{n}.yaml", out / "bags" / name if bags else None, ov)
        for name, n, ov in variants
    ]
    if bags:
        (out / "bags").mkdir(exist_ok=True)
    res = run_jobs(job_list, study, desc="stepper compare: ")
    names = [name for name, _, _ in variants if "@" not in name]
    wall = time.monotonic() - t0
    tables = _tables(res)
    found, goals = findings(res), targets(res)
    lines = [
        f"# Paper reproduction: {duration:g} s per set, mode {mode}",
        "",
        "RMS of e_theta over [32, 36] s, (21), on the measured position as the paper did. "
        "Rows ending in `_rig`: switched 4 kHz PWM and a one-sample computation delay. "
        f"Inferred rig: the paper's {INFERRED_RIG_HZ:g} Hz speed filter on the load masses "
        f"x {INFERRED_RIG_LOAD:g}, the lightest load on which every paper set runs without "
        "a trip with that filter (a lower bound on the rig's load).",
        "",
        *tables,
        *_every_set(res, names),
        *_convergence(res, names, out),
        *(_bench_section(res, effects) if effects else []),
        *(_current_fed_section(res) if current_fed else []),
        "",
        "## Section VII, finding by finding",
        "",
        *(f"- {f}" for f in found),
        "",
        "## Targets on the default plant",
        "",
        "| target | measured | met |",
        "|---|---|---|",
        *(f"| {t} | {m} | {'yes' if ok else '**no**'} |" for t, m, ok in goals),
        "",
        f"All runs: {wall:.1f} s of wall time."
        + (
            f" Bags: `{out / 'bags'}`."
            if bags
            else " No bags (engine mode); `stepper compare --bags` records one per set."
        ),
    ]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    (out / "results.json").write_text(json.dumps(res, indent=2))
    if echo:
        echo("\n\n".join(tables))
        echo("")
        for f in found:
            echo("- " + f.replace("**", ""))
        echo("")
        for t, m, ok in goals:
            echo(f"target: {t}: {m} -- {'met' if ok else 'NOT MET'}")
        echo(f"\nreport: {out / 'report.md'}  ({wall:.1f} s wall for {len(res)} runs)")
    return res


def _variants(sets, motor, rig: bool, effects: dict, current_fed: bool) -> list[tuple]:
    """(run name, set name, overrides or None) of every run of :func:`compare`."""
    variants = [(n, n, None) for n in sets]
    if rig:
        variants += [(f"{n}_rig", n, RIG) for n in RIG_SETS if n in sets]
        inferred = inferred_rig(motor)
        variants += [(f"{n}{INFERRED}", n, inferred) for n in RIG_SETS if n in sets]
    variants += [
        (_bench_name(n, effect), n, ov)
        for effect, ov in effects.items()
        for n in PAPER
        if n in sets
    ]
    if current_fed:
        variants += [(_fed_name(n), n, CURRENT_FED) for n in PAPER if n in sets]
    return variants


def _tables(res: dict) -> list[str]:
    """Tables II and III, measured and rig-like against the paper, one string each."""
    tables = []
    for title, table in (
        (
            "Table II -- adaptive learning control",
            ["adaptive_learning_n5", "adaptive_learning_n15"],
        ),
        (
            "Table III -- Padé repetitive learning control",
            ["repetitive_pade_m3", "repetitive_pade_m7"],
        ),
    ):
        t = [
            f"## {title}",
            "",
            "| set | measured [rad] | rig-like [rad] | inferred rig, 20 Hz [rad] | paper [rad] "
            "| measured / paper |",
            "|---|---|---|---|---|---|",
        ]
        for n in table:
            if n in res:
                m, p = res[n]["rms_e_theta_rad"], PAPER[n]
                rig, inferred = (_fmt(_get(res, n + x)) for x in ("_rig", INFERRED))
                t.append(f"| {n} | {m:.3e} | {rig} | {inferred} | {p:.3e} | {m / p:.2f} |")
        tables.append("\n".join(t))
    return tables


def _every_set(res: dict, names) -> list[str]:
    """The table of every set: RMS and periodic parts of the errors, peak current."""
    lines = [
        "",
        "## Every set",
        "",
        "Periodic part: the synchronous average over the last periods "
        "(`stepper analyze`), its harmonics k <= 20 in brackets.",
        "",
        "| set | RMS e_theta [rad] | periodic e_theta [rad] | trial 1 [rad] | RMS e_id [A] "
        "| periodic e_id [A] | RMS e_iq [A] | periodic e_iq [A] | peak current [A] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for n in names:
        r = res[n]
        per = lambda e: f"{_fmt(_per(res, n, e, 'rms_periodic'))} ({_fmt(_per(res, n, e))})"
        lines.append(
            f"| {n} | {_fmt(r['rms_e_theta_rad'])} | {per('e_theta_rad')} | "
            f"{_fmt(r['trials'][0]['rms_e_theta_rad'])} | {_fmt(r['rms_e_id_A'])} | "
            f"{per('e_id_A')} | {_fmt(r['rms_e_iq_A'])} | {per('e_iq_A')} | "
            f"{r['peak_phase_current_A']:.2f} |"
        )
    return lines


def _convergence(res: dict, names, out: Path) -> list[str]:
    """The per-trial RMS of every set: ``convergence.png`` and its table."""
    plot = _convergence_plot(res, names, out / "convergence.png")
    head = ["", "## Per-trial convergence", "", f"![per-trial RMS]({plot.name})", ""]
    return head + _trial_table({n: res[n] for n in names})


COLOURS = dict(zip(SETS, ("C0", "C1", "C2", "C3", "C4", "0.35", "C5", "C6", "C8", "C9", "k")))
"""Each set's colour in the figures (matplotlib's cycle, grey for the PI baseline); its
rig-like variant is drawn dashed in the same colour."""


def _convergence_plot(res, sets, path):
    import matplotlib  # only when the report is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 5.5))
    for n in sets:
        if n not in res or "trials" not in res[n]:
            continue
        base = n.removesuffix("_rig")
        rig = base != n
        tr = res[n]["trials"]
        ax.semilogy(
            [t["trial"] for t in tr],
            [t["rms_e_theta_rad"] for t in tr],
            color=COLOURS.get(base, "k"),
            ls="--" if rig else "-",
            marker="o",
            mfc="none" if rig else None,
            lw=1.2,
            label=n,
        )
    last = max((len(r["trials"]) for r in res.values() if "trials" in r), default=9)
    for n, value in PAPER.items():  # the paper's Tables II and III: RMS over [32, 36] s
        if n in res:
            ax.plot(last, value, marker="*", ms=13, color=COLOURS[n], mec="k", ls="none")
    ax.plot(
        [], [], marker="*", ms=11, color="w", mec="k", ls="none", label="paper (Tables II, III)"
    )
    ax.set_xlabel("trial (period T* = 4 s); the last is the window [32, 36] s of (21)")
    ax.set_ylabel("RMS of e_theta over the trial [rad]")
    ax.set_title("Per-trial convergence of every controller set; dashed: rig-like")
    ax.grid(True, which="both", alpha=0.3)
    # beside the axes: inside, it covered the paper's stars at the last trial
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
