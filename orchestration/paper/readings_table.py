"""The readings table: every number the paper quotes against the main run and the reading runs
of the same controller (the runs are :mod:`orchestration.paper.scenarios.readings`)."""
from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional, Tuple

from orchestration.paper.scenarios import get
from orchestration.paper.scenarios.readings import READINGS, is_reading, reading_of
from orchestration.engine.master import read_csv

__all__ = ["readings_rows", "readings_table", "readings_explain", "basis", "TOLERANCE"]

#: one paper unit [m]
_UNIT = 1e-6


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
        window = get(sid).final_value_window
        if window is not None:
            v = ((m.get("windows") or {}).get(window) or {}).get("final_value")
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

    ``results[sid][run]["metrics"]`` as :func:`orchestration.tools.report.run_scenario` returns."""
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
                ref_within = []
                for rn in candidates:
                    m = _m(runs[rn])
                    ours = _value(sid, key, m)
                    dist, ok, text = _distance(sid, key, paper, ours, event)
                    scored.append((dist, rn, ours, ok, text))
                    rm = _ref(runs[rn])
                    if rm and "error" not in rm and _distance(
                            sid, key, paper, _value(sid, key, rm), event)[1]:
                        ref_within.append(rn)
                if not scored:
                    continue
                best = min(scored, key=lambda s: s[0])
                main = next(s for s in scored if s[1] == paper_run)
                reached = [s[1] for s in scored if s[3]]
                bases = {rn: basis(sid, rn) for rn in candidates}
                confirming = [rn for rn in reached if bases[rn][0]]
                if confirming:
                    confirms = f"confirms ({bases[confirming[0]][1]})"
                elif reached:
                    confirms = "match only (" + "; ".join(
                        f"{rn}: {bases[rn][1]}" for rn in reached) + ")"
                else:
                    confirms = "nothing"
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
                    "reached_by": reached,
                    "reference_only": [rn for rn in ref_within if rn not in reached],
                    "confirms": confirms,
                })
    return rows


def basis(sid: str, run: str) -> Tuple[bool, str]:
    """``(confirms, why)``: whether a number that run ``run`` of ``sid`` reaches confirms the
    paper (the run is built from what the paper states) or is a match only (it rests on a
    choice the paper leaves open: a rule the paper does not name can be made to fit)."""
    reading = reading_of(sid, run)
    if reading is not None:
        return reading.confirms, reading.basis
    kind = run.split("-")[0] if run.startswith(("PID", "IMC")) else run
    if kind == "PID":
        return False, "the paper names no PID tuning; the main run's is the Rivera rule"
    if kind == "IMC":
        return False, "the paper leaves the IMC filter order open; the main run's is n = 2"
    if run == "MIMC":
        comps = get(sid).system(run).components
        if any(c.parameters.get("design_delay", 0.0) > 0 for c in comps):
            return False, "eq. 19 with a derivative filter the paper does not give"
        return True, "the paper's eq. 6/8 M-IMC"
    if run == "SP-MIMC":
        return True, "Fig. 6c's Smith predictor with the exact delay it draws"
    return True, "the paper's model and parameters"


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
         "reading runs of it (`orchestration/paper/scenarios/readings.py`; the readings are described in each "
         "scenario's section).  A run *gives* the number within a tolerance: settling time "
         f"within max({TOLERANCE['settling_s']:g} s, {TOLERANCE['settling_rel'] * 100:g} % of "
         "the paper's settling duration after the event), overshoot within "
         f"{TOLERANCE['overshoot_pts']:g} points ('slight': 0-{TOLERANCE['slight_max']:g} %), "
         f"final values and peaks within {TOLERANCE['value_rel'] * 100:g} %, the period within "
         f"{TOLERANCE['period_rel'] * 100:g} %.  Co-simulation values, settling on the band "
         "around the value the loop converges to (the set point with integral action); "
         "*reached by* lists every run within the tolerance, and the runs whose monolithic "
         "reference is within it but whose co-simulation is not.  *What it confirms*: a run "
         "built from what the paper states confirms the number; a run resting on a choice the "
         "paper leaves open (a rule it does not name, a filter it does not give) is a match "
         "only.", "",
         "| scenario | run | quantity | paper | main run | closest run | its value | how close | "
         "reached by | what it confirms |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        c = r["closest"]
        reached = ", ".join(r.get("reached_by", [])) or "**no reading**"
        if r.get("reference_only"):
            reached += " (reference only: " + ", ".join(r["reference_only"]) + ")"
        L.append(f"| {r['scenario']} | {r['paper_run']} | {r['quantity']} | {_fmt(r['paper'])} | "
                 f"{_fmt(r['main']['value'])} ({r['main']['how_close']}) | {c['run']} | "
                 f"{_fmt(c['value'])} | {c['how_close']} | {reached} | "
                 f"{r.get('confirms', '-')} |")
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
        window = get(sid).final_value_window
        if window is not None:
            w = (m.get("windows") or {}).get(window) or {}
            rw = (ref.get("windows") or {}).get(window) or {}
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
    scn = get(sid)
    w = next((w for w in scn.windows if w.name == scn.primary), None)
    if w is None or w.kind != "disturbance" or not w.size or not _csv(info):
        return ""
    try:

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
