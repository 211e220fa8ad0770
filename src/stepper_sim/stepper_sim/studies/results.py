"""The tables of a study as CSV, and its plot: a figure against each varied parameter.

matplotlib is imported when the plot is drawn, not before.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

__all__ = ["short_error", "write_csv", "plot_against"]


def short_error(text: str) -> str:
    """A failed job's error for a table cell: ``TRIP overcurrent at 0.152 s`` for a drive
    trip, else its first 60 characters (the CSV and JSON keep it whole)."""
    if "drive trip: " in text and " at t = " in text:
        fault, _, rest = text.split("drive trip: ", 1)[1].partition(" at t = ")
        return f"TRIP {fault} at {float(rest.split(' s')[0]):.3f} s"
    return text if len(text) <= 60 else text[:57] + "..."


def _cell(v):
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    if v is None:
        return ""
    return v


def write_csv(path: Path, rows: list[dict], columns: list[str]) -> Path:
    """``rows`` (dicts) as CSV with ``columns``; lists and dicts as JSON, None as empty."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell(r.get(k)) for k in columns])
    return path


def plot_against(
    path: Path,
    title: str,
    rows: list[dict],
    keys: list[str],
    y: str,
    ylabel: str,
    group=None,
    xlabel="{}",
    nominal=None,
    colours=None,
    hline=None,
) -> Path | None:
    """One panel per key of ``keys``: ``y`` of each row against the row's value of that
    key, on a log scale, a colour per ``group`` value (``colours``: group -> colour, else
    matplotlib's cycle); a row with an ``"error"`` (a trip, a failure) is drawn as a red
    cross at the top of the panel. ``xlabel`` formats a key into its axis label;
    ``nominal`` (key -> value) marks each panel's nominal value with a dotted line, and
    ``hline`` = (value, label) a horizontal line (a pass limit). Keys whose values are not
    numbers are left out; None when none is left."""
    keys = [k for k in keys if all(isinstance(r.get(k), (int, float)) for r in rows)]
    if not keys or not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({r.get(group, "") for r in rows}) if group else [""]
    cols = min(3, len(keys))
    nrows = math.ceil(len(keys) / cols)
    fig, axes = plt.subplots(
        nrows, cols, figsize=(4.2 * cols + 1.5, 3.2 * nrows + 0.8), squeeze=False
    )
    fig.suptitle(title)
    good = [r[y] for r in rows if "error" not in r and r.get(y) is not None and r[y] > 0]
    top = max(good) * 2.0 if good else 1.0
    for ax, key in zip(axes.ravel(), keys):
        for g in groups:
            sel = [r for r in rows if not group or r.get(group, "") == g]
            ok = [r for r in sel if "error" not in r]
            colour = (colours or {}).get(g)
            ax.plot(
                [r[key] for r in ok],
                [r[y] for r in ok],
                "o",
                ms=3.5,
                color=colour,
                label=g or None,
            )
        bad = [r for r in rows if "error" in r]
        if bad:
            ax.plot(
                [r[key] for r in bad], [top] * len(bad), "x", color="red", ms=7, label="failed"
            )
        if nominal and key in nominal:
            ax.axvline(nominal[key], color="k", ls=":", lw=1.0, label="nominal")
        if hline is not None:
            ax.axhline(hline[0], color="red", ls="--", lw=0.8, label=hline[1])
        ax.set_yscale("log")
        ax.set_xlabel(xlabel.format(key))
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    for ax in axes.ravel()[len(keys) :]:
        ax.set_visible(False)
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    if len(labels) > 1 or (labels and labels[0] == "failed"):
        fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=8)
        fig.tight_layout(rect=(0, 0.08, 1, 1))
    else:
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
