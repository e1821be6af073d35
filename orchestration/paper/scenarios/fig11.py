"""Section 5.1, Fig. 10a/11: a unit pulse disturbance at the plant output, r = 0."""
from __future__ import annotations

from typing import Any, Dict, List

from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import fmt, ranked
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import (
    _LINEAR,
    HYSTERESIS_CHOICE,
    IMC_CHOICE,
    PID_CHOICE,
    PID_DESIGN,
    PID_TUNING,
    UNIT,
    UNIT_CHOICE,
    _loop,
    _pulse_windows,
    _settle,
    _st,
    pid_rivera_fopdt,
)


def scenario() -> Scenario:
    d = dg.pulse(UNIT, 20.0, 20.0)
    r = dg.constant(0.0)
    return Scenario(
        id="fig11", title="Unit pulse disturbance at the plant output (r = 0)",
        paper="section 5.1, Fig. 10a/11", stop_time=60.0, step=1e-3,
        reproduce_step=0.02,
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
                       plant=_LINEAR), 60.0, SCENARIO.window("disturbance onset")),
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


SCENARIO = scenario()
