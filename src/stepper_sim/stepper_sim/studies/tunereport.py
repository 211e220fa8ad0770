"""The outputs of ``stepper tune``: the chosen set, its figures and the report.

- ``tuned.yaml``: the chosen trial as a controller set in the format of ``config/``,
  every tuned value commented with the study, the trial, its objectives and the envelope;
- ``pareto.png``: the worst RMS of e_theta against the worst RMS of e_iq of every trial
  that ran on every plant, the front, the set's own values and the chosen trial marked; a
  trial that tripped is not drawn at the worst of the plants it did not trip on (that
  would put it left of the front), and the figure says how many there are;
- ``history.png``: each trial's worst e_theta and e_iq on log axes, with the best so far
  of the feasible trials;
- ``importance.png``: Optuna's PED-ANOVA importances of e_theta, of the feasible trials
  alone, with their count;
- ``report.md``: the front, and the set's own values against the chosen ones on every
  plant of the envelope, with the command that reproduces each figure.

The chosen trial of two objectives is the front's balanced one: the trial whose worse
objective, each divided by its best value on the front, is the smallest (min-max of the
normalised objectives); of one objective, the feasible trial of the smallest e_theta.
"""

from __future__ import annotations

import re
import shlex
import warnings
from pathlib import Path

from ..errors import RunError

__all__ = [
    "feasible",
    "reference",
    "pareto_front",
    "choose",
    "why_infeasible",
    "trial_values",
    "counted",
    "write_outputs",
]


def feasible(study) -> list:
    """The complete trials whose constraints all hold: no trip, the worst e_theta within
    its bound, and the worst e_iq within its bound where there is one."""
    import optuna

    return [
        t
        for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        if t.constraints and all(x <= 0 for x in t.constraints.values())
    ]


def counted(study) -> tuple[list, list]:
    """(the trials that count towards ``--trials``, the ones an interruption cut short and
    that were asked again)."""
    import optuna

    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)
    done = [t for t in study.get_trials(deepcopy=False) if t.state in states]
    cut = [t for t in done if t.user_attrs.get("interrupted")]
    return [t for t in done if not t.user_attrs.get("interrupted")], cut


def why_infeasible(t, plants: int) -> str:
    """Why a counted trial is not feasible, in words ("" when it is)."""
    if t.values is None:
        return t.user_attrs.get("error", "failed")
    why = []
    cons = t.constraints or {}
    if cons.get("trips", 0) > 0:
        why.append(f"tripped on {int(cons['trips'])} of {plants} plants")
    if cons.get("e_theta_over_bound_rad", 0) > 0 and not cons.get("trips", 0) >= plants:
        why.append("worst e_theta above its bound")
    if cons.get("e_iq_over_bound_A", 0) > 0 and not cons.get("trips", 0) >= plants:
        why.append("worst e_iq above --max-e-iq")
    if cons.get("phase_margin_under_bound_deg", 0) > 0:
        pm = t.user_attrs.get("worst_phase_margin_deg")
        at = "no crossover" if pm is None else f"{pm:.1f} deg"
        why.append(f"worst phase margin ({at}) below --min-phase-margin")
    return ", ".join(why)


def _worst(t, key: str):
    """A trial's worst RMS of e_theta or e_iq over the plants it ran on (None: none)."""
    got = t.user_attrs.get(f"worst_{key}")
    if got is None and t.values is not None:  # a study made before these were kept
        i = 0 if key == "e_theta" else 1
        got = t.values[i] if i < len(t.values) else None
    return got


def reference(study) -> dict:
    """The set's own values on every plant (:func:`~.tune._figures`), kept in the study."""
    return study.user_attrs["reference"]


def pareto_front(trials) -> list:
    """The trials no other of ``trials`` dominates (every objective at most, one less)."""

    def dominated(a, b):
        return all(y <= x for x, y in zip(a.values, b.values)) and a.values != b.values

    return [a for a in trials if not any(dominated(a, b) for b in trials)]


def choose(front: list):
    """The chosen trial of the front (see the module docstring)."""
    if len(front[0].values) == 1:
        return min(front, key=lambda t: (t.values[0], t.number))
    best = [min(t.values[i] for t in front) for i in range(2)]
    return min(front, key=lambda t: (max(v / b for v, b in zip(t.values, best)), t.number))


def write_outputs(study, setup, ref: dict) -> dict:
    """Write every output into ``setup.study.out``; returns the chosen trial's summary.
    :class:`RunError` when no trial is feasible (the report says why)."""
    out = Path(setup.study.out)
    ok = feasible(study)
    front = sorted(pareto_front(ok), key=lambda t: t.values[0]) if ok else []
    chosen = choose(front) if front else None
    files = [_pareto_png(out / "pareto.png", study, front, chosen, ref, setup)]
    files.append(_history_png(out / "history.png", study, setup))
    files += _importance_png(out / "importance.png", study)
    if chosen is not None:
        values = trial_values(chosen, setup.space)
        files.append(_tuned_yaml(out / "tuned.yaml", setup, study, chosen, values))
    else:
        (out / "tuned.yaml").unlink(missing_ok=True)  # no earlier choice left as if this one
    files.append(_report(out / "report.md", setup, study, front, chosen, ref))
    if chosen is None:
        raise RunError(f"{_none_feasible(study, setup)} (report: {out / 'report.md'})")
    return {"trial": chosen.number, "values": chosen.values, "files": [str(f) for f in files]}


def trial_values(trial, space: dict) -> dict:
    """A finished trial's ``node.param`` values (its parameters and the fixed ones)."""
    return {k: (d.fixed if d.fixed is not None else trial.params[k]) for k, d in space.items()}


def _none_feasible(study, setup) -> str:
    """Why no trial is feasible, in one line: how many failed each way, and which."""
    trials, _ = counted(study)
    reasons: dict[str, list] = {}
    for t in trials:
        for why in why_infeasible(t, len(setup.plants)).split(", "):
            reasons.setdefault(why or "?", []).append(t.number)
    parts = []
    for why, numbers in sorted(reasons.items(), key=lambda x: -len(x[1])):
        few = ", ".join(map(str, numbers[:6])) + (", ..." if len(numbers) > 6 else "")
        parts.append(f"{len(numbers)} {why} (trial{'s' if len(numbers) > 1 else ''} {few})")
    return (
        f"no feasible trial in {len(trials)}: "
        + "; ".join(parts)
        + ("; no tuned.yaml is written: narrow the space or the envelope, or loosen a bound")
    )


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def _tuned_yaml(path: Path, setup, study, trial, values: dict) -> Path:
    """The set's own file with the tuned values in place, each commented; a tuned value
    the file does not hold is added to its node's section."""
    objectives = ", ".join(
        f"{n} {v:.4g}"
        for n, v in zip(("worst RMS e_theta [rad]", "worst RMS e_iq [A]"), trial.values)
    )
    note = f"trial {trial.number} of {study.study_name}: {objectives}, {len(setup.plants)} plants"
    lines = Path(setup.config).read_text().splitlines()
    todo = dict(values)
    node, body = None, []
    for line in lines:  # the values the file holds, in place
        section = re.match(r"^(\w+):\s*$", line)
        node = section.group(1) if section else node
        m = re.match(r"^(\s+)(\w+):\s*([^#]*?)\s*(#.*)?$", line)
        key = f"{node}.{m.group(2)}" if m else None
        if key in todo:
            own = m.group(3)
            line = f"{m.group(1)}{m.group(2)}: {todo.pop(key)!r}"
            line = f"{line:<38} # tuned ({note}); the set's {own}"
        body.append(line)
    out = [
        f"# Tuned by `stepper tune` from {setup.config} on {setup.study.motor}: study "
        f"{study.study_name} in {setup.storage},",
        f"# {note}, no trip on any (the envelope: {', '.join(setup.plants)}).",
        f"# Run it as it is: stepper run --config {path} --motor {setup.study.motor}",
    ]
    for line in body:  # then the ones it does not, at the top of their node's section
        out.append(line)
        section = re.match(r"^(\w+):\s*$", line)
        node = section.group(1) if section else node
        if line.strip() == "ros__parameters:":
            for k in [k for k in todo if k.startswith(f"{node}.")]:
                out.append(f"    {k.partition('.')[2]}: {todo.pop(k)!r}  # tuned ({note})")
    path.write_text("\n".join(out) + "\n")
    return path


def _pareto_png(path: Path, study, front, chosen, ref, setup) -> Path:
    """Every trial that ran on every plant at its worst e_theta and e_iq: feasible (filled),
    above a bound (hollow); a trial that tripped is not drawn (its worst values leave out
    the plants it tripped on, which would put it left of the front), the count said."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trials, _ = counted(study)
    ok = {t.number for t in feasible(study)}
    ran = [t for t in trials if t.values is not None and _worst(t, "e_iq") is not None]
    tripped = [t for t in ran if (t.constraints or {}).get("trips", 0) > 0]
    fig, ax = plt.subplots(figsize=(7.5, 5))
    for group, style, label in (
        (
            [t for t in ran if t.number not in ok and t not in tripped],
            dict(marker="o", facecolors="none", edgecolors="0.5"),
            "ran on every plant, above a bound",
        ),
        ([t for t in ran if t.number in ok], dict(marker="o", color="C0"), "feasible trials"),
    ):
        if group:
            x = [_worst(t, "e_theta") for t in group]
            ax.scatter(x, [_worst(t, "e_iq") for t in group], s=16, label=label, **style)
    if len(front) > 1 or (front and len(front[0].values) > 1):
        pts = sorted((_worst(t, "e_theta"), _worst(t, "e_iq")) for t in front)
        ax.plot(*zip(*pts), "C1-", lw=1, label="Pareto front")
    if chosen is not None:
        ax.plot(
            _worst(chosen, "e_theta"),
            _worst(chosen, "e_iq"),
            "C3D",
            ms=9,
            label=f"chosen: trial {chosen.number}",
        )
    notes = []
    if not ref["trips"] and not ref["failed"]:
        ax.plot(ref["e_theta"], ref["e_iq"], "k*", ms=14, label="the set as its file has it")
    else:
        notes.append(
            f"the set as its file has it trips on {ref['trips']} of {len(setup.plants)} "
            "plants: not drawn"
        )
    if tripped:
        notes.append(
            f"{len(tripped)} of {len(trials)} trials tripped on a plant: not drawn (their "
            "worst values leave out the plants they tripped on)"
        )
    if notes:
        ax.text(
            0.01,
            0.01,
            "\n".join(notes),
            transform=ax.transAxes,
            fontsize=7.5,
            va="bottom",
            color="0.3",
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("worst RMS of e_theta over the envelope (21) [rad]")
    ax.set_ylabel("worst RMS of e_iq over the envelope [A]")
    ax.set_title(f"{setup.config.stem} on {Path(setup.study.motor).name}: {len(trials)} trials")
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _history_png(path: Path, study, setup) -> Path:
    """Each counted trial's worst e_theta and e_iq, in the order they were told, on log
    axes: feasible filled, infeasible grey (a trip: at the worst of the plants it ran on,
    marked x), and the best so far of the feasible trials."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trials, _ = counted(study)
    ok = {t.number for t in feasible(study)}
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for ax, key, unit in ((axes[0], "e_theta", "rad"), (axes[1], "e_iq", "A")):
        best, line = None, []
        for t in trials:
            v = _worst(t, key)
            if v is None:
                continue
            good = t.number in ok
            tripped = (t.constraints or {}).get("trips", 0) > 0
            ax.plot(
                t.number,
                v,
                "o" if good else ("x" if tripped else "o"),
                color="C0" if good else "0.6",
                ms=4,
                mfc=None if good else "none",
            )
            if good:
                best = v if best is None else min(best, v)
            line.append((t.number, best))
        pts = [(n, b) for n, b in line if b is not None]
        if pts:
            ax.step(*zip(*pts), where="post", color="C3", lw=1.2, label="best so far, feasible")
            ax.legend(fontsize=8, loc="upper right")
        ax.set_yscale("log")
        ax.set_ylabel(f"worst RMS {key} [{unit}]")
        ax.grid(True, which="both", alpha=0.3)
    axes[1].set_xlabel("trial (filled: feasible; hollow: above a bound; x: a trip)")
    axes[0].set_title(f"{setup.config.stem}: {len(trials)} trials, {len(ok)} feasible")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


MIN_IMPORTANCE_TRIALS = 8
"""Feasible trials below which no importance is drawn (PED-ANOVA's ranks mean little)."""


def _importance_png(path: Path, study) -> list[Path]:
    """Optuna's PED-ANOVA importances of the worst e_theta over the feasible trials alone
    (an infeasible trial's values are partial), with their count in the title; none, and
    no stale file, where fewer than :data:`MIN_IMPORTANCE_TRIALS` are feasible."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization import matplotlib as ovm

    ok = feasible(study)
    path.unlink(missing_ok=True)
    if len(ok) < MIN_IMPORTANCE_TRIALS:
        return []
    alone = optuna.create_study(directions=study.directions)
    alone.add_trials(ok)
    level = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # experimental plots; PED-ANOVA's note on its target
        try:
            ax = ovm.plot_param_importances(
                alone,
                evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
                target=lambda t: t.values[0],
                target_name="worst RMS e_theta [rad]",
            )
        except (ValueError, RuntimeError):
            return []
        finally:
            optuna.logging.set_verbosity(level)
    ax.set_title(f"importance for the worst RMS of e_theta: {len(ok)} feasible trials")
    fig = ax.figure
    fig.set_size_inches(8, 4.5)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def _report(path: Path, setup, study, front, chosen, ref) -> Path:
    ok = feasible(study)
    trials, cut = counted(study)
    motor = setup.study.motor
    bound, why = study.user_attrs.get("e_theta_bound", [None, ""])
    rules = ["no drive trip on any plant"]
    if bound is not None:
        rules.append(f"the worst RMS of e_theta at most {bound:.3g} rad ({why})")
    if setup.e_iq_bound() is not None:
        rules.append(f"the worst RMS of e_iq at most {setup.e_iq_bound():g} A")
    if setup.min_phase_margin is not None:
        rules.append(
            f"the worst phase margin of the loops, linearised on each plant, at least "
            f"{setup.min_phase_margin:g} deg"
        )
    again = (
        f" ({len(cut)} more cut short by an interruption, their values asked again)" if cut else ""
    )
    lines = [
        f"# Tuning {setup.config.stem} on {motor}",
        "",
        f"Study `{study.study_name}` in `{setup.storage}` (open it with `optuna-dashboard "
        f"{setup.storage}`): {len(trials)} trials{again}, {len(ok)} feasible; seed "
        f"{setup.seed}; {setup.study.duration_s:g} s runs on {len(setup.plants)} plants. "
        "Trial 0 is the set's own values for the searched parameters, with the space's "
        "fixed ones; \"own\" below is the set as its file has it. "
        f"A trial is feasible with {', '.join(rules[:-1]) + ' and ' if len(rules) > 1 else ''}"
        f"{rules[-1]}. \"bus\" counts the plants on which the drive hit its bus limit.",
        "",
        "| parameter | range | scale |",
        "|---|---|---|",
    ]
    for k, d in setup.space.items():
        rng = f"fixed {d.fixed:g}" if d.fixed is not None else f"[{d.low:.4g}, {d.high:.4g}]"
        lines.append(f"| {k} | {rng} | {'log' if d.log else 'linear'} |")
    lines += ["", "## The Pareto front of the feasible trials", ""]
    keys = [k for k, d in setup.space.items() if d.fixed is None]
    lines.append(
        "| trial | worst e_theta [rad] | worst e_iq [A] | bus | " + " | ".join(keys) + " |"
    )
    lines.append("|---" * (4 + len(keys)) + "|")
    for t in front[:15]:
        mark = " (chosen)" if chosen is not None and t.number == chosen.number else ""
        lines.append(
            f"| {t.number}{mark} | {_fmt(_worst(t, 'e_theta'))} | {_fmt(_worst(t, 'e_iq'))} | "
            f"{t.user_attrs.get('worst_bus', '-')} | "
            + " | ".join(_fmt(t.params[k]) for k in keys)
            + " |"
        )
    if len(ok) < MIN_IMPORTANCE_TRIALS:
        lines += [
            "",
            f"importance.png is not drawn: {len(ok)} feasible trials, fewer than "
            f"{MIN_IMPORTANCE_TRIALS} to rank the parameters on.",
        ]
    if chosen is None:
        lines += ["", _none_feasible(study, setup) + "."]
    else:
        lines += _against(setup, chosen, ref, path.parent / "tuned.yaml")
    path.write_text("\n".join(lines) + "\n")
    return path


def _value(v) -> str:
    """A value of a command line with the digits that matter (0.98, not 0.9799999999999999)."""
    return f"{v:.10g}" if isinstance(v, float) else str(v)


def _against(setup, chosen, ref, tuned: Path) -> list[str]:
    """The set's own values against the chosen trial's, on every plant, with the command
    of each of the chosen trial's figures."""
    lines = [
        "",
        f"## The set's own values against trial {chosen.number}, on every plant",
        "",
        "| plant | own e_theta [rad] | own e_iq [A] | tuned e_theta [rad] | tuned e_iq [A] "
        "| command |",
        "|---|---|---|---|---|---|",
    ]
    for plant, ov in setup.plants.items():
        own, mine = ref["runs"][plant], chosen.user_attrs["runs"][plant]
        cmd = ["stepper", "run", "--config", str(tuned), "--motor", str(setup.study.motor)]
        cmd += ["--mode", "engine", "--no-bag", "--duration", f"{setup.study.duration_s:g}"]
        for k, v in ov.items():
            cmd += ["--set", f"{k}={_value(v)}"]
        cell = lambda r, k: "trip" if "error" in r else _fmt(r[k])  # noqa: E731
        lines.append(
            f"| {plant} | {cell(own, 'e_theta')} | {cell(own, 'e_iq')} | "
            f"{cell(mine, 'e_theta')} | {cell(mine, 'e_iq')} | `{shlex.join(cmd)}` |"
        )
    return lines
