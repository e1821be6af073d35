"""Design functions and numerical cores of the pza-cosim controllers (paper sections 2-3).

The plant model the controllers are designed for is eq. 9/10,

.. math::

    \\tilde G_{PZA}(s) = \\frac{k}{\\tau_p s^2 + \\tau_s s + 1},
    \\qquad \\tau_p = \\tau_1 \\tau_2, \\; \\tau_s = \\tau_1 + \\tau_2 ,

(``tau_prod`` and ``tau_sum``: the paper's tau1, tau2 are complex, their product and sum real).

Cores (no FMI; every one is exact for any communication step, its inputs held over the step):

* :class:`PIDCore` -- ``u = Kp e + Ki/s e + Kd s/(Tf s + 1) e + Kdd s^2/(Tf s + 1)^2 e``,
  ``e = r - y``, optional output limits with anti-windup by conditional integration;
* :class:`MIMCCore` -- the modified IMC of eq. 6/8 (``design_delay`` = 0) or eq. 19
  (``design_delay`` > 0, first-order Pade eq. 12) realized as a :class:`PIDCore`;
* :class:`IMCCore` -- classical IMC of Fig. 1 (inverse controller and internal model), one
  state space with inputs ``(r, y)`` and outputs ``(u, y_model)``;
* :class:`SmithPredictorCore` -- Fig. 6c / eq. 20-21: delay-free M-IMC as primary controller,
  delay-free internal model and its exactly delayed copy.

Every core has ``output(r, y)`` (outputs from the current inputs, no change of state),
``step(r, y, h, r_rate=0, y_rate=0)`` (advance by ``h`` with the inputs held, or, with rates,
ramping as ``r + r_rate (t - t_n)``: first-order hold, exact too) and
``get_state``/``set_state`` (JSON-able).  A parameter that cannot be used raises :class:`ValueError` whose message names
the parameter and its value (the FMUs pass it on to their host).
"""
from __future__ import annotations

import math
from collections import deque
from operator import mul
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .lti import LTI, Realization
from .pade import MAX_PADE_ORDER, pade_coefficients
from .paper import ALPHA, K_MODEL, TAU_PROD, TAU_SUM

__all__ = ["mimc_gains", "pid_realization", "imc_realization", "pade_coefficients",
           "PIDCore", "MIMCCore", "IMCCore", "SmithPredictorCore", "NO_LIMIT", "MAX_PADE_ORDER"]

#: u_min/u_max at or beyond this magnitude mean "no limit" (FMI start values must be finite)
NO_LIMIT = 1e30

_GRID = 4294967296.0  # 2**32: piece lengths of the delayed model are multiples of h / 2**32

def _bad(name: str, value, unit: str, reason: str) -> ValueError:
    unit = f" {unit}" if unit else ""
    return ValueError(f"parameter '{name}' = {value!r}{unit} is invalid: {reason}")


def _finite(**values) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise _bad(name, value, "", "must be finite")


def _check_model(k: float, tau_prod: float, tau_sum: float, *, internal: bool) -> None:
    """Rules on the plant model (eq. 10).  ``internal``: the model is simulated inside."""
    _finite(k=k, tau_prod=tau_prod, tau_sum=tau_sum)
    if k == 0.0:
        raise _bad("k", k, "m/V", "must be nonzero (the model is inverted)")
    if tau_prod < 0.0:
        raise _bad("tau_prod", tau_prod, "s2", "must be >= 0")
    if internal and not tau_sum > 0.0:
        raise _bad("tau_sum", tau_sum, "s", "must be > 0: the internal model "
                   "k/(tau_prod s^2 + tau_sum s + 1) must be a stable lag")
    if tau_sum < 0.0:
        raise _bad("tau_sum", tau_sum, "s", "must be >= 0")


def _limits(u_min: float, u_max: float) -> Tuple[float, float, bool]:
    """``(u_min, u_max, limited)``, checked; magnitudes >= :data:`NO_LIMIT` mean no limit."""
    _finite(u_min=u_min, u_max=u_max)
    if u_min > u_max:
        raise _bad("u_min", u_min, "V", f"must be <= u_max = {u_max!r} V")
    return float(u_min), float(u_max), u_min > -NO_LIMIT or u_max < NO_LIMIT


def _check_alpha(alpha: float) -> None:
    _finite(alpha=alpha)
    if not alpha > 0.0:
        raise _bad("alpha", alpha, "s", "must be > 0 (IMC filter time constant)")


def _check_delay_model(name: str, delay: float, delay_model: int) -> None:
    _finite(**{name: delay})
    if delay < 0.0:
        raise _bad(name, delay, "s", "must be >= 0")
    if int(delay_model) != delay_model or not 0 <= delay_model <= MAX_PADE_ORDER:
        raise _bad("delay_model", delay_model, "", f"must be an integer from 0 (exact delay) "
                   f"to {MAX_PADE_ORDER} (Pade order)")


# ----------------------------------------------------------------------------------- design
def _delayed_model_realization(k: float, tau_prod: float, tau_sum: float, delay: float,
                               order: int) -> Realization:
    """``k/(tau_prod s^2 + tau_sum s + 1)`` times the Pade approximation of ``exp(-delay s)``
    (strictly proper: the model's relative degree is at least 1, the approximation's 0)."""
    num, den = pade_coefficients(delay, order)
    return Realization.from_tf(np.polymul([k], num), np.polymul(_poly([tau_prod, tau_sum, 1.0]),
                                                                den))


def mimc_gains(k: float, tau_prod: float, tau_sum: float, alpha: float,
               design_delay: float = 0.0) -> Dict[str, float]:
    """PID gains of the modified IMC controller, eq. 6/8 and eq. 19.

    With ``dT = design_delay`` (first-order Pade approximation eq. 12 of the delay),

    .. math::

        G_{M-IMC}(s) = \\frac{(0.5\\,dT\\,s + 1)(\\tau_p s^2 + \\tau_s s + 1)}{k(\\alpha + 0.5\\,dT)s}
                     = K_p + \\frac{K_i}{s} + K_d s + K_{dd} s^2

    with ``K' = k (alpha + 0.5 dT)``:  ``Kp = (tau_s + 0.5 dT)/K'``, ``Ki = 1/K'``,
    ``Kd = (tau_p + 0.5 dT tau_s)/K'``, ``Kdd = 0.5 dT tau_p/K'``.  ``dT = 0`` is eq. 8:
    ``Kp = tau_s/(k alpha)``, ``Ki = 1/(k alpha)``, ``Kd = tau_p/(k alpha)``, ``Kdd = 0``.
    """
    _check_model(k, tau_prod, tau_sum, internal=False)
    _check_alpha(alpha)
    _finite(design_delay=design_delay)
    if design_delay < 0.0:
        raise _bad("design_delay", design_delay, "s", "must be >= 0")
    half = 0.5 * design_delay
    kk = k * (alpha + half)
    return {"Kp": (tau_sum + half) / kk, "Ki": 1.0 / kk,
            "Kd": (tau_prod + half * tau_sum) / kk, "Kdd": half * tau_prod / kk}


def pid_realization(Kp: float, Ki: float, Kd: float, Tf: float, Kdd: float = 0.0) -> Realization:
    """State space of ``Kp + Ki/s + Kd s/(Tf s+1) + Kdd s^2/(Tf s+1)^2``.

    Inputs ``(w_i, e)``: ``w_i`` drives the integrator (``e`` normally, 0 while anti-windup
    holds it), ``e`` everything else.  With ``L = 1/(Tf s + 1)`` and ``s L = (1 - L)/Tf`` the
    states are the integral ``x_i`` of ``w_i``, ``x_1 = L e`` and ``x_2 = L^2 e``:

    .. math::

        u = K_i x_i + K_p e + \\frac{K_d}{T_f}(e - x_1) + \\frac{K_{dd}}{T_f^2}(e - 2 x_1 + x_2)

    Blocks whose gain is zero get no state.  ``Tf`` must be > 0 when ``Kd`` or ``Kdd`` is
    nonzero (an ideal derivative is not proper).
    """
    _finite(Kp=Kp, Ki=Ki, Kd=Kd, Tf=Tf, Kdd=Kdd)
    if Tf < 0.0:
        raise _bad("Tf", Tf, "s", "must be >= 0")
    if Tf == 0.0 and (Kd != 0.0 or Kdd != 0.0):
        raise _bad("Tf", Tf, "s", f"must be > 0 when Kd = {Kd!r} (or Kdd = {Kdd!r}) is "
                   "nonzero: an unfiltered derivative is improper")
    d = Kp
    names = []
    if Ki != 0.0:
        names.append("i")
    if Kd != 0.0 or Kdd != 0.0:
        names.append("l1")
    if Kdd != 0.0:
        names.append("l2")
    n = len(names)
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    C = np.zeros((1, n))
    idx = {name: i for i, name in enumerate(names)}
    if "i" in idx:
        B[idx["i"], 0] = 1.0
        C[0, idx["i"]] = Ki
    if "l1" in idx:
        j = idx["l1"]
        A[j, j] = -1.0 / Tf
        B[j, 1] = 1.0 / Tf
        C[0, j] -= Kd / Tf
        d += Kd / Tf
    if "l2" in idx:
        j, l1 = idx["l2"], idx["l1"]
        A[j, j] = -1.0 / Tf
        A[j, l1] = 1.0 / Tf
        g = Kdd / (Tf * Tf)
        C[0, l1] -= 2.0 * g
        C[0, j] += g
        d += g
    return Realization(A, B, C, [[0.0, d]])


def _poly(p: Sequence[float]) -> np.ndarray:
    return np.trim_zeros(np.asarray(p, dtype=float), "f")


def imc_realization(k: float, tau_prod: float, tau_sum: float, alpha: float,
                    filter_order: int = 2, model: Optional[Realization] = None) -> Realization:
    """Classical IMC of Fig. 1 as one state space, inputs ``(r, y)``, outputs ``(u, y_model)``.

    .. math::

        G_{INV} = \\tilde G_{PZA}^{-1} G_f, \\quad G_f = \\frac{1}{(\\alpha s + 1)^n}, \\quad
        u = G_{INV}\\,(r - y + y_{model}), \\quad y_{model} = \\tilde G_{PZA}\\, u .

    ``n = filter_order`` must be at least the model's relative degree (2 when ``tau_prod`` > 0)
    so that ``G_INV`` is proper; a smaller order is rejected (no hidden extra filter).  From
    ``e = r - y`` the controller is ``u = G_INV/(1 - G_f) e``, which has an integrator: the
    realization keeps the inverse controller's and the model's states (``n + 2``), exactly the
    structure of Fig. 1, so ``y_model`` is available.

    ``model`` replaces the internal model ``k/(tau_prod s^2 + tau_sum s + 1)`` (the inverse
    keeps ``k``, ``tau_prod``, ``tau_sum``): a model that differs from the inverted one, or one
    with a Pade-approximated delay (:class:`IMCCore`).
    """
    _check_model(k, tau_prod, tau_sum, internal=True)
    _check_alpha(alpha)
    if int(filter_order) != filter_order or filter_order < 1:
        raise _bad("filter_order", filter_order, "", "must be an integer >= 1")
    n = int(filter_order)
    model_den = _poly([tau_prod, tau_sum, 1.0])
    rel_degree = model_den.size - 1
    if n < rel_degree:
        raise _bad("filter_order", filter_order, "", f"must be >= {rel_degree}, the relative "
                   f"degree of the model (tau_prod = {tau_prod!r} s2): with a smaller order "
                   "G_INV = model^-1 / (alpha s + 1)^n is improper")
    filt = np.array([1.0])
    for _ in range(n):
        filt = np.polymul(filt, [alpha, 1.0])
    q = Realization.from_tf(model_den / k, filt)        # G_INV
    m = Realization.from_tf([k], model_den) if model is None else model  # internal model
    A1, B1, C1, D1 = q.A, q.B, q.C, float(q.D[0, 0])
    A2, B2, C2, D2 = m.A, m.B, m.C, float(m.D[0, 0])
    n1, n2 = q.n, m.n
    g = 1.0 / (1.0 - D1 * D2)
    # u = g (C1 x1 + D1 C2 x2 + D1 (r - y)),  y_model = C2 x2 + D2 u
    Cu = g * np.hstack([C1, D1 * C2])
    Du = g * D1 * np.array([[1.0, -1.0]])
    Cym = np.hstack([np.zeros((1, n1)), C2]) + D2 * Cu
    Dym = D2 * Du
    # x1' = A1 x1 + B1 (r - y + y_model),  x2' = A2 x2 + B2 u
    A = np.block([[A1, B1 @ C2], [np.zeros((n2, n1)), A2]])
    Bu = np.vstack([B1 * D2, B2])
    A = A + Bu @ Cu
    B = np.vstack([B1 @ np.array([[1.0, -1.0]]), np.zeros((n2, 2))]) + Bu @ Du
    return Realization(A, B, np.vstack([Cu, Cym]), np.vstack([Du, Dym]))


# ----------------------------------------------------------------------------------- cores
class PIDCore:
    """PID controller with filtered derivative and optional limits (the PIDController FMU).

    .. math::

        u = \\mathrm{sat}\\Big(K_p e + \\frac{K_i}{s} e + \\frac{K_d s}{T_f s + 1} e
            + \\frac{K_{dd} s^2}{(T_f s + 1)^2} e\\Big), \\qquad e = r - y

    ``Tf`` is the time constant of the first-order filter on the derivative (> 0 whenever
    ``Kd`` or ``Kdd`` is nonzero).  ``sat`` clamps to ``[u_min, u_max]``; values with magnitude
    >= 1e30 mean no limit.

    Anti-windup is *conditional integration* (clamping): over a communication step the
    integrator is held when the unlimited output ``v`` at the step's start is beyond a limit and
    the error would drive it further (``v > u_max`` and ``Ki e > 0``, or ``v < u_min`` and
    ``Ki e < 0``).  It has no tuning parameter, keeps the controller linear while no limit is
    active (then the core is exactly the linear transfer function, for any step), and never
    lets the integral grow while the output is saturated.  ``anti_windup=False`` keeps the
    integrator running (for comparison).
    """

    def __init__(self, Kp: float = 0.0, Ki: float = 0.0, Kd: float = 0.0, Tf: float = 1e-4,
                 u_min: float = -NO_LIMIT, u_max: float = NO_LIMIT, Kdd: float = 0.0,
                 anti_windup: bool = True):
        _finite(u_min=u_min, u_max=u_max)
        if u_min > u_max:
            raise _bad("u_min", u_min, "V", f"must be <= u_max = {u_max!r} V")
        self.gains = {"Kp": float(Kp), "Ki": float(Ki), "Kd": float(Kd), "Kdd": float(Kdd)}
        self.Tf = float(Tf)
        self.lti = LTI(pid_realization(Kp, Ki, Kd, Tf, Kdd))
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        self.limited = u_min > -NO_LIMIT or u_max < NO_LIMIT
        self.anti_windup = bool(anti_windup)
        self._Ki = float(Ki)

    # unlimited output from e = r - y; the LTI's inputs are (w_i, e)
    def _v(self, e: float) -> float:
        return self.lti.output((e, e))[0]

    def output_e(self, e: float) -> float:
        v = self._v(e)
        if self.limited:
            return min(max(v, self.u_min), self.u_max)
        return v

    def output(self, r: float, y: float) -> float:
        return self.output_e(r - y)

    def step_e(self, e: float, h: float, e_rate: float = 0.0) -> None:
        """Advance by ``h`` with ``e + e_rate (t - t_n)`` (``e_rate`` = 0: ``e`` held)."""
        w = e
        w_rate = e_rate
        if self.limited and self.anti_windup and self._Ki != 0.0:
            v = self._v(e)
            ki_e = self._Ki * e
            if (v > self.u_max and ki_e > 0.0) or (v < self.u_min and ki_e < 0.0):
                w = 0.0
                w_rate = 0.0
        if e_rate == 0.0:
            self.lti.advance((w, e), h)
        else:
            self.lti.advance_foh((w, e), (w_rate, e_rate), h)

    def step(self, r: float, y: float, h: float, r_rate: float = 0.0,
             y_rate: float = 0.0) -> None:
        """Advance by ``h`` with ``r`` and ``y`` held, or ramping at ``r_rate``, ``y_rate``."""
        self.step_e(r - y, h, r_rate - y_rate)

    def get_state(self) -> Dict[str, List[float]]:
        return {"x": self.lti.get_state()}

    def set_state(self, state) -> None:
        self.lti.set_state(state["x"])


class MIMCCore(PIDCore):
    """Modified IMC in PID form (the MIMCController FMU): eq. 6/8, or eq. 19 with Pade eq. 12.

    ``u = Kp e + Ki/s e + Kd s/(Tf s + 1) e + Kdd s^2/(Tf s + 1)^2 e`` with the gains of
    :func:`mimc_gains`; ``Tf`` makes it proper (the loop with the matched model is then
    ``1/(alpha s)`` up to the fast ``Tf`` filter).  ``u_min``/``u_max`` limit the output with
    the PID's anti-windup by conditional integration (:class:`PIDCore`; none by default).

    Caution for co-simulation: the output at a communication point, ``C x + D e`` with
    ``D = Kp + Kd/Tf + Kdd/Tf^2``, is held by the plant over the whole step.  With
    ``design_delay`` > 0 and ``Tf`` = 1e-4 s, ``k D`` is about 50, and the sampled loop with
    the matched (delay-free) plant is unstable for steps >= 1 ms (docs/performance.md);
    ``Tf`` = 1e-2 s keeps it stable at every step up to 0.5 s.  ``design_delay`` = 0 is stable
    at every step with ``Tf`` = 1e-4 s.
    """

    def __init__(self, k: float = K_MODEL, tau_prod: float = TAU_PROD,
                 tau_sum: float = TAU_SUM, alpha: float = ALPHA, design_delay: float = 0.0,
                 Tf: float = 1e-4, u_min: float = -NO_LIMIT, u_max: float = NO_LIMIT):
        g = mimc_gains(k, tau_prod, tau_sum, alpha, design_delay)
        super().__init__(g["Kp"], g["Ki"], g["Kd"], Tf, u_min, u_max, Kdd=g["Kdd"])


class IMCCore:
    """Classical IMC of Fig. 1 (the IMCController FMU); see :func:`imc_realization`.

    The internal model is by default the inverted one.  ``model = (k_m, tau_prod_m, tau_sum_m)``
    gives it parameters of its own (the inverse keeps ``k``, ``tau_prod``, ``tau_sum``), and
    ``model_delay`` > 0 delays it, ``y_model = G_m(s) e^{-T_m s} u``, represented as chosen by
    ``delay_model``: 0 the exact delay, ``N`` >= 1 the Pade approximation of order ``N``
    (:func:`pade_coefficients`).  Pade: one state space as without delay.  Exact: the inverse
    controller ``G_INV`` and the delayed model are integrated together, exactly, over the
    pieces between the shifted breakpoints ``t_j + T_m`` of ``u`` (a buffer of past
    ``(t_j, u_j, du_j)``, at most ``T_m / h + 2`` entries), ``u`` as the plant receives it:
    held over each step, or (with input rates) the ramp between its values at the step's ends;
    a ``model_delay`` shorter than such a step replays that step's ``u`` held.
    """

    def __init__(self, k: float = K_MODEL, tau_prod: float = TAU_PROD,
                 tau_sum: float = TAU_SUM, alpha: float = ALPHA, filter_order: int = 2,
                 model: Optional[Sequence[float]] = None, model_delay: float = 0.0,
                 delay_model: int = 0, start_time: float = 0.0, u_min: float = -NO_LIMIT,
                 u_max: float = NO_LIMIT):
        self.u_min, self.u_max, self.limited = _limits(u_min, u_max)
        km, tpm, tsm = (k, tau_prod, tau_sum) if model is None else (float(v) for v in model)
        if model is not None:
            try:
                _check_model(km, tpm, tsm, internal=True)
            except ValueError as exc:  # name the model's own parameters
                text = str(exc)
                for name in ("k", "tau_prod", "tau_sum"):
                    text = text.replace(f"'{name}'", f"'{name}_model'", 1)
                raise ValueError(text) from None
        _check_delay_model("model_delay", model_delay, delay_model)
        _finite(start_time=start_time)
        self.model_delay = float(model_delay)
        self.delay_model = int(delay_model)
        self.exact_delay = self.model_delay > 0.0 and self.delay_model == 0
        self.t = float(start_time)
        if not self.exact_delay and not self.limited:
            m = None
            if self.model_delay > 0.0:
                m = _delayed_model_realization(km, tpm, tsm, self.model_delay, self.delay_model)
            elif model is not None:
                m = Realization.from_tf([km], _poly([tpm, tsm, 1.0]))
            self.lti = LTI(imc_realization(k, tau_prod, tau_sum, alpha, filter_order, m))
            return
        # exact delay, or limits: G_INV (input e_q = r - y + y_model) and the (delayed) model
        # together, inputs (r - y, w); w = u(t - T_m) from the buffer (exact delay) or the
        # limited u as the plant receives it, held over the step
        imc_realization(k, tau_prod, tau_sum, alpha, filter_order)  # the same parameter rules
        n = int(filter_order)
        filt = np.array([1.0])
        for _ in range(n):
            filt = np.polymul(filt, [alpha, 1.0])
        q = Realization.from_tf(_poly([tau_prod, tau_sum, 1.0]) / k, filt)
        if self.model_delay > 0.0 and not self.exact_delay:
            m = _delayed_model_realization(km, tpm, tsm, self.model_delay, self.delay_model)
        else:
            m = Realization.from_tf([km], _poly([tpm, tsm, 1.0]))
        nq, nm = q.n, m.n
        A = np.block([[q.A, q.B @ m.C], [np.zeros((nm, nq)), m.A]])
        B = np.block([[q.B, np.zeros((nq, 1))], [np.zeros((nm, 1)), m.B]])
        # outputs: u = C_q x_q + D_q (e + C_m x_m), y_model = C_m x_m
        Dq = float(q.D[0, 0])
        C = np.vstack([np.hstack([q.C, Dq * m.C]), np.hstack([np.zeros((1, nq)), m.C])])
        D = np.array([[Dq, 0.0], [0.0, 0.0]])
        self.lti = LTI(Realization(A, B, C, D))
        self.buffer: deque = deque()  # (t_j, u_j, du_j): u_j + du_j (t - t_j) from t_j on

    def output(self, r: float, y: float) -> Tuple[float, float]:
        """``(u, y_model)`` from the current inputs (``u`` limited to ``[u_min, u_max]``)."""
        if self.exact_delay or self.limited:
            u, ym = self.lti.output((r - y, 0.0))
            if self.limited:
                u = min(max(u, self.u_min), self.u_max)
            return u, ym
        u, ym = self.lti.output((r, y))
        return u, ym

    def step(self, r: float, y: float, h: float, r_rate: float = 0.0,
             y_rate: float = 0.0, t: Optional[float] = None) -> None:
        """Advance by ``h`` with ``r`` and ``y`` held, or ramping at ``r_rate``, ``y_rate``
        (``t``: the communication time of the step's start, for the exact model delay).
        With limits the inputs are held over the step (rates ignored: the limit is not
        linear) and the model is driven by the limited ``u``, held, as the plant receives it:
        the IMC's own anti-windup (G_INV and the model are stable, nothing integrates the
        error the limit leaves)."""
        if self.limited:
            r_rate = y_rate = 0.0
            if not self.exact_delay:
                u0 = self.output(r, y)[0]
                self.lti.advance((r - y, u0), h)
                self.t = (self.t if t is None else float(t)) + h
                return
        if not self.exact_delay:
            if r_rate == 0.0 and y_rate == 0.0:
                self.lti.advance((r, y), h)
            else:
                self.lti.advance_foh((r, y), (r_rate, y_rate), h)
            return
        t = self.t if t is None else float(t)
        u0 = self.output(r, y)[0]
        e, e_rate = r - y, r_rate - y_rate
        held = (r_rate == 0.0 and y_rate == 0.0) or self.model_delay < h
        if held:  # the model sees u as the plant does: held (or this step's u, held)
            self.buffer.append((t, u0, 0.0))
        self._advance(t, h, e, e_rate)
        if not held:
            u1 = self.lti.output((e + e_rate * h, 0.0))[0]
            self.buffer.append((t, u0, (u1 - u0) / h))
        self.t = t + h

    def _advance(self, t: float, h: float, e: float, e_rate: float) -> None:
        """Integrate over ``[t, t + h]`` piece by piece of ``w(s) = u(s - model_delay)``
        (pieces snapped to the grid ``h / 2**32`` as in :class:`SmithPredictorCore`)."""
        buf = self.buffer
        scale = _GRID / h
        g = h / _GRID
        half = 0.5 * g
        a = t - self.model_delay
        end = a + h
        j = -1
        nb = len(buf)
        while j + 1 < nb and buf[j + 1][0] <= a + half:
            j += 1
        lti = self.lti
        while True:
            if j >= 0:
                tj, u, du = buf[j]
            else:
                tj, u, du = a, 0.0, 0.0  # before the first entry: at rest, u = 0
            nxt = buf[j + 1][0] if j + 1 < nb else math.inf
            last = nxt >= end - half
            n = round(((end if last else nxt) - a) * scale)
            if n > 0:
                ea = e + e_rate * (a + self.model_delay - t)
                wa = u + du * (a - tj)
                if e_rate == 0.0 and du == 0.0:
                    lti.advance((ea, wa), n * g)
                else:
                    lti.advance_foh((ea, wa), (e_rate, du), n * g)
            if last:
                break
            a = nxt
            j += 1
        for _ in range(j):
            buf.popleft()

    def get_state(self) -> Dict[str, List[float]]:
        if self.exact_delay:
            buf = self.buffer
            return {"x": self.lti.get_state(), "t": self.t, "buffer_t": [b[0] for b in buf],
                    "buffer_u": [b[1] for b in buf], "buffer_du": [b[2] for b in buf]}
        return {"x": self.lti.get_state()}

    def set_state(self, state) -> None:
        if self.exact_delay != ("buffer_t" in state):
            raise ValueError("the state is of an IMC with another delay model "
                             f"(model_delay = {self.model_delay!r} s, delay_model = "
                             f"{self.delay_model})")
        self.lti.set_state(state["x"])
        if self.exact_delay:
            self.t = float(state["t"])
            self.buffer = deque((float(a), float(b), float(c)) for a, b, c in
                                zip(state["buffer_t"], state["buffer_u"], state["buffer_du"]))


class SmithPredictorCore:
    """Smith predictor with M-IMC primary controller (Fig. 6c, eq. 20-21).

    .. math::

        y_{pred}(t) = y(t) + \\hat y(t) - \\hat y(t - T_m), \\qquad
        u = C_{M-IMC}\\,(r - y_{pred}), \\qquad \\hat y = \\tilde G_{PZA}\\, u

    with ``T_m = model_delay`` and ``C_M-IMC`` the delay-free modified IMC (eq. 8 gains, ``Tf``
    derivative filter).  The model is driven by the controller output *as the plant receives
    it*: the value ``u_k`` at each communication point, held over the step.  The delayed model
    is the same model driven by that piecewise-constant signal shifted by ``T_m``: it is
    integrated exactly over the pieces between the shifted breakpoints ``t_j + T_m``, which a
    buffer of past ``(t_j, u_j)`` holds (at most ``T_m / h + 2`` entries).  So the delay is exact
    for any step, fixed or variable, whether or not ``T_m`` is a multiple of it.  Before the
    start time the model is at rest with ``u = 0``.  ``model_delay = 0`` is the plain M-IMC.

    ``step`` takes the communication time ``t`` of the step's start (the master's, so the
    buffer never accumulates rounding); without it the core keeps its own time.

    ``delay_model`` chooses how the model delay is represented: 0 (default) the exact delay
    above; ``N`` = 1 ... :data:`MAX_PADE_ORDER` its Pade approximation of order ``N``
    (:func:`pade_coefficients`; ``N`` = 1 is the paper's eq. 12), so that the delayed model is
    the rational ``G(s) P_N(-T_m s)/P_N(T_m s)``, with no buffer.  As with the exact delay,
    ``e = r - y_pred`` and ``u`` are held over a step with held inputs (both models driven by
    ``u`` as the plant receives it); with input rates the primary controller and both models
    are integrated as one exact linear system with inputs ``(r, y)``.
    """

    def __init__(self, k: float = K_MODEL, tau_prod: float = TAU_PROD,
                 tau_sum: float = TAU_SUM, alpha: float = ALPHA, model_delay: float = 0.0,
                 Tf: float = 1e-4, start_time: float = 0.0, delay_model: int = 0,
                 u_min: float = -NO_LIMIT, u_max: float = NO_LIMIT):
        self.u_min, self.u_max, self.limited = _limits(u_min, u_max)
        _check_model(k, tau_prod, tau_sum, internal=True)
        _finite(model_delay=model_delay, start_time=start_time)
        if model_delay < 0.0:
            raise _bad("model_delay", model_delay, "s", "must be >= 0")
        _check_delay_model("model_delay", model_delay, delay_model)
        self.delay_model = int(delay_model)
        self.controller = MIMCCore(k, tau_prod, tau_sum, alpha, 0.0, Tf, u_min, u_max)
        self.gains = self.controller.gains
        model = Realization.from_tf([k], _poly([tau_prod, tau_sum, 1.0]))
        #: Pade mode: the whole controller as one LTI, inputs (r, y), outputs (u, y_pred)
        self.pade: Optional[LTI] = None
        if self.delay_model > 0 and model_delay > 0.0:
            pade_model = _delayed_model_realization(k, tau_prod, tau_sum, model_delay,
                                                    self.delay_model)
            self.pade = LTI(self._pade_controller(self.controller, model, pade_model))
            self._pade_model = LTI(pade_model)
        self.model = LTI(model)
        self.delayed = LTI(model)   # shares the realization and its discretization cache
        self.model_delay = float(model_delay)
        self.t = float(start_time)
        self.buffer: deque = deque()  # (t_j, u_j, du_j): u_j + du_j (t - t_j) from t_j on
        self._c_model = [float(v) for v in model.C[0]]
        self._joint = self._joint_lti(self.controller, model)
        if model.D[0, 0] != 0.0:  # pragma: no cover - excluded by tau_sum > 0
            raise ValueError("the internal model must be strictly proper")
        self._memo = None

    def _yhat(self, x: List[float]) -> float:
        return sum(map(mul, self._c_model, x))

    @staticmethod
    def _pade_controller(controller: "PIDCore", model: Realization,
                         delayed: Realization) -> Realization:
        """Primary controller, model and (Pade-)delayed model as one state space.

        States ``[x_c, x_m, x_d]``; ``e = r - y - C_m x_m + C_d x_d``, ``u = C_c x_c + D_c e``
        (the controller's integrator and derivative inputs both take ``e``),
        ``y_pred = y + C_m x_m - C_d x_d``; model and delayed model are strictly proper.
        """
        c = controller.lti.sys
        Be = c.B[:, :1] + c.B[:, 1:]
        De = float(c.D[0, 0] + c.D[0, 1])
        nc, nm, nd = c.n, model.n, delayed.n
        Ce = np.hstack([np.zeros((1, nc)), -model.C, delayed.C])   # e = Ce x + [1, -1] (r, y)
        Ee = np.array([[1.0, -1.0]])
        Cu = np.hstack([c.C, np.zeros((1, nm + nd))]) + De * Ce
        Eu = De * Ee
        A = np.zeros((nc + nm + nd,) * 2)
        A[:nc, :nc] = c.A
        A[nc:nc + nm, nc:nc + nm] = model.A
        A[nc + nm:, nc + nm:] = delayed.A
        Bx = np.vstack([Be, np.zeros((nm + nd, 1))])
        Bu = np.vstack([np.zeros((nc, 1)), model.B, delayed.B])
        A = A + Bx @ Ce + Bu @ Cu
        B = Bx @ Ee + Bu @ Eu
        Cp = np.hstack([np.zeros((1, nc)), model.C, -delayed.C])
        return Realization(A, B, np.vstack([Cu, Cp]),
                           np.vstack([Eu, [[0.0, 1.0]]]))

    def output(self, r: float, y: float) -> Tuple[float, float]:
        """``(u, y_pred)`` from the current inputs (memoized until the next step)."""
        if self.pade is not None:
            u, y_pred = self.pade.output((r, y))
            if self.limited:
                u = min(max(u, self.u_min), self.u_max)
            return u, y_pred
        memo = self._memo
        if memo is not None and memo[0] == r and memo[1] == y:
            return memo[2], memo[3]
        y_pred = y + (self._yhat(self.model.x) - self._yhat(self.delayed.x))
        u = self.controller.output_e(r - y_pred)
        self._memo = (r, y, u, y_pred)
        return u, y_pred

    def step(self, r: float, y: float, h: float, t: Optional[float] = None,
             r_rate: float = 0.0, y_rate: float = 0.0) -> None:
        """Advance by ``h`` from the communication time ``t``.

        With ``r_rate`` = ``y_rate`` = 0 the inputs are held, and so is ``u`` for the model (as
        the plant of a zero-order-hold master receives it).  With a rate the inputs ramp (first
        -order hold): the primary controller and the undelayed model are then integrated as one
        exact linear system driven by ``r - y + yhat(t - model_delay)``, the delayed model
        output entering as the ramp between its values at the step's ends, and ``u`` is
        buffered as the ramp between its values at the step's ends, which the delayed model
        replays (second order in ``h``).  A ``model_delay`` shorter than the step replays the
        current step's part of ``u`` held.

        With limits (``u_min``, ``u_max``) the inputs are held over the step (rates ignored:
        the limit is not linear), the models are driven by the limited ``u`` and the primary
        controller's integrator has the PID's conditional-integration anti-windup.
        """
        t = self.t if t is None else float(t)
        if self.limited:
            r_rate = y_rate = 0.0
        if self.pade is not None:
            if r_rate == 0.0 and y_rate == 0.0:
                # as with the exact delay: e = r - y_pred and u held over the step, the model
                # and its Pade-delayed copy driven by u as the plant receives it
                u, y_pred = self.output(r, y)
                x = self.pade.x
                nc, nm = len(self.controller.lti.x), len(self.model.x)
                self.controller.lti.x = x[:nc]
                self.controller.step_e(r - y_pred, h)
                self.model.x = x[nc:nc + nm]
                self.model.advance((u,), h)
                self._pade_model.x = x[nc + nm:]
                self._pade_model.advance((u,), h)
                self.pade.x = self.controller.lti.x + self.model.x + self._pade_model.x
            else:  # first-order hold: the three as one exact linear system, as in the
                # exact-delay case (there the controller and the undelayed model)
                self.pade.advance_foh((r, y), (r_rate, y_rate), h)
            self.t = t + h
            return
        u, y_pred = self.output(r, y)
        self._memo = None
        if r_rate == 0.0 and y_rate == 0.0:
            self.controller.step_e(r - y_pred, h)
            self.model.advance((u,), h)
            if self.model_delay == 0.0:
                self.delayed.x = list(self.model.x)
            else:
                self.buffer.append((t, u, 0.0))
                self._advance_delayed(t - self.model_delay, t + h - self.model_delay, h)
            self.t = t + h
            return
        r1, y1 = r + r_rate * h, y + y_rate * h
        if self.model_delay == 0.0:
            self.controller.step_e(r - y, h, r_rate - y_rate)
            u1 = self.controller.output_e(r1 - y1)
            self.model.advance_foh((u,), ((u1 - u) / h,), h)
            self.delayed.x = list(self.model.x)
            self.t = t + h
            return
        short = self.model_delay < h
        if short:  # the delayed model needs this step's u before it is known: held
            self.buffer.append((t, u, 0.0))
        yd0 = self._yhat(self.delayed.x)
        self._advance_delayed(t - self.model_delay, t + h - self.model_delay, h)
        yd1 = self._yhat(self.delayed.x)
        joint = self._joint
        nc = len(self.controller.lti.x)
        x0 = self.controller.lti.x + self.model.x
        joint.x = x0
        s0 = r - y + yd0
        s_rate = r_rate - y_rate + (yd1 - yd0) / h
        joint.advance_foh((s0,), (s_rate,), h)
        self.controller.lti.x = joint.x[:nc]
        self.model.x = joint.x[nc:]
        if not short:
            # the delayed model replays this piece of the undelayed one exactly: from its
            # state at t with the same ramp of s (not u, whose kicks a line would smear)
            self.buffer.append((t, u, 0.0, x0, s0, s_rate))
        self.t = t + h

    @staticmethod
    def _joint_lti(controller: "PIDCore", model: Realization) -> LTI:
        """Primary controller and undelayed model as one system with the single input
        ``s = r - y + yhat_delayed`` (``e = s - C_m x_m``, ``u`` drives the model)."""
        c = controller.lti.sys
        Be = c.B[:, :1] + c.B[:, 1:]
        De = float(c.D[0, 0] + c.D[0, 1])
        Am, Bm, Cm = model.A, model.B, model.C
        A = np.block([[c.A, -Be @ Cm], [Bm @ c.C, Am - De * (Bm @ Cm)]])
        B = np.vstack([Be, De * Bm])
        C = np.hstack([c.C, -De * Cm])
        return LTI(Realization(A, B, C, [[De]]))

    def _advance_delayed(self, a: float, end: float, h: float) -> None:
        """Integrate the delayed model from ``a`` to ``end`` (delayed time) over the pieces.

        Piece lengths are snapped to the grid ``h / 2**32``: breakpoints closer than that
        merge, a whole step is exactly ``h``, and the lengths of a fixed-step run repeat
        exactly, so their discretizations are found in the cache (the time error is below
        1.2e-10 h per piece).  Entry ``(t_j, u_j, du_j)`` is ``u_j + du_j (t - t_j)`` from
        ``t_j`` on (``du_j`` = 0: held); an entry ``(t_j, u_j, 0, x_j, s_j, ds_j)`` is a
        first-order-hold step of the controller and the undelayed model together, from their
        state ``x_j`` with the input ``s_j + ds_j (t - t_j)``: the delayed model's state at a time
        in that piece is the model part of that trajectory, computed from ``x_j`` (exact).
        """
        buf = self.buffer
        scale = _GRID / h
        g = h / _GRID
        half = 0.5 * g
        j = -1          # index of the entry active at a (-1: before the first one, u = 0)
        nb = len(buf)
        while j + 1 < nb and buf[j + 1][0] <= a + half:
            j += 1
        advance = self.delayed.advance
        advance_foh = self.delayed.advance_foh
        while True:
            entry = buf[j] if j >= 0 else None
            if entry is not None:
                tj, u, du = entry[0], entry[1], entry[2]
            else:
                tj, u, du = a, 0.0, 0.0
            nxt = buf[j + 1][0] if j + 1 < nb else math.inf
            last = nxt >= end - half
            n = round(((end if last else nxt) - a) * scale)
            if n > 0:
                if entry is not None and len(entry) > 3:
                    m = round(((end if last else nxt) - tj) * scale)
                    joint = self._joint
                    joint.x = list(entry[3])
                    joint.advance_foh((entry[4],), (entry[5],), m * g)
                    self.delayed.x = joint.x[len(self.controller.lti.x):]
                elif du == 0.0:
                    advance((u,), n * g)
                else:
                    advance_foh((u + du * (a - tj),), (du,), n * g)
            if last:
                break
            a = nxt
            j += 1
        for _ in range(j):  # entries before the one active at ``end`` are no longer needed
            buf.popleft()

    def get_state(self) -> Dict:
        if self.pade is not None:
            return {"pade": self.pade.get_state(), "t": self.t}
        # the buffer as flat float lists: the FMU copies each in one slice (a master that rolls
        # back saves the state at every substep; nested entries cost several times more)
        buf = self.buffer
        ext = [b for b in buf if len(b) > 3]
        return {"controller": self.controller.get_state(), "model": self.model.get_state(),
                "delayed": self.delayed.get_state(), "buffer_t": [b[0] for b in buf],
                "buffer_u": [b[1] for b in buf], "buffer_du": [b[2] for b in buf],
                "buffer_ext": [1.0 if len(b) > 3 else 0.0 for b in buf],
                "buffer_x0": [v for b in ext for v in b[3]],
                "buffer_s": [v for b in ext for v in (b[4], b[5])], "t": self.t}

    def set_state(self, state) -> None:
        if self.pade is not None or "pade" in state:
            if self.pade is None or "pade" not in state:
                raise ValueError("the state is of a Smith predictor with another delay model "
                                 f"(delay_model = {self.delay_model})")
            self.pade.set_state(state["pade"])
            self.t = float(state["t"])
            return
        self.controller.set_state(state["controller"])
        self.model.set_state(state["model"])
        self.delayed.set_state(state["delayed"])
        if "buffer" in state:  # the older list of entries
            self.buffer = deque(
                (float(b[0]), float(b[1]), float(b[2]) if len(b) > 2 else 0.0) if len(b) <= 3
                else (float(b[0]), float(b[1]), float(b[2]), [float(v) for v in b[3]],
                      float(b[4]), float(b[5])) for b in state["buffer"])
        else:
            n = len(self.controller.lti.x) + len(self.model.x)
            xs, ss = state["buffer_x0"], state["buffer_s"]
            buf: deque = deque()
            j = 0
            for t, u, du, e in zip(state["buffer_t"], state["buffer_u"], state["buffer_du"],
                                   state["buffer_ext"]):
                if e:
                    buf.append((float(t), float(u), float(du),
                                [float(v) for v in xs[j * n:(j + 1) * n]],
                                float(ss[2 * j]), float(ss[2 * j + 1])))
                    j += 1
                else:
                    buf.append((float(t), float(u), float(du)))
            self.buffer = buf
        self.t = float(state["t"])
        self._memo = None
