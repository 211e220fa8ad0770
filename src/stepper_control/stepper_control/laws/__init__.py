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

from . import registry
from .registry import *  # noqa: F403  (the registry and the law interface)

__all__ = list(registry.__all__)

from . import adaptive, delay_line, pade, pi  # noqa: E402,F401  (the built-in laws register)
