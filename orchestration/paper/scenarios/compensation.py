"""The ``compensation`` scenario: inverse-hysteresis feedforward (HysteresisCompensator) on the
Bouc-Wen stack, carrying the steady Dahl model the project identifies from that stack's loop
(issue 14, issue 23 item 6).

The plant is the synthetic measured stack (``bouc_wen_stack``: PiezoActuator's law 2); the
compensator carries ``bouc_wen_identified`` (law 1, made by ``pza-cosim identify loop`` from an
open-loop record of that stack), so it is measured against a plant that is not its model.
Open loop, M-IMC and PID, each without and with the compensator, over :data:`PERIODS` periods
within the stack's 0-100 V.  The runs whose names start with ``check-`` check the compensator
itself and are not the result: ``check-matched-*`` carries the stack's own Bouc-Wen law (law 2:
the matched case, the best a compensator can do), ``check-mismatch-*`` that law with its
``bw_alpha`` x (1 - m), ``bw_beta`` and ``bw_gamma`` x (1 + m).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, Dict, List, Optional, Tuple

from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt
from orchestration.paper.presets import load, voltage_range
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import PID_TUNING, UNIT
from orchestration.paper.scenarios.hysteresis import limit_metrics, with_stack_range
from orchestration.engine.system import System

#: the plant: the synthetic measured stack (Bouc-Wen, law 2)
STACK = "bouc_wen_stack"
#: the compensator's model: the steady Dahl law identified from the stack's loop
IDENTIFIED = "bouc_wen_identified"
#: the drive: FREQUENCY [Hz] for PERIODS periods at STEP [s] (docs/compensation.md: the step
#: against a 10 ms run)
FREQUENCY = 0.1
PERIODS = 20
STEP = 0.05
#: the PID loops: their own step and coupling (a quadratic extrapolation makes them unstable,
#: docs/performance.md; the linear one's O(h) error needs the finer step)
PID_STEP = 0.02
PID_COUPLING = "linear+rates"
#: open loop: u = U_MID - U_AMP cos(2 pi f t) [V], inside 0-100 V with room for u_c (the
#: stack's remanence needs u_c about 8 V below u at the bottom, 7 V above it at the top)
U_MID, U_AMP = 50.0, 42.0
#: closed loops: r = R_MID - R_AMP cos(2 pi f t) [m], inside the stack's stroke
R_MID, R_AMP = 15.0 * UNIT, 11.0 * UNIT
#: check-mismatch-*: the Bouc-Wen model's bw_alpha x (1 - m), bw_beta, bw_gamma x (1 + m)
MISMATCH = (0.1, 0.3)
#: the designs: run name -> catalogue kind (None: open loop)
DESIGNS = (("open-loop", None), ("MIMC", "MIMC"), ("PID", "PID"))


def stack_plant() -> Dict[str, object]:
    """The PiezoActuator parameters of the Bouc-Wen stack, hysteresis on."""
    p: Dict[str, object] = {"hysteresis": True}
    p.update(load(STACK))
    return p


def compensator_parameters(model: str = "identified", mismatch: float = 0.0) -> Dict[str, object]:
    """The compensator's parameters: its model (``"identified"``: :data:`IDENTIFIED`;
    ``"matched"``: the stack's own Bouc-Wen law, off by ``mismatch``, see :data:`MISMATCH`) and
    u_c limited to the stack's voltage range."""
    if model == "identified":
        p: Dict[str, object] = dict(load(IDENTIFIED))
    elif model == "matched":
        p = dict(load(STACK))
        p["bw_alpha"] *= 1.0 - mismatch
        p["bw_beta"] *= 1.0 + mismatch
        p["bw_gamma"] *= 1.0 + mismatch
    else:
        raise ValueError(f"compensator model {model!r} is unknown: 'identified' or 'matched'")
    lo, hi = voltage_range(STACK)
    p.update(u_min=lo, u_max=hi)
    return p


def _compensation_metrics(run, system, result, again):
    import numpy as np

    off = {"plant.hysteresis": False}
    if any(c.name == "compensator" for c in system.components):
        # u_c = u: the eq. 25 law with no force (the linear design's own voltage)
        off.update({"compensator.hysteresis_law": 0, "compensator.b1": 0.0,
                    "compensator.b0": 0.0})
    lin = again(off)
    x = np.asarray(result.get("plant.x"))
    x0 = np.interp(result.time, lin.time, np.asarray(lin.get("plant.x")))
    err = float(np.sqrt(np.mean((x - x0) ** 2)))
    lim = limit_metrics(system, result, STACK)
    lo, hi = lim["u_range_V"]
    steady = np.asarray(result.time) >= 1.0 / FREQUENCY  # after the first period from rest
    return {"hysteresis_error_rms": err,
            "hysteresis_error_rms_after_first_period":
                float(np.sqrt(np.mean((x - x0)[steady] ** 2))),
            "hysteresis_error_max": float(np.max(np.abs(x - x0))),
            "hysteresis_error_rms_relative": err / float(np.ptp(x0)) if np.ptp(x0) else None,
            "within_voltage_range": bool(lo <= lim["plant_u_min_V"]
                                         and lim["plant_u_max_V"] <= hi),
            "check": run.startswith("check-"), **lim}


def _compensation() -> Scenario:
    f = FREQUENCY
    stop = PERIODS / f
    u = dg.signal(waveform=4, amplitude=U_AMP, offset=U_MID, frequency=f, phase=-math.pi / 2,
                  start_time=0.0)
    r = dg.signal(waveform=4, amplitude=R_AMP, offset=R_MID, frequency=f, phase=-math.pi / 2,
                  start_time=0.0)

    def design(kind: Optional[str], comp: Optional[Dict[str, object]]) -> Callable[[], System]:
        def make() -> System:
            if kind is None:
                s = dg.open_loop(u, plant=stack_plant(), description=(
                    f"open-loop Bouc-Wen stack, u = {U_MID:g} - {U_AMP:g} cos(2 pi {f:g} t) V "
                    "(the linear design: x = T u / K)"))
            else:
                s = with_stack_range(dg.closed_loop(
                    kind, plant=stack_plant(), reference=r,
                    controller=dict(PID_TUNING) if kind == "PID" else None,
                    description=f"{kind} on the Bouc-Wen stack, r = {R_MID / UNIT:g} - "
                    f"{R_AMP / UNIT:g} cos(2 pi {f:g} t) um, u within the stack's range"),
                    STACK)
            return s if comp is None else dg.with_compensator(s, comp)
        return make

    def own(kind: Optional[str]) -> Dict[str, object]:
        return {"step": PID_STEP, "coupling": PID_COUPLING} if kind == "PID" else {}

    runs: List[Run] = []
    for name, kind in DESIGNS:
        runs.append(Run(name, design(kind, None), "no compensator", **own(kind)))
        runs.append(Run(f"{name}+comp", design(kind, compensator_parameters()),
                        f"compensator carrying {IDENTIFIED} (law 1, identified)", **own(kind)))
    for name, kind in DESIGNS:
        runs.append(Run(f"check-matched-{name}", design(kind, compensator_parameters("matched")),
                        "check of the compensator: its model the stack's own law 2", **own(kind)))
    for m in MISMATCH:
        runs.append(Run(f"check-mismatch-{int(m * 100)}%-open-loop",
                        design(None, compensator_parameters("matched", m)),
                        f"check of the compensator: the stack's law 2 off by {m:.0%}"))
    return Scenario(
        id="compensation", title="Inverse hysteresis feedforward on the Bouc-Wen stack, its "
        "model identified", paper="beyond the paper", stop_time=stop, step=STEP, runs=runs,
        coupling="quadratic+rates",
        windows=[EventWindow("sine", 0.0, stop, "noise", None, 0.0)], primary="sine",
        paper_numbers={},
        paper_claim="The paper compensates nothing; hysteresis is left to the feedback.",
        choices=[Choice("plant and compensator", f"the plant is {STACK} (Bouc-Wen, law 2); the "
                        f"compensator carries {IDENTIFIED}, the steady Dahl law (law 1) that "
                        "`pza-cosim identify loop` fits to an open-loop record of that stack, "
                        "u_c limited to the stack's 0-100 V",
                        "A compensator's model is identified from the actuator, never the "
                        "actuator itself: the cut measured against a plant that is not its "
                        "model is the one to expect.  check-matched-* (the stack's own law) "
                        "and check-mismatch-* (that law scaled) only check the compensator."),
                 Choice("drive", f"{PERIODS} periods of {f:g} Hz: open loop u = {U_MID:g} - "
                        f"{U_AMP:g} cos(2 pi f t) V; M-IMC (eq. 8) and PID (fig11's tuning) "
                        f"tracking r = {R_MID / UNIT:g} - {R_AMP / UNIT:g} cos(2 pi f t) um, "
                        "the controllers limited to 0-100 V",
                        "Every voltage the stack receives stays within 0-100 V "
                        "(within_voltage_range): the command leaves room for u_c, which must "
                        "reach about 8 V below u at the bottom of the loop (the stack's "
                        "remanence) and 7 V above it at the top."),
                 Choice("metric", "hysteresis_error_rms: RMS over the run of plant.x minus "
                        "plant.x of the same diagram with hysteresis off and the compensator "
                        "passing u through; the cut: a design's error over the same design's "
                        "with the compensator",
                        "The part of the error that hysteresis causes, whatever the design's "
                        "own tracking error."),
                 Choice("step", f"{STEP * 1000:g} ms ({1 / (f * STEP):g} steps a period); the "
                        f"PID loops {PID_STEP * 1000:g} ms",
                        "Against 20 ms (PID: 10 and 5 ms) the errors without compensator agree "
                        "to 0.2 % (PID 0.3 %), those with it to 2 % (PID: 12 %, the linear "
                        "coupling's O(h) share); the matched checks' residual is the "
                        "coupling's and falls with the step (docs/compensation.md)."),
                 Choice("coupling", "quadratic+rates: the first-order hold through the FMUs' "
                        "X_rate inputs, the end value extrapolated quadratically",
                        "In the exact-delay order the sources step last, so the plant's and "
                        "the compensator's input ramps end on an extrapolated value and jump "
                        "at the next point.  A linear extrapolation misses by u'' h^2 a step, "
                        "and a rate-independent hysteresis counts every such zig of the "
                        "voltage path: an O(h) error (open loop 1.819 um at 100 ms, 1.886 at "
                        "10 ms, 1.895 with exact ramps); quadratic, O(h^2).  The PID loops keep "
                        f"{PID_COUPLING}: a quadratic extrapolation of their voltage is "
                        "unstable (docs/performance.md, fig11/PID).")],
        guard_bound=1e-3, growth_test=False, events=[],
        run_metrics=_compensation_metrics)


def _error(mm) -> Optional[float]:
    return mm.get("hysteresis_error_rms") if mm else None


def _compensation_summary(p, m, ref) -> Tuple[str, str, str]:
    return ("-", "hysteresis error RMS "
            f"{fmt((m.get('hysteresis_error_rms') or 0) / UNIT, '{:.3g}')} um"
            + (" (check)" if m.get("check") else ""), "-")


def cuts(m) -> Dict[str, Dict[str, Optional[float]]]:
    """Per design: its hysteresis error, with the identified and the matched compensator, the
    cut (without / with) and how far from the matched case (with / matched) [m, 1]."""
    out = {}
    for name, _ in DESIGNS:
        e0, e1 = _error(m.get(name)), _error(m.get(f"{name}+comp"))
        em = _error(m.get(f"check-matched-{name}"))
        out[name] = {"error": e0, "error_comp": e1, "error_matched": em,
                     "cut": e0 / e1 if e0 and e1 else None,
                     "cut_matched": e0 / em if e0 and em else None,
                     "from_matched": e1 / em if e1 and em else None}
    return out


def _compensation_explain(m, facts) -> List[str]:
    L = [f"- Plant: the Bouc-Wen stack ({STACK}, law 2); compensator: the steady Dahl law "
         f"identified from its loop ({IDENTIFIED}, law 1), u_c within 0-100 V.  The runs "
         "check-* only check the compensator (its model the stack's own law, or that law "
         "scaled)."]
    for name, c in cuts(m).items():
        if c["error"] is None or c["error_comp"] is None:
            continue
        line = (f"- {name}: hysteresis error RMS {c['error'] / UNIT:.3g} um without, "
                f"{c['error_comp'] / UNIT:.3g} um with the identified compensator: cut "
                f"{c['cut']:.3g}x")
        if c["error_matched"]:
            line += (f"; the matched check {c['error_matched'] / UNIT:.3g} um (cut "
                     f"{c['cut_matched']:.3g}x), the identified model's error "
                     f"{c['from_matched']:.3g} times the matched one")
        L.append(line + ".")
    out = [rn for rn, mm in m.items() if mm.get("within_voltage_range") is False]
    L.append("- Every run within the stack's 0-100 V." if not out else
             f"- Outside 0-100 V: {', '.join(out)}.")
    L.append("- Why the identified model stays above the matched case: the steady Dahl law is "
             "not the stack's Bouc-Wen law; fitted to the stack's major loop (0-100 V) it "
             "leaves 12 nm rms (3.7e-4 of the stroke), which the compensated position keeps "
             "(open loop, after the first period).  At the start u_c jumps from 8 V (the "
             "model at rest) to 10.5 V within a step, a kink the extrapolation rings on unless "
             "the start is refined (reproduce's refined-step: hysteresis_error_max 0.09 um, "
             "0.64 um without).  The closed loops "
             "drive smaller loops (u up to 60-71 V) than the one fitted, where the law-1 fit "
             "is worse.  The matched checks' residual is the coupling's: O(h^2) with the "
             "quadratic extrapolation, O(h) in the PID loops (linear), so the PID's matched "
             "case is the least clean (docs/compensation.md).")
    mis = [(rn, _error(mm)) for rn, mm in m.items() if rn.startswith("check-mismatch-")]
    if mis and _error(m.get("open-loop")):
        L.append("- Checks, the matched law scaled: " + "; ".join(
            f"{rn} cut {_error(m['open-loop']) / e:.3g}x" for rn, e in mis if e) + ".")
    return L


def scenario() -> Scenario:
    """The compensation scenario with what the report says of it."""
    return dataclasses.replace(_compensation(), summary=_compensation_summary,
                               explain=_compensation_explain)


SCENARIO = scenario()
