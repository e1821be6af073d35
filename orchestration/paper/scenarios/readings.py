"""The other defensible readings of the paper, as named runs (the table that compares them is
:mod:`orchestration.paper.readings_table`).

The paper leaves open how several of its experiments were built (DESIGN.md, "Scenarios").  Each
scenario keeps its main runs (the project's reading, argued in :mod:`orchestration.paper.scenarios`)
and gains here the runs of the other readings, so that a reader sees which of the paper's
numbers follow from which reading, and which follow from none:

========  ==================  ===================================================================
scenario  reading run          what differs from the main run of the same controller
========  ==================  ===================================================================
fig13     ``IMC-model-varied`` the IMC's internal model carries the plant variation, its inverse
                               ``G_INV`` stays nominal (``own_model``)
fig14     ``SP-MIMC-pade``     first-order Pade model delay inside the predictor (eq. 12)
fig15     ``SP-MIMC-pade``     as fig14
fig16     ``MIMC-delay2.5``,   the other sign of the 0.5 s mismatch: plant delay 2.5 s, the
          ``IMC-delay2.5``     M-IMC designed for 2 s (the IMC's model is delay free in both)
fig17     ``SP-MIMC-pade``     as fig14
fig17     ``MIMC-eq8``         the delay-free eq. 8 design in the 1.5 s loop (no compensation)
========  ==================  ===================================================================

:func:`add_to` appends the runs to the scenarios (called once by :mod:`orchestration.paper.scenarios`);
:func:`~orchestration.paper.readings_table.readings_rows` and
:func:`~orchestration.paper.readings_table.readings_table` compare every number the paper quotes with the
main run and the reading runs of the same controller.  Nothing here is fitted: each reading is
argued from the paper's text, and the table reports whatever the runs give.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple

from orchestration.paper import diagrams as dg
from orchestration.paper.scenario import Run
from orchestration.paper.scenarios.common import (_NOMINAL_PLANT, PLANT_VARIATION,
                                                   TF_DELAY_DESIGN, UNIT)

__all__ = ["Reading", "READINGS", "add_to", "is_reading", "reading_of"]

#: one paper unit [m]
_UNIT = UNIT


@dataclass(frozen=True)
class Reading:
    """A reading run: which main run of the paper it is another reading of, and why."""

    scenario: str
    run: str
    of: str            # the paper's run (main run name) it is an alternative to
    what: str
    why: str
    build: Callable[[], Any]
    #: :attr:`orchestration.paper.scenario.Run.converges_to` (a reading without integral action)
    converges_to: Optional[Mapping[str, float]] = None


def _varied_plant() -> Dict[str, float]:

    return {k: _NOMINAL_PLANT[k] * f for k, f in PLANT_VARIATION.items()}


def _fig13_imc_model_varied():
    plant = _varied_plant()
    # the internal model is the varied plant's eq. 9/10 form: k = T/K, tau_prod = M/K,
    # tau_sum = D/K; G_INV keeps the nominal k, tau_prod, tau_sum
    model = {"own_model": True, "k_model": plant["T"] / plant["K"],
             "tau_prod_model": plant["M"] / plant["K"], "tau_sum_model": plant["D"] / plant["K"]}
    return dg.closed_loop("IMC", controller=model, plant={"hysteresis": True, **plant},
                          reference=dg.step(_UNIT, 0.0), disturbance=dg.pulse(_UNIT, 20.0, 20.0),
                          description="IMC whose internal model carries the 10 % plant "
                                      "variation, G_INV nominal")


def _fig13_imc_model_varied_steady() -> Dict[str, float]:
    """What the fig13 IMC-model-varied loop converges to in each window [m] (r = 1, d = 1 on
    [20, 40) s): kp/km (r - d) + d."""
    g = (PLANT_VARIATION["T"] / PLANT_VARIATION["K"])
    return {"step": g * _UNIT, "disturbance onset": g * (_UNIT - _UNIT) + _UNIT,
            "disturbance end": g * _UNIT}


def _tf_delay_design() -> float:

    return TF_DELAY_DESIGN


def _closed(kind, controller=None, delay=None, reference=None, disturbance=None, note=""):
    def build():
        ctrl = dict(controller() if callable(controller) else controller or {})
        return dg.closed_loop(kind, controller=ctrl, plant={"hysteresis": True}, delay=delay,
                              reference=reference, disturbance=disturbance, description=note)
    return build


_PADE_WHY = ("The abstract, section 3 (eq. 12) and the conclusion say the dead time is "
             "approximated by a first-order Pade expansion; Fig. 6c draws the delay block.  "
             "This run puts eq. 12 inside the predictor (SmithPredictorMIMC.delay_model = 1), "
             "the main run the exact delay.")

READINGS: List[Reading] = [
    Reading("fig13", "IMC-model-varied", "IMC",
            "IMCController.own_model = true: internal model = the varied plant (k, tau_prod, "
            "tau_sum of M +10 %, D -10 %, K -10 %, T +10 %), G_INV nominal",
            "'10 % plant parameter variation ... compared to the nominal model' can mean that "
            "the model the IMC simulates in parallel was identified on the varied plant while "
            "its inverse was designed nominally; then y - y_model = 0 and the IMC is open loop "
            "u = G_INV r, so y settles at k_plant/k_nominal = 1.22, 'a slightly shifted value "
            "other than one'.", _fig13_imc_model_varied,
            # no integral action (y - y_model = 0 without d): u = G_INV (r - d), y = kp/km (r - d)
            # + d, kp/km = (T'/K')/(T/K) = 1.1/0.9, exactly (the linear reference's steady state)
            converges_to=_fig13_imc_model_varied_steady()),
    Reading("fig14", "SP-MIMC-pade", "SP-MIMC",
            "SmithPredictorMIMC.model_delay = 5 s, delay_model = 1 (eq. 12)", _PADE_WHY,
            _closed("SP-MIMC", {"model_delay": 5.0, "delay_model": 1}, 5.0, dg.constant(0.0),
                    dg.pulse(_UNIT, 20.0, 20.0), "SP-M-IMC with a first-order Pade model delay")),
    Reading("fig15", "SP-MIMC-pade", "SP-MIMC",
            "SmithPredictorMIMC.model_delay = 2 s, delay_model = 1 (eq. 12)", _PADE_WHY,
            _closed("SP-MIMC", {"model_delay": 2.0, "delay_model": 1}, 2.0, dg.step(_UNIT),
                    None, "SP-M-IMC with a first-order Pade model delay")),
    Reading("fig16", "MIMC-delay2.5", "MIMC",
            "plant delay 2.5 s, MIMCController.design_delay = 2 s (eq. 19)",
            "'A time delay of 2 s ... along with a mismatch of 0.5 s' does not say which side "
            "the 2 s is on; here the design (the model) assumes 2 s and the plant has 0.5 s "
            "more, the main run the reverse (plant 2 s, design 1.5 s).",
            _closed("MIMC", lambda: {"design_delay": 2.0, "Tf": _tf_delay_design()}, 2.5,
                    dg.constant(0.0), dg.step(_UNIT), "M-IMC designed for 2 s, plant 2.5 s")),
    Reading("fig16", "IMC-delay2.5", "IMC",
            "plant delay 2.5 s, IMC with its delay-free internal model (as the main run)",
            "The same reading of the mismatch for the classical IMC: the loop it must tolerate "
            "has 2.5 s.",
            _closed("IMC", None, 2.5, dg.constant(0.0), dg.step(_UNIT),
                    "IMC (delay-free model), plant delay 2.5 s")),
    Reading("fig17", "SP-MIMC-pade", "SP-MIMC",
            "SmithPredictorMIMC.model_delay = 1.5 s, delay_model = 1 (eq. 12)", _PADE_WHY,
            _closed("SP-MIMC", {"model_delay": 1.5, "delay_model": 1}, 1.5, dg.step(_UNIT),
                    dg.pulse(_UNIT, 60.0, 60.0), "SP-M-IMC with a first-order Pade model delay")),
    Reading("fig17", "MIMC-eq8", "MIMC",
            "MIMCController.design_delay = 0 (eq. 8) in the 1.5 s loop",
            "Section 5.7 compares 'M-IMC' with the Smith-predictor M-IMC without saying whether "
            "the M-IMC was redesigned for the delay (eq. 19, the main run) or is the delay-free "
            "eq. 8 design of section 2 (this run).",
            _closed("MIMC", {}, 1.5, dg.step(_UNIT), dg.pulse(_UNIT, 60.0, 60.0),
                    "delay-free M-IMC (eq. 8) with a 1.5 s delay")),
]

_BY_KEY: Dict[Tuple[str, str], Reading] = {(r.scenario, r.run): r for r in READINGS}


def add_to(scenarios: Mapping[str, Any]) -> None:
    """Append every reading run to its scenario (after the main runs; idempotent)."""
    for r in READINGS:
        scn = scenarios[r.scenario]
        if r.run in scn.run_names:
            continue
        if r.of not in scn.run_names:
            raise ValueError(f"reading {r.scenario}/{r.run}: the scenario has no run {r.of!r}")
        scn.runs.append(Run(r.run, r.build, f"reading of {r.of}: {r.what}",
                            converges_to=r.converges_to))


def is_reading(scenario: str, run: str) -> bool:
    return (scenario, run) in _BY_KEY


def reading_of(scenario: str, run: str) -> Optional[Reading]:
    return _BY_KEY.get((scenario, run))
