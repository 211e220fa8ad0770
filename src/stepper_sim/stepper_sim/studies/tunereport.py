"""The outputs of ``stepper tune``: the chosen set, its figures and the report.

- ``tuned.yaml``: the chosen trial as a controller set in the format of ``config/``,
  every tuned value commented with the study, the trial, its objectives and the envelope;
- ``pareto.png``: the worst RMS of e_theta against the worst RMS of e_iq of every trial,
  the front, the set's own values and the chosen trial marked;
- ``history.png`` and ``importance.png``: Optuna's own plots (PED-ANOVA importances);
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

__all__ = ["feasible", "reference", "pareto_front", "choose", "write_outputs"]


def feasible(study) -> list:
    """The complete trials whose constraints all hold (no trip; with one objective, the
    current noise within its bound)."""
    import optuna

    return [
        t
        for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        if t.constraints and all(x <= 0 for x in t.constraints.values())
    ]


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
    from .tune import trial_values

    out = setup.study.out
    ok = feasible(study)
    front = sorted(pareto_front(ok), key=lambda t: t.values[0]) if ok else []
    chosen = choose(front) if front else None
    files = [_pareto_png(out / "pareto.png", study, front, chosen, ref, setup)]
    files += _optuna_pngs(out, study)
    if chosen is not None:
        values = trial_values(chosen, setup.space)
        files.append(_tuned_yaml(out / "tuned.yaml", setup, study, chosen, values))
    files.append(_report(out / "report.md", setup, study, front, chosen, ref))
    if chosen is None:
        raise RunError(
            f"no feasible trial in {len(study.trials)}: each tripped on a plant of the "
            f"envelope (report: {out / 'report.md'}); narrow the space or the envelope"
        )
    return {"trial": chosen.number, "values": chosen.values, "files": [str(f) for f in files]}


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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [t for t in study.trials if t.values is not None and len(t.values) >= 1]
    ok = set(t.number for t in feasible(study))
    fig, ax = plt.subplots(figsize=(7.5, 5))
    for good, style in (
        (False, dict(marker="x", color="0.6")),
        (True, dict(marker="o", color="C0")),
    ):
        pts = [t for t in done if (t.number in ok) == good and len(t.values) > 1]
        if pts:
            ax.scatter(
                [t.values[0] for t in pts],
                [t.values[1] for t in pts],
                s=14,
                **style,
                label="feasible trials" if good else "infeasible (a trip)",
            )
    if len(front) and len(front[0].values) > 1:
        ax.plot(
            [t.values[0] for t in front],
            [t.values[1] for t in front],
            "C1-",
            lw=1,
            label="Pareto front",
        )
    if chosen is not None and len(chosen.values) > 1:
        ax.plot(*chosen.values, "C3D", ms=9, label=f"chosen: trial {chosen.number}")
    if not ref["trips"] and not ref["failed"]:
        ax.plot(ref["e_theta"], ref["e_iq"], "k*", ms=14, label="the set as its file has it")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("worst RMS of e_theta over the envelope (21) [rad]")
    ax.set_ylabel("worst RMS of e_iq over the envelope [A]")
    ax.set_title(f"{setup.config.stem} on {Path(setup.study.motor).name}: {len(done)} trials")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _optuna_pngs(out: Path, study) -> list[Path]:
    """Optuna's optimisation history and parameter importances of e_theta (PED-ANOVA:
    Optuna's own, no scikit-learn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization import matplotlib as ovm

    target = {"target": lambda t: t.values[0], "target_name": "worst RMS e_theta [rad]"}
    files = []
    level = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.ERROR)  # infeasible trials (inf) left out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # experimental plots; PED-ANOVA's note on its target
        for name, draw in (
            ("history.png", lambda: ovm.plot_optimization_history(study, **target)),
            (
                "importance.png",
                lambda: ovm.plot_param_importances(
                    study, evaluator=optuna.importance.PedAnovaImportanceEvaluator(), **target
                ),
            ),
        ):
            try:
                ax = draw()
            except (ValueError, RuntimeError):  # too few complete trials to plot
                continue
            fig = ax.figure
            fig.set_size_inches(8, 4.5)
            fig.tight_layout()
            fig.savefig(out / name, dpi=110)
            plt.close(fig)
            files.append(out / name)
    optuna.logging.set_verbosity(level)
    return files


def _report(path: Path, setup, study, front, chosen, ref) -> Path:
    ok = feasible(study)
    motor = setup.study.motor
    lines = [
        f"# Tuning {setup.config.stem} on {motor}",
        "",
        f"Study `{study.study_name}` in `{setup.storage}` (open it with `optuna-dashboard "
        f"{setup.storage}`): {len(study.trials)} trials, {len(ok)} feasible; seed "
        f"{setup.seed}; {setup.study.duration_s:g} s runs on {len(setup.plants)} plants. "
        "Trial 0 is the set's own values for the searched parameters, with the space's "
        "fixed ones; \"own\" below is the set as its file has it. "
        "A trial is feasible without a drive trip on any plant"
        + (
            f" and with the worst RMS of e_iq at most {setup.max_e_iq:g} A."
            if setup.objective == "theta"
            else "."
        ),
        "",
        "| parameter | range | scale |",
        "|---|---|---|",
    ]
    for k, d in setup.space.items():
        rng = f"fixed {d.fixed:g}" if d.fixed is not None else f"[{d.low:.4g}, {d.high:.4g}]"
        lines.append(f"| {k} | {rng} | {'log' if d.log else 'linear'} |")
    lines += ["", "## The Pareto front of the feasible trials", ""]
    keys = [k for k, d in setup.space.items() if d.fixed is None]
    lines.append("| trial | worst e_theta [rad] | worst e_iq [A] | " + " | ".join(keys) + " |")
    lines.append("|---" * (3 + len(keys)) + "|")
    for t in front[:15]:
        vals = list(t.values) + [None] * (2 - len(t.values))
        mark = " (chosen)" if chosen is not None and t.number == chosen.number else ""
        lines.append(
            f"| {t.number}{mark} | {_fmt(vals[0])} | {_fmt(vals[1])} | "
            + " | ".join(_fmt(t.params[k]) for k in keys)
            + " |"
        )
    if chosen is None:
        lines += ["", "No trial is feasible: every one tripped on a plant of the envelope."]
    else:
        lines += _against(setup, chosen, ref, path.parent / "tuned.yaml")
    path.write_text("\n".join(lines) + "\n")
    return path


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
            cmd += ["--set", f"{k}={v!r}".replace(" ", "")]
        cell = lambda r, k: "trip" if "error" in r else _fmt(r[k])  # noqa: E731
        lines.append(
            f"| {plant} | {cell(own, 'e_theta')} | {cell(own, 'e_iq')} | "
            f"{cell(mine, 'e_theta')} | {cell(mine, 'e_iq')} | `{shlex.join(cmd)}` |"
        )
    return lines
