"""Section 5.6, Fig. 16: a 2 s delay, a 0.5 s model-delay mismatch, a step disturbance."""
from __future__ import annotations

from typing import Any, Dict, List

from orchestration.engine.system import System
from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt, ranked
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import (
    _LINEAR,
    HYSTERESIS_CHOICE,
    IMC_CHOICE,
    MIMC_DELAY_CHOICE,
    TF_DELAY_DESIGN,
    UNIT,
    UNIT_CHOICE,
    _loop,
    _margin,
    _settle,
    _st,
    _tf_alternatives,
    _tf_spread,
)


def scenario() -> Scenario:
    r = dg.constant(0.0)
    d = dg.step(UNIT, 0.0)
    return Scenario(
        id="fig16", title="2 s delay, 0.5 s model-delay mismatch, step disturbance",
        paper="section 5.6, Fig. 16", stop_time=50.0, step=1e-3,
        reproduce_step=0.0125,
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
    scn = SCENARIO
    w = scn.window("step disturbance")

    def mimc(design_delay: float) -> System:
        return dg.closed_loop("MIMC", controller={"design_delay": design_delay,
                                                  "Tf": TF_DELAY_DESIGN},
                              delay=2.0, disturbance=dg.step(UNIT), plant=_LINEAR)

    alt = {"fig16 MIMC design_delay = 2.5 s (+0.5 s)": _settle(mimc(2.5), 50.0, w),
           "fig16 MIMC design_delay = 2 s (matched)": _settle(mimc(2.0), 50.0, w)}
    alt.update(_tf_alternatives(SCENARIO, "step disturbance"))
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


SCENARIO = scenario()
