"""Every slot of every signal row is written by name: each block's output row, the
plant's sampled row and the engine's rows start as NaN, and one step must leave no NaN
behind. A field added to a layout that no block writes fails here."""

import math

import numpy as np
import pytest

from stepper_control.controllers import (
    CO,
    PO,
    current_params,
    current_step,
    position_params,
    position_step,
)
from stepper_interfaces import contract as c
from stepper_sim.config import validate_section
from stepper_sim.graph import engine
from stepper_sim.model.plant import (
    SAMPLED,
    SENSORS,
    TS,
    plant_params,
    plant_sample,
    plant_state,
    plant_true_state,
)

ALGORITHMS = ("pi", "adaptive_learning", "repetitive_pade", "repetitive_delay")


def nan_row(n):
    return np.full(n, math.nan)


def unwritten(row, slots):
    return [name for name, j in slots._asdict().items() if math.isnan(row[j])]


def test_the_slots_are_the_layouts_values_in_order():
    for lay in (
        c.PHASE_CURRENTS_LAYOUT,
        c.TRUE_STATE_LAYOUT,
        c.POSITION_OUTPUT_LAYOUT,
        c.CURRENT_OUTPUT_LAYOUT,
    ):
        assert lay.slot._fields == lay.fields[len(c.STAMP_FIELDS) :]
        assert [lay.index[n] - len(c.STAMP_FIELDS) for n in lay.slot._fields] == list(lay.slot)
    assert SAMPLED._fields[: len(SENSORS)] == SENSORS._fields
    assert SAMPLED._fields[len(SENSORS) :] == tuple("true_" + f for f in TS._fields)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_the_position_controller_writes_every_slot(algorithm):
    p, s = position_params(validate_section(c.POSITION_CONTROLLER, {"algorithm": algorithm}))
    out = nan_row(len(PO))
    position_step(p, s, math.pi + 1e-3, 0.1, 0.5, -0.5, out)
    assert unwritten(out, PO) == []


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_the_current_controller_writes_every_slot(algorithm):
    p, s = current_params(validate_section(c.CURRENT_CONTROLLER, {"algorithm": algorithm}))
    out = nan_row(len(CO))
    current_step(p, s, math.pi + 1e-3, 0.1, 0.5, -0.5, 0.0, 0.2, 1.0, out)
    assert unwritten(out, CO) == []


def test_the_plant_writes_every_slot_of_its_rows():
    v = validate_section(c.PLANT)
    p = plant_params(v)
    s = plant_state(p, v)
    true = nan_row(len(TS))
    plant_true_state(p, s, true)
    assert unwritten(true, TS) == []
    sampled = nan_row(len(SAMPLED))
    assert plant_sample(p, s, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0, sampled) == 0
    assert unwritten(sampled, SAMPLED) == []


def test_the_engine_loop_writes_every_column_of_its_rows():
    params = {n: validate_section(n) for n in c.GRAPH_NODES}
    b = engine.build_blocks(params)
    n = 3
    rows = [np.full((n, len(s)), math.nan) for s in (c.MEASUREMENTS, PO, CO, TS)]
    args = engine.loop_args(b, b.noise.rows(n), *rows, True)
    assert engine.loop_for(b, args)(*args) == (n, 0)
    for r, slots in zip(rows, (c.MEASUREMENTS, PO, CO, TS)):
        assert [unwritten(row, slots) for row in r] == [[]] * n
