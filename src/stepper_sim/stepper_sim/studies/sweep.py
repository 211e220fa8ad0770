"""``stepper sweep``: a grid of parameter values in engine mode on all cores."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import yaml

from ..config import load_run, with_overrides
from ..errors import ConfigError
from .jobs import run_jobs

__all__ = ["parse_grid", "sweep"]


def parse_grid(sets: list[str]) -> list[dict]:
    """``["position_controller.mu_q=0.5,1,2", ...]`` -> every combination as
    ``{"node.param": value}``."""
    axes = []
    for item in sets:
        key, _, values = item.partition("=")
        if "." not in key or not values:
            raise ConfigError(f"--set {item!r}: expected NODE.PARAM=V1,V2,...")
        axes.append([(key, yaml.safe_load(v)) for v in values.split(",")])
    return [dict(combo) for combo in itertools.product(*axes)] if axes else [{}]


def sweep(config, motor, sets, duration, out: Path, bags=True, jobs=2, echo=print):
    """Run every point of the grid of ``sets`` in engine mode; table in ``out/sweep.md``."""
    grid = parse_grid(sets)
    base = load_run(config, motor)
    for point in grid:  # every point refused here, before any run, if it is bad
        with_overrides(base, point)
    out.mkdir(parents=True, exist_ok=True)
    job_list = [
        (
            f"point{i:03d}",
            str(config),
            str(motor),
            "engine",
            duration,
            str(out / f"point{i:03d}") if bags else None,
            point,
        )
        for i, point in enumerate(grid)
    ]
    res = run_jobs(job_list, jobs, "engine")
    keys = sorted({k for p in grid for k in p})
    window = next(iter(res.values()))["window_s"]
    head = (
        "| point | "
        + " | ".join(keys)
        + f" | RMS e_theta [{window[0]:g}, {window[1]:g}] s [rad] |"
    )
    rows = [head, "|---" * (len(keys) + 2) + "|"]
    for j in job_list:
        name, point = j[0], j[-1]
        rows.append(
            f"| {name} | "
            + " | ".join(str(point[k]) for k in keys)
            + f" | {res[name]['rms_e_theta_rad']:.4e} |"
        )
    (out / "sweep.md").write_text("\n".join(rows) + "\n")
    (out / "sweep.json").write_text(json.dumps({"grid": grid, "results": res}, indent=2))
    if echo:
        echo("\n".join(rows))
        echo(f"table: {out / 'sweep.md'}")
    return res
