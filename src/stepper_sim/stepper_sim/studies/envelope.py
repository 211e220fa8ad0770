"""``stepper robustness --boundary``: how far each uncertain plant parameter may move.

For every controller set and every uncertain plant parameter of section II (R, K_m,
the load masses, the rotor inertia, D, the cogging torque, the flux-harmonic ratios and
the bus voltage, each scaled by a factor on its own, the controllers unchanged), two
boundaries on each side of nominal:

* ``trip``: the factor where the set first trips the drive;
* ``2x``: the factor where its RMS of e_theta (21) first exceeds twice the set's
  nominal value (or it trips).

Each is found by bisection on a log scale between nominal (factor 1, which passes) and
the end of the range, 0.1 below and 10 above, to :data:`RESOLUTION` (2 %): the boundary
is the failing factor nearest nominal, the last passing one is within 2 % of it. Where
the end of the range passes, the boundary lies beyond it, and the table says so. A
bisection assumes that failure is monotonic in the factor; :data:`CHECKS` points inside
the interval found to pass are run too, and any that fails is reported as
non-monotonic.

All the runs of one round of every bisection go to Dask at once (:func:`.jobs.run_jobs`),
and every result is kept in ``points.jsonl``: ``--resume`` takes them back. The results
go to ``OUT/envelope.md``, ``.csv``, ``.json`` and ``envelope.png``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from stepper_interfaces import contract as c

from ..config import load_param_file
from ..errors import RunError
from ..specs import StudySpec
from .jobs import Tally, make_job, run_jobs
from .plants import SCALED, scaled
from .results import write_csv
from .robustness import SETS

__all__ = ["ENVELOPE", "RANGE", "RESOLUTION", "CHECKS", "Search", "envelope"]

ENVELOPE = {**SCALED, "bus voltage": ("bus_voltage_V",)}
"""Each uncertain quantity and the plant parameters its factor scales."""
RANGE = (0.1, 10.0)
"""The factors searched, below and above nominal."""
RESOLUTION = 1.02
"""A boundary is bracketed to this ratio (2 %)."""
CHECKS = 3
"""Points, log-spaced inside the interval found to pass, run to check monotonicity."""
LIMIT = 2.0
"""The ``2x`` criterion: RMS of e_theta at most LIMIT x nominal."""
CRITERIA = ("trip", "2x")
MAX_RUNS_PER_SEARCH = 1 + math.ceil(math.log2(math.log(RANGE[1]) / math.log(RESOLUTION))) + CHECKS
"""The most runs of one :class:`Search`: ``far``, the bisection, the checks (11)."""


@dataclass
class Search:
    """One bisection, on a log scale, for the first failing factor between nominal and
    ``far``.

    Attributes
    ----------
    far : float
        The end of the range searched (0.1 below, 10 above).
    good : float
        The passing factor nearest ``far`` so far.
    bad : float or None
        The failing factor nearest nominal so far (None: none failed yet).
    beyond : bool
        ``far`` itself passes: the boundary lies beyond the range.
    failed_inside : list of float
        Factors of the checks inside the passing interval that failed (non-monotonic).
    """

    far: float
    good: float = 1.0
    bad: float | None = None
    beyond: bool = False
    started: bool = False
    failed_inside: list = field(default_factory=list)
    done: bool = False

    def _bisecting(self) -> bool:
        return (
            self.bad is not None
            and max(self.bad, self.good) / min(self.bad, self.good) > RESOLUTION
        )

    def next(self) -> list[float]:
        """The factors to run next (none: done): ``far`` first, then the midpoint of the
        bracket in log scale until it is within :data:`RESOLUTION`, then the checks."""
        if self.done:
            return []
        if not self.started:
            return [self.far]
        if self._bisecting():
            return [math.sqrt(self.bad * self.good)]
        return [self.good ** ((i + 1) / (CHECKS + 1)) for i in range(CHECKS)]

    def update(self, results: dict[float, bool]):
        """``results``: factor -> whether it failed, for the factors of :meth:`next`."""
        if not self.started:
            self.started = True
            if results[self.far]:
                self.bad = self.far
            else:
                self.good, self.beyond = self.far, True
        elif self._bisecting():
            ((f, failed),) = results.items()
            if failed:
                self.bad = f
            else:
                self.good = f
        else:
            self.failed_inside = sorted(f for f, failed in results.items() if failed)
            self.done = True

    def record(self) -> dict:
        """What the table and the JSON give of it."""
        return {
            "boundary": None if self.beyond else self.bad,
            "last_passing": self.good,
            "beyond_range": self.beyond,
            "non_monotonic": self.failed_inside,
        }


def _key(factor: float) -> str:
    return f"{factor:.6g}"


def _failed(r: dict, criterion: str, nominal_rms: float) -> bool:
    if "error" in r:
        return bool(r.get("trip")) or criterion == "2x"
    return criterion == "2x" and r["rms_e_theta_rad"] > LIMIT * nominal_rms


def envelope(study: StudySpec, configs=None, labels=None, sets=SETS, config_dir=Path("config")):
    """The boundaries of every set on every parameter of ``labels`` (default
    :data:`ENVELOPE`), into ``study.out/envelope.*``. Returns ``{set: {label: {side:
    {criterion: record}}}}`` (:meth:`Search.record`), with each set's nominal figures."""
    out, echo = study.out, study.echo
    study = replace(study, mode="engine")
    labels = list(labels or ENVELOPE)
    files = (
        {Path(f).stem: Path(f) for f in configs}
        if configs
        else {s: Path(config_dir) / f"{s}.yaml" for s in sets}
    )
    nominal_plant = load_param_file(study.motor, (c.PLANT,))[c.PLANT]
    results: dict[str, dict] = {}

    def run(points):  # points: set, label, factor -> result dicts
        jobs = []
        for s, label, f in points:
            name = f"{s}|{label}|{_key(f)}"
            if name not in results:
                ov = scaled(nominal_plant, ENVELOPE[label], f) if label else {}
                jobs.append(make_job(name, study, files[s], None, ov))
        if jobs:
            results.update(run_jobs(jobs, study, keep_going=True, tally=tally))

    # one progress line over every round; its total is the most runs the searches can take
    # (fewer when searches share a factor, or a boundary lies beyond the range)
    total = len(files) * (1 + len(labels) * 2 * len(CRITERIA) * MAX_RUNS_PER_SEARCH)
    tally = Tally(total, "stepper envelope (total: at most): ")
    try:
        doc = _search(run, results, files, labels)
    finally:
        tally.close()
    _write(out, doc, labels, len(results))
    if echo:
        echo((out / "envelope.md").read_text())
        files = ", ".join(str(out / f"envelope.{x}") for x in ("md", "csv", "json", "png"))
        echo(f"report: {files}")
    return doc


def _search(run, results: dict, files: dict, labels) -> dict:
    """The bisections of :func:`envelope`, a round of every search at a time (``run``)."""
    run([(s, "", 1.0) for s in files])  # the nominal runs
    nominal = {s: results[f"{s}||1"] for s in files}
    for s, r in nominal.items():
        if "error" in r:
            raise RunError(f"{s} fails on the nominal plant: {r['error']}")
    searches = {
        (s, label, side, crit): Search(far)
        for s in files
        for label in labels
        for side, far in (("below", RANGE[0]), ("above", RANGE[1]))
        for crit in CRITERIA
    }
    while True:
        todo = {k: srch.next() for k, srch in searches.items()}
        todo = {k: fs for k, fs in todo.items() if fs}
        if not todo:
            break
        run({(k[0], k[1], f) for k, fs in todo.items() for f in fs})
        for (s, label, side, crit), fs in todo.items():
            rms = nominal[s]["rms_e_theta_rad"]
            searches[(s, label, side, crit)].update(
                {f: _failed(results[f"{s}|{label}|{_key(f)}"], crit, rms) for f in fs}
            )
    doc = {
        s: {
            "nominal_rms_e_theta_rad": nominal[s]["rms_e_theta_rad"],
            "boundaries": {
                label: {
                    side: {crit: searches[(s, label, side, crit)].record() for crit in CRITERIA}
                    for side in ("below", "above")
                }
                for label in labels
            },
        }
        for s in files
    }
    return doc


def _span(rec_below: dict, rec_above: dict) -> str:
    def one(r, beyond):
        text = beyond if r["beyond_range"] else f"{r['boundary']:.3g}"
        return text + (" (non-monotonic)" if r["non_monotonic"] else "")

    return f"{one(rec_below, '<0.1')} .. {one(rec_above, '>10')}"


def _write(out: Path, doc: dict, labels, runs: int):
    out.mkdir(parents=True, exist_ok=True)
    (out / "envelope.json").write_text(json.dumps(doc, indent=2))
    names = list(doc)
    rows, lines = (
        [],
        [
            "# Stability envelope: the factor on each plant parameter where each set first "
            "trips, and where its RMS of e_theta (21) first exceeds 2x nominal",
            "",
            f"Bisection on a log scale in [{RANGE[0]:g}, {RANGE[1]:g}] to "
            f"{100 * (RESOLUTION - 1):.0f} %, {CHECKS} checks inside each passing interval; "
            f"{runs} runs. Each cell: below .. above nominal (1); `<0.1`, `>10`: beyond the "
            "range.",
            "",
        ],
    )
    for crit, title in (("2x", "RMS within 2x nominal"), ("trip", "no drive trip")):
        lines += [f"## {title}", "", "| parameter | " + " | ".join(names) + " |"]
        lines.append("|---" * (len(names) + 1) + "|")
        for label in labels:
            cells = []
            for s in names:
                b = doc[s]["boundaries"][label]
                cells.append(_span(b["below"][crit], b["above"][crit]))
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    for s in names:
        for label in labels:
            for side in ("below", "above"):
                for crit in CRITERIA:
                    r = doc[s]["boundaries"][label][side][crit]
                    rows.append(
                        {"set": s, "parameter": label, "side": side, "criterion": crit, **r}
                    )
    write_csv(
        out / "envelope.csv",
        rows,
        [
            "set",
            "parameter",
            "side",
            "criterion",
            "boundary",
            "last_passing",
            "beyond_range",
            "non_monotonic",
        ],
    )
    (out / "envelope.md").write_text("\n".join(lines) + "\n")
    _plot(out / "envelope.png", doc, labels)


def _plot(path: Path, doc: dict, labels):
    """One panel per parameter: a bar per set from its lower to its upper boundary (2x:
    dark, trip: light), log scale, nominal marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(doc)
    fig, axes = plt.subplots(
        len(labels),
        1,
        figsize=(8, 1.0 + (0.8 + 0.3 * len(names)) * len(labels)),
        squeeze=False,
        sharex=True,
    )
    fig.suptitle(
        "stability envelope: dark, RMS e_theta within 2x nominal; light, no drive trip",
        fontsize=10,
    )
    colours = plt.get_cmap("tab10")
    for ax, label in zip(axes[:, 0], labels):
        for i, s in enumerate(names):
            b = doc[s]["boundaries"][label]
            for crit, alpha, h in (("trip", 0.35, 0.8), ("2x", 0.9, 0.45)):
                lo = b["below"][crit]
                hi = b["above"][crit]
                left = RANGE[0] if lo["beyond_range"] else lo["boundary"]
                right = RANGE[1] if hi["beyond_range"] else hi["boundary"]
                ax.barh(i, right - left, left=left, height=h, color=colours(i % 10), alpha=alpha)
        ax.axvline(1.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlim(RANGE[0] * 0.9, RANGE[1] * 1.1)
        ax.set_yticks(range(len(names)), names, fontsize=7)
        ax.set_title(f"factor on {label} (nominal: 1)", fontsize=9, loc="left")
    axes[-1, 0].set_xlabel("factor on the plant parameter [-]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
