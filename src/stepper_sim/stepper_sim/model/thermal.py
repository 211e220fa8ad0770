r"""The winding's temperature, and the resistance it gives.

One thermal state, the winding's temperature rise dT over ambient, heated by the
copper loss and cooled through R_th::

    C_th d(dT)/dt = R(T) (i_a^2 + i_b^2) - dT / R_th,     R(T) = R (1 + alpha dT)

integrated exactly over each sample at the interval's starting loss (time constant
tau_th = R_th C_th of many minutes against a sample of 0.25 ms). alpha = 0 (the default)
keeps R constant, as the paper's model (1) does.
"""

from __future__ import annotations

import math

from stepper_control.jit import njit
from stepper_interfaces.params import ParamSpec

from .records import AUX

__all__ = ["THERMAL_PARAMS", "thermal_fields", "heat"]

THERMAL_PARAMS = (
    ParamSpec(
        "resistance_temp_coeff_1_K",
        0.0,
        "alpha of R(T) = R (1 + alpha dT) [1/K] (0: R constant; copper 0.00393)",
        0.0,
        0.1,
        tunable=True,
    ),
    ParamSpec(
        "thermal_resistance_K_W",
        1.5,
        "R_th, winding to ambient [K/W]: dT = R_th P_cu at steady state (NEMA 34 class)",
        1e-3,
        100.0,
        tunable=True,
    ),
    ParamSpec(
        "thermal_time_constant_s",
        900.0,
        "tau_th = R_th C_th of the winding temperature [s] (NEMA 34 class, 10-20 min)",
        1e-3,
        1e6,
        tunable=True,
    ),
)
"""The winding's thermal parameters, with unit and provenance."""


def thermal_fields(v: dict, ts: float) -> dict:
    """The fields of :class:`~stepper_sim.model.records.PlantParams` of the thermal
    state, from validated values ``v`` and the sample time ``ts`` [s]."""
    return dict(
        alpha=v["resistance_temp_coeff_1_K"],
        R_th=v["thermal_resistance_K_W"],
        th_decay=math.exp(-ts / v["thermal_time_constant_s"]),
    )


@njit(cache=True, inline="always")  # on the step's path: no call
def resistance(p, aux):
    """The phase resistance R(T) [ohm] at the temperature rise in ``aux``."""
    return p.R * (1.0 + p.alpha * aux[AUX.dT_K])  # R(T) = R0 (1 + alpha dT)


@njit(cache=True, inline="always")  # on the step's path: no call
def heat(p, aux, i_a, i_b):
    r"""The winding's temperature rise in ``aux`` over one sample that started at the
    phase currents ``i_a``, ``i_b`` [A], integrated exactly at that loss.

    .. math:: \Delta T_{k+1} = \Delta T_k e^{-T_s/\tau_{th}}
              + R_{th} R(T_k) (i_a^2 + i_b^2) (1 - e^{-T_s/\tau_{th}})

    Parameters
    ----------
    p : PlantParams
        The record.
    aux : ndarray, shape (3,)
        The slow states, slots AUX; its temperature rise [K] is advanced in place.
    i_a, i_b : float
        The phase currents at the start of the sample [A].

    Examples
    --------
    >>> from stepper_sim.model.plant import plant_at_start
    >>> p, s = plant_at_start({"thermal_time_constant_s": 1e-3})  # Ts / tau_th = 0.25
    >>> heat(p, s.aux, 2.0, 0.0)  # steady state: R_th R i^2 = 1.5 K/W 0.4 ohm 4 A^2 = 2.4 K
    >>> round(float(s.aux[AUX.dT_K]), 6) == round(2.4 * (1 - math.exp(-0.25)), 6)
    True
    """
    p_cu = resistance(p, aux) * (i_a * i_a + i_b * i_b)  # copper loss over the interval [W]
    dT = aux[AUX.dT_K]
    aux[AUX.dT_K] = dT * p.th_decay + p.R_th * p_cu * (1.0 - p.th_decay)  # C_th dT' = P - dT/R_th
