r"""The PiezoActuator's hysteresis laws beside eq. 25 as printed: steady Dahl and Bouc-Wen.

``hysteresis_law`` selects one (the derivations are in docs/hysteresis.md, sections 1-4):

0. ``LITERAL``: eq. 22-25 as printed (the paper's; the default), integrated by :mod:`.plant`
   and :mod:`.plant_strong`.
1. ``STEADY_DAHL``: the second-order space-domain Dahl model of Bliman and Sorine,
   :math:`dV/ds = A V + B u_p \operatorname{sgn}(\dot x)`, :math:`s` the path length
   (:math:`ds = |dx|`), :math:`A = [[0, 1], [-a_2, -a_1]]`, :math:`B = [0, 1]^T`,
   :math:`F_h = b_1 p_1 + b_0 p_2`.  In time:

   .. math::  \dot p_1 = p_2 |\dot x|, \qquad
              \dot p_2 = -a_2 p_1 |\dot x| - a_1 p_2 |\dot x| + u_p \dot x.

   It is eq. 23-25 with :math:`p_2 \to \operatorname{sgn}(\dot x) p_2` (which turns the
   paper's :math:`A_h \dot x` and :math:`C_h = [b_1, \operatorname{sgn}(\dot x) b_0]` into the
   above) except for the input term, :math:`u_p |\dot x|` in the paper's variables instead of
   :math:`u_p \dot x`.  Its x-domain fixed points are :math:`(\pm u_p/a_2, 0)`, one per
   direction, so a cycle converges to a closed, rate-independent loop.  ``p2`` here is the
   path-length derivative of ``p1`` (the paper's ``p2`` is ``sgn(dx)`` times it), and
   :math:`F_h` is continuous across velocity reversals, also with ``b0 != 0`` (no
   Coulomb-like jump, no stick band).
2. ``BOUC_WEN``: the standard piezo model :math:`x = d u - h`,
   :math:`\dot h = \alpha d \dot u - \beta |\dot u| h - \gamma \dot u |h|`, with the stack's
   dynamics of eq. 22 around it through the force :math:`F_h = K h`:

   .. math::  M \ddot x + D \dot x + K x = T u - K h,

   whose rest position is :math:`x = (T/K) u - h`: the standard model when ``T = K bw_d`` (the
   default ``bw_d`` is the paper's T/K).  ``h`` [m] depends on the voltage path only, so it is
   advanced in the voltage domain, :math:`dh/du = \alpha d - \beta \operatorname{sgn}(du) h
   - \gamma |h|`, exactly (:func:`bouc_wen_advance`).  A held input that jumps at a
   communication point moves ``h`` along the jump as an infinitely fast ramp would (the law is
   rate independent); within a step ``u`` ramps at ``u_rate`` (first-order hold; 0 for a
   zero-order hold, where ``h`` is then constant over the step and the step is the exact
   linear map; along a ramp that keeps ``h``'s sign ``h`` is one exponential in time,
   :func:`bouc_wen_ramp`, and the plant's step is in closed form, else it is integrated by
   :func:`advance_bouc_wen`).  Admissible: ``bw_d > 0``, ``bw_alpha >= 0``, ``|bw_gamma| <= bw_beta`` (the
   bounded class of Ikhouane and Rodellar: ``h`` stays within ``max(|h0|, alpha d / (beta -
   |gamma|))``).

The time-domain integrators here follow :func:`.plant_strong.advance`: Dormand-Prince 5(4)
with error control (``RK_TOL`` of the response scale), the steady Dahl form's velocity
reversals located as events (its right-hand side is a polynomial on each branch), and the step
ended once the actuator is at rest under a held input.  Only the standard library is used.
"""
from __future__ import annotations

import math
from typing import List, Mapping

from .paper import K as _K_PAPER, T as _T_PAPER
from .plant_strong import (MAX_RK_STEPS, REST_TOL, RK_TOL, X_FLOOR, StrongCouplingError,
                           _named, _not_at_rest, _overflowed, _zero_time, dopri)

__all__ = ["LITERAL", "STEADY_DAHL", "BOUC_WEN", "LAWS", "LAW_DESCRIPTION", "BW_PARAMETERS",
           "check_law", "bouc_wen_advance", "bouc_wen_ramp", "advance_steady", "steady_at_rest",
           "advance_bouc_wen"]

LITERAL, STEADY_DAHL, BOUC_WEN = 0, 1, 2
#: value -> what it is
LAWS = {LITERAL: "eq. 22-25 as printed", STEADY_DAHL: "steady Dahl (Bliman-Sorine space domain)",
        BOUC_WEN: "Bouc-Wen"}
LAW_DESCRIPTION = ("hysteresis law: 0 eq. 22-25 as printed (the paper's, default; no steady "
                   "loop), 1 steady rate-independent Dahl (Bliman-Sorine space domain: eq. 25 "
                   "with u_p |dx|, p2 the path-length form, F_h = b1 p1 + b0 p2), 2 Bouc-Wen "
                   "(F_h = K h, dh/dt = bw_alpha bw_d du/dt - bw_beta |du/dt| h - bw_gamma "
                   "du/dt |h|)")

#: Bouc-Wen parameters and their defaults: the paper's T/K as d (so that the rest position is
#: x = d u - h), and a stack with a 12 % loop (alpha, beta [1/V], gamma [1/V])
BW_PARAMETERS = {"bw_d": _T_PAPER / _K_PAPER, "bw_alpha": 0.30, "bw_beta": 0.03,
                 "bw_gamma": 0.01}


def check_law(law, params: Mapping[str, float]) -> int:
    """The law as an int; ``ValueError`` naming the parameter and its value if unusable."""
    if isinstance(law, bool) or not isinstance(law, (int, float)) or law not in LAWS:
        raise ValueError(f"parameter 'hysteresis_law' = {law!r} is invalid: must be "
                         + ", ".join(f"{k} ({v})" for k, v in LAWS.items()))
    for name in BW_PARAMETERS:
        value = params[name]
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"parameter '{name}' = {value!r} is invalid: must be finite")
    if not params["bw_d"] > 0.0:
        raise ValueError(f"parameter 'bw_d' = {params['bw_d']!r} m/V is invalid: must be > 0")
    if not params["bw_alpha"] >= 0.0:
        raise ValueError(f"parameter 'bw_alpha' = {params['bw_alpha']!r} is invalid: "
                         "must be >= 0")
    if not params["bw_beta"] >= 0.0:
        raise ValueError(f"parameter 'bw_beta' = {params['bw_beta']!r} 1/V is invalid: "
                         "must be >= 0")
    if not abs(params["bw_gamma"]) <= params["bw_beta"]:
        raise ValueError(f"parameter 'bw_gamma' = {params['bw_gamma']!r} 1/V is invalid: "
                         f"|bw_gamma| must be <= bw_beta = {params['bw_beta']!r} 1/V (else h "
                         "grows without bound along a monotone voltage)")
    return int(law)


# ====================================================================== Bouc-Wen, voltage domain
def _phi(q: float, xi: float) -> float:
    """(1 - exp(-q xi)) / q, continuous at q = 0 (= xi)."""
    z = q * xi
    if abs(z) < 1e-300 or q == 0.0:
        return xi
    return -math.expm1(-z) / q


def _bouc_wen_branch(h: float, du: float, d: float, alpha: float, beta: float, gamma: float):
    r"""``(xi, q, slope, xi_star)`` of :func:`bouc_wen_advance` for ``du != 0``: the branch
    ``h`` keeps its sign on over the progress ``xi = |du|``, where :math:`h(\xi) = h +
    \mathrm{slope}\,(1 - e^{-q \xi})/q`, and ``xi_star``, the progress at which it reaches zero
    (inf: never)."""
    sig = 1.0 if du > 0.0 else -1.0
    xi = du * sig
    drive = sig * alpha * d  # dh/dxi at h = 0
    if h == 0.0:
        sg = 1.0 if drive > 0.0 else (-1.0 if drive < 0.0 else 0.0)
    else:
        sg = 1.0 if h > 0.0 else -1.0
    q = beta + sig * gamma * sg
    slope = drive - q * h
    xi_star = math.inf
    if h != 0.0 and slope * h < 0.0 and drive * h < 0.0:
        # heading for zero and beyond: where h = 0, phi* = -h / slope
        phi_star = -h / slope
        z = q * phi_star
        if q == 0.0:
            xi_star = phi_star
        elif z < 1.0:
            xi_star = -math.log1p(-z) / q
    return xi, q, slope, xi_star


def bouc_wen_advance(h: float, du: float, d: float, alpha: float, beta: float,
                     gamma: float) -> float:
    r"""``h`` after a monotone voltage change ``du`` [V], exactly.

    With :math:`\sigma = \operatorname{sgn}(du)` and the progress :math:`\xi = \sigma (u - u_0)
    \ge 0`, :math:`dh/d\xi = \sigma \alpha d - q h`, :math:`q = \beta + \sigma \gamma
    \operatorname{sgn}(h)`: linear while ``h`` keeps its sign, so :math:`h = h_0 + (\sigma
    \alpha d - q h_0)(1 - e^{-q \xi})/q`; ``h`` crosses zero at most once (after it, it moves
    away from zero towards :math:`\sigma \alpha d / q`), where the solution is continued with
    the other sign."""
    if du == 0.0:
        return h
    xi, q, slope, xi_star = _bouc_wen_branch(h, du, d, alpha, beta, gamma)
    if xi_star < xi:
        # the rest of the change on the branch that leaves zero
        _, q, slope, _ = _bouc_wen_branch(0.0, du, d, alpha, beta, gamma)
        return slope * _phi(q, xi - xi_star)
    return h + slope * _phi(q, xi)


def bouc_wen_ramp(h: float, du: float, d: float, alpha: float, beta: float, gamma: float):
    r"""``(h_inf, q)`` [m, 1/V]: ``h`` along the monotone voltage change ``du`` [V] is
    :math:`h_\infty + (h - h_\infty) e^{-q \xi}` (:math:`\xi = |u - u_0|`, the branch of
    :func:`bouc_wen_advance`), or ``None`` where it is not one exponential: ``h`` crosses
    zero within ``du``, or ``q <= 0`` (``h`` linear in :math:`\xi`), or ``du = 0``."""
    if du == 0.0:
        return None
    xi, q, slope, xi_star = _bouc_wen_branch(h, du, d, alpha, beta, gamma)
    if xi_star < xi or not q > 0.0:
        return None
    return h + slope / q, q


# ====================================================================== time-domain integrators
def advance_steady(state: List[float], coef, u: float, u_rate: float, h: float,
                   omega: float) -> List[float]:
    """Advance ``[x, v, p1, p2, s, stuck, dt]`` by ``h`` under ``u + u_rate t``, steady Dahl law.

    ``coef = (T, K, D, M, a1, a2, b1, b0, u_p)``; ``s`` is the direction of the last motion,
    ``stuck`` is always 0 (the force is continuous: at rest the actuator moves in the
    direction of the net force ``R = T u - K x - F_h``), ``dt`` the next step size."""
    T, K, D, M, a1, a2, b1, b0, up = coef
    x, v, p1, p2, s, _, dt = state
    Tu0, Tr = T * u, T * u_rate
    invM, invK = 1.0 / M, 1.0 / K
    scale = max(abs(x), abs(Tu0) * invK, abs(Tu0 + Tr * h) * invK, X_FLOOR)
    ab1 = abs(b1)
    rho = a1 + math.sqrt(a2)
    t = 0.0
    steps = 0
    f = None
    fs = None
    if v != 0.0 and not s * v > 0.0:  # a motion given by initial conditions: its direction
        s = 1.0 if v > 0.0 else -1.0
    while t < h:
        if v == 0.0:
            R = Tu0 + Tr * t - K * x - b1 * p1 - b0 * p2
            if R > 0.0:
                s = 1.0
            elif R < 0.0:
                s = -1.0
            elif Tr != 0.0:
                s = 1.0 if Tr > 0.0 else -1.0
            else:
                return [x, 0.0, p1, p2, s, 0.0, dt]
            if Tr == 0.0:
                Keff = K + s * (b1 * p2 + b0 * (up * s - a2 * p1 - a1 * p2))
                if Keff > 0.0 and abs(R) <= REST_TOL * scale * Keff:
                    return [x, 0.0, p1, p2, s, 0.0, dt]
        if fs != s:
            f = _steady_rhs(Tu0, Tr, K, D, invM, a1, a2, b1, b0, up * s, s)
            fs = s
        kd = s * (b1 * p2 + b0 * (up * s - a2 * p1 - a1 * p2))
        rate = max(omega, math.sqrt(abs(K + kd) * invM), rho * abs(v))
        if not dt > 0.0:
            dt = 0.05 / rate
        dt = min(dt, h - t)
        if dt <= 0.0:
            break
        new, k1, k7, err = dopri(f, t, dt, x, v, p1, p2)
        steps += 1
        if steps > MAX_RK_STEPS:
            raise _not_at_rest(h, rate, D)
        sc = max(scale, abs(new[0]))
        e = max(abs(err[0]) / sc, abs(err[1]) / (rate * sc),
                abs(b1 * err[2] + b0 * err[3]) * invK / sc,
                (ab1 * abs(err[3]) + b0 * (a2 * abs(err[2]) + a1 * abs(err[3]))) * invK)
        e /= RK_TOL
        if not math.isfinite(e):
            raise _overflowed(new, u, u_rate, "the steady Dahl law, parameters " + _named(coef))
        if not e <= 1.0:
            dt *= max(0.2, 0.9 * e ** -0.2)
            continue
        x1, v1, q1, q2 = new
        if v1 * s < 0.0:
            # the velocity changes sign in this step: cut it at the zero (Newton on the step
            # length, each iterate a fresh step from the step's start)
            tau = _zero_time(v, k1[1], v1, k7[1], dt)
            for _ in range(8):
                mid, _, km, _ = dopri(f, t, tau, x, v, p1, p2)
                if km[1] == 0.0:
                    break
                nxt = tau - mid[1] / km[1]
                if not 0.0 < nxt <= dt:
                    break
                done = abs(nxt - tau) <= 1e-15 * dt
                tau = nxt
                if done:
                    break
            mid, _, _, _ = dopri(f, t, tau, x, v, p1, p2)
            x, v, p1, p2 = mid[0], 0.0, mid[2], mid[3]
            t += tau
            scale = max(scale, abs(x))
            continue
        x, v, p1, p2 = x1, v1, q1, q2
        t += dt
        scale = max(scale, abs(x))
        dt *= min(5.0, 0.9 * e ** -0.2) if e > 0.0 else 5.0
        if Tr == 0.0:
            # rest: the motion about the branch's equilibrium has died out
            F = b1 * p1 + b0 * p2
            Keff = K + s * (b1 * p2 + b0 * (up * s - a2 * p1 - a1 * p2))
            if Keff > 0.0:
                dxe = (Tu0 - F - K * x) / Keff
                if dxe * dxe + v * v * M / Keff <= (REST_TOL * scale) ** 2:
                    return [x, 0.0, p1, p2, s, 0.0, dt]
    return [x, v, p1, p2, s, 0.0, dt]


def steady_at_rest(x: float, p1: float, p2: float, coef, u: float) -> bool:
    """Does the actuator at rest at ``x`` stay there under the held ``u`` (the net force within
    :func:`advance_steady`'s rest tolerance of the branch it would move on)?"""
    T, K, D, M, a1, a2, b1, b0, up = coef
    R = T * u - K * x - b1 * p1 - b0 * p2
    if R == 0.0:
        return True
    s = 1.0 if R > 0.0 else -1.0
    Keff = K + s * (b1 * p2 + b0 * (up * s - a2 * p1 - a1 * p2))
    scale = max(abs(x), abs(T * u) / K, X_FLOOR)
    return Keff > 0.0 and abs(R) <= REST_TOL * scale * Keff


def _steady_rhs(Tu0, Tr, K, D, invM, a1, a2, b1, b0, ups, s):
    """The steady Dahl law's right-hand side on the branch of direction ``s`` (a polynomial:
    ``|v| = s v``)."""

    def f(tt, x, v, p1, p2):
        w = s * v
        return (v, (Tu0 + Tr * tt - b1 * p1 - b0 * p2 - D * v - K * x) * invM, p2 * w,
                (ups - a2 * p1 - a1 * p2) * w)

    return f


def advance_bouc_wen(state: List[float], coef, u: float, u_rate: float, h: float,
                     omega: float) -> List[float]:
    """Advance ``[x, v, h_bw, 0, s, 0, dt]`` by ``h`` under ``u + u_rate t`` (``u_rate != 0``).

    ``coef = (T, K, D, M, d, alpha, beta, gamma)``.  ``x, v, h`` are integrated together (the
    right-hand side is continuous; its kink at ``h = 0`` is in the second derivative of h and
    is left to the error control)."""
    T, K, D, M, d, alpha, beta, gamma = coef
    x, v, hb, _, s, _, dt = state
    Tu0, Tr = T * u, T * u_rate
    invM, invK = 1.0 / M, 1.0 / K
    ra = u_rate * alpha * d
    rb = abs(u_rate) * beta
    rg = u_rate * gamma

    def f(tt, x, v, hb, _):
        return (v, (Tu0 + Tr * tt - K * hb - D * v - K * x) * invM,
                ra - rb * hb - rg * (hb if hb >= 0.0 else -hb), 0.0)

    rate = max(omega, (beta + abs(gamma)) * abs(u_rate))
    scale = max(abs(x), abs(Tu0) * invK, abs(Tu0 + Tr * h) * invK, abs(hb), X_FLOOR)
    t = 0.0
    steps = 0
    if not dt > 0.0:
        dt = 0.05 / rate
    while t < h:
        dt = min(dt, h - t)
        if dt <= 0.0:
            break
        new, _, _, err = dopri(f, t, dt, x, v, hb, 0.0)
        steps += 1
        if steps > MAX_RK_STEPS:
            raise StrongCouplingError(
                f"the plant needs more than {MAX_RK_STEPS} internal steps in one communication "
                f"step of {h!r} s under the ramp 'u_rate' = {u_rate!r} V/s")
        sc = max(scale, abs(new[0]), abs(new[2]))
        e = max(abs(err[0]) / sc, abs(err[1]) / (rate * sc), abs(err[2]) / sc) / RK_TOL
        if not math.isfinite(e):
            raise _overflowed(new, u, u_rate, "the Bouc-Wen law")
        if not e <= 1.0:
            dt *= max(0.2, 0.9 * e ** -0.2)
            continue
        x, v, hb = new[0], new[1], new[2]
        t += dt
        scale = sc
        dt *= min(5.0, 0.9 * e ** -0.2) if e > 0.0 else 5.0
    return [x, v, hb, 0.0, s, 0.0, dt]
