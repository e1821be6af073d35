r"""General integrator of eq. 22-25: any coupling strength, ``b0 != 0`` with stick-slip.

:mod:`.plant` takes the Dahl force as a weak forcing of the exact linear map; that is fast and
exact to 1e-6 of the range of x only while :math:`|dF_h/dx| \ll K`.  Where the Dahl force is a
sizeable part of the total force, or where :math:`b_0 \ne 0` makes it jump at every velocity
reversal, the plant calls :func:`advance` instead: eq. 22-25 integrated in time as one system
of four ODEs, with error control and the velocity reversals located as events.

Between reversals, the direction :math:`s = \operatorname{sgn}(\dot x)` is constant and the
right-hand side

.. math::

    \dot x = v,\quad M\dot v = T u(t) - D v - K x - b_1 p_1 - b_0 s p_2,\quad
    \dot p_1 = p_2 v,\quad \dot p_2 = (u_p - a_2 p_1 - a_1 s p_2)\, v

is a polynomial, integrated by the Dormand-Prince 5(4) pair with local error control on x, on
v (scaled by the fastest rate) and on the force errors :math:`b_1 e_{p1} + b_0 e_{p2}`,
:math:`b_1 e_{p2}` (scaled by K).  An accepted step whose velocity changes sign is cut at the
zero of v (cubic Hermite estimate, then Newton iterations, each a fresh Runge-Kutta step from
the step's start); there the direction is decided again.

The stuck actuator (stated model).  At :math:`v = 0` the b0 term is set-valued,
:math:`F_h \in b_1 p_1 + b_0 p_2 [-1, 1]` (Filippov).  With the non-Dahl, non-damping force
:math:`R = T u - K x - b_1 p_1`, a motion in direction ``s`` is consistent when
:math:`s (R - b_0 p_2 s) > 0`:

* up if :math:`R - b_0 p_2 > 0`, down if :math:`R + b_0 p_2 < 0`;
* neither (only when :math:`p_2 \ge 0`, :math:`|R| \le b_0 p_2`): the actuator *sticks*:
  :math:`v = 0`, x and the Dahl state held, :math:`F_h = T u - K x` the holding force, until
  :math:`|R(t)|` exceeds :math:`b_0 p_2` (the break-away time is exact under a ramping input,
  R being linear in t);
* both (only when :math:`p_2 < 0`: the b0 term is then anti-friction): the direction of R;
  with :math:`R = 0` the actuator stays at rest.

With ``b0 = 0`` this is the usual reversal: the direction of R.  None of it depends on the
host's step: the integration runs on its own error-controlled steps across communication
points, which only cut a step short.

Rest.  With the input held (no ramp), once the motion about the equilibrium of the current
branch (linearized: :math:`K_{eff} = K + dF_h/dx`) is below ``REST_TOL`` of the response
scale, the actuator is put at rest (v = 0) and the step ends there: a step of any length from
near rest costs one Runge-Kutta step, and a transient costs its own duration, not the step's.
"""
from __future__ import annotations

import math
from typing import List, Tuple

__all__ = ["advance", "dopri", "StrongCouplingError", "RK_TOL", "REST_TOL"]

#: local error per Runge-Kutta step, relative to the response scale
RK_TOL = 1e-9
#: motion amplitude, relative to the response scale, below which the actuator is at rest
#: (above the noise the error control leaves, RK_TOL; its snap moves x by less than this)
REST_TOL = 1e-8
#: smallest response scale [m] (an actuator at rest at x = 0 under u = 0)
X_FLOOR = 1e-12
#: bound on the work of one call: Runge-Kutta steps (accepted or rejected)
MAX_RK_STEPS = 2_000_000

# Dormand-Prince 5(4) (scipy.integrate.RK45's tableau), written out on floats: scipy's solvers
# cost about 100 us of overhead per step on this 4-state system, the plain loop a tenth of it.
_C2, _C3, _C4, _C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9
_A21 = 1 / 5
_A31, _A32 = 3 / 40, 9 / 40
_A41, _A42, _A43 = 44 / 45, -56 / 15, 32 / 9
_A51, _A52, _A53, _A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
_A61, _A62, _A63, _A64, _A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
_B1, _B3, _B4, _B5, _B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
_E1, _E3, _E4, _E5, _E6, _E7 = (71 / 57600, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525,
                                -1 / 40)


class StrongCouplingError(ValueError):
    """The integration would take more than ``MAX_RK_STEPS`` steps within one call."""


#: the names of ``coef`` of :func:`advance` (and of the steady Dahl law's integrator), in order
COEF_NAMES = ("T", "K", "D", "M", "a1", "a2", "b1", "b0", "u_p")


def _not_at_rest(h: float, rate: float, D: float) -> StrongCouplingError:
    """The refusal of a step of ``h`` [s] that needs more than ``MAX_RK_STEPS`` internal steps
    at ``rate`` [1/s] (a Dahl-type law whose motion does not die out, ``D`` [N.s/m])."""
    return StrongCouplingError(
        f"the plant needs more than {MAX_RK_STEPS} internal steps in one communication "
        f"step of {h!r} s (rate {rate!r} 1/s): it does not come to rest "
        f"(parameter 'D' = {D!r} N.s/m too small?)")


def _overflowed(state, u: float, u_rate: float, law: str) -> StrongCouplingError:
    """The refusal of a motion no longer finite after a step from ``state`` under ``u`` [V]
    and ``u_rate`` [V/s]; ``law`` says which law with which parameters (:func:`_named`)."""
    return StrongCouplingError(
        f"the plant's motion overflowed (state {state!r}) under input 'u' = {u!r} V, "
        f"'u_rate' = {u_rate!r} V/s with {law}: it is no longer finite")


def _named(coef) -> str:
    """``coef`` (:data:`COEF_NAMES`) as "'T' = 1.0, 'K' = 2.0, ..." for a message."""
    return ", ".join(f"'{n}' = {c!r}" for n, c in zip(COEF_NAMES, coef))


def _rk_step(c, s, t, dt, x, v, p1, p2):
    """One Dormand-Prince step of length ``dt`` from ``(x, v, p1, p2)`` at ``t``.

    Returns the new state, its acceleration and the error estimate (ex, ev, ep1, ep2)."""
    Tu0, Tr, K, D, invM, a1, a2, b1, b0, up = c
    b0s = b0 * s
    a1s = a1 * s

    def f(tt, x, v, p1, p2):
        return (v, (Tu0 + Tr * tt - b1 * p1 - b0s * p2 - D * v - K * x) * invM, p2 * v,
                (up - a2 * p1 - a1s * p2) * v)

    new, k1, k7, err = dopri(f, t, dt, x, v, p1, p2)
    return new, k1[1], k7[1], err


def dopri(f, t, dt, x, v, p1, p2):
    """One Dormand-Prince 5(4) step of ``(x, v, p1, p2)' = f(t, x, v, p1, p2)`` (plain floats).

    Returns the new state, the derivatives at the start and at the end (FSAL) and the error
    estimate, all as sequences of four floats."""
    k1 = f(t, x, v, p1, p2)
    h = dt
    k2 = f(t + _C2 * h, x + h * _A21 * k1[0], v + h * _A21 * k1[1], p1 + h * _A21 * k1[2],
           p2 + h * _A21 * k1[3])
    k3 = f(t + _C3 * h, *[y + h * (_A31 * a + _A32 * b)
                          for y, a, b in zip((x, v, p1, p2), k1, k2)])
    k4 = f(t + _C4 * h, *[y + h * (_A41 * a + _A42 * b + _A43 * cc)
                          for y, a, b, cc in zip((x, v, p1, p2), k1, k2, k3)])
    k5 = f(t + _C5 * h, *[y + h * (_A51 * a + _A52 * b + _A53 * cc + _A54 * d)
                          for y, a, b, cc, d in zip((x, v, p1, p2), k1, k2, k3, k4)])
    k6 = f(t + h, *[y + h * (_A61 * a + _A62 * b + _A63 * cc + _A64 * d + _A65 * e)
                    for y, a, b, cc, d, e in zip((x, v, p1, p2), k1, k2, k3, k4, k5)])
    new = [y + h * (_B1 * a + _B3 * cc + _B4 * d + _B5 * e + _B6 * g)
           for y, a, cc, d, e, g in zip((x, v, p1, p2), k1, k3, k4, k5, k6)]
    k7 = f(t + h, *new)
    err = [h * (_E1 * a + _E3 * cc + _E4 * d + _E5 * e + _E6 * g + _E7 * q)
           for a, cc, d, e, g, q in zip(k1, k3, k4, k5, k6, k7)]
    return new, k1, k7, err


def _decide(c, t, x, p1, p2) -> Tuple[float, bool]:
    """Direction after a zero of the velocity: ``(s, stuck)`` (module docstring)."""
    Tu0, Tr, K, D, invM, a1, a2, b1, b0, up = c
    R = Tu0 + Tr * t - K * x - b1 * p1
    f = b0 * p2
    up_ok = R - f > 0.0
    down_ok = R + f < 0.0
    if up_ok and down_ok:  # anti-friction (p2 < 0): the direction of R
        return (1.0 if R > 0.0 else -1.0), False
    if up_ok:
        return 1.0, False
    if down_ok:
        return -1.0, False
    if b0 > 0.0 and f > 0.0:
        return 0.0, True
    # b0 = 0 (or b0 p2 = 0) and R = 0: in balance; a ramp decides at the next look
    if Tr != 0.0:
        return (1.0 if Tr > 0.0 else -1.0), False
    return 0.0, False


def advance(state: List[float], coef, u: float, u_rate: float, h: float,
            omega: float) -> List[float]:
    """Advance ``state = [x, v, p1, p2, s, stuck, dt]`` by ``h`` under ``u + u_rate t``.

    ``coef = (T, K, D, M, a1, a2, b1, b0, u_p)``; ``omega`` the largest pole modulus of the
    linear part.  Returns the new state (``dt`` the step size to try next)."""
    T, K, D, M, a1, a2, b1, b0, up = coef
    x, v, p1, p2, s, stuck, dt = state
    c = (T * u, T * u_rate, K, D, 1.0 / M, a1, a2, b1, b0, up)
    Tu0, Tr = c[0], c[1]
    invK = 1.0 / K
    scale = max(abs(x), abs(Tu0) * invK, abs(Tu0 + Tr * h) * invK, X_FLOOR)
    ab1 = abs(b1)
    t = 0.0
    steps = 0
    while t < h:
        if stuck or v == 0.0:
            # at rest: does (or when does) the input move it?
            R0 = Tu0 + Tr * t - K * x - b1 * p1
            fc = b0 * p2 if b0 * p2 > 0.0 else 0.0
            if stuck:
                R1 = R0 + Tr * (h - t)
                if -fc <= R1 <= fc and -fc <= R0 <= fc:
                    return [x, 0.0, p1, p2, s, 1.0, dt]
                if not -fc <= R0 <= fc:
                    tb = t
                else:  # leaves the band during the step (R is linear in t)
                    edge = fc if R1 > fc else -fc
                    tb = t + (edge - R0) / Tr
                    if not tb < h:
                        return [x, 0.0, p1, p2, s, 1.0, dt]
                t = tb
                stuck = 0.0
                Rb = R0 if not -fc <= R0 <= fc else R1
                s = 1.0 if Rb > 0.0 else -1.0
                v = 0.0
            else:
                s, now_stuck = _decide(c, t, x, p1, p2)
                if now_stuck:
                    stuck = 1.0
                    continue
                if s == 0.0:
                    if Tr == 0.0:
                        return [x, 0.0, p1, p2, 0.0, 0.0, dt]
                    # in balance at this instant under a ramp: it moves with the ramp
                    s = 1.0 if Tr > 0.0 else -1.0
                elif Tr == 0.0 and not b0 * p2:
                    # held input and no b0 term: already in balance (to the rest tolerance)?
                    Keff = K + b1 * p2
                    if Keff > 0.0 and abs(R0) <= REST_TOL * scale * Keff:
                        return [x, 0.0, p1, p2, s, 0.0, dt]
        # fastest rate: the linear part, the Dahl branch's stiffness, the Dahl law's own
        f2 = up - a2 * p1 - a1 * s * p2
        kd = b1 * p2 + b0 * s * f2
        rate = max(omega, math.sqrt(abs(K + kd) * c[4]), (a1 + math.sqrt(a2)) * abs(v))
        if not dt > 0.0:
            dt = 0.05 / rate
        dt = min(dt, h - t)
        if dt <= 0.0:
            break
        new, acc0, acc1, err = _rk_step(c, s, t, dt, x, v, p1, p2)
        steps += 1
        if steps > MAX_RK_STEPS:
            raise _not_at_rest(h, rate, D)
        sc = max(scale, abs(new[0]))
        e = max(abs(err[0]) / sc, abs(err[1]) / (rate * sc),
                abs(b1 * err[2] + b0 * s * err[3]) * invK / sc, ab1 * abs(err[3]) * invK)
        e /= RK_TOL
        if not math.isfinite(e):
            raise _overflowed(new, u, u_rate, "parameters " + _named(coef))
        if not e <= 1.0:
            dt *= max(0.2, 0.9 * e ** -0.2)
            continue
        x1, v1, q1, q2 = new
        if v1 * s < 0.0:
            # the velocity changes sign in this step: cut it at the zero
            tau = _zero_time(v, acc0, v1, acc1, dt)
            for _ in range(8):
                mid, accm, _, _ = _rk_step(c, s, t, tau, x, v, p1, p2)
                if accm == 0.0:
                    break
                nxt = tau - mid[1] / accm
                if not 0.0 < nxt <= dt:
                    break
                done = abs(nxt - tau) <= 1e-15 * dt
                tau = nxt
                if done:
                    break
            mid, _, _, _ = _rk_step(c, s, t, tau, x, v, p1, p2)
            x, v, p1, p2 = mid[0], 0.0, mid[2], mid[3]
            t += tau
            scale = max(scale, abs(x))
            s_new, now_stuck = _decide(c, t, x, p1, p2)
            if now_stuck:
                stuck = 1.0
            elif s_new == 0.0:
                s = 0.0
            else:
                s = s_new
            continue
        x, v, p1, p2 = x1, v1, q1, q2
        t += dt
        scale = max(scale, abs(x))
        dt *= min(5.0, 0.9 * e ** -0.2) if e > 0.0 else 5.0
        if Tr == 0.0:
            # rest: the motion about the branch's equilibrium has died out
            F = b1 * p1 + b0 * s * p2
            f2 = up - a2 * p1 - a1 * s * p2
            Keff = K + b1 * p2 + b0 * s * f2
            if Keff > 0.0:
                dxe = (Tu0 - F - K * x) / Keff
                A2 = dxe * dxe + v * v * M / Keff
                if A2 <= (REST_TOL * scale) ** 2:
                    v = 0.0
                    s_new, now_stuck = _decide(c, t, x, p1, p2)
                    if now_stuck:
                        return [x, 0.0, p1, p2, s, 1.0, dt]
                    return [x, 0.0, p1, p2, s, 0.0, dt]
    return [x, v, p1, p2, s, stuck, dt]


def _zero_time(v0: float, a0: float, v1: float, a1: float, dt: float) -> float:
    """First zero in (0, dt] of the cubic Hermite interpolant of v (a the derivatives)."""
    import numpy as np  # only at reversals

    m0, m1 = a0 * dt, a1 * dt
    # v(r) = h00 v0 + h10 m0 + h01 v1 + h11 m1, r in [0, 1]
    c3 = 2 * v0 + m0 - 2 * v1 + m1
    c2 = -3 * v0 - 2 * m0 + 3 * v1 - m1
    c1 = m0
    c0 = v0
    roots = np.roots([c3, c2, c1, c0]) if any((c3, c2)) else np.roots([c1, c0])
    best = 1.0
    for r in roots:
        if abs(r.imag) <= 1e-9 and 0.0 < r.real <= 1.0:
            best = min(best, r.real)
    return float(best * dt)
