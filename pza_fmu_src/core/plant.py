r"""Numerical core of the ``PiezoActuator`` FMU: mass-spring-damper with Dahl hysteresis.

Model (paper eq. 22-25, 29-30)
------------------------------

.. math::

    M\ddot x + D\dot x + K x &= T u - F_h, \\
    \dot p_1 &= p_2 \dot x, \qquad
    \dot p_2 = -a_2 p_1 \dot x - a_1 p_2 |\dot x| + u_p \dot x, \\
    F_h &= b_1 p_1 + b_0 p_2 \operatorname{sgn}(\dot x),

state :math:`X = [x, v, p_1, p_2]`, input ``u`` held constant over each communication step
(zero-order hold).  With ``hysteresis`` off, :math:`F_h = 0` and the plant is the linear
:math:`T/(Ms^2 + Ds + K)` of eq. 31.

Units.  The Dahl law is rate independent: dividing by :math:`\dot x` gives its x-domain form

.. math::

    \frac{dp_1}{dx} = p_2, \qquad
    \frac{dp_2}{dx} = -a_2 p_1 - a_1 s\, p_2 + u_p, \qquad s = \operatorname{sgn}(dx),

so with x in m and :math:`u_p` dimensionless, :math:`p_2` is in m, :math:`p_1` in m², and
:math:`a_1` [1/m], :math:`a_2` [1/m²], :math:`b_1` [N/m²], :math:`b_0` [N/m].  (The paper
identifies a1, a2 from times, eq. 26-27; its numbers are used as they stand in these units.)

Integration scheme
------------------

The communication step ``h`` ranges from 1e-5 s to 0.5 s, while the poles of the linear part
are at about -520 +/- 618j rad/s (:math:`\omega_n = \sqrt{K/M}` = 808 rad/s), so ``h`` is
anything from 0.008 to 400 times :math:`1/\omega_n`.  Three ingredients make every ``h`` work:

1. *Linear part exact.*  For :math:`z = [x, v]`, :math:`\dot z = A z + B w(t)`,
   :math:`w = T u - F_h(t)`, and a forcing that is a polynomial in :math:`\tau = t/\delta` over
   a (sub-)step :math:`\delta`, :math:`w = w_0 - c_1\tau - c_2\tau^2`,

   .. math::  z(\delta) = z_{eq} + \Phi(\delta)\,(z_0 - z_{eq}) - G_1 c_1 - G_2 c_2,
              \qquad z_{eq} = [w_0/K,\ 0],

   with :math:`\Phi = e^{A\delta}` and :math:`G_k = \int_0^\delta e^{A(\delta-s)} B
   (s/\delta)^k ds`, taken from one 5x5 matrix exponential (augmented with the polynomial's
   states) per sub-step size, cached as plain Python floats.  Writing it about the equilibrium
   (instead of :math:`\Phi z_0 + G_0 w_0`) is the same map and makes rest a bit-exact fixed
   point: once the deviation underflows, ``x`` stays constant, so nothing can chatter.  With
   hysteresis off this is the whole step: exact for any ``h``, about a dozen float operations.

2. *Dahl part exact in the x-domain.*  Along a monotone piece of the path (fixed ``s``) the
   x-domain law is linear with constant coefficients, so over an increment :math:`\Delta x`

   .. math::  p \leftarrow p + \Delta x\, \varphi_1(\Delta x A_s) f(p), \quad
              A_s = \begin{bmatrix}0 & 1\\ -a_2 & -a_1 s\end{bmatrix},\quad
              f(p) = \frac{dp}{dx},\quad \varphi_1(N) = \sum_k \frac{N^k}{(k+1)!},

   summed by Horner with as many terms as :math:`\rho = |\Delta x|(a_1 + \sqrt{a_2})` needs for
   1e-17 relative truncation (2-6 terms in practice; pieces with :math:`\rho > 0.5` are split).
   ``s`` is the sign of the increment itself, never of a velocity, and a zero increment changes
   nothing: the Dahl state cannot chatter or stall at rest.  The form has no division by
   :math:`a_2` and no cancellation; it holds for any finite parameters.

3. *Weak coupling, quadratic in time.*  :math:`F_h` is tiny against the spring force
   (:math:`F_h/Kx \approx 7\cdot10^{-4}` at 20 um), so it is treated as a known forcing over
   each internal sub-step :math:`\delta`: a quadratic in time through its values at
   :math:`t = 0, \delta/2, \delta`.  Predictor: the motion with :math:`F_h` frozen gives the node
   positions, and :math:`F_h` at them is its second-order Taylor expansion in x along the branch
   (:math:`dF_h/dx = b_1 p_2 + b_0 s f_2`, :math:`d^2F_h/dx^2 = b_1 f_2 + \dots`, from the law
   itself).  Corrector: the exact linear map with the quadratic forcing gives the node positions
   and the end state, and the Dahl state is advanced exactly along the node path
   :math:`x_0 \to x_{\delta/2} \to x_\delta` of that corrected motion (so p stays consistent
   with x; no drift).  The node-value error of the predictor only enters at order
   :math:`(F'_h/K)^1` times the motion, i.e. 1e-3 below the forcing correction itself.

   Accuracy.  The interpolation error of :math:`F_h(t)` is :math:`O((\omega\delta)^3)` relative
   to its variation over the sub-step and Simpson-like (zero mean for a cubic), and it acts on x
   through the weak coupling :math:`\kappa = |dF_h/dx|/K`.  :math:`F_h(t)` stays :math:`C^2`
   across velocity reversals when :math:`b_0 = 0` (:math:`\dot F_h = b_1 p_2 \dot x`), so the
   order holds there too; a reversal between two nodes only loses the total-variation of the
   excursion inside the sub-step, which enters at :math:`a_1\,\kappa` times that tiny excursion.
   With :math:`b_0 \ne 0` the force jumps by :math:`2 b_0 p_2` at each reversal (a
   Coulomb-like term of level :math:`b_0 p_2`, with stick-slip): this scheme is not used then.

   Sub-step size.  The local error is estimated as :math:`\kappa\, A\, (\omega\delta)^3` with
   :math:`A` the amplitude of the free motion about the current equilibrium
   (:math:`\sqrt{(x-x_{eq})^2 + (v/\omega)^2}`), and the largest dyadic sub-step
   :math:`\delta = h/2^j` with estimate below ``RTOL`` times the response scale is taken, never
   finer than :math:`\delta_{min} \approx` ``OMEGA_DELTA_MIN`` :math:`/\omega`.  Fine sub-steps
   are thus used during transients only; once the motion has decayed (``A`` -> 0) one sub-step
   covers the whole communication step, whatever ``h``.  Dyadic sizes keep the cache small and
   the sub-step ends exactly on the communication point.

4. *Where the coupling is not weak, and whenever b0 != 0*, :mod:`.plant_strong` integrates
   eq. 22-25 in time with error control, velocity reversals located as events and the
   stuck-actuator model stated there (Filippov: the actuator sticks while the other forces stay
   within the b0 friction band).  The choice is made per communication step from the coupling
   bound :math:`\kappa = |b_1| (|p_2| + 2 f A)/K` over the coming motion (``KAPPA_FAST``); the
   fast scheme's error grows like :math:`\kappa` times its step error, so it is kept where it
   is exact to far below 1e-6 of the range (the paper's parameters: :math:`\kappa \le 0.012`
   at 100 V).

5. *Long steps.*  A communication step longer than ``OMEGA_CHUNK``/omega is taken in pieces of
   that length, and ends as soon as the actuator is at rest (motion below ``_REST_TOL`` of the
   response scale; held input): a step of any length costs the transient, not its length.

Both schemes are checked against ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-10 to 1e-11) on
random piecewise-constant inputs at communication steps from 1e-5 to 0.1 s
(``tests/test_plant_core.py``, ``tests/test_plant_strong.py``).
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from . import hysteresis_laws as laws
from .paper import PLANT
from .plant_strong import X_FLOOR as _X_FLOOR, advance as _advance_general

__all__ = ["PAPER_PARAMETERS", "BW_PARAMETERS", "PiezoPlant", "dynamics", "output",
           "model_parameters", "check_parameters"]

#: The paper's parameters: eq. 31 (M, D, K, T) and eq. 26-28 (Dahl), from :mod:`.paper`.
PAPER_PARAMETERS: Dict[str, float] = dict(PLANT)
#: the Bouc-Wen law's parameters (``hysteresis_law`` = 2) and their defaults
BW_PARAMETERS: Dict[str, float] = dict(laws.BW_PARAMETERS)

#: Local error target of the coupling, relative to the response scale, per sub-step.  The
#: estimate (kappa A (omega delta)^3) is pessimistic by orders, so the target is looser than
#: the accuracy it gives (tests/test_plant_core.py bounds the error against solve_ivp;
#: docs/performance.md section 5b compares it with the former 1e-8)
RTOL = 1e-6
#: Finest sub-step: omega * delta_min <= this (omega = largest pole modulus).
OMEGA_DELTA_MIN = 0.6
#: Dahl increments with rho = |dx| (a1 + sqrt(a2)) above this are split into pieces.
_RHO_MAX = 0.5
#: at most this many exact pieces per Dahl increment (a bound on the work of one step)
_PIECES_MAX = 100_000
#: Relative truncation of the phi_1 series.
_SERIES_TOL = 1e-17
#: Step sizes kept in the cache before it is cleared (variable-step masters).
_CACHE_MAX = 64
#: the fast (weak-coupling) scheme is used while the coupling bound |dF_h/dx|/K over the coming
#: motion stays below this; above it, and whenever b0 != 0, :mod:`.plant_strong` integrates
KAPPA_FAST = 0.02
#: longest piece of a communication step for the fast scheme, times the largest pole modulus
#: (longer steps are cut into such pieces, and end early once the actuator is at rest)
OMEGA_CHUNK = 400.0
#: motion amplitude, relative to the response scale, below which the actuator is at rest
_REST_TOL = 1e-14
#: bound on the pieces of one communication step (a bound on its work)
_CHUNKS_MAX = 4096
#: steady Dahl law: dyadic levels below the finest one of the literal law's scheme, for the
#: sub-steps that hold a velocity reversal (where its F_h(t) is only C1)
_J_REVERSAL = 6


def _series_table() -> Tuple[Tuple[float, int], ...]:
    """(rho limit, number of terms) so that rho^(m+1)/(m+2)! <= _SERIES_TOL."""
    table = []
    for m in range(1, 40):
        limit = (_SERIES_TOL * math.factorial(m + 2)) ** (1.0 / (m + 1))
        table.append((limit, m))
        if limit >= _RHO_MAX:
            break
    return tuple(table)


_SERIES = _series_table()
_RECIP = (0.0,) + tuple(1.0 / k for k in range(1, 64))  # _RECIP[k] = 1/k (k >= 1)


def check_parameters(params: Mapping[str, float]) -> None:
    """Raise ``ValueError`` naming the parameter and its value if it cannot be used."""
    for name in ("M", "D", "K", "T", "a1", "a2", "b1", "b0", "u_p"):
        value = params[name]
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"parameter '{name}' = {value!r} is invalid: must be finite")
    rules = (("M", lambda v: v > 0, "must be > 0"), ("K", lambda v: v > 0, "must be > 0"),
             ("D", lambda v: v >= 0, "must be >= 0"), ("a1", lambda v: v >= 0, "must be >= 0"),
             ("a2", lambda v: v >= 0, "must be >= 0"), ("b0", lambda v: v >= 0, "must be >= 0"))
    for name, rule, reason in rules:
        if not rule(params[name]):
            raise ValueError(f"parameter '{name}' = {params[name]!r} is invalid: {reason}")


def model_parameters(params: Mapping[str, float], hysteresis_law,
                     owner: str) -> Tuple[Dict[str, float], int]:
    """``(p, law)``: the defaults (:data:`PAPER_PARAMETERS`, :data:`BW_PARAMETERS`) updated by
    ``params`` and checked, and the law checked (:func:`.hysteresis_laws.check_law`); an unknown
    name is a ``TypeError`` naming the ``owner`` ("plant", "compensator")."""
    unknown = set(params) - set(PAPER_PARAMETERS) - set(BW_PARAMETERS)
    if unknown:
        raise TypeError(f"unknown {owner} parameter(s): {', '.join(sorted(unknown))}")
    p = dict(PAPER_PARAMETERS)
    p.update(BW_PARAMETERS)
    p.update({k: float(v) for k, v in params.items()})
    check_parameters(p)
    return p, laws.check_law(hysteresis_law, p)


def _sgn(v: float) -> float:
    return 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)


def dynamics(t: float, X, u, params: Optional[Mapping[str, Any]] = None) -> np.ndarray:
    """Right-hand side of eq. 29-30, python-control's nonlinear signature.

    ``X = [x, v, p1, p2]``, ``u`` the voltage (scalar or 1-element array), ``params`` any of the
    :data:`PAPER_PARAMETERS` keys and ``hysteresis`` (default True).  ``sgn(0) = 0``, as in the
    paper's equations; use it with ``control.nlsys(dynamics, output, states=4, inputs=1,
    outputs=1)``.  ``hysteresis_law`` 1 (steady Dahl) gives the space-domain law in time,
    ``p1' = |v| p2``, ``p2' = |v| (-a2 p1 - a1 p2) + u_p v``, ``F_h = b1 p1 + b0 p2``; Bouc-Wen
    (2) needs the input's derivative, which this signature does not carry (``ValueError``).
    """
    p = dict(PAPER_PARAMETERS)
    hysteresis = True
    law = laws.LITERAL
    if params:
        p.update({k: v for k, v in params.items() if k not in ("hysteresis", "hysteresis_law")})
        hysteresis = bool(params.get("hysteresis", True))
        law = params.get("hysteresis_law", laws.LITERAL)
    if law not in (laws.LITERAL, laws.STEADY_DAHL):
        raise ValueError(f"parameter 'hysteresis_law' = {law!r} is invalid here: dynamics() "
                         "has the laws 0 and 1 (Bouc-Wen needs du/dt)")
    x, v, p1, p2 = (float(X[0]), float(X[1]), float(X[2]), float(X[3]))
    u = float(np.asarray(u, dtype=float).reshape(-1)[0])
    s = _sgn(v)
    if law == laws.STEADY_DAHL:
        F_h = (p["b1"] * p1 + p["b0"] * p2) if hysteresis else 0.0
    else:
        F_h = (p["b1"] * p1 + p["b0"] * p2 * s) if hysteresis else 0.0
    a = (p["T"] * u - F_h - p["D"] * v - p["K"] * x) / p["M"]
    if not hysteresis:
        dp1 = dp2 = 0.0
    elif law == laws.STEADY_DAHL:
        av = abs(v)
        dp1 = p2 * av
        dp2 = -(p["a2"] * p1 + p["a1"] * p2) * av + p["u_p"] * v
    else:
        dp1 = p2 * v
        dp2 = -p["a2"] * p1 * v - p["a1"] * p2 * s * v + p["u_p"] * v
    return np.array([v, a, dp1, dp2])


def output(t: float, X, u, params: Optional[Mapping[str, Any]] = None) -> np.ndarray:
    """Output of eq. 29: the displacement x."""
    return np.array([float(X[0])])


def dahl_step(p1: float, p2: float, dx: float, a1: float, a2: float, up: float,
               rho_per_m: float) -> Tuple[float, float]:
    """Advance the Dahl state exactly along a monotone increment ``dx`` (x-domain law)."""
    if dx == 0.0:
        return p1, p2
    adx = dx if dx > 0.0 else -dx
    rho = adx * rho_per_m
    pieces = 1
    if rho > _RHO_MAX:
        if rho > _RHO_MAX * _PIECES_MAX:  # finite but unbounded work: a hang, not a result
            raise ValueError(
                f"the Dahl law is too stiff for this motion: (a1 + sqrt(a2)) |dx| = {rho!r} "
                f"(a1 = {a1!r} 1/m, a2 = {a2!r} 1/m2, |dx| = {adx!r} m) would need more than "
                f"{_PIECES_MAX} exact pieces per sub-step; parameter 'a1' or 'a2' is out of range")
        pieces = int(math.ceil(rho / _RHO_MAX))
        dx /= pieces
        adx /= pieces
        rho /= pieces
    for limit, m in _SERIES:
        if rho <= limit:
            break
    e = a2 * dx
    g = a1 * adx
    sa1 = a1 if dx > 0.0 else -a1
    recip = _RECIP
    for _ in range(pieces):
        f1 = p2
        f2 = up - a2 * p1 - sa1 * p2
        y1 = f1
        y2 = f2
        for k in range(m + 1, 1, -1):
            r = recip[k]
            y1, y2 = f1 + dx * y2 * r, f2 - (e * y1 + g * y2) * r
        p1 += dx * y1
        p2 += dx * y2
    return p1, p2


def _turning_point(x0: float, x1: float, m0: float, m1: float) -> float:
    """Extremum of the cubic Hermite interpolant through (x0, slope m0), (x1, slope m1).

    Slopes are per unit of the normalized time (velocity times interval length) and of opposite
    signs, so the derivative has exactly one root in (0, 1).
    """
    dx = x1 - x0
    a = 3.0 * (m0 + m1) - 6.0 * dx
    b = 6.0 * dx - 4.0 * m0 - 2.0 * m1
    c = m0
    if a == 0.0:
        tau = -c / b
    else:
        disc = b * b - 4.0 * a * c
        q = -0.5 * (b + math.copysign(math.sqrt(disc if disc > 0.0 else 0.0), b))
        tau = c / q if q != 0.0 else 0.5
        if not 0.0 <= tau <= 1.0:
            tau = q / a
    if not 0.0 <= tau <= 1.0:
        tau = 0.5
    t2 = tau * tau
    t3 = t2 * tau
    xt = ((2.0 * t3 - 3.0 * t2 + 1.0) * x0 + (t3 - 2.0 * t2 + tau) * m0
          + (3.0 * t2 - 2.0 * t3) * x1 + (t3 - t2) * m1)
    # the extremum lies beyond both ends, on the side the motion started towards
    if m0 > 0.0:
        return max(xt, x0, x1)
    return min(xt, x0, x1)


class PiezoPlant:
    """The piezo actuator of eq. 22-25: ``step(u, h)`` advances it by a held-input interval.

    Parameters are keyword arguments with the names of :data:`PAPER_PARAMETERS` (paper defaults),
    ``hysteresis`` (``F_h = 0`` when False) and the initial conditions ``x0`` [m], ``v0`` [m/s]
    (Dahl state initially zero, direction undefined: ``sgn = 0`` until the first motion).
    ``hysteresis_law`` selects the law (:mod:`.hysteresis_laws`): 0 eq. 22-25 as printed (the
    default), 1 the steady Dahl form, 2 Bouc-Wen with the parameters of :data:`BW_PARAMETERS`
    (its ``h`` is kept in ``p1``; it starts at 0 with the voltage at 0).

    >>> plant = PiezoPlant()
    >>> for n in range(200):
    ...     plant.step(75.0, 1e-3)
    >>> round(plant.x * 1e6, 1)   # um
    21.1
    """

    def __init__(self, *, hysteresis: bool = True, x0: float = 0.0, v0: float = 0.0,
                 hysteresis_law: int = laws.LITERAL, **params: float):
        p, self.law = model_parameters(params, hysteresis_law, "plant")
        for name, value in (("x0", x0), ("v0", v0)):
            if not math.isfinite(value):
                raise ValueError(f"initial condition '{name}' = {value!r} is invalid: must be finite")
        self.params: Dict[str, float] = p
        self.hysteresis = bool(hysteresis)
        M, D, K = p["M"], p["D"], p["K"]
        self._A = np.array([[0.0, 1.0], [-K / M, -D / M]])
        self._B = np.array([0.0, 1.0 / M])
        # largest pole modulus: it sets the finest sub-step
        disc = (D / M) ** 2 - 4.0 * K / M
        self.omega = math.sqrt(K / M) if disc <= 0 else 0.5 * (D / M + math.sqrt(disc))
        if not (math.isfinite(self.omega) and self.omega > 0.0):
            raise ValueError(f"parameters 'M' = {M!r} kg, 'D' = {D!r} N.s/m, 'K' = {K!r} N/m "
                             f"are invalid: the largest pole modulus {self.omega!r} rad/s "
                             "must be finite and > 0")
        self._coef = (p["T"], p["K"], p["a1"], p["a2"], p["b1"], p["b0"], p["u_p"],
                      p["a1"] + math.sqrt(p["a2"]), self.omega, 1.0 / self.omega)
        self._cache: Dict[float, Any] = {}
        self._paths: Dict[Tuple[float, int], Any] = {}  # linear_path's maps per (h, n)
        self._x = float(x0)
        self._v = float(v0)
        self._p1 = 0.0
        self._p2 = 0.0
        self._s = 0.0
        self._stuck = 0.0  # 1.0 while held by the b0 (Coulomb-like) term, see the docstring
        self._dt = 0.0  # next internal step of the general integrator (0: choose afresh)
        self.u = 0.0
        self._gcoef = (p["T"], K, D, M, p["a1"], p["a2"], p["b1"], p["b0"], p["u_p"])
        self._bwcoef = (p["T"], K, D, M, p["bw_d"], p["bw_alpha"], p["bw_beta"], p["bw_gamma"])
        self._lin: Dict[float, Any] = {}  # linear maps per step size (Bouc-Wen law)
        # finer sub-steps the steady law's fast scheme may take at velocity reversals
        self._j_extra = _J_REVERSAL if self.law == laws.STEADY_DAHL else 0
        self._chunk = OMEGA_CHUNK / self.omega
        self.substeps = 0  # internal sub-steps taken so far (diagnostics)

    # ------------------------------------------------------------------ state
    @property
    def x(self) -> float:
        """Displacement [m]."""
        return self._x

    @property
    def v(self) -> float:
        """Velocity [m/s]."""
        return self._v

    @property
    def p1(self) -> float:
        return self._p1

    @property
    def p2(self) -> float:
        return self._p2

    @property
    def F_h(self) -> float:
        """Hysteresis force [N] (``sgn`` is the direction of the last motion)."""
        if not self.hysteresis:
            return 0.0
        p = self.params
        if self.law:
            if self.law == laws.STEADY_DAHL:
                return p["b1"] * self._p1 + p["b0"] * self._p2
            return p["K"] * self._p1  # Bouc-Wen: K h
        if self._stuck:
            # static: whatever holds the rest position, within b1 p1 +/- b0 p2
            return p["T"] * self.u - p["K"] * self._x
        return p["b1"] * self._p1 + p["b0"] * self._p2 * self._s

    def get_state(self) -> List[float]:
        """``[x, v, p1, p2, s, stuck, u, dt]`` as plain floats (JSON-able, bit-exact).

        With the steady Dahl law ``p2`` is the path-length form; with Bouc-Wen ``p1`` is ``h``
        [m] and ``u`` the voltage ``h`` has followed (a new input jumps from it).

        ``s`` is the direction of the last motion (0 before any), ``stuck`` is 1.0 while the
        b0 term holds the actuator at rest (never with b0 = 0), ``u`` the last held input,
        ``dt`` the next internal step of the general integrator (0 when unused).
        """
        return [self._x, self._v, self._p1, self._p2, self._s, self._stuck, self.u, self._dt]

    def set_state(self, state: Sequence[float]) -> None:
        """Restore :meth:`get_state`'s list (a 7-entry list of an older version: ``dt`` = 0)."""
        if len(state) not in (7, 8):
            raise ValueError(f"plant state must have 8 entries, got {len(state)}")
        values = [float(s) for s in state]
        if not all(math.isfinite(s) for s in values):
            raise ValueError(f"plant state {state!r} is invalid: must be finite")
        if len(values) == 7:
            values.append(0.0)
        self._x, self._v, self._p1, self._p2, self._s, self._stuck, self.u, self._dt = values

    # ------------------------------------------------------------------ discretization
    def _maps(self, delta: float) -> Tuple[float, ...]:
        """(Phi11, Phi12, Phi21, Phi22, G1x, G1v, G2x, G2v) for a sub-step ``delta``."""
        from scipy.linalg import expm

        N = np.zeros((5, 5))
        N[0:2, 0:2] = self._A * delta
        N[0:2, 2] = self._B * delta
        N[2, 3] = 1.0
        N[3, 4] = 1.0
        E = expm(N)
        # input a0 + a1 r + a2 r^2/2 (r = t/delta) enters through columns 2, 3, 4
        return (float(E[0, 0]), float(E[0, 1]), float(E[1, 0]), float(E[1, 1]),
                float(E[0, 3]), float(E[1, 3]), float(2.0 * E[0, 4]), float(2.0 * E[1, 4]))

    def linear_path(self, u: float, h: float, n: int, u_rate: float = 0.0,
                    start: Optional[Tuple[float, float]] = None):
        """``(x, v)``: arrays [m], [m/s] of the linear part (``F_h = 0``) at ``t_k = k h / n``,
        ``k = 0 .. n``, from the current state (or ``start = (x, v)``) under ``u + u_rate t``;
        the state is unchanged.

        Each point is the exact map of :meth:`step` (hysteresis off) over ``t_k`` from the
        start, evaluated for all ``k`` at once (numpy arrays): the maps for ``(h, n)`` are
        computed once and cached.  ``n`` >= 1."""
        key = (h, n)
        maps = self._paths.get(key)
        if maps is None:
            if len(self._paths) >= _CACHE_MAX:
                self._paths.clear()
            # the maps at t_k from the sub-step's one (a single matrix exponential: scipy's
            # expm costs 10 us to 10 ms a call on a loaded machine, by its BLAS threads):
            # Phi(t_k) = Phi(delta)^k, and the response g_k to the unit ramp forcing t from
            # rest, sub-step by sub-step about the equilibrium [t_k / K, 0] of each start
            delta = h / n
            F11, F12, F21, F22, H1x, H1v = self._maps(delta)[:6]
            K = self._coef[1]
            a, b, c, d = 1.0, 0.0, 0.0, 1.0
            gx = gv = 0.0
            rows = [(a, b, c, d, gx, gv)]
            for k in range(n):
                a, b, c, d = F11 * a + F12 * c, F11 * b + F12 * d, F21 * a + F22 * c, \
                    F21 * b + F22 * d
                xe = k * delta / K
                gx, gv = (xe + F11 * (gx - xe) + F12 * gv + H1x * delta,
                          F21 * (gx - xe) + F22 * gv + H1v * delta)
                rows.append((a, b, c, d, gx, gv))
            r = np.array(rows)
            # [x; v] = maps @ [x0 - xe, v0, T u_rate] (+ xe for x): one product per call
            maps = self._paths[key] = np.concatenate((r[:, [0, 1, 4]], r[:, [2, 3, 5]]))
        T, K = self._coef[0], self._coef[1]
        xe = T * u / K
        x0, v0 = (self._x, self._v) if start is None else start
        xv = maps @ np.array((x0 - xe, v0, T * u_rate))
        return xv[:n + 1] + xe, xv[n + 1:]

    def _level(self, delta: float) -> Tuple[float, ...]:
        """Coefficients of one sub-step size: the end map and the x-row of the mid map."""
        e = self._maps(delta)
        m = self._maps(0.5 * delta)
        w = self.omega * delta
        # mid node: polynomial in t/delta = (t/(delta/2))/2 -> G1/2, G2/4
        return e + (m[0], m[1], m[2], m[3], 0.5 * m[4], 0.5 * m[5], 0.25 * m[6], 0.25 * m[7],
                    w * w * w, delta)

    def _plan(self, h: float):
        plan = self._cache.get(h)
        if plan is None:
            if len(self._cache) >= _CACHE_MAX:
                self._cache.clear()
            J = 0
            if self.hysteresis:
                J = max(0, int(math.ceil(math.log2(h * self.omega / OMEGA_DELTA_MIN))))
                J = min(J + self._j_extra, 40)
            if self.hysteresis:
                levels = [self._level(h / (1 << j)) for j in range(J + 1)]
            else:
                e = self._maps(h)
                levels = [e[:4], e[4:6]]
            plan = [h, J, levels]
            self._cache[h] = plan
        return plan

    # ------------------------------------------------------------------ stepping
    def step(self, u: float, h: float, u_rate: float = 0.0) -> None:
        """Advance by ``h`` [s] with the voltage ``u`` [V] held constant, or, with ``u_rate``
        [V/s], ramping as ``u + u_rate (t - t_n)`` (first-order hold); ``u`` becomes the
        value at the end, ``u + u_rate h``."""
        if not (h > 0.0 and h < math.inf):
            raise ValueError(f"step size h = {h!r} s is invalid: must be > 0 and finite")
        if not (-math.inf < u < math.inf):
            raise ValueError(f"input u = {u!r} V is invalid: must be finite")
        if not (-math.inf < u_rate < math.inf):
            raise ValueError(f"input u_rate = {u_rate!r} V/s is invalid: must be finite")
        T, K = self._coef[0], self._coef[1]
        if not self.hysteresis:
            plan = self._cache.get(h) or self._plan(h)
            P11, P12, P21, P22 = plan[2][0]
            xe = T * u / K
            dx = self._x - xe
            v = self._v
            if u_rate == 0.0:
                self._x = xe + P11 * dx + P12 * v
                self._v = P21 * dx + P22 * v
            else:  # forcing T u + (T u_rate h) t/h: the G_1 columns of the map
                G1x, G1v = plan[2][1]
                c = T * u_rate * h
                self._x = xe + P11 * dx + P12 * v + G1x * c
                self._v = P21 * dx + P22 * v + G1v * c
                u = u + u_rate * h
            self.u = u
            self.substeps += 1
            return
        if self.law:
            self._step_law(u, h, u_rate)
        elif self._weak(u, u_rate, h):
            if h <= self._chunk:
                self._step_hysteresis(u, self._cache.get(h) or self._plan(h), u_rate)
            else:
                self._step_long(u, h, u_rate)
        else:
            self._step_general(u, h, u_rate)
        self.u = u + u_rate * h if u_rate != 0.0 else u

    def _step_law(self, u: float, h: float, u_rate: float) -> None:
        """A step under the steady Dahl or the Bouc-Wen law (:mod:`.hysteresis_laws`)."""
        state = [self._x, self._v, self._p1, self._p2, self._s, self._stuck, self._dt]
        if self.law == laws.STEADY_DAHL:
            if h <= self._chunk and self._weak_steady(u, u_rate, h):
                # at rest under a held input with the forces in balance (to the integrator's
                # rest tolerance): nothing moves, bit for bit
                if self._v == 0.0 and u_rate == 0.0 and \
                        laws.steady_at_rest(self._x, self._p1, self._p2, self._gcoef, u):
                    self.substeps += 1
                    return
                self._step_steady_fast(u, self._cache.get(h) or self._plan(h), u_rate)
                return
            state = laws.advance_steady(state, self._gcoef, u, u_rate, h, self.omega)
        else:
            T, K, D, M, d, alpha, beta, gamma = self._bwcoef
            # the input's jump at the communication point moves h as a fast ramp would
            hb = laws.bouc_wen_advance(self._p1, u - self.u, d, alpha, beta, gamma)
            state[2] = hb
            lin = self._lin.get(h)
            if lin is None:
                if len(self._lin) >= _CACHE_MAX:
                    self._lin.clear()
                lin = self._lin[h] = self._maps(h)[:4]
            if u_rate != 0.0:
                ramp = self._bouc_wen_ramp(u, u_rate, h, hb, lin)
                if ramp is None:
                    state = laws.advance_bouc_wen(state, self._bwcoef, u, u_rate, h, self.omega)
                else:
                    state[0], state[1], state[2] = ramp
            else:  # h constant over the step: the exact linear map under T u - K h
                P11, P12, P21, P22 = lin
                xe = T * u / K - hb
                dx = self._x - xe
                v = self._v
                state[0] = xe + P11 * dx + P12 * v
                state[1] = P21 * dx + P22 * v
        self._x, self._v, self._p1, self._p2, self._s, self._stuck, self._dt = state
        self.substeps += 1

    def _bouc_wen_ramp(self, u: float, u_rate: float, h: float, hb: float, lin):
        r"""``(x, v, h_bw)`` after a Bouc-Wen step under the ramp ``u + u_rate t``, in closed
        form, or ``None`` where the closed form does not hold or is ill-conditioned (then
        :func:`.hysteresis_laws.advance_bouc_wen` integrates the step).

        ``h_bw`` depends on the voltage path only: along the ramp it is
        :math:`h_\infty + B e^{-\lambda t}`, :math:`B = h_0 - h_\infty`, :math:`\lambda = q
        |\dot u|` (:func:`.hysteresis_laws.bouc_wen_ramp`: one exponential while ``h_bw`` keeps
        its sign).  The forcing :math:`T u(t) - K h_{bw}(t)` of the linear part is then a
        ramp plus an exponential, whose particular solution is
        :math:`x_p = X_0 + V t + C e^{-\lambda t}`, :math:`V = T \dot u / K`,
        :math:`X_0 = (T u - K h_\infty - D V)/K`, :math:`C = -K B / (M\lambda^2 - D\lambda +
        K)`, and :math:`z(h) = z_p(h) + \Phi(h)(z_0 - z_p(0))` with the exact map
        :math:`\Phi` of :meth:`step` (``lin``).  The terms :math:`h_\infty`, ``C`` can be
        large where they nearly cancel (``q`` near 0, ``lambda`` near a real pole); the form is
        used only while they stay within 1e6 of the response scale, so that its rounding
        (1e-16 of them) stays below the integrator's tolerance ``RK_TOL`` (1e-9)."""
        T, K, D, M, d, alpha, beta, gamma = self._bwcoef
        br = laws.bouc_wen_ramp(hb, u_rate * h, d, alpha, beta, gamma)
        if br is None:
            return None
        h_inf, q = br
        lam = q * abs(u_rate)
        den = (M * lam - D) * lam + K
        scale = max(abs(self._x), abs(T * u) / K, abs(T * (u + u_rate * h)) / K, abs(hb),
                    _X_FLOOR)
        if den == 0.0:
            return None
        C = -K * (hb - h_inf) / den
        if not max(abs(h_inf), abs(C), abs(lam * C) / self.omega) <= 1e6 * scale:
            return None
        V = T * u_rate / K
        X0 = (T * u - K * h_inf - D * V) / K
        P11, P12, P21, P22 = lin
        dx = self._x - X0 - C
        dv = self._v - V + lam * C
        E = math.exp(-lam * h)
        x = X0 + V * h + C * E + P11 * dx + P12 * dv
        v = V - lam * C * E + P21 * dx + P22 * dv
        return x, v, laws.bouc_wen_advance(hb, u_rate * h, d, alpha, beta, gamma)

    def _weak(self, u: float, u_rate: float, h: float) -> bool:
        """Is the coupling weak over the coming step (the fast scheme accurate)?"""
        T, K, a1, a2, b1, b0, up, rho_per_m, omega, inv_omega = self._coef
        if b0 != 0.0:
            return False
        if self._stuck:
            return False
        p1, p2 = self._p1, self._p2
        xe = (T * u - b1 * p1) / K
        dx0 = self._x - xe
        vw = self._v * inv_omega
        A = math.sqrt(dx0 * dx0 + vw * vw) + abs(T * u_rate * h) / K
        f2b = abs(up) + abs(a2 * p1) + a1 * abs(p2)
        kappa = abs(b1) * (abs(p2) + 2.0 * f2b * A) / K
        return kappa <= KAPPA_FAST

    def _step_general(self, u: float, h: float, u_rate: float) -> None:
        state = [self._x, self._v, self._p1, self._p2, self._s, self._stuck, self._dt]
        x, v, p1, p2, s, stuck, dt = _advance_general(state, self._gcoef, u, u_rate, h,
                                                      self.omega)
        self._x, self._v, self._p1, self._p2, self._s, self._stuck, self._dt = (
            x, v, p1, p2, s, stuck, dt)
        self.substeps += 1

    def _step_long(self, u: float, h: float, u_rate: float) -> None:
        """A step longer than the fast scheme's piece: pieces until the actuator is at rest.

        Held input only reaches a rest; under a ramp every piece is integrated (bounded by
        ``_CHUNKS_MAX``)."""
        chunk = self._chunk
        n = int(h // chunk)
        rest = h - n * chunk
        T, K = self._coef[0], self._coef[1]
        for k in range(n + 1):
            hk = chunk if k < n else rest
            if not hk > 0.0:
                break
            if k >= _CHUNKS_MAX:
                raise ValueError(
                    f"communication step h = {h!r} s is too long: the actuator is not at rest "
                    f"after {_CHUNKS_MAX * chunk!r} s (parameter 'D' = {self.params['D']!r} "
                    "N.s/m too small?)")
            uk = u + u_rate * k * chunk
            if not self._weak(uk, u_rate, hk):
                self._step_general(uk, hk, u_rate)
            else:
                self._step_hysteresis(uk, self._cache.get(hk) or self._plan(hk), u_rate)
            if u_rate == 0.0 and k < n:
                F = self._coef[4] * self._p1
                dxe = self._x - (T * u - F) / K
                vw = self._v * self._coef[9]
                scale = max(abs(self._x), abs(T * u / K), 1e-12)
                if dxe * dxe + vw * vw <= (_REST_TOL * scale) ** 2:
                    self._v = 0.0
                    break

    def _step_hysteresis(self, u: float, plan, u_rate: float = 0.0) -> None:
        T, K, a1, a2, b1, b0, up, rho_per_m, omega, inv_omega = self._coef
        h, J, levels = plan
        x, v, p1, p2, s = self._x, self._v, self._p1, self._p2, self._s
        Tu = T * u
        Tr = T * u_rate  # slope of the force T u(t) [N/s]
        # (b0 = 0 and not stuck here: _weak sends those to the general integrator)
        invK = 1.0 / K
        ab0 = b0 if b0 >= 0 else -b0
        ab1 = b1 if b1 >= 0 else -b1
        aup = up if up >= 0 else -up
        total = 1 << J
        pos = 0  # position in units of the finest sub-step
        j = J
        n = 0
        tol = RTOL
        finest = h / total
        while pos < total:
            if Tr != 0.0:
                Tu = T * u + Tr * (pos * finest)  # T u(t) at the sub-step's start
            F0 = b1 * p1 + b0 * p2 * s
            w0 = Tu - F0
            xe = w0 * invK
            dx0 = x - xe
            vw = v * inv_omega
            A = math.sqrt(dx0 * dx0 + vw * vw)
            # coupling strength |dF_h/dx| / K over a motion of amplitude A
            f2b = aup + (a2 * p1 if p1 >= 0 else -a2 * p1) + a1 * (p2 if p2 >= 0 else -p2)
            kappa = (ab1 * ((p2 if p2 >= 0 else -p2) + f2b * A) + ab0 * f2b) * invK
            scale = A
            ax = x if x >= 0 else -x
            if ax > scale:
                scale = ax
            axe = xe if xe >= 0 else -xe
            if axe > scale:
                scale = axe
            budget = tol * scale
            errA = kappa * A
            # coarsest dyadic level allowed by the error estimate and by the alignment
            j = J
            if pos:
                align = J - ((pos & -pos).bit_length() - 1)  # coarsest level pos lies on
            else:
                align = 0
            while j > align and errA * levels[j - 1][16] <= budget:
                j -= 1
            lev = levels[j]
            (P11, P12, P21, P22, G1x, G1v, G2x, G2v,
             Q11, Q12, Q21, Q22, H1x, H1v, H2x, H2v, _, delta) = lev
            # predictor: F_h frozen, node positions, F_h by its Taylor expansion in x
            xm = xe + Q11 * dx0 + Q12 * v
            xn = xe + P11 * dx0 + P12 * v
            if Tr != 0.0:  # the ramp of T u(t) is the forcing -c1 tau, c1 = -Tr delta
                cr = Tr * delta
                xm += H1x * cr
                xn += G1x * cr
            sp = 1.0 if xn >= x else -1.0
            f2 = up - a2 * p1 - sp * a1 * p2
            k1 = b1 * p2 + b0 * sp * f2
            k2 = 0.5 * (b1 * f2 + b0 * sp * (-a2 * p2 - sp * a1 * f2))
            d = xm - x
            Fm = F0 + d * (k1 + k2 * d)
            d = xn - x
            Fn = F0 + d * (k1 + k2 * d)
            # corrector: quadratic F_h through the nodes, exact linear map
            c1 = 4.0 * Fm - 3.0 * F0 - Fn
            c2 = 2.0 * (F0 + Fn) - 4.0 * Fm
            if Tr != 0.0:
                c1 -= Tr * delta
            xm = xe + Q11 * dx0 + Q12 * v - H1x * c1 - H2x * c2
            vm = Q21 * dx0 + Q22 * v - H1v * c1 - H2v * c2
            xn = xe + P11 * dx0 + P12 * v - G1x * c1 - G2x * c2
            vn = P21 * dx0 + P22 * v - G1v * c1 - G2v * c2
            # Dahl state along the corrected node path, through the turning points
            half = 0.5 * delta
            xa = x
            for xb, va, vb in ((xm, v, vm), (xn, vm, vn)):
                if va * vb < 0.0:
                    xt = _turning_point(xa, xb, va * half, vb * half)
                    d = xt - xa
                    if d != 0.0:
                        p1, p2 = dahl_step(p1, p2, d, a1, a2, up, rho_per_m)
                        s = 1.0 if d > 0 else -1.0
                    xa = xt
                d = xb - xa
                if d != 0.0:
                    p1, p2 = dahl_step(p1, p2, d, a1, a2, up, rho_per_m)
                    s = 1.0 if d > 0 else -1.0
                xa = xb
            v = vn
            x = xn
            pos += 1 << (J - j)
            n += 1
        self._x, self._v, self._p1, self._p2, self._s = x, v, p1, p2, s
        self.substeps += n

    # ------------------------------------------------------------------ steady law, weak coupling
    def _weak_steady(self, u: float, u_rate: float, h: float) -> bool:
        """Is the steady law's coupling weak over the coming step (its fast scheme accurate)?"""
        T, K, a1, a2, b1, b0, up, rho_per_m, omega, inv_omega = self._coef
        p1, p2 = self._p1, self._p2
        xe = (T * u - b1 * p1 - b0 * p2) / K
        dx0 = self._x - xe
        vw = self._v * inv_omega
        A = math.sqrt(dx0 * dx0 + vw * vw) + abs(T * u_rate * h) / K
        f2b = abs(up) + abs(a2 * p1) + a1 * abs(p2)
        kappa = (abs(b1) * (abs(p2) + 2.0 * f2b * A) + abs(b0) * f2b) / K
        return kappa <= KAPPA_FAST

    def _step_steady_fast(self, u: float, plan, u_rate: float = 0.0) -> None:
        """The fast scheme of :meth:`_step_hysteresis` for the steady Dahl law.

        The same exact linear map with the force as a quadratic forcing, and the Dahl state
        advanced exactly along the node path (in the path length: ``dahl_step`` over ``|dx|`` with
        the input ``u_p sgn(dx)``), ``F_h = b1 p1 + b0 p2``.  Two differences: b0 != 0 is
        fine (the force is continuous), and a sub-step that holds a velocity reversal is
        refined until the error of its corner is within the budget: the law's dF_h/dx changes
        sign there, so F_h(t) is only C1 and its quadratic interpolation errs by about
        ``|dF_h/ds|/K (omega delta)^4 A / 8`` in x."""
        T, K, a1, a2, b1, b0, up, rho_per_m, omega, inv_omega = self._coef
        h, J, levels = plan
        x, v, p1, p2, s = self._x, self._v, self._p1, self._p2, self._s
        Tu = T * u
        Tr = T * u_rate
        invK = 1.0 / K
        ab0 = b0 if b0 >= 0 else -b0
        ab1 = b1 if b1 >= 0 else -b1
        aup = up if up >= 0 else -up
        total = 1 << J
        pos = 0
        n = 0
        tol = RTOL
        finest = h / total
        while pos < total:
            if Tr != 0.0:
                Tu = T * u + Tr * (pos * finest)
            F0 = b1 * p1 + b0 * p2
            w0 = Tu - F0
            xe = w0 * invK
            dx0 = x - xe
            vw = v * inv_omega
            A = math.sqrt(dx0 * dx0 + vw * vw)
            f2b = aup + abs(a2 * p1) + a1 * abs(p2)
            kappa = (ab1 * (abs(p2) + f2b * A) + ab0 * f2b) * invK
            scale = max(A, abs(x), abs(xe))
            budget = tol * scale
            errA = kappa * A
            align = J - ((pos & -pos).bit_length() - 1) if pos else 0
            j = J - _J_REVERSAL  # the finest level the smooth error estimate needs
            if j < align:  # after a refined reversal: on to the next aligned point
                j = align
            while j > align and errA * levels[j - 1][16] <= budget:
                j -= 1
            while True:
                (P11, P12, P21, P22, G1x, G1v, G2x, G2v,
                 Q11, Q12, Q21, Q22, H1x, H1v, H2x, H2v, w3, delta) = levels[j]
                xm = xe + Q11 * dx0 + Q12 * v
                xn = xe + P11 * dx0 + P12 * v
                if Tr != 0.0:
                    cr = Tr * delta
                    xm += H1x * cr
                    xn += G1x * cr
                sp = 1.0 if xn >= x else -1.0
                g2 = up * sp - a2 * p1 - a1 * p2
                k1 = sp * (b1 * p2 + b0 * g2)
                k2 = 0.5 * (b1 * g2 + b0 * (-a2 * p2 - a1 * g2))
                d = xm - x
                Fm = F0 + d * (k1 + k2 * d)
                d = xn - x
                Fn = F0 + d * (k1 + k2 * d)
                c1 = 4.0 * Fm - 3.0 * F0 - Fn
                c2 = 2.0 * (F0 + Fn) - 4.0 * Fm
                if Tr != 0.0:
                    c1 -= Tr * delta
                xm = xe + Q11 * dx0 + Q12 * v - H1x * c1 - H2x * c2
                vm = Q21 * dx0 + Q22 * v - H1v * c1 - H2v * c2
                xn = xe + P11 * dx0 + P12 * v - G1x * c1 - G2x * c2
                vn = P21 * dx0 + P22 * v - G1v * c1 - G2v * c2
                if (v * vm < 0.0 or vm * vn < 0.0) and j < J:
                    slope = abs(b1 * p2 + b0 * g2) + abs(b1 * p2 - b0 * (g2 - 2.0 * up * sp))
                    if slope * invK * w3 * omega * delta * A > budget:
                        j += 1  # a reversal in this sub-step: finer (aligned: j only grows)
                        continue
                break
            half = 0.5 * delta
            xa = x
            for xb, va, vb in ((xm, v, vm), (xn, vm, vn)):
                path = (xb,)
                if va * vb < 0.0:
                    path = (_turning_point(xa, xb, va * half, vb * half), xb)
                for xc in path:
                    if xc > xa:
                        p1, p2 = dahl_step(p1, p2, xc - xa, a1, a2, up, rho_per_m)
                        s = 1.0
                    elif xc < xa:
                        p1, p2 = dahl_step(p1, p2, xa - xc, a1, a2, -up, rho_per_m)
                        s = -1.0
                    xa = xc
            v = vn
            x = xn
            pos += 1 << (J - j)
            n += 1
        self._x, self._v, self._p1, self._p2, self._s = x, v, p1, p2, s
        self.substeps += n
