"""Section 5.5, Fig. 15: a unit step with a 2 s delay, with and without Smith predictor."""
from __future__ import annotations

from typing import Any, Dict, List

from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import (
    _LINEAR,
    HYSTERESIS_CHOICE,
    MIMC_DELAY_CHOICE,
    SP_CHOICE,
    TF_DELAY_DESIGN,
    UNIT,
    UNIT_CHOICE,
    _loop,
    _margin,
    _settle,
    _st,
    _tf_alternatives,
    _tf_line,
)


def scenario() -> Scenario:
    r = dg.step(UNIT, 0.0)
    return Scenario(
        id="fig15", title="Unit step with a 2 s delay, with and without Smith predictor",
        paper="section 5.5, Fig. 15", stop_time=40.0, step=1e-3,
        reproduce_step=0.0125,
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
                40.0, SCENARIO.window("step")), **_tf_alternatives(SCENARIO, "step")}}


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


SCENARIO = scenario()
