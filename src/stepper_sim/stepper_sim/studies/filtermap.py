"""``stepper robustness --filter-map``: the load inertia against the speed filter's cut-off.

The paper leaves the speed filter's cut-off open (its ref. [21] used 20 Hz); the
controller gains stay the paper's. This study runs every set on a grid of load-mass
factors (J and m g l together) and cut-offs, and records in each cell whether the drive
tripped, the RMS of e_theta (21) and the RMS of e_iq. A cell passes without a trip and
within 2x of the same set's RMS on the nominal load at the same cut-off.

The cut-off it recommends is the one whose passing load range, for every set at once,
is the widest: the contiguous run of load factors around nominal where every set
passes, measured as the ratio of its ends (the lowest cut-off of the widest, which lets
the least encoder noise into i_q*). Next to it the table gives, on the default plant,
the RMS of e_theta and of e_iq at each cut-off: the price of a wider filter in current
noise.

The results go to ``OUT/filter_map.md``, ``.csv``, ``.json`` and ``filter_map.png``
(heat maps: one column per set, RMS of e_theta and of e_iq, trips marked).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

from stepper_interfaces import contract as c

from ..config import load_param_file
from ..specs import StudySpec
from .jobs import make_job, run_jobs
from .plants import SCALED, scaled
from .results import write_csv
from .robustness import SETS

__all__ = [
    "LOADS",
    "CUTOFFS_HZ",
    "widest_range",
    "choose_cutoff",
    "load_edges",
    "filter_map",
    "predict_cells",
    "margin_counts",
    "margin_lines",
]

LOADS = (0.25, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0)
"""Factors on the load masses (J and m g l of the load together)."""
CUTOFFS_HZ = (20.0, 25.0, 30.0, 35.0, 40.0, 50.0, 60.0, 80.0, 100.0, 120.0, 160.0)
"""Speed-filter cut-offs f_c [Hz] (the radius of its Butterworth pole pattern)."""
LIMIT = 2.0
"""A cell passes within LIMIT x the set's RMS on the nominal load at its cut-off."""


def widest_range(passes: dict[float, bool]) -> tuple[float, float] | None:
    """The contiguous run of load factors around nominal (1) where ``passes`` holds:
    (lowest, highest), or None if nominal itself fails."""
    loads = sorted(passes)
    if not passes.get(1.0):
        return None
    i = j = loads.index(1.0)
    while i > 0 and passes[loads[i - 1]]:
        i -= 1
    while j < len(loads) - 1 and passes[loads[j + 1]]:
        j += 1
    return loads[i], loads[j]


def choose_cutoff(ranges: dict, cutoffs) -> float | None:
    """The lowest cut-off of the widest load range (``ranges``: cut-off -> (lo, hi) or
    None), or None where no cut-off has a range that holds."""
    width = {fc: (rng[1] / rng[0] if rng else 0.0) for fc, rng in ranges.items()}
    widest = max(width.values(), default=0.0)
    return min(fc for fc in cutoffs if width[fc] == widest) if widest else None


def load_edges(loads):
    """The edges of the map's cells along the load axis, halfway between the loads on a
    log axis (so that 1 -> 1.01 is narrow and 2 -> 3 wide, as their values are)."""
    import numpy as np

    logs = np.log(np.asarray(loads, float))
    mid = (logs[1:] + logs[:-1]) / 2 if len(logs) > 1 else np.array([])
    first = logs[0] - (mid[0] - logs[0] if len(mid) else 0.1)
    last = logs[-1] + (logs[-1] - mid[-1] if len(mid) else 0.1)
    return np.exp(np.concatenate([[first], mid, [last]]))


def filter_map(
    study: StudySpec,
    configs=None,
    sets=SETS,
    config_dir=Path("config"),
    loads=LOADS,
    cutoffs=CUTOFFS_HZ,
) -> dict:
    """Run every set on every (load factor, cut-off) cell; ``study.out/filter_map.*``.
    Returns ``{"cells": {set: {cutoff: {load: figures}}}, "ranges": {cutoff: (lo, hi) or
    None}, "chosen_hz": cutoff}``."""
    out, echo = study.out, study.echo
    study = replace(study, mode="engine")
    files = (
        {Path(f).stem: Path(f) for f in configs}
        if configs
        else {s: Path(config_dir) / f"{s}.yaml" for s in sets}
    )
    nominal = load_param_file(study.motor, (c.PLANT,))[c.PLANT]
    jobs, where = [], {}
    for s, path in files.items():
        for fc in cutoffs:
            for load in loads:
                name = f"{s}|{fc:g} Hz|load {load:g}"
                ov = {
                    **scaled(nominal, SCALED["load masses"], load),
                    f"{c.SPEED_FILTER}.bandwidth_hz": fc,
                }
                jobs.append(make_job(name, study, path, None, ov))
                where[name] = (s, fc, load)
    res = run_jobs(jobs, study, keep_going=True, desc="stepper filter map: ")
    predicted = predict_cells(jobs, study)
    cells: dict = {s: {fc: {} for fc in cutoffs} for s in files}
    for name, r in res.items():
        s, fc, load = where[name]
        cells[s][fc][load] = {**r, "predicted": predicted[name]}
    rows, ranges = _judge(cells, loads, cutoffs)
    chosen = choose_cutoff(ranges, cutoffs)
    doc = {
        "loads": list(loads),
        "cutoffs_hz": list(cutoffs),
        "cells": {
            s: {_k(fc): {_k(ld): r for ld, r in v.items()} for fc, v in m.items()}
            for s, m in cells.items()
        },
        "ranges": {_k(fc): ranges[fc] for fc in cutoffs},
        "chosen_hz": chosen,
    }
    _write(out, doc, rows)
    if echo:
        echo((out / "filter_map.md").read_text())
        files = ", ".join(str(out / f"filter_map.{x}") for x in ("md", "csv", "json", "png"))
        echo(f"report: {files}")
    return doc


def _predict_job(job) -> tuple:
    """(name, :func:`~stepper_sim.studies.loops.predict` of the job's parameters); runs in
    a Dask worker."""
    from .jobs import job_spec
    from .loops import predict

    return job[0], predict(job_spec(job).params)


def predict_cells(jobs, study: StudySpec) -> dict:
    """{job name: its linearised prediction} of every cell, on the study's Dask cluster."""
    from .jobs import cluster

    with cluster(study.workers, study.scheduler) as client:
        return dict(client.gather(client.map(_predict_job, jobs, pure=False)))


MARGIN_TRIPS_DEG = 0.0
"""A speed-loop phase margin at or below which the linearised loop predicts a trip."""


def margin_counts(doc: dict) -> dict:
    """{set: {"cells", "tripped", "by_margin", "by_stability"}}: of a filter map's cells,
    how many tripped, and in how many the speed loop's phase margin (a trip where it is at
    most :data:`MARGIN_TRIPS_DEG`) and the closed graph's stability predict the outcome."""
    out = {}
    for s, per in doc["cells"].items():
        n = tripped = by_margin = by_stability = 0
        for loads in per.values():
            for r in loads.values():
                pred = r["predicted"]
                trip = bool(r.get("trip"))
                pm = pred["speed_phase_margin_deg"]
                n += 1
                tripped += trip
                by_margin += trip == (pm is None or pm <= MARGIN_TRIPS_DEG)
                by_stability += trip == (not pred["stable"])
        out[s] = {
            "cells": n,
            "tripped": tripped,
            "by_margin": by_margin,
            "by_stability": by_stability,
        }
    return out


def margin_lines(doc: dict) -> list[str]:
    """The filter map's cells against the speed loop's phase margin, as markdown: a count
    a set, then a grid a set (cut-off by load factor: the margin, and T where the run
    tripped; * where the margin predicts wrong)."""
    counts = margin_counts(doc)
    lines = [
        "## The speed loop's phase margin against the outcome",
        "",
        "Each cell's speed loop linearised at the reference's mean angle (`stepper loops`): "
        f"a phase margin at most {MARGIN_TRIPS_DEG:g} deg predicts a trip; so does an "
        "unstable closed graph (every loop closed).",
        "",
        "| set | cells | tripped | predicted right by the margin | by the closed graph |",
        "|---|---|---|---|---|",
    ]
    for s, k in counts.items():
        lines.append(
            f"| {s} | {k['cells']} | {k['tripped']} | {k['by_margin']} | {k['by_stability']} |"
        )
    loads = [_k(x) for x in doc["loads"]]
    for s, per in doc["cells"].items():
        lines += [
            "",
            f"{s}: speed-loop phase margin [deg] by cut-off [Hz] (rows) and load factor "
            "(columns); T: tripped; *: the margin predicts wrong",
            "",
            "| cut-off | " + " | ".join(loads) + " |",
            "|---" * (1 + len(loads)) + "|",
        ]
        for fc, cells in per.items():
            row = []
            for ld in loads:
                r = cells[ld]
                pm = r["predicted"]["speed_phase_margin_deg"]
                trip = bool(r.get("trip"))
                wrong = trip != (pm is None or pm <= MARGIN_TRIPS_DEG)
                row.append(f"{_fmt(pm)}{' T' if trip else ''}{' *' if wrong else ''}")
            lines.append(f"| {fc} | " + " | ".join(row) + " |")
    return lines


def _k(x: float) -> str:
    return f"{x:g}"


def _judge(cells: dict, loads, cutoffs):
    """One row a cell, and for each cut-off the load range where every set passes."""
    ranges, rows = {}, []
    for fc in cutoffs:
        every = dict.fromkeys(loads, True)
        for s, by_fc in cells.items():
            base = by_fc[fc].get(1.0, {}).get("rms_e_theta_rad")
            for load in loads:
                r = by_fc[fc][load]
                ok = "error" not in r and base is not None and r["rms_e_theta_rad"] <= LIMIT * base
                every[load] &= ok
                rows.append(
                    {
                        "set": s,
                        "cutoff_hz": fc,
                        "load_factor": load,
                        "trip": "error" in r and bool(r.get("trip")),
                        "rms_e_theta_rad": r.get("rms_e_theta_rad"),
                        "rms_e_iq_A": r.get("rms_e_iq_A"),
                        "ratio_to_nominal_load": r["rms_e_theta_rad"] / base
                        if "error" not in r and base
                        else None,
                        "passed": ok,
                        "error": r.get("error"),
                    }
                )
        ranges[fc] = widest_range(every)
    return rows, ranges


def _fmt(x):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3g}"


def _write(out: Path, doc: dict, rows: list):
    out.mkdir(parents=True, exist_ok=True)
    (out / "filter_map.json").write_text(json.dumps(doc, indent=2))
    columns = ["set", "cutoff_hz", "load_factor", "trip", "rms_e_theta_rad", "rms_e_iq_A"]
    write_csv(out / "filter_map.csv", rows, columns + ["ratio_to_nominal_load", "passed", "error"])
    cells, loads, cutoffs, chosen = doc["cells"], doc["loads"], doc["cutoffs_hz"], doc["chosen_hz"]
    names = list(cells)
    lines = [
        "# Load masses against the speed filter's cut-off",
        "",
        f"Every set on load factors {', '.join(map(_k, loads))} and cut-offs "
        f"{', '.join(map(_k, cutoffs))} Hz; the controller gains are the paper's. A cell "
        f"passes without a trip and within {LIMIT:g}x of the set's RMS of e_theta on the "
        "nominal load at the same cut-off.",
        "",
        "| cut-off [Hz] | load range where every set passes | width (hi / lo) | "
        + " | ".join(f"{s}: e_theta [rad] / e_iq [A] at load 1" for s in names)
        + " |",
        "|---" * (3 + len(names)) + "|",
    ]
    for fc in cutoffs:
        rng = doc["ranges"][_k(fc)]
        span = f"{rng[0]:g} .. {rng[1]:g}" if rng else "none"
        wid = f"{rng[1] / rng[0]:.2f}" if rng else "0"
        nom = [
            f"{_fmt(r.get('rms_e_theta_rad'))} / {_fmt(r.get('rms_e_iq_A'))}"
            for r in (cells[s][_k(fc)]["1"] for s in names)
        ]
        mark = " **(chosen)**" if fc == chosen else ""
        lines.append(f"| {fc:g}{mark} | {span} | {wid} | " + " | ".join(nom) + " |")
    lines += [
        "",
        f"Chosen: {chosen:g} Hz, the lowest cut-off of the widest load range."
        if chosen is not None
        else "No load range holds: at no cut-off does every set pass on the nominal load, "
        "so no cut-off is chosen.",
    ]
    if all("predicted" in r for per in cells.values() for v in per.values() for r in v.values()):
        lines += ["", *margin_lines(doc)]
    (out / "filter_map.md").write_text("\n".join(lines) + "\n")
    _plot(out / "filter_map.png", doc)


def _plot(path, doc: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cells, loads, cutoffs = doc["cells"], doc["loads"], doc["cutoffs_hz"]
    names = list(cells)
    x_edges = load_edges(loads)  # the loads at their values; the cut-offs one row each
    y_edges = np.arange(len(cutoffs) + 1) - 0.5
    logs = np.log(np.asarray(loads, float))
    ticks = [x for k, x in enumerate(loads) if k == 0 or logs[k] - logs[k - 1] > 0.15]
    fig, axes = plt.subplots(2, len(names), figsize=(2.6 * len(names) + 1, 6.5), squeeze=False)
    for j, s in enumerate(names):
        for i, (key, label) in enumerate(
            (("rms_e_theta_rad", "RMS e_theta [rad]"), ("rms_e_iq_A", "RMS e_iq [A]"))
        ):
            grid = np.full((len(cutoffs), len(loads)), np.nan)
            trips = []
            for a, fc in enumerate(cutoffs):
                for b, load in enumerate(loads):
                    r = cells[s][_k(fc)][_k(load)]
                    if "error" in r:
                        trips.append((b, a))
                    else:
                        grid[a, b] = r[key]
            ax = axes[i, j]
            im = ax.pcolormesh(x_edges, y_edges, np.log10(grid), cmap="viridis")
            for b, a in trips:
                ax.text(loads[b], a, "x", ha="center", va="center", color="red", fontsize=8)
            ax.set_xscale("log")  # the loads at their values: 1 -> 1.01 narrow, 2 -> 3 wide
            ax.set_xticks(ticks, [f"{x:g}" for x in ticks], fontsize=7)
            ax.minorticks_off()
            ax.tick_params(axis="x", labelrotation=90)
            ax.set_yticks(range(len(cutoffs)), [f"{x:g}" for x in cutoffs], fontsize=7)
            ax.axvline(1.0, color="w", lw=0.6, ls="--")
            if i == 1:
                ax.set_xlabel("load-mass factor [-]", fontsize=8)
            if j == 0:
                ax.set_ylabel("cut-off [Hz]", fontsize=8)
            ax.set_title(f"{s}\nlog10 {label}", fontsize=8)
            fig.colorbar(im, ax=ax, fraction=0.046)
    fig.suptitle(
        "speed-filter cut-off against load masses, at their values on a log axis "
        "(x: drive trip; dashed: nominal load)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
