"""Section 5.4, Fig. 14: a 5 s plant delay and a pulse disturbance."""
from __future__ import annotations

from typing import Any, Dict, List

from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import fmt
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import (
    _LINEAR,
    HYSTERESIS_CHOICE,
    IMC_CHOICE,
    PID_TUNING,
    SP_CHOICE,
    TF_DELAY_DESIGN,
    UNIT,
    UNIT_CHOICE,
    _loop,
    _margin,
    _pulse_windows,
    _st,
)
from orchestration.paper import metrics as M
from orchestration.paper import references as R


def scenario() -> Scenario:
    d = dg.pulse(UNIT, 20.0, 20.0)
    r = dg.constant(0.0)
    return Scenario(
        id="fig14", title="Large measurement delay (5 s) with a pulse disturbance",
        paper="section 5.4, Fig. 14a/b", stop_time=100.0, step=1e-3,
        reproduce_step={"*": 0.0125, "SP-MIMC": 0.01},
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
        "by an IMC with n = 1 (the same loop: the reading run IMC-n1, "
        f"{'unstable' if m.get('IMC-n1', {}).get('stable') is False else 'NOT unstable'} "
        "in the co-simulation), not by our n = 2 IMC at exactly 5 s."]


SCENARIO = scenario()
