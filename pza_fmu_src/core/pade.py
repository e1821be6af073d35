"""Pade approximations of a dead time, written out for the FMU cores (no python-control)."""
from __future__ import annotations

import math
from typing import List, Tuple

__all__ = ["MAX_PADE_ORDER", "pade_coefficients"]

#: the highest Pade order a model delay may have (beyond it the coefficients span more than
#: 1e30 for the delays of the paper and the realization is ill-conditioned)
MAX_PADE_ORDER = 10


def pade_coefficients(delay: float, order: int) -> Tuple[List[float], List[float]]:
    r"""Numerator and denominator (highest power first) of the ``order``-th Pade approximation
    of ``exp(-delay s)``.

    Written out here because an FMU may not import python-control (``control.pade`` gives the
    same polynomials; the tests compare them).  The [N/N] Pade approximant of ``exp(-x)`` is
    ``P_N(-x)/P_N(x)`` with

    .. math::

        P_N(x) = \sum_{j=0}^{N} c_j x^j, \qquad
        c_j = \frac{(2N - j)!\,N!}{(2N)!\,j!\,(N - j)!}

    (Baker & Graves-Morris, *Pade Approximants*, 2nd ed., 1996, sec. 1.2), and ``x = delay s``.
    ``order`` = 1 is the paper's eq. 12, ``(1 - 0.5 dT s)/(1 + 0.5 dT s)``.  ``delay`` = 0 gives
    ``1/1``.  The polynomials are scaled so that the denominator's leading coefficient is 1, as
    ``control.pade`` returns them.
    """
    if not math.isfinite(delay) or delay < 0.0:
        raise ValueError(f"parameter 'delay' = {delay!r} s is invalid: must be finite and >= 0")
    if int(order) != order or not 1 <= order <= MAX_PADE_ORDER:
        raise ValueError(f"parameter 'delay_model' = {order!r} is invalid: Pade order must be "
                         f"an integer from 1 to {MAX_PADE_ORDER}")
    n = int(order)
    if delay == 0.0:
        return [1.0], [1.0]
    c = [math.factorial(2 * n - j) * math.factorial(n)
         / (math.factorial(2 * n) * math.factorial(j) * math.factorial(n - j)) for j in range(n + 1)]
    num = [c[j] * (-delay) ** j for j in range(n, -1, -1)]
    den = [c[j] * delay ** j for j in range(n, -1, -1)]
    lead = den[0]
    return [v / lead for v in num], [v / lead for v in den]
