r"""Numerical core of the ``HysteresisCompensator`` FMU: inverse Dahl feedforward.

A linear design (open-loop gain, PID, IMC, M-IMC) asks for the voltage ``u`` that would move
the *linear* actuator of eq. 31, :math:`M\ddot x + D\dot x + K x = T u`.  The hysteretic
actuator of eq. 22 obeys :math:`M\ddot x + D\dot x + K x = T u_c - F_h`; it follows the
linear one exactly if

.. math::  u_c = u + \hat F_h / T,

with :math:`\hat F_h` the Dahl force along the path the linear actuator takes.  The
compensator therefore carries its own model of the actuator: the linear part (``M``, ``D``,
``K``, ``T``: the model it inverts against, integrated exactly like the plant's, see
:class:`~.plant.PiezoPlant` with hysteresis off) driven by ``u``, and the Dahl law of eq. 25
(``a1``, ``a2``, ``b1``, ``b0``, ``u_p``) driven by the model's displacement :math:`x_m`,
advanced exactly in the x-domain along it (the path sampled at internal sub-steps with
:math:`\omega h \le 1/2` so that the model's reversals are found; a reversal inside a
sub-step is placed at the extremum of the cubic Hermite interpolant of :math:`x_m`; one exact
Dahl step per monotone piece of the path).

With the compensator's parameters equal to the plant's, the plant's x equals :math:`x_m` but
for the hold of :math:`u_c` over each communication step; with other parameters (mismatch)
the cancellation is partial.  The Dahl law is rate independent, so the compensation does not
depend on the speed of the command, only on its path.

:math:`\hat F_h = b_1 p_1 + b_0 p_2 \operatorname{sgn}(\dot x_m)` (0 for the sign at rest).

``hysteresis_law`` selects the compensator's model of the actuator's hysteresis as in the plant
(:mod:`.hysteresis_laws`): 0 eq. 25 as printed (above), 1 the steady Dahl form (the same
path, the space-domain law: :math:`\hat F_h = b_1 p_1 + b_0 p_2`), 2 Bouc-Wen.  Bouc-Wen's
``h`` is driven by the voltage applied, so the inverse is implicit: :math:`u_c` solves
:math:`T u_c - K h(u_c) = T u`, with ``h`` moved exactly along the voltage path from the last
:math:`u_c` (:func:`.hysteresis_laws.bouc_wen_advance`; Newton's method on a monotone scalar
function while :math:`K\, dh/du_c < T`, i.e. while the stack's static map is invertible).  The
cancellation is then algebraic: the actuator's force :math:`T u_c - K h` is :math:`T u` at
every communication point whatever its ``M``, ``D``, ``K`` dynamics.

``u_min``, ``u_max`` [V] limit :math:`u_c` to the stack's voltage range (default: none,
magnitudes >= :data:`~.controllers.NO_LIMIT`): the compensator never asks the actuator for a
voltage it may not take.  A clipped :math:`u_c` cancels the hysteresis only in part there; the
Bouc-Wen model's ``h`` follows the clipped :math:`u_c` (the voltage the actuator receives),
the Dahl models' state the linear model's path as before (it does not depend on :math:`u_c`).
"""
from __future__ import annotations

import math
from typing import Dict, List, Mapping, Sequence

from . import hysteresis_laws as laws
from .controllers import NO_LIMIT
from .plant import PiezoPlant, dahl_step, _turning_point, model_parameters

__all__ = ["DahlCompensator"]

#: internal sub-steps per communication step: omega * delta <= this
_OMEGA_SUB = 0.5
#: at most this many sub-steps per communication step (bounded work)
_SUB_MAX = 1000
#: a sub-step holding a reversal is sampled again at this many points (_reversals)
_REFINE = 8


def _monotone_pieces(points: List[float]) -> List[float]:
    """The ends [m] of the monotone pieces of the path through ``points`` [m]: increments of
    one sign are one piece, a zero increment changes nothing."""
    path = [points[0]]
    last, direction = points[0], 0.0
    for y in points[1:]:
        if y == last:
            continue
        step = 1.0 if y > last else -1.0
        if step != direction and direction != 0.0:
            path.append(last)
        direction, last = step, y
    path.append(last)
    return path


class DahlCompensator:
    """Inverse Dahl feedforward: ``output(u) = u + F_h_model / T``.

    Keyword parameters are those of :data:`~.plant.PAPER_PARAMETERS` (paper defaults): the
    linear model ``M``, ``D``, ``K``, ``T`` and the Dahl model ``a1``, ``a2``, ``b1``, ``b0``,
    ``u_p``.  ``T`` must be nonzero (it is divided by).  ``u_min`` <= ``u_max`` [V]: the
    range ``u_c`` is clipped to (default: none).
    """

    def __init__(self, hysteresis_law: int = laws.LITERAL, u_min: float = -NO_LIMIT,
                 u_max: float = NO_LIMIT, **params: float):
        p, self.law = model_parameters(params, hysteresis_law, "compensator")
        if p["T"] == 0.0:
            raise ValueError("parameter 'T' = 0.0 is invalid: must be nonzero (u_c = u + F_h/T)")
        for name, value in (("u_min", u_min), ("u_max", u_max)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ValueError(f"parameter {name!r} = {value!r} V is invalid: must be finite")
        if u_min > u_max:
            raise ValueError(f"parameter 'u_min' = {u_min!r} V is invalid: must be <= "
                             f"u_max = {u_max!r} V")
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.params: Dict[str, float] = p
        self.model = PiezoPlant(hysteresis=False, **p)
        self._rho = p["a1"] + math.sqrt(p["a2"])
        self._p1 = 0.0
        self._p2 = 0.0
        self._s = 0.0
        self._h = 0.0  # Bouc-Wen: h [m] and the voltage u_c it has followed
        self._uc = 0.0
        self.u = 0.0

    # ------------------------------------------------------------------ outputs
    @property
    def F_h(self) -> float:
        """The model's Dahl force [N]."""
        p = self.params
        if self.law == laws.STEADY_DAHL:
            return p["b1"] * self._p1 + p["b0"] * self._p2
        if self.law == laws.BOUC_WEN:
            return p["K"] * self._h
        return p["b1"] * self._p1 + p["b0"] * self._p2 * self._s

    @property
    def x_model(self) -> float:
        """The displacement of the linear model [m] (where the actuator should be)."""
        return self.model.x

    def output(self, u: float) -> float:
        """``u_c`` [V] for the command ``u`` [V] at the current time."""
        if self.law == laws.BOUC_WEN:
            return self._clip(self._bouc_wen_inverse(u)[0])
        return self._clip(u + self.F_h / self.params["T"])

    def _clip(self, uc: float) -> float:
        """``uc`` within ``[u_min, u_max]`` [V]."""
        return min(max(uc, self.u_min), self.u_max)

    def _bouc_wen_inverse(self, u: float):
        """``(u_c, h)``: the voltage whose force ``T u_c - K h`` is ``T u``, and ``h`` there."""
        p = self.params
        T, K = p["T"], p["K"]
        d, alpha, beta, gamma = p["bw_d"], p["bw_alpha"], p["bw_beta"], p["bw_gamma"]
        h0, uc0 = self._h, self._uc
        g0 = T * uc0 - K * h0 - T * u  # increasing in u_c: the root lies on the side of -g0
        if g0 == 0.0:
            return uc0, h0
        sig = 1.0 if (g0 < 0.0) == (T > 0.0) else -1.0
        uc = u + K * h0 / T
        if not (uc - uc0) * sig > 0.0:
            uc = uc0 + sig * abs(g0 / T)
        hb = h0
        for _ in range(60):
            hb = laws.bouc_wen_advance(h0, uc - uc0, d, alpha, beta, gamma)
            G = T * uc - K * hb - T * u
            slope = T - K * (alpha * d - sig * beta * hb - gamma * abs(hb))
            if not slope * T > 0.0:
                raise ValueError(
                    f"the Bouc-Wen model cannot be inverted at u = {u!r} V: K dh/du_c >= T "
                    f"(parameters 'bw_alpha' = {alpha!r}, 'bw_d' = {d!r} m/V, 'K' = {K!r} N/m, "
                    f"'T' = {T!r} N/V)")
            nxt = uc - G / slope
            if not (nxt - uc0) * sig > 0.0:
                nxt = 0.5 * (uc + uc0)
            if abs(nxt - uc) <= 1e-15 * max(abs(uc), abs(u), 1.0):
                uc = nxt
                break
            uc = nxt
        hb = laws.bouc_wen_advance(h0, uc - uc0, d, alpha, beta, gamma)
        return uc, hb

    # ------------------------------------------------------------------ stepping
    def step(self, u: float, h: float, u_rate: float = 0.0) -> None:
        """Advance the model by ``h`` [s] under ``u + u_rate (t - t_n)``."""
        if not (h > 0.0 and h < math.inf):
            raise ValueError(f"step size h = {h!r} s is invalid: must be > 0 and finite")
        for name, value in (("u", u), ("u_rate", u_rate)):
            if not (-math.inf < value < math.inf):
                raise ValueError(f"input {name} = {value!r} is invalid: must be finite")
        p = self.params
        if self.law == laws.BOUC_WEN:
            # the force cancels algebraically; the linear model only says where x should be
            uc, hb = self._bouc_wen_inverse(u + u_rate * h)
            clipped = self._clip(uc)
            if clipped != uc:  # h follows the voltage the actuator receives
                hb = laws.bouc_wen_advance(self._h, clipped - self._uc, p["bw_d"], p["bw_alpha"],
                                           p["bw_beta"], p["bw_gamma"])
            self._uc, self._h = clipped, hb
            self.model.step(u, h, u_rate)
            self.u = u + u_rate * h
            return
        self._follow_path(u, h, u_rate)
        self.u = u + u_rate * h

    def _follow_path(self, u: float, h: float, u_rate: float) -> None:
        r"""Advance the linear model by ``h`` and the Dahl state along the model's path.

        The path is sampled at ``n`` sub-steps with :math:`\omega \delta \le 1/2` (all at
        once, :meth:`.PiezoPlant.linear_path`); a sub-step that holds a reversal (the
        velocity changes sign, or the increment is against it) is sampled again and the
        reversal placed on the fine samples (:meth:`_reversals`), and between reversals the
        path is monotone (as it is between two samples of one velocity sign when
        :math:`\omega \delta \le 1/2`).  The Dahl law is rate independent and,
        along a monotone piece, the exact flow of a linear x-domain equation
        (:func:`.plant.dahl_step`), so one exact step per monotone piece is the same as one per
        sub-step (to rounding), at one or two steps per communication step instead of ``n``.
        The steady law (1) takes the path length ``|dx|`` with the input ``u_p sgn(dx)``,
        eq. 25 (0) the signed ``dx``."""
        p = self.params
        model = self.model
        n = min(_SUB_MAX, max(1, int(math.ceil(h * model.omega / _OMEGA_SUB))))
        delta = h / n
        xs, vs = model.linear_path(u, h, n, u_rate)
        x0 = model.x
        model.step(u, h, u_rate)
        xs[0], xs[-1] = x0, model.x  # the path ends where the model is, bit for bit
        d = xs[1:] - xs[:-1]
        if (d.min() >= 0.0 and vs.min() >= 0.0) or (d.max() <= 0.0 and vs.max() <= 0.0):
            # samples and velocities of one sign: _reversals would find none, one piece (the
            # usual step; also at rest)
            path = [x0, model.x]
        else:
            path = _monotone_pieces(self._reversals(u, u_rate, delta, xs.tolist(), vs.tolist()))
        a1, a2, up, rho = p["a1"], p["a2"], p["u_p"], self._rho
        p1, p2, s = self._p1, self._p2, self._s
        steady = self.law == laws.STEADY_DAHL
        xa = path[0]
        for xb in path[1:]:
            if xb > xa:
                p1, p2 = dahl_step(p1, p2, xb - xa, a1, a2, up, rho)
                s = 1.0
            elif xb < xa:
                if steady:  # the path length, with the input u_p sgn(dx)
                    p1, p2 = dahl_step(p1, p2, xa - xb, a1, a2, -up, rho)
                else:
                    p1, p2 = dahl_step(p1, p2, xb - xa, a1, a2, up, rho)
                s = -1.0
            xa = xb
        self._p1, self._p2, self._s = p1, p2, s

    def _reversals(self, u: float, u_rate: float, delta: float, xs: List[float],
                   vs: List[float]) -> List[float]:
        """The path through the samples ``xs`` [m] (velocities ``vs`` [m/s], ``delta`` [s]
        apart) with its reversals: a sub-step whose velocity changes sign, or whose increment
        is against the velocity at an end (a dip between samples), is sampled again at
        ``_REFINE`` points from its start, and a sign change of the velocity between two of
        those is placed at the extremum of their cubic Hermite interpolant.  (At the coarse
        samples, ``omega delta = 1/2``, that extremum is off by about 1e-5 of the loop's force
        range; at the fine ones by (1/``_REFINE``)^4 of that.)"""
        points = [xs[0]]
        fine = delta / _REFINE
        for k in range(len(xs) - 1):
            xa, xb, va, vb = xs[k], xs[k + 1], vs[k], vs[k + 1]
            if va * vb < 0.0 or (xb - xa) * va < 0.0 or (xb - xa) * vb < 0.0:
                fx, fv = self.model.linear_path(u + u_rate * k * delta, delta, _REFINE, u_rate,
                                                start=(xa, va))
                fx, fv = fx.tolist(), fv.tolist()
                fx[-1], fv[-1] = xb, vb
                for j in range(_REFINE):
                    if fv[j] * fv[j + 1] < 0.0:
                        points.append(_turning_point(fx[j], fx[j + 1], fv[j] * fine,
                                                     fv[j + 1] * fine))
                    points.append(fx[j + 1])
            else:
                points.append(xb)
        return points

    # ------------------------------------------------------------------ state
    def get_state(self) -> Dict[str, List[float]]:
        """The linear model's state, the Dahl state ``[p1, p2, s]`` and the Bouc-Wen state
        ``[h, u_c]`` (JSON-able)."""
        return {"model": self.model.get_state(), "dahl": [self._p1, self._p2, self._s],
                "bw": [self._h, self._uc], "u": [self.u]}

    def set_state(self, state: Mapping[str, Sequence[float]]) -> None:
        dahl = [float(v) for v in state["dahl"]]
        if len(dahl) != 3 or not all(math.isfinite(v) for v in dahl):
            raise ValueError(f"compensator Dahl state {state['dahl']!r} is invalid: "
                             "3 finite numbers expected")
        bw = [float(v) for v in state.get("bw", (0.0, 0.0))]
        if len(bw) != 2 or not all(math.isfinite(v) for v in bw):
            raise ValueError(f"compensator Bouc-Wen state {state['bw']!r} is invalid: "
                             "2 finite numbers expected")
        self.model.set_state(state["model"])
        self._p1, self._p2, self._s = dahl
        self._h, self._uc = bw
        self.u = float(state["u"][0])
