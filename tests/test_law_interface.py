"""Every built-in law implements the interface of :mod:`stepper_control.laws.registry`:
its step has the parameters of :class:`PositionLawStep` or :class:`CurrentLawStep`, by
name, its build the two positional ones of :class:`LawBuild`, and what build returns is
a record of the law's own class and a state record."""

import inspect

import pytest

from stepper_control.laws import (
    CURRENT_LAWS,
    POSITION_LAWS,
    CurrentLawStep,
    LawBuild,
    PositionLawStep,
    is_builtin,
)
from stepper_sim.config import validate_section

BUILTIN = ("pi", "adaptive_learning", "repetitive_pade", "repetitive_delay")


def names(fn):
    fn = getattr(fn, "py_func", fn)
    return [p for p in inspect.signature(fn).parameters]


def protocol_names(proto):
    return names(proto.__call__)[1:]  # without self


@pytest.mark.parametrize(
    "table, step_proto, node",
    [
        (POSITION_LAWS, PositionLawStep, "position_controller"),
        (CURRENT_LAWS, CurrentLawStep, "current_controller"),
    ],
)
@pytest.mark.parametrize("algorithm", BUILTIN)
def test_a_builtin_law_implements_the_protocol(table, step_proto, node, algorithm):
    law = table[algorithm]
    assert is_builtin(law.record)
    assert names(law.step) == protocol_names(step_proto)
    assert len(names(law.build)) == len(protocol_names(LawBuild))  # (values, ts), positional
    assert hasattr(law.record, "_fields")  # an immutable NamedTuple record
    record, state = law.build(validate_section(node, {"algorithm": algorithm}), 2.5e-4)
    assert type(record) is law.record
    assert hasattr(type(state), "_fields")


def test_a_step_of_other_parameters_does_not_pass():
    def step(p, s, k, t, e_theta, e_omega, base):  # i_q missing
        return 0.0, 0.0

    assert names(step) != protocol_names(PositionLawStep)
