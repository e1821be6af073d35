"""The experiments of the paper's section 5 as data: scenarios, runs, windows, paper numbers.

A :class:`Scenario` holds the runs of one figure (each run is a
:class:`~orchestration.system.System` made by :mod:`orchestration.diagrams`), its stop time and
default communication step, the event windows the metrics are measured in, the numbers the
paper quotes, and every choice the paper leaves open (:class:`Choice`), so that the report can
name them.  Nothing here is tuned to the paper's numbers: each choice is argued from the paper's
text or from a named design rule, and its consequence is reported whatever it is.

Beside its definition each scenario carries what the report says of it: ``explain`` (the
differences with the paper, from the run's metrics), ``analysis`` (the facts from the references
that the explanation quotes), ``summary`` (its cells of the summary table, when settling time and
overshoot are not the point) and ``extra_metrics``; :mod:`orchestration.report` only lays them
out.  A new scenario is one function returning a :class:`Scenario` and one entry in
:data:`SCENARIOS`.

Units: the paper plots normalized units (a unit set-point step, a unit disturbance).  Here one
paper unit is :data:`UNIT` = 1 um = 1e-6 m, within the actuator's 30 um travel (Table 1), and the
plots are in um.  The loops are linear but for the Dahl hysteresis, whose force is 8.2e-4 of
the spring force at fig7's 21 um and about 4e-5 at 1 um (the ratio grows as x, eq. 25): the
choice of unit does not change the normalized responses.
"""
from __future__ import annotations

from typing import Any, Callable, Dict, List, Mapping, Tuple

import numpy as np

from orchestration import diagrams as dg
from orchestration.metrics import EventWindow, fmt, ranked
from orchestration.scenario import UNIT, Choice, Run, Scenario
from orchestration.system import System
from pza_fmu_src.core import paper

__all__ = ["UNIT", "Choice", "Run", "Scenario", "SCENARIOS", "get", "PID_TUNING",
           "pid_rivera_fopdt", "PLANT_VARIATION"]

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
    from orchestration.references import mimc_gains_paper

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
    from orchestration import metrics as M
    from orchestration import references as R

    ref = R.reference(system, stop, 1e-3)
    return M.window_metrics(ref.time, ref["output.y"], window)


def _margin(kind: str, delay: float, controller=None) -> Dict[str, float]:
    """The delay margin of the linear ``kind`` loop with a measurement delay ``delay``."""
    from orchestration import references as R

    return R.delay_margin(dg.closed_loop(kind, controller=controller or {}, delay=delay,
                                         plant=_LINEAR))


def _st(m: Mapping[str, Mapping[str, Any]], run: str) -> str:
    return fmt(m[run].get("settling_time"), "{:.2f}")


def _tf_alternatives(sid: str, window: str) -> Dict[str, Dict[str, Any]]:
    """The reference settling of the scenario's MIMC run with each of :data:`TF_ALTERNATIVES`."""
    scn = get(sid)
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


# ====================================================================== the scenarios
def _fig7() -> Scenario:
    u = dg.step(paper.STEP_VOLTAGE, 0.0)
    return Scenario(
        id="fig7", title="Open-loop response of the actuator to a 75 V step",
        paper="section 4, Fig. 7, eq. 26-28", stop_time=0.05, step=1e-5,
        runs=[Run("open-loop", lambda: dg.open_loop(u, plant={"hysteresis": True}),
                  "PiezoActuator with the paper's parameters, 75 V step at t = 0")],
        windows=[EventWindow("step", 0.0, 0.05, "step", None, 0.0)],
        primary="step",
        paper_numbers={"open-loop": {"final_value_um": 21.1, "first_peak_um": 28.6,
                                     "second_peak_um": 26.4, "peak_period_s": 0.006}},
        paper_claim="Final value 21.1 um (G_dc = 21.1/75); the identification of eq. 27 reads "
                    "the peaks 28.6 and 26.4 um, 6 ms apart, from the measured Fig. 7.",
        choices=[HYSTERESIS_CHOICE,
                 Choice("step time", "75 V applied at t = 0, 50 ms recorded at 10 us",
                        "Fig. 7 shows the step from rest; the damped period is ~10 ms.")],
        guard_bound=1e-3, events=[0.0], extra_metrics=_fig7_peaks, summary=_fig7_summary,
        explain=_fig7_explain, time_unit=(1e-3, "ms"), ylabel="displacement x [um]")


def _peaks(t: np.ndarray, y: np.ndarray) -> List[Tuple[float, float]]:
    i = np.where((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:]))[0] + 1
    return [(float(t[k]), float(y[k])) for k in i]


def _fig7_peaks(t: np.ndarray, y: np.ndarray) -> Dict[str, Any]:
    """The first three peaks of the step response and the time between the first two."""
    pk = _peaks(t, y)
    out: Dict[str, Any] = {"peaks": pk[:3]}
    if len(pk) >= 2:
        out["peak_period"] = pk[1][0] - pk[0][0]
    return out


def _fig7_summary(p, m, ref) -> Tuple[str, str, str]:
    return (f"final {p.get('final_value_um')} um, peak {p.get('first_peak_um')} um",
            f"final {m['final_value'] / UNIT:.2f} um, peak "
            + (f"{m['peaks'][0][1] / UNIT:.2f} um" if m.get("peaks") else "-"),
            f"final {fmt((ref.get('final_value') or 0) / UNIT, '{:.2f}')} um")


def _fig7_explain(m, facts) -> List[str]:
    mm = m["open-loop"]
    pk = mm.get("peaks") or []
    L = [f"- Final value {mm['final_value'] / UNIT:.2f} um = T u/K = "
         f"{paper.T!r}*75/{paper.K!r} = {paper.T * 75 / paper.K / UNIT:.2f} um: eq. 31 "
         "reproduces the paper's 21.1 um."]
    if pk:
        L.append(f"- First peak {pk[0][1] / UNIT:.2f} um at {pk[0][0] * 1e3:.2f} ms"
                 + (f", period {mm.get('peak_period', float('nan')) * 1e3:.2f} ms" if
                    mm.get("peak_period") else "")
                 + ".  The paper's measured Fig. 7 has peaks 28.6 and 26.4 um 6 ms apart: the "
                 "linear model of eq. 31 (zeta = 0.644, omega_n = 807.6 rad/s, 7 % overshoot, "
                 "10.2 ms damped period) was identified from sine tests (section 4) and does "
                 "not reproduce the measured step's 36 % overshoot; the Dahl force with the "
                 f"parameters of eq. 28 is {_dahl_ratio(mm['final_value']):.2g} of the spring "
                 "force at the final value (F_h = b1 p1, p1 = u_p x^2/2 for small x, eq. 25), "
                 "so the hysteresis cannot add it.  This is a property of the paper's model, "
                 "not of the co-simulation.")
    L.append("- Table 1 gives a static large-signal stiffness of 27 N/um; eq. 31's K = "
             f"{paper.K:g} N/m is {paper.K * 1e-6:.3f} N/um, {27e6 / paper.K:.0f} times smaller.  "
             "Eq. 31 was identified from voltage and displacement only, where only the ratios "
             "T/K, M/K, D/K are identifiable (`orchestration/identify.py`): its M, D, K, T are "
             "one scaling of the transfer function, not the stack's physical mass and "
             f"stiffness (with K = 27 N/um the same transfer function needs T = "
             f"{paper.T / paper.K * 27e6:.1f} N/V).")
    return L


def _dahl_ratio(x: float) -> float:
    """|F_h|/(K x) of eq. 25 for a displacement x from rest (p1 = u_p x^2/2, F_h = b1 p1)."""
    return paper.B1 * paper.U_P * abs(x) / (2.0 * paper.K)


def _fig11() -> Scenario:
    d = dg.pulse(UNIT, 20.0, 20.0)
    r = dg.constant(0.0)
    return Scenario(
        id="fig11", title="Unit pulse disturbance at the plant output (r = 0)",
        paper="section 5.1, Fig. 10a/11", stop_time=60.0, step=1e-3,
        runs=[Run("PID", _loop("PID", controller=PID_TUNING, reference=r, disturbance=d)),
              Run("IMC", _loop("IMC", reference=r, disturbance=d)),
              Run("MIMC", _loop("MIMC", reference=r, disturbance=d))],
        windows=_pulse_windows(20.0, 20.0, 60.0), primary="disturbance onset",
        paper_numbers={"PID": {"settling_time": 36.0, "overshoot": 0.0},
                       "IMC": {"settling_time": 31.0, "overshoot": 0.0},
                       "MIMC": {"settling_time": 28.0, "overshoot": 0.0}},
        paper_claim="M-IMC settles at 28 s, IMC at 31 s, PID at 36 s; no overshoot.",
        choices=[UNIT_CHOICE, PID_CHOICE, IMC_CHOICE, HYSTERESIS_CHOICE,
                 Choice("disturbance", "pulse of 1 um from t = 20 s, width 20 s, at the "
                        "measured output (Sum 'output')", "Section 5.1 and Fig. 10a."),
                 Choice("settling window", "[20, 40) s, band 2 % of the 1 um amplitude",
                        "The paper quotes one settling time per controller, after the onset "
                        "at t = 20 s; M-IMC: 20 + alpha ln 50 = 27.82 s.")],
        quiet_from=40.0, events=[20.0, 40.0], analysis=_fig11_analysis,
        explain=_fig11_explain)


_FIG11_PID_THETA0 = "fig11 PID, Rivera rule with theta = 0"


def _fig11_analysis() -> Dict[str, Any]:
    rivera0 = pid_rivera_fopdt(**{**PID_DESIGN, "theta": 0.0})  # Kd = 0, Tf = 0
    return {"alternatives": {_FIG11_PID_THETA0: dict(_settle(
        dg.closed_loop("PID", controller=rivera0, disturbance=dg.pulse(UNIT, 20, 20),
                       plant=_LINEAR), 60.0, get("fig11").window("disturbance onset")),
        gains=rivera0)}}


def _fig11_explain(m, facts) -> List[str]:
    alt = facts.get("alternatives", {})
    return [
        f"- M-IMC settles at {_st(m, 'MIMC')} s: the loop is L = 1/(alpha s) (eq. 6), the "
        "output returns as e^{-(t-20)/alpha}, 20 + 2 ln 50 = 27.82 s (paper 28 s).",
        f"- IMC settles at {_st(m, 'IMC')} s: with the proper filter n = 2 the output "
        "returns as (1 + t'/alpha) e^{-t'/alpha}, 2 % at t' = 11.67 s -> 31.67 s "
        "(paper 31 s).  With n = 1 the classical IMC would equal the M-IMC (27.8 s).",
        f"- PID settles at {_st(m, 'PID')} s (paper 36 s).  The paper's PID gains are "
        "unknown; ours come from a named rule (see the choices).  The same rule on the "
        "delay-free plant (theta = 0) gives eq. 8's Kp = "
        f"{fmt(alt.get(_FIG11_PID_THETA0, {}).get('gains', {}).get('Kp'), '{:.1f}')} V/m and "
        f"Ki = {fmt(alt.get(_FIG11_PID_THETA0, {}).get('gains', {}).get('Ki'), '{:.4g}')} "
        "V/(m s) but Kd = 0 (eq. 8: Kd = tau_prod/(k alpha) = 2.72 V s/m); the missing "
        "derivative acts only near the plant's 800 rad/s, so that PID settles at "
        f"{fmt(alt.get(_FIG11_PID_THETA0, {}).get('settling_time'), '{:.2f}')} s, as the "
        "M-IMC.  "
        + ("The ranking M-IMC < IMC < PID is reproduced" if ranked(m, ["MIMC", "IMC", "PID"])
           else "The paper's ranking M-IMC < IMC < PID is NOT reproduced")
        + "; the PID number is a consequence of the rule, not a check of the paper."]


def _fig12() -> Scenario:
    d = dg.noise(0.1 * UNIT ** 2, paper.NOISE_SAMPLE_TIME, paper.NOISE_SEED, 0.0)
    r = dg.constant(0.0)
    return Scenario(
        id="fig12", title="Band-limited white noise at the plant output (r = 0)",
        paper="section 5.2, Fig. 12", stop_time=40.0, step=1e-3,
        runs=[Run("IMC", _loop("IMC", reference=r, disturbance=d)),
              Run("MIMC", _loop("MIMC", reference=r, disturbance=d))],
        windows=[EventWindow("noise", 0.0, 40.0, "noise", None, 0.0)], primary="noise",
        paper_numbers={"IMC": {"claim": "slower nullification"},
                       "MIMC": {"claim": "quicker nullification of the noise"}},
        paper_claim="M-IMC nullifies the band white noise more quickly than IMC (no number).",
        choices=[UNIT_CHOICE, IMC_CHOICE, HYSTERESIS_CHOICE,
                 Choice("noise", "Simulink's Band-Limited White Noise defaults scaled to 1 um: "
                        "noise power 0.1 um^2 s = 1e-13 m^2 s, sample time 0.1 s (paper), "
                        "seed 23341; variance = power/sample time, standard deviation 1 um",
                        "The paper names the block and its sample time only; the other "
                        "values are the block's defaults."),
                 Choice("metric", "RMS and IAE of y over [0, 40) s, and their ratio to the "
                        "noise's; no settling time for a stationary disturbance",
                        "'Quicker nullification' is a statement about the attenuation of the "
                        "disturbance; the sensitivity functions are S = alpha s/(alpha s+1) "
                        "(M-IMC) and 1 - 1/(alpha s+1)^2 (IMC, n = 2).")],
        quiet_from=0.0, growth_test=False, events=[], summary=_fig12_summary,
        explain=_fig12_explain)


def _fig12_summary(p, m, ref) -> Tuple[str, str, str]:
    return (str(p.get("claim", "-")),
            f"RMS {fmt((m.get('rms') or 0) / UNIT, '{:.3f}')} um, "
            f"IAE {fmt((m.get('iae') or 0) / UNIT, '{:.3f}')} um s",
            f"RMS {fmt((ref.get('rms') or 0) / UNIT, '{:.3f}')} um")


def _fig12_explain(m, facts) -> List[str]:
    return [
        f"- RMS of y: IMC {fmt((m['IMC'].get('rms') or 0) / UNIT, '{:.3f}')} um, M-IMC "
        f"{fmt((m['MIMC'].get('rms') or 0) / UNIT, '{:.3f}')} um for a 1 um-RMS noise.  "
        "The noise held for 0.1 s is mostly faster than either loop (alpha = 2 s), so "
        "both pass most of it; the slow part is attenuated about twice as well by the "
        "M-IMC, whose sensitivity alpha s/(alpha s + 1) is half of the IMC's "
        "(~2 alpha s) at low frequency.  The paper's 'quicker nullification' is "
        "reproduced as a lower RMS and IAE; the difference is small, and in the time plot "
        "both outputs lie on top of the noise.  The right panel of the figure shows it where "
        "it is: the attenuation |Y/D| (Welch spectra of the recorded y and d) against the "
        "sensitivities, M-IMC below IMC under 0.1 Hz."]


def _fig13() -> Scenario:
    plant = {k: _NOMINAL_PLANT[k] * f for k, f in PLANT_VARIATION.items()}
    r = dg.step(UNIT, 0.0)
    d = dg.pulse(UNIT, 20.0, 20.0)
    return Scenario(
        id="fig13", title="Unit step with a pulse disturbance, 10 % plant parameter variation",
        paper="section 5.3, Fig. 13", stop_time=60.0, step=1e-3,
        runs=[Run("IMC", _loop("IMC", plant=plant, reference=r, disturbance=d)),
              Run("MIMC", _loop("MIMC", plant=plant, reference=r, disturbance=d))],
        windows=[EventWindow("step", 0.0, 20.0, "step", None, UNIT)]
        + _pulse_windows(20.0, 20.0, 60.0, target=UNIT),
        primary="step",
        paper_numbers={"IMC": {"final_value_um": "settles off 1"},
                       "MIMC": {"final_value_um": 1.0}},
        paper_claim="M-IMC regulates to the set point 1 with less settling time; IMC steadies "
                    "at a slightly shifted value other than one.",
        choices=[UNIT_CHOICE, IMC_CHOICE, HYSTERESIS_CHOICE,
                 Choice("parameter variation",
                        "plant M +10 %, D -10 %, K -10 %, T +10 % (controllers keep the nominal "
                        "model): DC gain T/K +22 %, natural frequency -9.5 %, damping -9 %",
                        "The paper says '10 % plant parameter variation' only.  Every identified "
                        "parameter of eq. 31 is moved by 10 % in the direction that takes the "
                        "plant farthest from the model (higher gain, lower damping).  Moving "
                        "all four in the same direction would leave the transfer function "
                        "unchanged (eq. 31 scales)."),
                 Choice("events", "unit step of r at t = 0, pulse of 1 um at t = 20 s, "
                        "width 20 s", "As in section 5.1.")],
        quiet_from=40.0, events=[0.0, 20.0, 40.0], summary=_fig13_summary,
        explain=_fig13_explain)


def _fig13_summary(p, m, ref) -> Tuple[str, str, str]:
    fv = m["windows"]["step"]["final_value"] / UNIT
    return (f"final value {p.get('final_value_um')}",
            f"final {fv:.5f}, settles {fmt(m.get('settling_time'), '{:.2f}')} s, "
            f"OS {fmt(m.get('overshoot'), '{:.1f}')} %",
            f"final {fmt((ref.get('final_value') or 0) / UNIT, '{:.5f}')}, "
            f"settles {fmt(ref.get('settling_time'), '{:.2f}')} s")


def _fig13_explain(m, facts) -> List[str]:
    fi = m["IMC"]["windows"]["step"]["final_value"] / UNIT
    fm = m["MIMC"]["windows"]["step"]["final_value"] / UNIT
    return [
        f"- Final values before the pulse: IMC {fi:.5f}, M-IMC {fm:.5f} (set point 1).  "
        "Both reach 1: a classical IMC with G_f(0) = 1 and Q(0) = 1/k_model has "
        "T(0) = G(0)Q(0)/(1 + Q(0)(G(0) - G_model(0))) = 1 for *any* stable plant "
        "gain (the IMC structure has integral action), so the paper's 'IMC steadies at "
        "a slightly shifted value' cannot be reproduced by the structure of Fig. 1.  "
        "A shifted value appears only if the run ends before the IMC has settled, or "
        "with a steady-state gain error in G_f or in the inverse.",
        f"- Settling of the step: IMC {_st(m, 'IMC')} s, M-IMC {_st(m, 'MIMC')} s; the +22 % "
        "plant gain makes both faster than nominally; M-IMC is still the faster one."]


def _fig14() -> Scenario:
    d = dg.pulse(UNIT, 20.0, 20.0)
    r = dg.constant(0.0)
    return Scenario(
        id="fig14", title="Large measurement delay (5 s) with a pulse disturbance",
        paper="section 5.4, Fig. 14a/b", stop_time=100.0, step=1e-3,
        runs=[Run("SP-MIMC", _loop("SP-MIMC", controller={"model_delay": 5.0}, delay=5.0,
                                   reference=r, disturbance=d)),
              Run("IMC", _loop("IMC", delay=5.0, reference=r, disturbance=d))],
        windows=_pulse_windows(20.0, 20.0, 100.0), primary="disturbance onset",
        paper_numbers={"SP-MIMC": {"settling_time": 36.5, "overshoot": 13.0, "stable": True},
                       "IMC": {"stable": False}},
        paper_claim="SP-M-IMC is stable with 13 % overshoot and settles at 36.5 s; conventional "
                    "IMC turns unstable.",
        choices=[UNIT_CHOICE, SP_CHOICE, IMC_CHOICE, HYSTERESIS_CHOICE,
                 Choice("delay", "TransportDelay 'delay' of 5 s between plant.x and the "
                        "measurement, y_start = 0", "Fig. 5: the delay is in the measurement."),
                 Choice("run length", "100 s, so that a growing or slowly decaying "
                        "oscillation shows", "The paper's Fig. 14b shows the output growing.")],
        quiet_from=45.0, events=[20.0, 40.0], analysis=_fig14_analysis,
        explain=_fig14_explain)


def _fig14_analysis() -> Dict[str, Any]:
    from orchestration import metrics as M
    from orchestration import references as R

    margins = {"IMC (n = 2)": _margin("IMC", 5.0),
               "M-IMC, design_delay = 0": _margin("MIMC", 5.0),
               "PID (Rivera, theta = 1.5 s)": _margin("PID", 5.0, PID_TUNING),
               "M-IMC, design_delay = 5 s": _margin(
                   "MIMC", 5.0, {"design_delay": 5.0, "Tf": TF_DELAY_DESIGN}),
               "IMC (n = 2) at 5 s": _margin("IMC", 5.0)}
    s = dg.closed_loop("IMC", delay=5.0, disturbance=dg.pulse(UNIT, 20, 20), plant=_LINEAR)
    ref = R.reference(s, 400.0, 1e-2)
    return {"delay_margins": margins, "fig14 IMC 400 s": {
        "amplitude 45-400 s quarters": M.growth_ratio(ref.time, ref["output.y"], 45.0)}}


def _fig14_explain(m, facts) -> List[str]:
    dmi = facts.get("delay_margins", {}).get("IMC (n = 2) at 5 s", {})
    return [
        f"- SP-M-IMC settles at {_st(m, 'SP-MIMC')} s with "
        f"{fmt(m['SP-MIMC'].get('overshoot'), '{:.1f}')} % overshoot: with an exact "
        "delay model the loop is eq. 21, the delay-free response shifted by 5 s: "
        "25 + 2 ln 50 = 32.82 s, no overshoot.  The paper's 36.5 s and 13 % need a "
        "predictor whose model differs from the plant (for instance a Pade "
        "approximation of the delay inside the predictor); Fig. 6c shows an exact delay.",
        f"- IMC (n = 2, delay-free model): {'stable' if m['IMC']['stable'] else 'UNSTABLE'}"
        f" in the co-simulation.  Its loop at the delay cut is "
        "L = e^{-theta s}/(alpha s (alpha s + 2)); crossover "
        f"{fmt(dmi.get('crossover'), '{:.4f}')} rad/s, phase margin at 5 s "
        f"{fmt(dmi.get('phase_margin_deg'), '{:.2f}')} deg, largest stable delay "
        f"{fmt(dmi.get('critical_delay'), '{:.3f}')} s.  So at 5 s it is stable but "
        "barely (a slowly decaying oscillation, overshoot "
        f"{fmt(m['IMC'].get('overshoot'), '{:.0f}')} %), and it becomes unstable beyond "
        f"{fmt(dmi.get('critical_delay'), '{:.2f}')} s.  The paper's 'unstable' is "
        "reproduced by the M-IMC without delay compensation (critical delay pi s) or "
        "by an IMC with n = 1 (the same loop), not by our n = 2 IMC at exactly 5 s."]


def _fig15() -> Scenario:
    r = dg.step(UNIT, 0.0)
    return Scenario(
        id="fig15", title="Unit step with a 2 s delay, with and without Smith predictor",
        paper="section 5.5, Fig. 15", stop_time=40.0, step=1e-3,
        runs=[Run("SP-MIMC", _loop("SP-MIMC", controller={"model_delay": 2.0}, delay=2.0,
                                   reference=r)),
              Run("MIMC", _loop("MIMC", controller={"design_delay": 2.0, "Tf": TF_DELAY_DESIGN},
                                delay=2.0, reference=r))],
        windows=[EventWindow("step", 0.0, 40.0, "step", None, UNIT)], primary="step",
        paper_numbers={"SP-MIMC": {"settling_time": 11.0, "overshoot": "slight"},
                       "MIMC": {"settling_time": 16.0}},
        paper_claim="The Smith-predictor design settles at 11 s with a slight overshoot, the "
                    "design without it at 16 s.",
        choices=[UNIT_CHOICE, SP_CHOICE, MIMC_DELAY_CHOICE, HYSTERESIS_CHOICE,
                 Choice("run without predictor", "MIMC with design_delay = 2 s (eq. 19)",
                        "The project's scenario table names the run MIMC; the paper says 'IMC ... without Smith "
                        "predictor'.  The report also gives design_delay = 0 from the "
                        "reference.")],
        quiet_from=20.0, events=[0.0], analysis=_fig15_analysis, explain=_fig15_explain)


def _fig15_analysis() -> Dict[str, Any]:
    return {"delay_margins": {"M-IMC, design_delay = 2 s": _margin(
                "MIMC", 2.0, {"design_delay": 2.0, "Tf": TF_DELAY_DESIGN})},
            "alternatives": {"fig15 MIMC design_delay = 0": _settle(
                dg.closed_loop("MIMC", delay=2.0, reference=dg.step(UNIT), plant=_LINEAR),
                40.0, get("fig15").window("step")), **_tf_alternatives("fig15", "step")}}


def _fig15_explain(m, facts) -> List[str]:
    a = facts.get("alternatives", {}).get("fig15 MIMC design_delay = 0", {})
    pm = facts.get("delay_margins", {}).get("M-IMC, design_delay = 2 s", {})
    return [
        f"- SP-M-IMC settles at {_st(m, 'SP-MIMC')} s (2 + 2 ln 50 = 9.82 s, no overshoot; "
        "paper 11 s with a slight overshoot: the exact-delay predictor has none).",
        f"- M-IMC with the eq. 19 design settles at {_st(m, 'MIMC')} s, *faster* than the "
        "Smith predictor: eq. 19 makes the design loop (1 - theta s/2)/(alpha s + 1), "
        "whose inverse response is absent with a real delay, and the real delay loop "
        f"keeps {fmt(pm.get('phase_margin_deg'), '{:.0f}')}"
        " deg of phase margin.  Without delay compensation (design_delay = 0) "
        f"the M-IMC settles at {fmt(a.get('settling_time'), '{:.2f}')} s with "
        f"{fmt(a.get('overshoot'), '{:.0f}')} % overshoot.  The paper's 16 s lies between "
        "the two; which controller the paper ran is not stated precisely enough to say.",
        _tf_line("fig15", facts)]


def _fig16() -> Scenario:
    r = dg.constant(0.0)
    d = dg.step(UNIT, 0.0)
    return Scenario(
        id="fig16", title="2 s delay, 0.5 s model-delay mismatch, step disturbance",
        paper="section 5.6, Fig. 16", stop_time=50.0, step=1e-3,
        runs=[Run("MIMC", _loop("MIMC", controller={"design_delay": 1.5, "Tf": TF_DELAY_DESIGN},
                                delay=2.0, reference=r, disturbance=d)),
              Run("IMC", _loop("IMC", delay=2.0, reference=r, disturbance=d))],
        windows=[EventWindow("step disturbance", 0.0, 50.0, "disturbance", UNIT, 0.0)],
        primary="step disturbance",
        paper_numbers={"MIMC": {"settling_time": 8.5}, "IMC": {"settling_time": 30.0}},
        paper_claim="M-IMC compensates the step disturbance smoothly and settles at 8.5 s, "
                    "conventional IMC unevenly at 30 s.",
        choices=[UNIT_CHOICE, MIMC_DELAY_CHOICE, IMC_CHOICE, HYSTERESIS_CHOICE,
                 Choice("mismatch sign", "the M-IMC design assumes 1.5 s, the plant has 2 s "
                        "(the model underestimates the delay by 0.5 s)",
                        "Unmodelled extra delay is the usual robustness test; the report also "
                        "gives +0.5 s (design 2.5 s) from the reference."),
                 Choice("disturbance", "step of 1 um at t = 0 at the measured output, r = 0",
                        "The paper quotes settling times without an event time; with the step "
                        "at t = 0 they are both absolute and relative.")],
        quiet_from=25.0, events=[0.0], analysis=_fig16_analysis, explain=_fig16_explain)


def _fig16_analysis() -> Dict[str, Any]:
    scn = get("fig16")
    w = scn.window("step disturbance")

    def mimc(design_delay: float) -> System:
        return dg.closed_loop("MIMC", controller={"design_delay": design_delay,
                                                  "Tf": TF_DELAY_DESIGN},
                              delay=2.0, disturbance=dg.step(UNIT), plant=_LINEAR)

    alt = {"fig16 MIMC design_delay = 2.5 s (+0.5 s)": _settle(mimc(2.5), 50.0, w),
           "fig16 MIMC design_delay = 2 s (matched)": _settle(mimc(2.0), 50.0, w)}
    alt.update(_tf_alternatives("fig16", "step disturbance"))
    return {"delay_margins": {"IMC (n = 2) at 2 s": _margin("IMC", 2.0)}, "alternatives": alt}


def _fig16_explain(m, facts) -> List[str]:
    alt = facts.get("alternatives", {})
    dm = facts.get("delay_margins", {})
    a = alt.get("fig16 MIMC design_delay = 2.5 s (+0.5 s)", {})
    b = alt.get("fig16 MIMC design_delay = 2 s (matched)", {})
    spread = _tf_spread("fig16", facts)
    known = [x for x in spread if x is not None]
    inside = bool(known) and min(known) <= 8.5 <= max(known)
    return [
        f"- M-IMC (design 1.5 s, plant 2 s) settles at {_st(m, 'MIMC')} s; with the other "
        f"sign (design 2.5 s) {fmt(a.get('settling_time'), '{:.2f}')} s, matched "
        f"{fmt(b.get('settling_time'), '{:.2f}')} s.  This settling time is "
        "ill-conditioned: the response overshoots by about 3 %, just beyond the 2 % band, "
        "and with the derivative filter Tf = 0.1 / 1 / 10 ms the reference gives "
        + " / ".join(fmt(x, "{:.2f}") for x in spread) + " s.  "
        + ("The paper's 8.5 s is within that spread" if inside
           else "The paper's 8.5 s is outside that spread")
        + "; no single number should be read as a confirmation or a refutation.",
        f"- IMC settles at {_st(m, 'IMC')} s with {fmt(m['IMC'].get('overshoot'), '{:.0f}')} % "
        "overshoot (an uneven, oscillatory return: phase margin "
        f"{fmt(dm.get('IMC (n = 2) at 2 s', {}).get('phase_margin_deg'), '{:.1f}')} deg); "
        "the paper says 30 s.  "
        + ("The ranking M-IMC faster than IMC is reproduced." if ranked(m, ["MIMC", "IMC"])
           else "The paper's ranking (M-IMC faster) is NOT reproduced.")]


def _fig17() -> Scenario:
    r = dg.step(UNIT, 0.0)
    d = dg.pulse(UNIT, 60.0, 60.0)  # on until after the end of the run
    return Scenario(
        id="fig17", title="Unit step and a pulse disturbance at t = 60 s, 1.5 s delay",
        paper="section 5.7, Fig. 17", stop_time=100.0, step=1e-3,
        runs=[Run("PID", _loop("PID", controller=PID_TUNING, delay=1.5, reference=r,
                               disturbance=d)),
              Run("IMC", _loop("IMC", delay=1.5, reference=r, disturbance=d)),
              Run("MIMC", _loop("MIMC", controller={"design_delay": 1.5, "Tf": TF_DELAY_DESIGN},
                                delay=1.5, reference=r, disturbance=d)),
              Run("SP-MIMC", _loop("SP-MIMC", controller={"model_delay": 1.5}, delay=1.5,
                                   reference=r, disturbance=d))],
        windows=[EventWindow("step", 0.0, 60.0, "step", None, UNIT),
                 EventWindow("disturbance onset", 60.0, 100.0, "disturbance", UNIT, UNIT)],
        primary="disturbance onset",
        paper_numbers={"PID": {"settling_time": 84.0}, "IMC": {"settling_time": 75.0},
                       "MIMC": {"settling_time": 71.0}, "SP-MIMC": {"settling_time": 69.5}},
        paper_claim="After the impulse at t = 60 s: PID settles at 84 s, IMC at 75 s, M-IMC at "
                    "71 s and SP-M-IMC at 69.5 s.",
        choices=[UNIT_CHOICE, PID_CHOICE, IMC_CHOICE, MIMC_DELAY_CHOICE, SP_CHOICE,
                 HYSTERESIS_CHOICE,
                 Choice("pulse width", "1 um from t = 60 s to the end of the run (100 s; the "
                        "SignalSource pulse is 60 s wide so that it is still on at t = 100 s)",
                        "The paper gives no width; its PID settling time of 84 s, 24 s after "
                        "the onset, needs the pulse to last at least that long, so the pulse "
                        "is kept on for the 40 s left.")],
        quiet_from=60.0, events=[0.0, 60.0], analysis=_fig17_analysis,
        explain=_fig17_explain)


def _fig17_analysis() -> Dict[str, Any]:
    return {"delay_margins": {
        "M-IMC, design_delay = 1.5 s": _margin("MIMC", 1.5, {"design_delay": 1.5,
                                                             "Tf": TF_DELAY_DESIGN}),
        "IMC (n = 2) at 1.5 s": _margin("IMC", 1.5)},
        "alternatives": _tf_alternatives("fig17", "disturbance onset")}


def _fig17_explain(m, facts) -> List[str]:
    dm = facts.get("delay_margins", {})
    return [
        f"- After the pulse at 60 s: PID {_st(m, 'PID')}, IMC {_st(m, 'IMC')}, M-IMC "
        f"{_st(m, 'MIMC')}, SP-M-IMC {_st(m, 'SP-MIMC')} s (paper 84 / 75 / 71 / 69.5).",
        "- SP-M-IMC: 60 + 1.5 + 2 ln 50 = 69.32 s expected from eq. 21 (paper 69.5 s).  "
        f"IMC (n = 2 filter, delay-free model, phase margin "
        f"{fmt(dm.get('IMC (n = 2) at 1.5 s', {}).get('phase_margin_deg'), '{:.0f}')} deg at "
        f"1.5 s): {_st(m, 'IMC')} s with {fmt(m['IMC'].get('overshoot'), '{:.0f}')} % overshoot "
        "(paper 75 s).  M-IMC with the eq. 19 design: "
        f"{_st(m, 'MIMC')} s (paper 71 s); as in fig15 it is not slower than the Smith "
        f"predictor here.  PID: {_st(m, 'PID')} s (paper 84 s): its gains are ours (see the "
        "choices), so its number is a consequence of the rule.  "
        + ("The paper's 'PID slowest' is reproduced." if all(
            ranked(m, [r, "PID"]) for r in ("IMC", "MIMC", "SP-MIMC"))
           else "The paper's 'PID slowest' is NOT reproduced with this rule: a PID "
                "tuned for lambda = 2 s and the 1.5 s delay rejects the disturbance "
                "about as fast as the IMC designs, as it must when all are designed "
                "for the same closed-loop time constant."),
        _tf_line("fig17", facts)]


#: the coupling of the open-loop sines (sine, hysteresis, compensation)
SINE_COUPLING = Choice(
    "coupling", "first-order hold (linear+rates): the plant integrates u linearly "
    "interpolated between the communication points, exactly",
    "A hold lags the sine by half a step: at 10 Hz and 1 ms that is 0.031 rad, which opened "
    "the x(u) loop by 0.03 of the travel on its own; the first-order hold follows the sine to "
    "O((2 pi f h)^2) (docs/performance.md, section 5b).")


def _sine() -> Scenario:
    """The sinusoidal identification tests of section 4 (1 and 10 Hz, 10 and 50 V peak to
    peak), open loop: the plot is the hysteresis loop x against u."""
    import math

    stop = 2.0

    def build(f: float, vpp: float) -> Callable[[], System]:
        # u = Vpp/2 (1 - cos 2 pi f t): unipolar, from rest, as a piezo amplifier drives it
        u = dg.signal(waveform=4, amplitude=vpp / 2, offset=vpp / 2, frequency=f,
                      phase=-math.pi / 2, start_time=0.0)
        return lambda: dg.open_loop(u, plant={"hysteresis": True},
                                    description=f"open-loop plant, {f:g} Hz {vpp:g} V pp sine")

    runs = [Run(f"{f:g}Hz-{vpp:g}Vpp", build(f, vpp), f"u = {vpp / 2:g} V (1 - cos 2 pi {f:g} t)")
            for f, vpp in paper.SINE_TESTS]
    return Scenario(
        id="sine", title="Sinusoidal identification tests: x(u), a phase-lag loop of the linear "
                         "dynamics (the paper's Dahl force is too weak to show; see 'hysteresis')",
        paper="section 4, eq. 31 (the experiments behind it)", stop_time=stop, step=1e-3,
        coupling="linear+rates",
        runs=runs, windows=[EventWindow("sine", 0.0, stop, "noise", None, 0.0)],
        primary="sine", paper_numbers={},
        paper_claim="The paper identifies M, D, K, T of eq. 31 from 1 Hz and 10 Hz sines of "
                    "10 V and 50 V peak to peak; it shows no loop, so there is no number to "
                    "compare.",
        choices=[HYSTERESIS_CHOICE,
                 Choice("sine form", "u = Vpp/2 (1 - cos 2 pi f t) from t = 0, 2 s recorded "
                        "at 1 ms", "A piezo is driven unipolar from rest; the paper gives "
                        "only the frequencies and the peak-to-peak amplitudes."),
                 SINE_COUPLING],
        guard_bound=1e-3, growth_test=False, events=[], extra_metrics=_sine_travel,
        summary=_sine_summary, plot="loops")


def _sine_travel(t: np.ndarray, x: np.ndarray) -> Dict[str, Any]:
    """Peak-to-peak displacement over the last second (a whole number of periods of the 1 and
    10 Hz sines): how far the actuator travels."""
    last = t >= t[-1] - 1.0
    return {"x_peak_to_peak": float(np.ptp(x[last])) if np.any(last) else None}


def _sine_summary(p, m, ref) -> Tuple[str, str, str]:
    return ("(no loop shown)",
            f"x peak to peak {fmt((m.get('x_peak_to_peak') or 0) / UNIT, '{:.3f}')} um",
            "linear model")


SCENARIOS: Dict[str, Scenario] = {s.id: s for s in (
    _fig7(), _fig11(), _fig12(), _fig13(), _fig14(), _fig15(), _fig16(), _fig17(), _sine())}


def get(scenario_id: str) -> Scenario:
    """The scenario ``scenario_id``.

    Parameters
    ----------
    scenario_id : str
        One of :data:`SCENARIOS` (``"fig7"``, ``"fig11"``, ...).

    Returns
    -------
    Scenario

    Raises
    ------
    KeyError
        For an unknown id (the message lists the scenarios).
    """
    try:
        return SCENARIOS[scenario_id]
    except KeyError:
        raise KeyError(f"unknown scenario {scenario_id!r}; the scenarios are "
                       f"{', '.join(SCENARIOS)}") from None


# ====================================================================== beyond the paper
# hysteresis, compensation and the realistic-actuator copies (orchestration/hysteresis_scenarios.py)
from orchestration import hysteresis_scenarios as _hysteresis  # noqa: E402

_hysteresis.add_to(SCENARIOS)

# ====================================================================== reading runs
# the other defensible readings of the paper (orchestration/readings.py), after the main runs
from orchestration import readings as _readings  # noqa: E402

_readings.add_to(SCENARIOS)
