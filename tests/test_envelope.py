"""The stability envelope: the bisection against boundaries set by construction, and a
small study end to end."""

import json
import math

import pytest

from stepper_sim.specs import StudySpec
from stepper_sim.studies.envelope import CHECKS, RESOLUTION, Search, envelope

from conftest import CONFIG


def search(far, fails):
    s, runs = Search(far), []
    while True:
        fs = s.next()
        if not fs:
            return s, runs
        runs += fs
        s.update({f: fails(f) for f in fs})


@pytest.mark.parametrize("far, edge", [(0.1, 0.37), (10.0, 4.1), (0.1, 0.95), (10.0, 1.03)])
def test_the_bisection_brackets_a_boundary_to_two_percent(far, edge):
    fails = (lambda f: f < edge) if far < 1 else (lambda f: f > edge)
    s, runs = search(far, fails)
    r = s.record()
    assert not r["beyond_range"] and r["non_monotonic"] == []
    lo, hi = sorted((r["boundary"], r["last_passing"]))
    assert lo <= edge <= hi and hi / lo <= RESOLUTION  # the boundary within 2 %
    assert fails(r["boundary"]) and not fails(r["last_passing"])
    # log-scale bisection: far, then about log2(ln(far) / ln(1.02)) midpoints, then the checks
    assert (
        len(runs) <= 1 + math.ceil(math.log2(abs(math.log(far)) / math.log(RESOLUTION))) + CHECKS
    )


def test_a_boundary_beyond_the_range_is_said_so():
    s, runs = search(0.1, lambda f: False)
    assert s.record() == {
        "boundary": None,
        "last_passing": 0.1,
        "beyond_range": True,
        "non_monotonic": [],
    }
    assert len(runs) == 1 + CHECKS


def test_a_failure_inside_the_passing_interval_is_reported_as_non_monotonic():
    # fails below 0.2, and also in a window around 0.45 that the bisection steps over
    s, _ = search(0.1, lambda f: f < 0.2 or 0.42 < f < 0.47)
    r = s.record()
    assert r["boundary"] is not None and r["non_monotonic"]
    assert all(0.42 < f < 0.47 for f in r["non_monotonic"])


def test_a_small_envelope_study_end_to_end(tmp_path):
    study = StudySpec(tmp_path, CONFIG / "motor.yaml", 1.0, workers=2, echo=None)
    doc = envelope(study, configs=[CONFIG / "pi_baseline.yaml"], labels=["bus voltage"])
    b = doc["pi_baseline"]["boundaries"]["bus voltage"]
    assert doc["pi_baseline"]["nominal_rms_e_theta_rad"] > 0
    for side in ("below", "above"):
        for crit in ("trip", "2x"):
            r = b[side][crit]
            assert r["beyond_range"] or (
                r["boundary"] < 1 if side == "below" else r["boundary"] > 1
            )
    # a set that trips has failed the 2x criterion too, no later
    lo2, lot = b["below"]["2x"], b["below"]["trip"]
    if not lot["beyond_range"]:
        assert not lo2["beyond_range"] and lo2["boundary"] >= lot["boundary"] / RESOLUTION
    assert json.loads((tmp_path / "envelope.json").read_text()) == doc
    assert "| bus voltage |" in (tmp_path / "envelope.md").read_text()
    assert (tmp_path / "envelope.png").stat().st_size > 10_000
    assert len((tmp_path / "envelope.csv").read_text().splitlines()) == 1 + 4


def test_the_widest_passing_load_range_is_contiguous_around_nominal():
    from stepper_sim.studies.filtermap import widest_range

    passes = {0.25: True, 0.35: False, 0.5: True, 0.7: True, 1.0: True, 1.4: True, 2.0: False}
    assert widest_range(passes) == (0.5, 1.4)  # 0.25 passes but is cut off by 0.35
    assert widest_range({**passes, 1.0: False}) is None
    assert widest_range(dict.fromkeys(passes, True)) == (0.25, 2.0)


def test_no_cut_off_is_chosen_where_no_load_range_holds_and_loads_sit_at_their_values():
    """The report's choice needs a range that holds (it used to name the lowest cut-off of
    a range of "none"); the map's cells along the load axis are as wide as the loads'
    log-distances, not one category each."""
    import numpy as np

    from stepper_sim.studies.filtermap import choose_cutoff, load_edges

    assert choose_cutoff({20.0: None, 40.0: None}, [20.0, 40.0]) is None
    assert choose_cutoff({20.0: (1.0, 3.0), 40.0: (0.5, 1.5)}, [20.0, 40.0]) == 20.0
    edges = np.log(load_edges([1.0, 1.01, 2.0, 3.0]))
    widths = np.diff(edges)
    assert widths[0] < 0.05 * widths[-1]  # 1 -> 1.01 narrow, 2 -> 3 wide
    assert np.allclose((edges[1:-1]), (np.log([1.0, 1.01, 2.0])[:] + np.log([1.01, 2.0, 3.0])) / 2)


def test_a_small_filter_map_end_to_end(tmp_path):
    from stepper_sim.studies.filtermap import filter_map

    study = StudySpec(tmp_path, CONFIG / "motor.yaml", 1.0, workers=2, echo=None)
    doc = filter_map(
        study, configs=[CONFIG / "pi_baseline.yaml"], loads=(0.5, 1.0, 2.0), cutoffs=(30.0, 60.0)
    )
    cells = doc["cells"]["pi_baseline"]
    assert set(cells) == {"30", "60"} and all(set(v) == {"0.5", "1", "2"} for v in cells.values())
    assert doc["chosen_hz"] in (30.0, 60.0)
    # more speed-filter bandwidth lets more encoder noise through to i_q*
    assert cells["60"]["1"]["rms_e_iq_A"] > cells["30"]["1"]["rms_e_iq_A"]
    assert (tmp_path / "filter_map.png").stat().st_size > 10_000
    assert len((tmp_path / "filter_map.csv").read_text().splitlines()) == 1 + 6
    # each cell's linearised prediction: at 30 Hz the light load has no speed-loop margin
    # left and trips (a margin of -6.3 deg in the full map), the nominal load holds with 45
    pm = {k: cells["30"][k]["predicted"]["speed_phase_margin_deg"] for k in ("0.5", "1")}
    assert pm["0.5"] == pytest.approx(-6.2, abs=1.0) and pm["1"] == pytest.approx(45.0, abs=1.0)
    assert cells["30"]["0.5"].get("trip") and not cells["30"]["1"].get("trip")
    text = (tmp_path / "filter_map.md").read_text()
    assert "| pi_baseline | 6 | " in text and "## The speed loop's phase margin" in text


def test_the_margin_counts_cells_it_predicts_right():
    from stepper_sim.studies.filtermap import margin_counts

    def cell(pm, stable, trip):
        r = {"predicted": {"speed_phase_margin_deg": pm, "stable": stable}}
        return {**r, "trip": True, "error": "drive trip"} if trip else r

    doc = {
        "cells": {
            "s": {
                "20": {"1": cell(-5.0, False, True), "2": cell(3.0, True, True)},
                "80": {"1": cell(80.0, True, False), "2": cell(None, False, False)},
            }
        }
    }
    assert margin_counts(doc) == {
        "s": {"cells": 4, "tripped": 2, "by_margin": 2, "by_stability": 2}
    }
