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
from typing import Any, NamedTuple, Protocol

import numpy as np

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
    "LinearLaw",
    "POSITION_INPUTS",
    "CURRENT_INPUTS",
    "terms_ss",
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


POSITION_INPUTS = ("e_omega", "i_q_base")
"""The signals a position law's linear model may read: e_omega [rad/s] and i_q - base
[A], the measured current less the feedback part of (10) (F_q of (12) and (16) reads
i_q - i_q* = i_q - base - the law's own term, a loop the model closes itself)."""

CURRENT_INPUTS = ("e_iq", "i_q", "v_q")
"""The signals a current law's linear model (its q axis) may read: e_iq = i_q - i_q* [A],
the measured i_q [A] and v_q [V], the part of u_q of (11) without the law's term (the
current observer of (15) reads i_q and v_q, not e_iq)."""


class LinearLaw(NamedTuple):
    """A law's linear model: the map from the signals it reads (``inputs``, names of
    :data:`POSITION_INPUTS` or :data:`CURRENT_INPUTS`) to its two outputs, the learning
    term and its time derivative (zero for a current law), with any projection or
    saturation inactive.

    ``ss`` is ``(A, B, C, D)``, discrete at Ts (arrays of shapes (n, n), (n, inputs),
    (2, n), (2, inputs)); a law whose states are too many to realise (a delay line of
    one period, T*/Ts samples) gives ``ss = None`` and ``response(z)``, its frequency
    response at the points ``z`` of the unit circle, an array (len(z), 2, inputs), and
    ``period_gain(z, rest)``, the gain from one period's stored term to the next's (the
    repetitive-control condition: below 1 at every frequency, the learning converges),
    where ``rest`` is the rest of the graph's response from the law's outputs (those the
    graph reads: both for a position law, the term for a current law) to its inputs,
    (len(z), inputs, outputs)."""

    inputs: tuple
    ss: tuple | None = None
    response: Any = None
    period_gain: Any = None


LINEAR: dict = {}
"""The linear model of a law, by the class of its record: ``fn(record, state) ->``
:class:`LinearLaw` (the state gives a law's sizes, such as its Fourier terms)."""


def register_linear(record: type, fn) -> None:
    """Give the law of record class ``record`` its linear model (:data:`LINEAR`)."""
    LINEAR[record] = fn


def linear_of(p, s, what: str) -> LinearLaw:
    """The linear model of the law whose record ``p`` and state ``s`` are;
    :class:`ParameterError` in one line naming the law (``what``) where it has none."""
    fn = LINEAR.get(type(p))
    if fn is None:
        raise ParameterError(f"{what}: this law has no linear model (stepper loops needs one)")
    return fn(p, s)


def terms_ss(q_terms, dq_terms) -> tuple:
    """``(A, B, C, D)`` of one input and two outputs (q, dq) whose transfer functions are
    the sums of ``q_terms`` and ``dq_terms``, lists of ``(num, den)`` in z (descending
    powers, each strictly proper or a gain). Each denominator is realised once, in
    controllable canonical form, for both outputs: a resonator that the estimate and its
    derivative share is one mode, not two (a copy of it would stay on the unit circle,
    cut off from the loop, and read as instability)."""
    groups: dict[tuple, list] = {}
    D = np.zeros((2, 1))
    for row, terms in enumerate((q_terms, dq_terms)):
        for num, den in terms:
            lead = float(den[0])
            den = tuple(float(x) / lead for x in den)
            num = np.asarray(num, float) / lead
            if len(den) == 1:  # a gain
                D[row, 0] += num[-1]
                continue
            groups.setdefault(den, [np.zeros(len(den) - 1), np.zeros(len(den) - 1)])
            b = np.zeros(len(den) - 1)
            b[len(b) - len(num) :] = num  # strictly proper: deg num < deg den
            groups[den][row] += b
    n = sum(len(d) - 1 for d in groups)
    A, B, C, at = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((2, n)), 0
    for den, (bq, bdq) in groups.items():  # block diagonal
        m = len(den) - 1
        A[at, at : at + m] = -np.asarray(den[1:])
        A[at + 1 : at + m, at : at + m - 1] = np.eye(m - 1)
        B[at, 0] = 1.0
        C[:, at : at + m] = np.vstack([bq, bdq])
        at += m
    return A, B, C, D
