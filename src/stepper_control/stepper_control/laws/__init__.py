"""The control laws that plug into the two controllers, and their registry.

A *position law* supplies the learning term of i_q* in (10) and its time
derivative, which u_q of (11) carries::

    step(p, s, k, t, e_theta, e_omega, i_q, base) -> (estimate [A], d estimate/dt [A/s])

``base`` is the feedback part -k_omega e_omega - k_v e_theta of (10), so that
a law that feeds back e_iq = i_q - (base + estimate) can solve that
algebraic loop itself (footnote 12).

A *current law* supplies the learning terms of u_d and u_q in (11)::

    step(p, s, k, t, e_id, e_iq, omega, i_d, i_q, v_d, v_q) -> (q_d_hat [V], q_q_hat [V])

with the speed estimate, the measured d, q currents and the voltages of (11)
without the learning terms, which an observer-based law needs.

``p`` is the law's parameter record (an immutable :class:`typing.NamedTuple`
class of the law's own) and ``s`` its state record (arrays, updated in
place); ``k`` is the step, ``t = k Ts`` [s]. Both functions are compiled with
numba and must be numba-compatible. A law is registered with
:func:`register_position_law` or :func:`register_current_law`; the
``algorithm`` parameter of the controller names it. The controllers call a
law through :func:`position_law_step` and :func:`current_law_step`, which
select the law's ``step`` by the class of its record (at compile time with
numba, so every law is called directly). A law knows only its own gains, N_r,
L0 and T* (``common``).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable

from stepper_interfaces.params import ParameterError, ParamSpec

from ..jit import on_numba, uncached

__all__ = [
    "Law",
    "POSITION_LAWS",
    "CURRENT_LAWS",
    "register_position_law",
    "register_current_law",
    "import_law_modules",
    "position_law_step",
    "current_law_step",
]


@dataclass(frozen=True)
class Law:
    """One control law of one loop.

    Attributes
    ----------
    name : str
        The ``algorithm`` value that selects it.
    params : tuple of ParamSpec
        Its parameters (declared by the node when selected).
    build : callable
        ``build(values, ts) -> (record, state)``: ``values`` holds the
        validated parameters of the whole controller (its common ones and the
        law's), ``ts`` the sample time [s].
    record : type
        The NamedTuple class of its parameter record.
    step : callable
        The compiled step function (signature in the module docstring).
    """

    name: str
    params: tuple[ParamSpec, ...]
    build: Callable
    record: type
    step: Callable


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
        _TWINS[fn] = uncached(fn, **callees)
    return _TWINS[fn]


def is_builtin(record) -> bool:
    """Whether a law record (or its class) is one of this package's built-in laws, which the
    cached controllers may carry; any other runs through uncached twins (:func:`jit.uncached`)."""
    cls = record if isinstance(record, type) else type(record)
    return cls.__module__.startswith(__name__ + ".")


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

from . import adaptive, delay_line, pade, pi  # noqa: E402,F401  (the built-in laws register)
