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
fig14     ``IMC-n1``           the IMC of eq. 1-5 with filter order n = 1, in its feedback form
                               C = Q/(1 - G Q) = G^-1/(alpha s) (the eq. 8 gains: Q itself is
                               improper for the second-order model)
fig16     ``MIMC-Tf1ms``       the main run's design (1.5 s) with the derivative filter Tf = 1 ms
fig16     ``MIMC-matched``     the M-IMC designed for the plant's 2 s (no mismatch), Tf = 10 ms
fig11,    ``PID-ZN``           a Ziegler-Nichols PI tuned on the 1.5 s loop (Ku = 1/k, Pu from
fig17                          the -180 degree crossover, Kc = 0.45 Ku, Ti = Pu/1.2), the same
                               gains in both figures
fig17     ``PID-rivera-whole`` the Rivera rule of the main run with tau_F filtering the whole PID
                               (the main run filters D only)
========  ==================  ===================================================================

``confirms``: whether a reading is built from what the paper's text states (then a number it
reaches confirms the paper) or from a choice the paper leaves open (then it is a match only: a
rule the paper does not name can be made to fit).

:func:`with_readings` returns the scenarios with these runs after their main runs (new
objects, called once by :mod:`orchestration.paper.scenarios` when it makes the registry);
:func:`~orchestration.paper.readings_table.readings_rows` and
:func:`~orchestration.paper.readings_table.readings_table` compare every number the paper quotes with the
main run and the reading runs of the same controller.  Nothing here is fitted: each reading is
argued from the paper's text, and the table reports whatever the runs give.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Tuple

from orchestration.paper import diagrams as dg
from orchestration.paper.scenario import Run, Scenario
from orchestration.paper.scenarios.common import (_NOMINAL_PLANT, PID_RIVERA_WHOLE,
                                                   PID_ZN_THETA, PID_ZN_TUNING,
                                                   PLANT_VARIATION,
                                                   TF_DELAY_DESIGN, UNIT)

__all__ = ["Reading", "READINGS", "with_readings", "is_reading", "reading_of"]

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
    #: built from what the paper states (a number it reaches confirms the paper), or from a
    #: choice the paper leaves open (a match only); ``basis`` says which
    confirms: bool = False
    basis: str = ""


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
_PADE_BASIS = "the abstract and eq. 12 state the first-order Pade approximation of the delay"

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
            converges_to=_fig13_imc_model_varied_steady(), confirms=False,
            basis="one reading of the text's '10 % plant parameter variation'"),
    Reading("fig14", "SP-MIMC-pade", "SP-MIMC",
            "SmithPredictorMIMC.model_delay = 5 s, delay_model = 1 (eq. 12)", _PADE_WHY,
            _closed("SP-MIMC", {"model_delay": 5.0, "delay_model": 1}, 5.0, dg.constant(0.0),
                    dg.pulse(_UNIT, 20.0, 20.0), "SP-M-IMC with a first-order Pade model delay"), confirms=True, basis=_PADE_BASIS),
    Reading("fig15", "SP-MIMC-pade", "SP-MIMC",
            "SmithPredictorMIMC.model_delay = 2 s, delay_model = 1 (eq. 12)", _PADE_WHY,
            _closed("SP-MIMC", {"model_delay": 2.0, "delay_model": 1}, 2.0, dg.step(_UNIT),
                    None, "SP-M-IMC with a first-order Pade model delay"), confirms=True, basis=_PADE_BASIS),
    Reading("fig16", "MIMC-delay2.5", "MIMC",
            "plant delay 2.5 s, MIMCController.design_delay = 2 s (eq. 19)",
            "'A time delay of 2 s ... along with a mismatch of 0.5 s' does not say which side "
            "the 2 s is on; here the design (the model) assumes 2 s and the plant has 0.5 s "
            "more, the main run the reverse (plant 2 s, design 1.5 s).",
            _closed("MIMC", lambda: {"design_delay": 2.0, "Tf": _tf_delay_design()}, 2.5,
                    dg.constant(0.0), dg.step(_UNIT), "M-IMC designed for 2 s, plant 2.5 s"),
            confirms=False, basis="the paper gives no derivative filter for eq. 19"),
    Reading("fig16", "IMC-delay2.5", "IMC",
            "plant delay 2.5 s, IMC with its delay-free internal model (as the main run)",
            "The same reading of the mismatch for the classical IMC: the loop it must tolerate "
            "has 2.5 s.",
            _closed("IMC", None, 2.5, dg.constant(0.0), dg.step(_UNIT),
                    "IMC (delay-free model), plant delay 2.5 s"),
            confirms=False, basis="the paper leaves the IMC filter order open"),
    Reading("fig17", "SP-MIMC-pade", "SP-MIMC",
            "SmithPredictorMIMC.model_delay = 1.5 s, delay_model = 1 (eq. 12)", _PADE_WHY,
            _closed("SP-MIMC", {"model_delay": 1.5, "delay_model": 1}, 1.5, dg.step(_UNIT),
                    dg.pulse(_UNIT, 60.0, 60.0), "SP-M-IMC with a first-order Pade model delay"), confirms=True, basis=_PADE_BASIS),
    Reading("fig17", "MIMC-eq8", "MIMC",
            "MIMCController.design_delay = 0 (eq. 8) in the 1.5 s loop",
            "Section 5.7 compares 'M-IMC' with the Smith-predictor M-IMC without saying whether "
            "the M-IMC was redesigned for the delay (eq. 19, the main run) or is the delay-free "
            "eq. 8 design of section 2 (this run).",
            _closed("MIMC", {}, 1.5, dg.step(_UNIT), dg.pulse(_UNIT, 60.0, 60.0),
                    "delay-free M-IMC (eq. 8) with a 1.5 s delay"),
            confirms=True, basis="eq. 8 is the paper's own M-IMC design"),
]

_ZN_WHAT = (f"PIDController Kp = {PID_ZN_TUNING['Kp']:.6g} V/m, Ki = {PID_ZN_TUNING['Ki']:.6g} "
            f"V/(m s), Kd = 0: a Ziegler-Nichols PI tuned on the {PID_ZN_THETA:g} s loop "
            "(Ku = 1/k, Pu = 2 pi/w_180 of G e^{-1.5 s}, Kc = 0.45 Ku, Ti = Pu/1.2)")
_ZN_WHY = ("The paper gives no PID tuning; Ziegler-Nichols is the textbook rule a 'conventional "
           "PID' most often means, and the PI form because the derivative of the 800 rad/s "
           "plant acts far above the loop's crossover.  Tuned once, on fig17's 1.5 s delay, "
           "and used unchanged in fig11 as the main PID is.")
_NO_RULE = "the paper names no PID tuning"

READINGS += [
    Reading("fig14", "IMC-n1", "IMC",
            "IMC of eq. 1-5 with filter order n = 1 and a delay-free internal model, realized "
            "as its feedback form C = Q/(1 - G Q) = G^-1/(alpha s) (MIMCController, "
            "design_delay = 0: the eq. 8 gains, Tf = 0.1 ms)",
            "Eq. 1 leaves the filter order n open; n = 1 is the textbook first choice.  With "
            "n = 1, Q = G^-1/(alpha s + 1) is improper for the second-order model (the "
            "IMCController refuses it), but the loop it makes with a matched model is the "
            "feedback controller G^-1/(alpha s) (eq. 6), which the MIMCController realizes.  "
            "Its delay margin is (pi/2)/(1/alpha) = pi s, below the 5 s delay.",
            _closed("MIMC", {}, 5.0, dg.constant(0.0), dg.pulse(_UNIT, 20.0, 20.0),
                    "IMC with n = 1 (its feedback form, eq. 6/8), plant delay 5 s"),
            confirms=False, basis="the paper leaves the IMC filter order open"),
    Reading("fig16", "MIMC-Tf1ms", "MIMC",
            "MIMCController.design_delay = 1.5 s, Tf = 1 ms (the main run: 10 ms), plant 2 s",
            "Eq. 19 is improper, so its derivative filter is a choice; 1 ms is the other value "
            "the scenarios' explanations compare, and the one the fig16 settling time is most "
            "sensitive to (the response overshoots by about the 2 % band).",
            _closed("MIMC", {"design_delay": 1.5, "Tf": 1e-3}, 2.0, dg.constant(0.0),
                    dg.step(_UNIT), "M-IMC designed for 1.5 s with Tf = 1 ms, plant 2 s"),
            confirms=False, basis="the paper gives no derivative filter for eq. 19"),
    Reading("fig16", "MIMC-matched", "MIMC",
            "MIMCController.design_delay = 2 s = the plant delay (no mismatch), Tf = 10 ms",
            "The matched design is the limit of the mismatch experiment; it shows how much of "
            "the 8.5 s is the design rather than the 0.5 s mismatch the paper describes.",
            _closed("MIMC", lambda: {"design_delay": 2.0, "Tf": _tf_delay_design()}, 2.0,
                    dg.constant(0.0), dg.step(_UNIT), "M-IMC designed for the plant's 2 s"),
            confirms=False, basis="not the experiment the paper describes (it has a 0.5 s "
                                  "mismatch)"),
    Reading("fig11", "PID-ZN", "PID", _ZN_WHAT, _ZN_WHY,
            _closed("PID", dict(PID_ZN_TUNING), None, dg.constant(0.0),
                    dg.pulse(_UNIT, 20.0, 20.0), "Ziegler-Nichols PI (tuned on 1.5 s)"),
            confirms=False, basis=_NO_RULE),
    Reading("fig17", "PID-ZN", "PID", _ZN_WHAT, _ZN_WHY,
            _closed("PID", dict(PID_ZN_TUNING), 1.5, dg.step(_UNIT),
                    dg.pulse(_UNIT, 60.0, 60.0), "Ziegler-Nichols PI (tuned on 1.5 s)"),
            confirms=False, basis=_NO_RULE),
    Reading("fig17", "PID-rivera-whole", "PID",
            "the main run's Rivera rule with tau_F on the whole PID, Kc (1 + 1/(tau_I s) + "
            "tau_D s)/(tau_F s + 1), in the PIDController's D-filtered form by partial "
            f"fractions: Kp = {PID_RIVERA_WHOLE['Kp']:.6g}, Ki = {PID_RIVERA_WHOLE['Ki']:.6g}, "
            f"Kd = {PID_RIVERA_WHOLE['Kd']:.6g}, Tf = {PID_RIVERA_WHOLE['Tf']:.6g} s "
            "(the same transfer function exactly)",
            "Rivera, Morari & Skogestad's Table 1 writes the filter 1/(tau_F s + 1) as a factor "
            "of the whole controller; the main run applies it to the derivative only.  Both "
            "readings of the table are in use.",
            _closed("PID", dict(PID_RIVERA_WHOLE), 1.5, dg.step(_UNIT),
                    dg.pulse(_UNIT, 60.0, 60.0), "Rivera PID, filter on the whole controller"),
            confirms=False, basis=_NO_RULE),
]

_BY_KEY: Dict[Tuple[str, str], Reading] = {(r.scenario, r.run): r for r in READINGS}


def with_readings(scenarios: Iterable[Scenario]) -> List[Scenario]:
    """``scenarios`` with their reading runs after their main runs: a new
    :class:`~orchestration.paper.scenario.Scenario` (``dataclasses.replace``) for each one that
    has readings, the same object for the others; nothing given is changed.

    Raises
    ------
    ValueError
        For a reading of a scenario that is not given, of a run the scenario does not have, or
        under the name of one of its runs.
    """
    scenarios = list(scenarios)
    ids = {s.id for s in scenarios}
    unknown = sorted({r.scenario for r in READINGS} - ids)
    if unknown:
        raise ValueError(f"readings of scenario(s) {', '.join(unknown)}, which are not among "
                         f"{', '.join(sorted(ids))}")
    out = []
    for scn in scenarios:
        extra = []
        for r in READINGS:
            if r.scenario != scn.id:
                continue
            if r.of not in scn.run_names:
                raise ValueError(f"reading {r.scenario}/{r.run}: the scenario has no run "
                                 f"{r.of!r}")
            if r.run in scn.run_names or r.run in [x.name for x in extra]:
                raise ValueError(f"reading {r.scenario}/{r.run}: the scenario has a run of "
                                 "that name already")
            extra.append(Run(r.run, r.build, f"reading of {r.of}: {r.what}",
                             converges_to=r.converges_to))
        out.append(dataclasses.replace(scn, runs=[*scn.runs, *extra]) if extra else scn)
    return out


def is_reading(scenario: str, run: str) -> bool:
    return (scenario, run) in _BY_KEY


def reading_of(scenario: str, run: str) -> Optional[Reading]:
    return _BY_KEY.get((scenario, run))
