"""The other defensible readings of the paper, as named runs, and the table that compares them.

The paper leaves open how several of its experiments were built (DESIGN.md, "Scenarios").  Each
scenario keeps its main runs (the project's reading, argued in :mod:`orchestration.scenarios`)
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

:func:`add_to` appends the runs to the scenarios (called once by :mod:`orchestration.scenarios`);
:func:`readings_rows` and :func:`readings_table` compare every number the paper quotes with the
main run and the reading runs of the same controller.  Nothing here is fitted: each reading is
argued from the paper's text, and the table reports whatever the runs give.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple

from orchestration import diagrams as dg

__all__ = ["Reading", "READINGS", "add_to", "is_reading", "reading_of", "readings_rows",
           "readings_table", "readings_explain", "TOLERANCE"]

#: one paper unit [m] (as :data:`orchestration.scenarios.UNIT`; repeated to avoid an import
#: cycle: the scenarios import this module)
_UNIT = 1e-6


@dataclass(frozen=True)
class Reading:
    """A reading run: which main run of the paper it is another reading of, and why."""

    scenario: str
    run: str
    of: str            # the paper's run (main run name) it is an alternative to
    what: str
    why: str
    build: Callable[[], Any]


def _varied_plant() -> Dict[str, float]:
    from orchestration.scenarios import _NOMINAL_PLANT, PLANT_VARIATION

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


def _tf_delay_design() -> float:
    from orchestration.scenarios import TF_DELAY_DESIGN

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
            "other than one'.", _fig13_imc_model_varied),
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
    from orchestration.scenarios import Run

    for r in READINGS:
        scn = scenarios[r.scenario]
        if r.run in scn.run_names:
            continue
        if r.of not in scn.run_names:
            raise ValueError(f"reading {r.scenario}/{r.run}: the scenario has no run {r.of!r}")
        scn.runs.append(Run(r.run, r.build, f"reading of {r.of}: {r.what}"))


def is_reading(scenario: str, run: str) -> bool:
    return (scenario, run) in _BY_KEY


def reading_of(scenario: str, run: str) -> Optional[Reading]:
    return _BY_KEY.get((scenario, run))


# ====================================================================== the readings table
#: when a run "gives" a paper number: settling time within max(0.5 s, 10 % of the paper's
#: settling duration after the event), overshoot within 3 percentage points ("slight": 0-5 %),
#: final values and peaks within 2 %, the period within 5 %, stability equal
TOLERANCE = {"settling_s": 0.5, "settling_rel": 0.10, "overshoot_pts": 3.0, "value_rel": 0.02,
             "period_rel": 0.05, "slight_max": 5.0}


def _value(sid: str, key: str, m: Mapping[str, Any]) -> Optional[float]:
    """Our number for the paper's ``key`` from a run's metrics ``m`` (None: not measured)."""
    if key == "settling_time":
        return m.get("settling_time")
    if key == "overshoot":
        return m.get("overshoot")
    if key == "stable":
        return m.get("stable")
    if key == "final_value_um":
        if sid == "fig13":
            w = (m.get("windows") or {}).get("step") or {}
            v = w.get("final_value")
        else:
            v = m.get("final_value")
        return None if v is None else v / _UNIT
    peaks = m.get("peaks") or []
    if key == "first_peak_um":
        return peaks[0][1] / _UNIT if len(peaks) > 0 else None
    if key == "second_peak_um":
        return peaks[1][1] / _UNIT if len(peaks) > 1 else None
    if key == "peak_period_s":
        return m.get("peak_period")
    return None


def _distance(sid: str, key: str, paper: Any, ours: Any, event: float) -> Tuple[float, bool, str]:
    """``(distance for ranking, within the tolerance, how close as text)``."""
    if ours is None:
        return math.inf, False, "not measured (not settled / no peak)"
    if key == "stable":
        same = bool(ours) == bool(paper)
        return (0.0 if same else 1.0), same, "same verdict" if same else "opposite verdict"
    if isinstance(paper, str):
        if key == "overshoot" and paper == "slight":
            ok = 0.0 < ours <= TOLERANCE["slight_max"]
            dist = 0.0 if ok else 1.0 + abs(ours - 0.5 * TOLERANCE["slight_max"])
            return dist, ok, f"{ours:.2f} % ({'slight' if ok else 'not slight'})"
        if key == "final_value_um" and "off 1" in paper:
            off = abs(ours - 1.0)
            ok = off > TOLERANCE["value_rel"]
            return (0.0 if ok else 1.0 - off), ok, f"{ours:.4f} ({'off 1' if ok else 'at 1'})"
        return math.inf, False, "no comparable number"
    d = float(ours) - float(paper)
    if key == "settling_time":
        tol = max(TOLERANCE["settling_s"], TOLERANCE["settling_rel"] * (float(paper) - event))
        return abs(d), abs(d) <= tol, f"{d:+.2f} s (tolerance {tol:.2f} s)"
    if key == "overshoot":
        return abs(d), abs(d) <= TOLERANCE["overshoot_pts"], f"{d:+.1f} points"
    rel = d / abs(float(paper)) if paper else math.inf
    lim = TOLERANCE["period_rel"] if key == "peak_period_s" else TOLERANCE["value_rel"]
    return abs(rel), abs(rel) <= lim, f"{rel * 100:+.1f} %"


def readings_rows(results: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> List[Dict[str, Any]]:
    """One row per number the paper quotes: the candidate runs (the main run of that controller
    and its reading runs), the closest, how close, and whether any gives it.

    ``results[sid][run]["metrics"]`` as :func:`orchestration.report.run_scenario` returns."""
    from orchestration.scenarios import get

    rows: List[Dict[str, Any]] = []
    for sid, runs in results.items():
        scn = get(sid)
        event = next((w.start for w in scn.windows if w.name == scn.primary), 0.0)
        for paper_run, numbers in scn.paper_numbers.items():
            if paper_run not in runs:
                continue
            candidates = [paper_run] + [r.run for r in READINGS
                                        if r.scenario == sid and r.of == paper_run
                                        and r.run in runs]
            for key, paper in numbers.items():
                if key == "claim":
                    continue
                scored = []
                for rn in candidates:
                    m = _m(runs[rn])
                    ours = _value(sid, key, m)
                    dist, ok, text = _distance(sid, key, paper, ours, event)
                    scored.append((dist, rn, ours, ok, text))
                if not scored:
                    continue
                best = min(scored, key=lambda s: s[0])
                main = next(s for s in scored if s[1] == paper_run)
                rows.append({
                    "scenario": sid, "paper_run": paper_run, "quantity": key, "paper": paper,
                    "main": {"run": paper_run, "value": main[2], "within": main[3],
                             "how_close": main[4]},
                    "closest": {"run": best[1], "value": best[2], "within": best[3],
                                "how_close": best[4],
                                "reading": reading_of(sid, best[1]).what
                                if is_reading(sid, best[1]) else "main run"},
                    "candidates": [s[1] for s in scored],
                    "follows": any(s[3] for s in scored),
                })
    return rows


def _m(info: Any) -> Mapping[str, Any]:
    """The metrics of a run result (a RunResult or its dict form)."""
    return info.metrics if hasattr(info, "metrics") else info["metrics"]


def _ref(info: Any) -> Mapping[str, Any]:
    if hasattr(info, "reference_metrics"):
        return info.reference_metrics or {}
    return info.get("reference") or {}


def _csv(info: Any) -> Optional[str]:
    return getattr(info, "csv", None) if not isinstance(info, Mapping) else info.get("csv")


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "stable" if v else "unstable"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def readings_table(rows: List[Dict[str, Any]]) -> List[str]:
    """The Markdown section: per paper number the closest reading and how close; then the
    numbers that follow from no reading."""
    L = ["## Readings: which of the paper's numbers follow from which reading", "",
         "Every number the paper quotes, against the main run of the same controller and the "
         "reading runs of it (`orchestration/readings.py`; the readings are described in each "
         "scenario's section).  A run *gives* the number within a tolerance: settling time "
         f"within max({TOLERANCE['settling_s']:g} s, {TOLERANCE['settling_rel'] * 100:g} % of "
         "the paper's settling duration after the event), overshoot within "
         f"{TOLERANCE['overshoot_pts']:g} points ('slight': 0-{TOLERANCE['slight_max']:g} %), "
         f"final values and peaks within {TOLERANCE['value_rel'] * 100:g} %, the period within "
         f"{TOLERANCE['period_rel'] * 100:g} %.  Co-simulation values.", "",
         "| scenario | run | quantity | paper | main run | closest run | its value | how close | "
         "follows |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        c = r["closest"]
        L.append(f"| {r['scenario']} | {r['paper_run']} | {r['quantity']} | {_fmt(r['paper'])} | "
                 f"{_fmt(r['main']['value'])} ({r['main']['how_close']}) | {c['run']} | "
                 f"{_fmt(c['value'])} | {c['how_close']} | "
                 f"{'yes' if r['follows'] else '**no reading**'} |")
    none = [r for r in rows if not r["follows"]]
    L += ["", "Numbers that follow from no reading: "
          + ("; ".join(f"{r['scenario']} {r['paper_run']} {r['quantity']} = {_fmt(r['paper'])} "
                       f"(closest {r['closest']['run']}: {_fmt(r['closest']['value'])})"
                       for r in none) if none else "none") + ".", ""]
    return L


def readings_explain(sid: str, runs: Mapping[str, Mapping[str, Any]]) -> List[str]:
    """The scenario section's lines on its reading runs: what each reads differently, why,
    and what it gives (co-simulation and reference)."""
    L: List[str] = []
    for r in READINGS:
        if r.scenario != sid or r.run not in runs:
            continue
        m = _m(runs[r.run])
        ref = _ref(runs[r.run])
        if sid == "fig13":
            w = (m.get("windows") or {}).get("step") or {}
            rw = (ref.get("windows") or {}).get("step") or {}
            got = (f"final value before the pulse {_fmt((w.get('final_value') or 0) / _UNIT)} "
                   f"(reference {_fmt((rw.get('final_value') or 0) / _UNIT)})")
        else:
            got = (f"settles {_fmt(m.get('settling_time'))} s, overshoot "
                   f"{_fmt(m.get('overshoot'))} % (reference {_fmt(ref.get('settling_time'))} s,"
                   f" {_fmt(ref.get('overshoot'))} %)")
        L.append(f"- Reading `{r.run}` (another reading of {r.of}): {r.what}.  *Why*: {r.why}  "
                 f"*Gives*: {got}." + _below_set_point(sid, runs[r.run]))
    return L


def _below_set_point(sid: str, info: Mapping[str, Any]) -> str:
    """For a disturbance window: the overshoot measured from the set point instead of from the
    window's end value (they differ when the output has not settled when the window ends)."""
    from orchestration.scenarios import get

    scn = get(sid)
    w = next((w for w in scn.windows if w.name == scn.primary), None)
    if w is None or w.kind != "disturbance" or not w.size or not _csv(info):
        return ""
    try:
        from orchestration.master import read_csv

        d = read_csv(_csv(info))
    except (OSError, ValueError, KeyError):
        return ""
    t, y = d["time"], d["output.y"]
    sel = (t >= w.start) & (t < w.end)
    if not sel.any():
        return ""
    dip = max(0.0, float(max(-math.copysign(1.0, w.size) * (y[sel] - w.target))))
    end = float(y[sel][-1] - w.target)
    return (f"  (Overshoot is measured from the output at the window's end, "
            f"{end / _UNIT:+.3f} um at t = {w.end:g} s; from the set point the excursion is "
            f"{dip / abs(w.size) * 100:.1f} % of the disturbance.)")
