"""Fig. 7: the open-loop 75 V step of the actuator (section 4, eq. 26-28)."""
from __future__ import annotations

from typing import Any, Dict, List, Tuple

import numpy as np
from pza_fmu_src.core import paper

from orchestration.components import catalogue
from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper import references as R
from orchestration.paper.scenarios.common import HYSTERESIS_CHOICE, UNIT

#: what the open loop converges to: the steady state T u/K of its (linear) reference, analytic
_PLANT = R.DEFAULTS[catalogue.model_for_role("plant")]
STEADY_STATE = _PLANT["T"] * paper.STEP_VOLTAGE / _PLANT["K"]


def scenario() -> Scenario:
    u = dg.step(paper.STEP_VOLTAGE, 0.0)
    return Scenario(
        id="fig7", title="Open-loop response of the actuator to a 75 V step",
        paper="section 4, Fig. 7, eq. 26-28", stop_time=0.05, step=1e-5,
        runs=[Run("open-loop", lambda: dg.open_loop(u, plant={"hysteresis": True}),
                  "PiezoActuator with the paper's parameters, 75 V step at t = 0")],
        windows=[EventWindow("step", 0.0, 0.05, "step", None, 0.0,
                             converges_to=STEADY_STATE)],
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
             "T/K, M/K, D/K are identifiable (`orchestration/identification/fit.py`): its M, D, K, T are "
             "one scaling of the transfer function, not the stack's physical mass and "
             f"stiffness (with K = 27 N/um the same transfer function needs T = "
             f"{paper.T / paper.K * 27e6:.1f} N/V).")
    return L


def _dahl_ratio(x: float) -> float:
    """|F_h|/(K x) of eq. 25 for a displacement x from rest (p1 = u_p x^2/2, F_h = b1 p1)."""
    return paper.B1 * paper.U_P * abs(x) / (2.0 * paper.K)


SCENARIO = scenario()
