"""Section 5.7, Fig. 17: a unit step and a pulse at t = 60 s with a 1.5 s delay."""
from __future__ import annotations

from typing import Any, Dict, List

from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt, ranked
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import (
    HYSTERESIS_CHOICE,
    IMC_CHOICE,
    MIMC_DELAY_CHOICE,
    PID_CHOICE,
    PID_TUNING,
    SP_CHOICE,
    TF_DELAY_DESIGN,
    UNIT,
    UNIT_CHOICE,
    _loop,
    _margin,
    _st,
    _tf_alternatives,
    _tf_line,
)


def scenario() -> Scenario:
    r = dg.step(UNIT, 0.0)
    d = dg.pulse(UNIT, 60.0, 60.0)  # on until after the end of the run
    return Scenario(
        id="fig17", title="Unit step and a pulse disturbance at t = 60 s, 1.5 s delay",
        paper="section 5.7, Fig. 17", stop_time=100.0, step=1e-3,
        reproduce_step=0.02,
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
        "alternatives": _tf_alternatives(SCENARIO, "disturbance onset")}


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


SCENARIO = scenario()
