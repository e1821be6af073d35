r"""Eq. 26-28 from the readings of a step response, as the paper does it (section 4).

The paper reads off its measured Fig. 7 the times ``t1``, ``t2`` of the first two peaks, their
heights ``H1``, ``H2``, the steady state ``Hs``, the input step and the initial slope ``S0``,
and computes

.. math::

    a_1 = \frac{2}{t_2 - t_1}\ln\frac{H_1 - H_s}{H_2 - H_s},\quad
    a_2 = \frac{4\pi^2}{(t_2 - t_1)^2} + \frac{a_1^2}{4},\quad
    b_1 = G_{dc}\,a_2,\quad b_0 = S_0,\quad G_{dc} = H_s/\mathrm{step}

(eq. 26; it prints ``t1 - t2`` but eq. 27 inserts ``0.021 - 0.015 > 0``, the period).  With
t1 = 0.015 s, t2 = 0.021 s, H1 = 28.6, H2 = 26.4, Hs = 21.1 (um), step = 75 V, S0 = 0 this gives
eq. 27's a1 = 115.732 and, with the paper's pi = 3.14, eq. 28's a2 = 1098859.58 (the exact pi
gives 1099971.19).  :func:`dahl_from_readings` is that computation; :func:`readings_command`
is ``pza-cosim identify readings``.  Also the home of :class:`IdentificationError`, which
:mod:`orchestration.identification.fit` raises too.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, Optional, Union

from orchestration.components.params import write_params

__all__ = ["IdentificationError", "dahl_from_readings", "readings_parameters",
           "write_readings_params"]


class IdentificationError(ValueError):
    """The data cannot give the parameters; the message says what is missing and where."""


def dahl_from_readings(t1: float, t2: float, H1: float, H2: float, Hs: float, step: float,
                       S0: float = 0.0, pi: float = math.pi) -> Dict[str, float]:
    """Eq. 26 from the readings of a step response (any consistent units).

    ``t1 < t2`` are the times of the first and second peaks, ``t2 - t1`` the period; ``H1``,
    ``H2`` the peak heights, ``Hs`` the steady state, ``step`` the input step, ``S0`` the initial
    slope; ``pi`` the value of pi in eq. 26 (the paper's eq. 28 used 3.14).  Returns ``a1``,
    ``a2``, ``b1`` (= ``G_dc a2``, in the units of H per unit of step), ``b0`` (= ``S0``),
    ``G_dc`` and ``period``.
    """
    vals = dict(t1=t1, t2=t2, H1=H1, H2=H2, Hs=Hs, step=step, S0=S0, pi=pi)
    for k, v in vals.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise IdentificationError(f"reading {k}={v!r} is not finite")
    if not pi > 0:
        raise IdentificationError(f"reading pi={pi!r} must be > 0")
    period = t2 - t1
    if period <= 0:
        raise IdentificationError(f"the second peak (t2={t2!r}) must come after the first "
                                  f"(t1={t1!r}): t2 - t1 is the oscillation period")
    if step == 0:
        raise IdentificationError("the step amplitude is zero: no excitation")
    sgn = -1.0 if Hs < 0 else 1.0  # a negative step: overshoots are below the steady state
    o1, o2 = sgn * (H1 - Hs), sgn * (H2 - Hs)
    if not (o1 > 0 and o2 > 0) or o2 >= o1:
        raise IdentificationError(
            f"no decaying oscillation: the peaks must overshoot the steady state and decay "
            f"(H1 - Hs = {o1!r}, H2 - Hs = {o2!r})")
    a1 = 2.0 / period * math.log(o1 / o2)
    a2 = 4.0 * pi ** 2 / period ** 2 + a1 ** 2 / 4.0
    g_dc = Hs / step
    return {"a1": a1, "a2": a2, "b1": g_dc * a2, "b0": S0, "G_dc": g_dc, "period": period}


def readings_parameters(t1: float, t2: float, H1: float, H2: float, Hs: float, step: float,
                        S0: float = 0.0, pi: float = math.pi) -> Dict[str, object]:
    """PARAMS.json content: the PiezoActuator parameters ``a1, a2, b1, b0`` of eq. 26 from the
    readings, and a ``_meta`` entry with the readings and the conventions."""
    d = dahl_from_readings(t1, t2, H1, H2, Hs, step, S0, pi)
    return {"a1": d["a1"], "a2": d["a2"], "b1": d["b1"], "b0": d["b0"], "_meta": {
        "method": "readings: paper eq. 26-28 from t1, t2, H1, H2, Hs, step, S0",
        "readings": {"t1": t1, "t2": t2, "H1": H1, "H2": H2, "Hs": Hs, "step": step, "S0": S0},
        "pi": pi,
        "period": d["period"],
        "G_dc": d["G_dc"],
        "units": {"a1": "1/s (t in s)", "a2": "1/s2", "b1": "a2 * G_dc, G_dc = Hs/step in the "
                  "units of the heights per unit of the step (the paper: um/V, b1 = 0.281 a2)",
                  "b0": "S0, in the units of the heights per second"},
        "meaning": "eq. 26 fits s^2 + a1 s + a2 to the step response: a1 = 2*decay rate, "
                   "a2 = natural frequency^2",
    }}


def write_readings_params(path: Union[str, Path], t1: float, t2: float, H1: float, H2: float,
                          Hs: float, step: float, S0: float = 0.0,
                          pi: Optional[float] = None) -> Dict[str, object]:
    """Write PARAMS.json for the readings (atomically: a temporary name, then renamed)."""
    params = readings_parameters(t1, t2, H1, H2, Hs, step, S0, math.pi if pi is None else pi)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_params(path, params)
    return params
