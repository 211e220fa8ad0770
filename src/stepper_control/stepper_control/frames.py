"""The Park transform between the fixed (a, b) phase frame and the rotor's (d, q) frame.

The electrical angle of a hybrid step motor is N_r theta (paper section II). The
plant, the position controller and the current controller all turn phase
quantities into (d, q) and back through these two functions; each takes the
cosine and the sine of the angle, which its caller has computed once for the
sample.
"""

from __future__ import annotations

from .jit import njit

__all__ = ["park", "inv_park"]


@njit(cache=True, inline="always")  # on the step's path: no call
def park(c, s, x_a, x_b):
    r"""The (d, q) components of the phase quantities (x_a, x_b).

    .. math::

        x_d = \cos(N_r \theta) x_a + \sin(N_r \theta) x_b, \qquad
        x_q = -\sin(N_r \theta) x_a + \cos(N_r \theta) x_b

    Parameters
    ----------
    c, s : float
        cos(N_r theta) and sin(N_r theta) [-].
    x_a, x_b : float
        Phase currents [A] or voltages [V].

    Returns
    -------
    x_d, x_q : float
        The same quantity in the (d, q) frame, in the unit of the inputs.

    Examples
    --------
    >>> park(0.0, 1.0, 2.0, 3.0)  # N_r theta = pi / 2
    (3.0, -2.0)
    """
    return c * x_a + s * x_b, -s * x_a + c * x_b


@njit(cache=True, inline="always")  # on the step's path: no call
def inv_park(c, s, x_d, x_q):
    r"""The phase quantities (x_a, x_b) of the (d, q) components (x_d, x_q).

    .. math::

        x_a = \cos(N_r \theta) x_d - \sin(N_r \theta) x_q, \qquad
        x_b = \sin(N_r \theta) x_d + \cos(N_r \theta) x_q

    Parameters
    ----------
    c, s : float
        cos(N_r theta) and sin(N_r theta) [-].
    x_d, x_q : float
        (d, q) components [A] or [V].

    Returns
    -------
    x_a, x_b : float
        The phase quantities, in the unit of the inputs.

    Examples
    --------
    >>> inv_park(0.0, 1.0, 3.0, -2.0)  # undoes the example of park
    (2.0, 3.0)
    """
    return c * x_d - s * x_q, s * x_d + c * x_q
