"""What the scenarios of the paper share: the plant model, the choices the paper leaves
open, and the helpers that build loops and their references."""
from __future__ import annotations

import math
from typing import Any, Callable, Dict, List, Mapping

from pza_fmu_src.core import paper

from orchestration.engine.system import System
from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt
from orchestration.paper.scenario import UNIT, Choice, Scenario
from orchestration.paper.references import mimc_gains_paper
from orchestration.paper import metrics as M
from orchestration.paper import references as R

__all__ = ["UNIT", "K_PLANT", "TAU_PROD", "TAU_SUM", "ALPHA", "pid_rivera_fopdt", "PID_DESIGN",
           "PID_TUNING", "PID_CHOICE", "pi_ziegler_nichols", "pid_filter_on_whole",
           "PID_ZN_THETA", "PID_ZN_TUNING", "PID_RIVERA_WHOLE", "PLANT_VARIATION", "HYSTERESIS_CHOICE", "UNIT_CHOICE",
           "IMC_CHOICE", "TF_DELAY_DESIGN", "TF_ALTERNATIVES", "MIMC_DELAY_CHOICE", "SP_CHOICE",
           "SINE_COUPLING"]

#: the plant model of eq. 9/10 (the controllers' defaults)

#: the plant model of eq. 9/10 (the controllers' defaults)
K_PLANT, TAU_PROD, TAU_SUM = paper.K_MODEL, paper.TAU_PROD, paper.TAU_SUM
ALPHA = paper.ALPHA


# ====================================================================== the conventional PID
def pid_rivera_fopdt(k: float, tau: float, theta: float, lam: float) -> Dict[str, float]:
    """IMC-PID of Rivera, Morari & Skogestad (1986), Table 1, first-order-plus-dead-time
    process ``k e^{-theta s}/(tau s + 1)`` with a first-order Pade approximation of the delay:

    ``Kc = (2 tau + theta)/(2 k (lam + theta))``, ``tau_I = tau + theta/2``,
    ``tau_D = tau theta/(2 tau + theta)``, filter ``tau_F = lam theta/(2 (lam + theta))``.

    Returned in the parallel form of the PIDController FMU: ``Kp = Kc``, ``Ki = Kc/tau_I``,
    ``Kd = Kc tau_D``, and ``Tf = tau_F`` (the FMU filters the derivative term only).
    """
    kc = (2 * tau + theta) / (2 * k * (lam + theta))
    ti = tau + theta / 2
    td = tau * theta / (2 * tau + theta)
    tf = lam * theta / (2 * (lam + theta))
    return {"Kp": kc, "Ki": kc / ti, "Kd": kc * td, "Tf": tf}


#: the FOPDT description of the plant the PID rule is applied to
PID_DESIGN = {"k": K_PLANT, "tau": TAU_SUM, "theta": 1.5, "lam": ALPHA}
PID_TUNING = pid_rivera_fopdt(**PID_DESIGN)

PID_CHOICE = Choice(
    "conventional PID tuning",
    "IMC-PID rule of Rivera, Morari & Skogestad (1986) for a first-order-plus-dead-time model, "
    f"k = {K_PLANT:g} m/V, tau = tau_sum = {TAU_SUM:g} s (the plant's first moment), "
    f"theta = {PID_DESIGN['theta']:g} s, lambda = alpha = {ALPHA:g} s: "
    f"Kp = {PID_TUNING['Kp']:.6g} V/m, Ki = {PID_TUNING['Ki']:.6g} V/(m s), "
    f"Kd = {PID_TUNING['Kd']:.6g} V s/m, Tf = tau_F = {PID_TUNING['Tf']:.6g} s; "
    "the same gains in fig11 and fig17",
    "The paper does not give its PID.  A conventional PID is tuned once for the actuator and "
    "the worst delay it must tolerate; the only PID scenario with a delay is fig17 (1.5 s), so "
    "the rule is applied with theta = 1.5 s, and with the closed-loop time constant lambda = "
    "alpha = 2 s that every IMC design of the paper uses.  Tuned on the delay-free plant the "
    "same rule gives eq. 8's Kp and Ki but Kd = 0 (eq. 8: Kd = 2.72 V s/m; the FOPDT model "
    "has no tau_prod), and a PID that responds as the M-IMC on the loop's time scale, which "
    "would make the PID run a copy of the MIMC run.  The derivative time "
    "(1.6 ms) is far below the loop's time scale, so the PID acts as a PI there.  Its "
    "high-frequency gain k*Kp = 0.21 < 1 keeps the co-simulation stable at any step.  The "
    "fig11 consequence was computed analytically when this rule was chosen; it is not a fit.")

def _phase_crossover(k: float, tau_prod: float, tau_sum: float, theta: float) -> float:
    """The -180 degree crossover [rad/s] of ``k e^{-theta s}/(tau_prod s^2 + tau_sum s + 1)``:
    the root of ``atan2(tau_sum w, 1 - tau_prod w^2) + theta w = pi`` below ``pi/theta``
    (the plant's phase lag is monotone, so the root is unique; bisection to 1e-12 rad/s)."""
    def excess(w: float) -> float:
        return math.atan2(tau_sum * w, 1.0 - tau_prod * w * w) + theta * w - math.pi

    lo, hi = 0.0, math.pi / theta
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) < 0.0 else (lo, mid)
    return 0.5 * (lo + hi)


def pi_ziegler_nichols(k: float, tau_prod: float, tau_sum: float, theta: float) -> Dict[str, float]:
    """A Ziegler-Nichols PI (ultimate-cycle rule) for the plant with a delay ``theta``:
    ``Ku = 1/k`` (the plant is static below its 800 rad/s resonance, so its gain at the
    crossover is k to 1e-5), ``Pu = 2 pi / w_180`` from the -180 degree crossover of
    ``G e^{-theta s}``, ``Kc = 0.45 Ku``, ``Ti = Pu/1.2``; in the PIDController's parallel
    form ``Kp = Kc``, ``Ki = Kc/Ti``, ``Kd = 0``."""
    w180 = _phase_crossover(k, tau_prod, tau_sum, theta)
    ku, pu = 1.0 / k, 2.0 * math.pi / w180
    kc, ti = 0.45 * ku, pu / 1.2
    return {"Kp": kc, "Ki": kc / ti, "Kd": 0.0}


def pid_filter_on_whole(Kp: float, Ki: float, Kd: float, Tf: float) -> Dict[str, float]:
    """The PID with its filter on the whole controller, ``(Kp + Ki/s + Kd s)/(Tf s + 1)``, in
    the PIDController's form ``Kp' + Ki'/s + Kd' s/(Tf s + 1)`` (the FMU filters D only): the
    same transfer function exactly, by partial fractions, with ``Kp' = Kp - Ki Tf``,
    ``Ki' = Ki`` and ``Kd' = Kd - Kp Tf + Ki Tf^2`` (negative for a filter slower than the
    derivative time)."""
    return {"Kp": Kp - Ki * Tf, "Ki": Ki, "Kd": Kd - Kp * Tf + Ki * Tf ** 2, "Tf": Tf}


#: the delay the Ziegler-Nichols PI is tuned on (fig17's loop); the same gains in fig11
PID_ZN_THETA = 1.5
PID_ZN_TUNING = pi_ziegler_nichols(K_PLANT, TAU_PROD, TAU_SUM, PID_ZN_THETA)
#: the Rivera rule of :data:`PID_TUNING` with tau_F filtering the whole PID
PID_RIVERA_WHOLE = pid_filter_on_whole(PID_TUNING["Kp"], PID_TUNING["Ki"], PID_TUNING["Kd"],
                                       PID_TUNING["Tf"])

#: fig13: the plant parameters that differ from the nominal model (factors)
PLANT_VARIATION = {"M": 1.10, "D": 0.90, "K": 0.90, "T": 1.10}

_NOMINAL_PLANT = {name: paper.PLANT[name] for name in PLANT_VARIATION}

HYSTERESIS_CHOICE = Choice(
    "hysteresis in the plant",
    "on (PiezoActuator.hysteresis = true, Dahl parameters of eq. 26-28) in every scenario run",
    "The paper simulates its nonlinear model (Fig. 8).  With its parameters the Dahl force is "
    "8.2e-4 of the spring force at fig7's 21 um and ~4e-5 at the 1 um of the closed loops "
    "(p1 = u_p x^2/2 for small x, F_h = b1 p1), so the hysteresis has no visible effect: "
    "the responses are those of the linear model to within that; the monolithic references "
    "are linear (hysteresis off) and the report gives the difference.")

UNIT_CHOICE = Choice(
    "units",
    "1 paper unit = 1 um = 1e-6 m (unit set-point step and unit disturbance); plots in um",
    "The paper plots normalized units; 1 um is a physically meaningful amplitude within the "
    "actuator's 30 um travel, and the metrics (settling, overshoot in percent) are "
    "independent of the unit for a linear loop.")

IMC_CHOICE = Choice(
    "IMC filter order",
    "n = 2 (G_f = 1/(alpha s + 1)^2, alpha = 2 s): the lowest order that makes "
    "Q = G^-1 G_f proper for the second-order plant; internal model equal to the nominal "
    "eq. 9 model, without delay",
    "Eq. 1 leaves n open; with n = 1 the classical IMC of Fig. 1 is improper and, with a "
    "matched model, its loop is identical to the M-IMC one (eq. 6).  In the delayed scenarios "
    "its internal model is delay free (IMCController.model_delay = 0), as Fig. 1 draws it "
    "and as the paper's 'conventional IMC' is not said to know the delay.")

#: derivative filter of the eq. 19 M-IMC (design_delay > 0)
TF_DELAY_DESIGN = 0.01

def _mimc_kick_gain(design_delay: float, tf: float) -> float:
    """``k (Kp + Kd/Tf + Kdd/Tf^2)``: the loop gain of an eq. 19 M-IMC at high frequency, the
    factor by which the plant holds a set-point edge's kick over a communication step."""

    g = mimc_gains_paper(K_PLANT, TAU_PROD, TAU_SUM, ALPHA, design_delay)
    return K_PLANT * (g["Kp"] + g["Kd"] / tf + g["Kdd"] / tf ** 2)


#: the derivative filters whose settling times the fig15/16/17 explanations compare
TF_ALTERNATIVES = (1e-4, 1e-3, 1e-2)

MIMC_DELAY_CHOICE = Choice(
    "M-IMC with plant delay",
    "MIMCController.design_delay = the plant delay (eq. 19, first-order Pade design); in fig16 "
    "the design delay is 0.5 s short of the plant's.  Derivative filter Tf = 10 ms for these "
    "runs (FMU default 0.1 ms)",
    "Section 3 designs the M-IMC of a delayed plant with eq. 19; the run named MIMC uses it.  "
    "Eq. 19 is improper (a cubic over a linear polynomial), so the filter is a choice the "
    "paper does not make.  With Tf = 0.1 ms the second-derivative term Kdd s^2/(Tf s+1)^2 "
    "has a high-frequency gain k(Kp + Kd/Tf + Kdd/Tf^2) = "
    f"{_mimc_kick_gain(2.0, 1e-4):.0f} (fig15): held by the plant for a whole 1 ms "
    "communication step, its kick at a set-point or disturbance edge is far too large and the "
    "co-simulated output spikes.  With Tf = 10 ms (ten communication steps) the gain is "
    f"{_mimc_kick_gain(2.0, TF_DELAY_DESIGN):.2f}.  How much the references' settling times "
    "depend on Tf (0.1, 1 and 10 ms) is in the explanations of fig15, fig16 and fig17: where the "
    "response overshoots by a little more than the 2 % band, which ripple leaves the band last "
    "is decided by small details.")

SP_CHOICE = Choice(
    "Smith predictor delay model",
    "exact delay (a buffer inside SmithPredictorMIMC, model_delay = plant delay), M-IMC "
    "primary controller of eq. 6/8 with Tf = 1e-4 s",
    "Fig. 6c has the delay block itself, not its Pade approximation; with a matched model the "
    "closed loop is eq. 21, the delay-free loop shifted by the delay.  The abstract and "
    "eq. 12 approximate the dead time by a first-order Pade expansion: that reading is the "
    "run SP-MIMC-pade (delay_model = 1) beside this one.")


# ====================================================================== helpers
def _loop(kind: str, *, controller=None, plant=None, delay=None, reference=None,
          disturbance=None, note: str = "") -> Callable[[], System]:
    def build() -> System:
        p = {"hysteresis": True}
        p.update(plant or {})
        return dg.closed_loop(kind, controller=dict(controller or {}), plant=p, delay=delay,
                              reference=reference, disturbance=disturbance, description=note)
    return build


_LINEAR = {"hysteresis": False}  # the references' plant (they are linear)


def _settle(system: System, stop: float, window: EventWindow) -> Dict[str, Any]:
    """The metrics of the reference of ``system`` (1 ms grid) in ``window``."""

    ref = R.reference(system, stop, 1e-3)
    return M.window_metrics(ref.time, ref["output.y"], window)


def _margin(kind: str, delay: float, controller=None) -> Dict[str, float]:
    """The delay margin of the linear ``kind`` loop with a measurement delay ``delay``."""

    return R.delay_margin(dg.closed_loop(kind, controller=controller or {}, delay=delay,
                                         plant=_LINEAR))


def _st(m: Mapping[str, Mapping[str, Any]], run: str) -> str:
    return fmt(m[run].get("settling_time"), "{:.2f}")


def _tf_alternatives(scn: Scenario, window: str) -> Dict[str, Dict[str, Any]]:
    """The reference settling of the scenario's MIMC run with each of :data:`TF_ALTERNATIVES`."""
    sid = scn.id
    return {f"{sid} MIMC Tf = {tf:g} s": _settle(
        scn.system("MIMC", {"controller.Tf": tf, "plant.hysteresis": False}), scn.stop_time,
        scn.window(window)) for tf in TF_ALTERNATIVES}


def _tf_spread(sid: str, facts: Mapping[str, Any]) -> List[Any]:
    alt = facts.get("alternatives", {})
    return [alt.get(f"{sid} MIMC Tf = {tf:g} s", {}).get("settling_time")
            for tf in TF_ALTERNATIVES]


def _tf_line(sid: str, facts: Mapping[str, Any]) -> str:
    return ("- The derivative filter of the eq. 19 M-IMC (a choice): with Tf = 0.1 / 1 / 10 ms "
            "the reference settles at " + " / ".join(fmt(x, "{:.3f}") for x in
                                                     _tf_spread(sid, facts)) + " s.")


def _pulse_windows(t_on: float, width: float, stop: float, target: float = 0.0,
                   amp: float = UNIT) -> List[EventWindow]:
    return [EventWindow("disturbance onset", t_on, t_on + width, "disturbance", amp, target),
            EventWindow("disturbance end", t_on + width, stop, "disturbance", -amp, target)]


#: the coupling of the open-loop sines (sine, hysteresis, compensation)
SINE_COUPLING = Choice(
    "coupling", "first-order hold (linear+rates): the plant integrates u linearly "
    "interpolated between the communication points, exactly",
    "A hold lags the sine by half a step: at 10 Hz and 1 ms that is 0.031 rad, which opened "
    "the x(u) loop by 0.03 of the travel on its own; the first-order hold follows the sine to "
    "O((2 pi f h)^2) (docs/performance.md, section 5b).")


