"""``stepper sweep``: a grid of parameter values in engine mode, on a Dask cluster.

Every point of the grid runs the base configuration with its values; a point
that trips or fails is recorded with its error and the rest go on. The results
go to ``OUT/sweep.md``, ``sweep.csv``, ``sweep.json`` and ``sweep.png`` (the
RMS (21) against each swept parameter, failures marked).
"""

from __future__ import annotations

import itertools
import json
from dataclasses import replace
from pathlib import Path

import yaml

from ..config import load_run, with_overrides
from ..errors import ConfigError
from ..specs import StudySpec
from .jobs import make_job, run_jobs
from .results import plot_against, short_error, write_csv

__all__ = ["parse_grid", "sweep"]


def parse_grid(sets: list[str]) -> list[dict]:
    """``["position_controller.mu_q=0.5,1,2", ...]`` -> every combination as
    ``{"node.param": value}``. Parameters joined by ``+`` are one axis: they take each
    value together (``position_controller.beta+current_controller.beta=0.8,0.9``)."""
    axes = []
    for item in sets:
        key, eq, values = item.partition("=")
        keys = key.split("+")
        if not eq or not values.strip() or not all(_node_param(k) for k in keys):
            raise ConfigError(f"--set {item!r}: expected NODE.PARAM=V1,V2,...")
        parts = [v.strip() for v in values.split(",")]
        if any(not v for v in parts):
            raise ConfigError(f"--set {item!r}: an empty value in the list")
        try:
            axes.append([[(k, yaml.safe_load(v)) for k in keys] for v in parts])
        except yaml.YAMLError:
            raise ConfigError(f"--set {item!r}: a value is not YAML") from None
    return [dict(itertools.chain(*combo)) for combo in itertools.product(*axes)] if axes else [{}]


def _node_param(key: str) -> bool:
    node, _, param = key.partition(".")
    return bool(node and param)


FIGURES = (
    "rms_e_theta_rad",
    "rms_e_theta_true_rad",
    "rms_e_id_A",
    "rms_e_iq_A",
    "periodic_e_iq_harmonics_A",
)
"""The figures of each point in the CSV (the table has the first, the fourth and the
last): the last is the RMS of e_iq's periodic part in its harmonics k <= 20, the part a
learning current loop can remove (``stepper analyze``)."""


def _figures(r: dict) -> dict:
    harmonics = r.get("periodic", {}).get("e_iq_A", {}).get("rms_harmonics")
    return {**{f: r.get(f) for f in FIGURES}, "periodic_e_iq_harmonics_A": harmonics}


def _nominal(base: dict, key: str):
    """The value of ``NODE.PARAM`` in the parameters ``base`` if it is a number, else None."""
    node, _, param = key.partition(".")
    v = base.get(node, {}).get(param)
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def sweep(study: StudySpec, config, sets, bags=True) -> dict:
    """Run every point of the grid of ``sets`` (``NODE.PARAM=V1,V2,...``) from ``config`` in
    engine mode; ``study.out/sweep.*``. Returns ``{point name: figures or {"error": ...}}``."""
    out, echo = study.out, study.echo
    study = replace(study, mode="engine")
    grid = parse_grid(sets)
    base = load_run(config, study.motor)
    for point in grid:  # every point refused here, before any run, if it is bad
        with_overrides(base, point)
    out.mkdir(parents=True, exist_ok=True)
    job_list = [
        make_job(f"point{i:03d}", study, config, out / f"point{i:03d}" if bags else None, point)
        for i, point in enumerate(grid)
    ]
    res = run_jobs(job_list, study, keep_going=True, desc="stepper sweep: ")
    keys = sorted({k for p in grid for k in p})
    rows = []
    for j in job_list:
        name, point, r = j[0], j[-1], res[j[0]]
        row = {"point": name, **point}
        row.update(_figures(r))
        if "error" in r:
            row["error"] = r["error"]
        rows.append(row)
    window = next((r["window_s"] for r in res.values() if "window_s" in r), None)
    span = f" [{window[0]:g}, {window[1]:g}] s" if window else ""
    lines = [
        "| point | " + " | ".join(keys) + f" | RMS e_theta{span} [rad] | RMS e_iq [A] "
        "| e_iq, periodic k <= 20 [A] |",
        "|---" * (len(keys) + 4) + "|",
    ]
    for row in rows:
        vals = " | ".join(str(row[k]) for k in keys)
        if "error" in row:
            lines.append(f"| {row['point']} | {vals} | **{short_error(row['error'])}** | | |")
        else:
            band = row["periodic_e_iq_harmonics_A"]
            lines.append(
                f"| {row['point']} | {vals} | {row['rms_e_theta_rad']:.4e} | "
                f"{row['rms_e_iq_A']:.4e} | {'-' if band is None else f'{band:.4e}'} |"
            )
    failed = [r for r in rows if "error" in r]
    verdict = f"{len(failed)} of {len(rows)} points failed." if failed else "No point failed."
    (out / "sweep.md").write_text("\n".join(lines + ["", verdict]) + "\n")
    write_csv(out / "sweep.csv", rows, ["point", *keys, *FIGURES, "error"])
    (out / "sweep.json").write_text(json.dumps({"grid": grid, "results": res}, indent=2))
    plot = plot_against(
        out / "sweep.png",
        f"sweep of {Path(config).stem}: RMS e_theta (21){span}",
        rows,
        keys,
        "rms_e_theta_rad",
        f"RMS e_theta (21){span} [rad]",
        xlabel="{} (its unit: the name's suffix)",
        nominal={k: _nominal(base, k) for k in keys if _nominal(base, k) is not None},
    )
    if echo:
        echo("\n".join(lines + ["", verdict]))
        echo(
            f"table: {out / 'sweep.md'}, {out / 'sweep.csv'}" + (f", plot: {plot}" if plot else "")
        )
    return res
