"""The paper's comparison: Tables II and III and the findings of section VII.

``stepper compare`` runs the paper's four sets, the delay-line set and the PI
baseline (plus the learning-position/PI-current variants that isolate the
effect of learning in the current loops) for 36 s each, analyses every bag
and writes ``report.md``: Tables II and III side by side with the paper,
the per-trial convergence of every set, current-error RMS, and each
qualitative finding of section VII with the numbers that confirm or
contradict it.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from .jobs import run_jobs

__all__ = ["PAPER", "SETS", "findings", "compare"]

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
]


def _fmt(x):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3e}"


def findings(res: dict) -> list[str]:
    """Section VII's qualitative findings, each with the measured numbers."""
    g = lambda name, key="rms_e_theta_rad": res[name][key] if name in res else math.nan
    out = []
    a5, a15, p3, p7 = (
        g(n)
        for n in (
            "adaptive_learning_n5",
            "adaptive_learning_n15",
            "repetitive_pade_m3",
            "repetitive_pade_m7",
        )
    )
    verdict = lambda ok: "**confirmed**" if ok else "**not confirmed**"
    out.append(
        f"More Fourier terms give a smaller residual error: N = 15 {a15:.3e} rad vs N = 5 "
        f"{a5:.3e} rad "
        f"-- {verdict(a15 < a5)}."
    )
    out.append(
        f"A higher Padé order gives a smaller residual error: m = 7 {p7:.3e} rad vs m = 3 "
        f"{p3:.3e} rad "
        f"-- {verdict(p7 < p3)}."
    )
    for key, label in (("rms_e_iq_A", "e_iq"), ("rms_e_id_A", "e_id")):
        x5, x15, y3, y7 = (
            g(n, key)
            for n in (
                "adaptive_learning_n5",
                "adaptive_learning_n15",
                "repetitive_pade_m3",
                "repetitive_pade_m7",
            )
        )
        out.append(
            f"Larger N or m give smaller current tracking errors ({label} RMS): N = 5 {x5:.3e} A, "
            f"N = 15 {x15:.3e} A; m = 3 {y3:.3e} A, m = 7 {y7:.3e} A -- "
            f"{verdict(x15 < x5 and y7 < y3)}."
        )
    pairs = [
        ("adaptive_learning_n15", "adaptive_learning_n15_pi_current"),
        ("repetitive_pade_m7", "repetitive_pade_m7_pi_current"),
        ("repetitive_delay", "repetitive_delay_pi_current"),
    ]
    parts, ok = [], True
    for learn, pi in pairs:
        if learn in res and pi in res:
            a, b = g(learn, "rms_e_iq_A"), g(pi, "rms_e_iq_A")
            parts.append(f"{learn} {a:.3e} A vs PI current loops {b:.3e} A")
            ok = ok and a < b
    out.append(
        "Learning in the current loops shrinks the current errors (e_iq RMS): "
        + "; ".join(parts)
        + f" -- {verdict(ok)}."
    )
    if "repetitive_pade_m7" in res:
        tr = [t["rms_e_theta_rad"] for t in res["repetitive_pade_m7"]["trials"]]
        worst = max(range(len(tr)), key=lambda i: tr[i]) + 1
        out.append(
            f"The Padé controller's first trial (t <= 4 s) is not its worst: trial 1 "
            f"{tr[0]:.3e} rad, "
            f"worst trial {worst} {max(tr):.3e} rad -- {verdict(worst != 1)}."
        )
        firsts = {
            n: res[n]["trials"][0]["rms_e_theta_rad"]
            for n in ("repetitive_delay", "adaptive_learning_n15")
            if n in res
        }
        if firsts:
            out.append(
                "Its first trial against the other learning controllers' first trials (the "
                "paper's point: "
                "no trial without learning): Padé m = 7 "
                f"{tr[0]:.3e} rad, "
                + ", ".join(f"{n} {v:.3e} rad" for n, v in firsts.items())
                + f" -- {verdict(all(tr[0] < v for v in firsts.values()))}."
            )
    if "repetitive_delay" in res:
        tr = [t["rms_e_theta_rad"] for t in res["repetitive_delay"]["trials"]]
        out.append(
            f"(For contrast, the delay-line scheme learns nothing in its first trial: trial 1 "
            f"{tr[0]:.3e} rad "
            f"is its worst: {max(tr) == tr[0]}.)"
        )
    ratio = a15 / p7 if p7 else math.nan
    out.append(
        f"Both learning controllers reach similar steady-state errors for large N and m: "
        f"adaptive N = 15 "
        f"{a15:.3e} rad, Padé m = 7 {p7:.3e} rad, ratio {ratio:.2f} -- "
        f"{verdict(0.5 <= ratio <= 2.0)} "
        f"(similar taken as within a factor 2)."
    )
    return out


def compare(
    out: Path,
    mode: str = "engine",
    duration: float = 36.0,
    motor="config/motor.yaml",
    jobs: int = 2,
    sets=SETS,
    config_dir: Path = CONFIG_DIR,
    echo=print,
    bags: bool = False,
) -> dict:
    """Run ``sets`` for ``duration`` s each; Tables II and III and the findings in
    ``out/report.md``, the figures in ``out/results.json``."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    bags = bags or mode != "engine"  # the node graph always records
    job_list = [
        (
            n,
            str(config_dir / f"{n}.yaml"),
            str(motor),
            mode,
            duration,
            str(out / "bags" / n) if bags else None,
            None,
        )
        for n in sets
    ]
    if bags:
        (out / "bags").mkdir(exist_ok=True)
    res = run_jobs(job_list, jobs, mode)
    wall = time.monotonic() - t0
    lines = [
        f"# Paper reproduction: {duration:g} s per set, mode {mode}",
        "",
        "RMS of e_theta over [32, 36] s, (21), on the measured position as the paper did.",
        "",
    ]
    tables = []
    for title, names in (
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
            "| set | measured [rad] | paper [rad] | measured / paper |",
            "|---|---|---|---|",
        ]
        for n in names:
            if n in res:
                m, p = res[n]["rms_e_theta_rad"], PAPER[n]
                t.append(f"| {n} | {m:.3e} | {p:.3e} | {m / p:.2f} |")
        tables.append("\n".join(t))
    lines += tables
    lines += [
        "",
        "## Every set",
        "",
        "| set | RMS e_theta [rad] | true position [rad] | trial 1 [rad] | RMS e_id [A] | RMS "
        "e_iq [A] | "
        "peak current [A] | wall [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n in sets:
        if n in res:
            r = res[n]
            lines.append(
                f"| {n} | {_fmt(r['rms_e_theta_rad'])} | {_fmt(r['rms_e_theta_true_rad'])} | "
                f"{_fmt(r['trials'][0]['rms_e_theta_rad'] if r['trials'] else None)} | "
                f"{_fmt(r['rms_e_id_A'])} | {_fmt(r['rms_e_iq_A'])} | "
                f"{r['peak_phase_current_A']:.2f} | "
                f"{r['wall_s']:.1f} |"
            )
    plot = _convergence_plot(res, sets, out / "convergence.png")
    lines += [
        "",
        "## Per-trial convergence",
        "",
        f"![per-trial RMS]({plot.name})",
        "",
        "| set | "
        + " | ".join(f"trial {i + 1}" for i in range(max(len(r['trials']) for r in res.values())))
        + " |",
        "|---|" + "---|" * max(len(r['trials']) for r in res.values()),
    ]
    for n in sets:
        if n in res:
            lines.append(
                f"| {n} | "
                + " | ".join(_fmt(t["rms_e_theta_rad"]) for t in res[n]["trials"])
                + " |"
            )
    lines += ["", "## Section VII, finding by finding", ""] + [f"- {f}" for f in findings(res)]
    lines += [
        "",
        f"All runs: {wall:.1f} s of wall time."
        + (
            f" Bags: `{out / 'bags'}`."
            if bags
            else " No bags (engine mode, compiled kernel); "
            "`stepper compare --bags` records one per set."
        ),
    ]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    (out / "results.json").write_text(json.dumps(res, indent=2))
    if echo:
        echo("\n\n".join(tables))
        echo("")
        for f in findings(res):
            echo("- " + f.replace("**", ""))
        echo(f"\nreport: {out / 'report.md'}  ({wall:.1f} s wall for {len(res)} runs)")
    return res


def _convergence_plot(res, sets, path):
    import matplotlib  # 0.9 s to import: only when the report is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5))
    for n in sets:
        if n in res:
            tr = res[n]["trials"]
            ax.semilogy(
                [t["trial"] for t in tr], [t["rms_e_theta_rad"] for t in tr], marker="o", label=n
            )
    ax.set_xlabel("trial (period T* = 4 s)")
    ax.set_ylabel("RMS e_theta per trial [rad]")
    ax.set_title("Per-trial convergence of every controller set")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
