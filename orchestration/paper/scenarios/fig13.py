"""Section 5.3, Fig. 13: a unit step with 10 % plant parameter variation and a pulse."""
from __future__ import annotations

from typing import List, Tuple

from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import (
    _NOMINAL_PLANT,
    HYSTERESIS_CHOICE,
    IMC_CHOICE,
    PLANT_VARIATION,
    UNIT,
    UNIT_CHOICE,
    _loop,
    _pulse_windows,
    _st,
)


def scenario() -> Scenario:
    plant = {k: _NOMINAL_PLANT[k] * f for k, f in PLANT_VARIATION.items()}
    r = dg.step(UNIT, 0.0)
    d = dg.pulse(UNIT, 20.0, 20.0)
    return Scenario(
        id="fig13", title="Unit step with a pulse disturbance, 10 % plant parameter variation",
        paper="section 5.3, Fig. 13", stop_time=60.0, step=1e-3,
        reproduce_step=0.02, final_value_window="step",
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


SCENARIO = scenario()
