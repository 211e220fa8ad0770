"""The registry of the control laws and the interface a law implements.

The built-in laws (:mod:`stepper_control.laws`) and any law of a user's module
register here; the controllers look a law up by its ``algorithm`` name and call
its step by the class of its record. The interface is :class:`LawBuild`,
:class:`PositionLawStep` and :class:`CurrentLawStep`; the package docstring
says what each term means.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Protocol

from stepper_interfaces.params import ParameterError, ParamSpec

from ..jit import enabled, fallback, on_numba, uncached

_PACKAGE = __name__.rpartition(".")[0]
"""The package of the built-in laws, ``stepper_control.laws``."""

__all__ = [
    "Law",
    "LawBuild",
    "PositionLawStep",
    "CurrentLawStep",
    "POSITION_LAWS",
    "CURRENT_LAWS",
    "register_position_law",
    "register_current_law",
    "import_law_modules",
    "position_law_step",
    "current_law_step",
    "compiled_for",
    "is_builtin",
    "LINEAR",
    "register_linear",
    "linear_of",
]


class LawBuild(Protocol):
    """How a law makes its record and state from the controller's validated values."""

    def __call__(self, values: dict, ts: float) -> tuple[Any, Any]:
        """``(record, state)``: ``values`` holds the controller's common parameters and
        the law's own; ``ts`` is the sample time [s]."""


class PositionLawStep(Protocol):
    """The step of a position law: the learning term of i_q* in (10) and its derivative."""

    def __call__(
        self, p, s, k: int, t: float, e_theta: float, e_omega: float, i_q: float, base: float
    ) -> tuple[float, float]:
        """``(estimate [A], d estimate/dt [A/s])`` at step ``k``, ``t = k Ts`` [s], from the
        tracking errors e_theta [rad], e_omega [rad/s], the measured i_q [A] and ``base``
        [A], the feedback part of (10)."""


class CurrentLawStep(Protocol):
    """The step of a current law: the learning terms of u_d and u_q in (11)."""

    def __call__(
        self,
        p,
        s,
        k: int,
        t: float,
        e_id: float,
        e_iq: float,
        omega: float,
        i_d: float,
        i_q: float,
        v_d: float,
        v_q: float,
    ) -> tuple[float, float]:
        """``(q_d_hat [V], q_q_hat [V])`` at step ``k``, ``t = k Ts`` [s], from the current
        errors [A], the speed estimate [rad/s], the measured d, q currents [A] and the
        voltages of (11) without the learning terms [V]."""


@dataclass(frozen=True)
class Law:
    """One control law of one loop.

    Attributes
    ----------
    name : str
        The ``algorithm`` value that selects it.
    params : tuple of ParamSpec
        Its parameters (declared by the node when selected).
    build : LawBuild
        ``build(values, ts) -> (record, state)``.
    record : type
        The NamedTuple class of its parameter record.
    step : PositionLawStep or CurrentLawStep
        The compiled step function.
    """

    name: str
    params: tuple[ParamSpec, ...]
    build: LawBuild
    record: type
    step: PositionLawStep | CurrentLawStep


POSITION_LAWS: dict[str, Law] = {}
"""The ``algorithm`` values of ``position_controller``."""
CURRENT_LAWS: dict[str, Law] = {}
"""The ``algorithm`` values of ``current_controller``."""
_BY_RECORD: dict[type, Law] = {}


def _register(table, name, params, build, record, step):
    if name in table and table[name].record is not record:
        raise ValueError(f"a law named {name!r} is registered already")
    if record in _BY_RECORD and _BY_RECORD[record].name != name:
        raise ValueError(
            f"record {record.__name__} belongs to the law {_BY_RECORD[record].name!r}"
        )
    law = Law(name, tuple(params), build, record, step)
    table[name] = _BY_RECORD[record] = law
    return law


_TWINS: dict = {}


def compiled_for(fn, *records, **callees):
    """``fn`` if every law record in ``records`` is built in, else its uncached twin calling
    ``callees`` (:func:`stepper_control.jit.uncached`), made once per process."""
    if all(is_builtin(r) for r in records):
        return fn
    if fn not in _TWINS:
        if enabled:
            laws = sorted(
                f"{_BY_RECORD[type(r)].name!r} ({type(r).__module__})"
                for r in records
                if not is_builtin(r) and type(r) in _BY_RECORD
            )
            fallback(
                f"law {', '.join(laws) or 'of another module'} is not built ahead of time",
                "its controllers and loop compile just in time at each start (a few seconds, "
                "then as fast as the built-in laws)",
            )
        _TWINS[fn] = uncached(fn, **callees)
    return _TWINS[fn]


def is_builtin(record) -> bool:
    """Whether a law record (or its class) is one of this package's built-in laws, which the
    cached controllers may carry; any other runs through uncached twins (:func:`jit.uncached`)."""
    cls = record if isinstance(record, type) else type(record)
    return cls.__module__.startswith(_PACKAGE + ".")


def import_law_modules(names, where: str = "") -> None:
    """Import the modules ``names`` (dotted), each of which registers its laws when imported.

    This is how a law outside this package is made available to the nodes and the
    runners: the ``law_modules`` parameter of the controllers lists its module.
    """
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise ParameterError(
                f"{where}law_modules = {list(names)!r}: cannot import {name!r} ({exc})"
            ) from None


def register_position_law(name: str, params, build, record: type, step) -> Law:
    """Make a position law available as ``algorithm: NAME`` of ``position_controller``."""
    return _register(POSITION_LAWS, name, params, build, record, step)


def register_current_law(name: str, params, build, record: type, step) -> Law:
    """Make a current law available as ``algorithm: NAME`` of ``current_controller``."""
    return _register(CURRENT_LAWS, name, params, build, record, step)


def position_law_step(p, s, k, t, e_theta, e_omega, i_q, base):
    """The step of the position law whose record ``p`` is (see the module docstring)."""
    return _BY_RECORD[type(p)].step(p, s, k, t, e_theta, e_omega, i_q, base)


def current_law_step(p, s, k, t, e_id, e_iq, omega, i_d, i_q, v_d, v_q):
    """The step of the current law whose record ``p`` is (see the module docstring)."""
    return _BY_RECORD[type(p)].step(p, s, k, t, e_id, e_iq, omega, i_d, i_q, v_d, v_q)


def _overloads(numba):
    """The law dispatch inside compiled code: the step of the record's class, called directly."""
    from numba.extending import overload

    @overload(position_law_step)
    def _position_law_step(p, s, k, t, e_theta, e_omega, i_q, base):
        step = _BY_RECORD[p.instance_class].step

        def impl(p, s, k, t, e_theta, e_omega, i_q, base):
            return step(p, s, k, t, e_theta, e_omega, i_q, base)

        return impl

    @overload(current_law_step)
    def _current_law_step(p, s, k, t, e_id, e_iq, omega, i_d, i_q, v_d, v_q):
        step = _BY_RECORD[p.instance_class].step

        def impl(p, s, k, t, e_id, e_iq, omega, i_d, i_q, v_d, v_q):
            return step(p, s, k, t, e_id, e_iq, omega, i_d, i_q, v_d, v_q)

        return impl


on_numba(_overloads)


LINEAR: dict = {}
"""The linear model of a law, by the class of its record: ``fn(record, state) -> (q,
dq)``, each a list of terms ``(num, den)`` (discrete transfer functions in z at Ts,
coefficients in descending powers) whose sum is the map from the law's error input
(e_omega of a position law, e_iq of a current law's q-axis) to its learning term, and to
that term's derivative. The state gives a law's sizes (the Fourier terms)."""


def register_linear(record: type, fn) -> None:
    """Give the law of record class ``record`` its linear model (:data:`LINEAR`)."""
    LINEAR[record] = fn


def linear_of(p, s, what: str):
    """The linear model of the law whose record ``p`` and state ``s`` are;
    :class:`ParameterError` in one line naming the law (``what``) where it has none."""
    fn = LINEAR.get(type(p))
    if fn is None:
        raise ParameterError(f"{what}: this law has no linear model yet (stepper loops needs one)")
    return fn(p, s)
