"""The ``compensation`` scenario: inverse Dahl feedforward (HysteresisCompensator) on a
realistic actuator, open loop and in closed loop (issue 14, issue 23 item 6)."""
from __future__ import annotations

import dataclasses

from typing import Callable, Dict, List, Optional, Tuple

from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import SINE_COUPLING, UNIT
from orchestration.paper.scenarios.hysteresis import (limit_metrics, realistic_plant,
                                                       with_stack_range)
from orchestration.engine.system import System


#: compensator model mismatch: its b1 x (1 - m), a1 and a2 x (1 + m)
MISMATCH = (0.1, 0.3)


def compensator_parameters(mismatch: float = 0.0) -> Dict[str, float]:
    """The compensator's model: the realistic actuator, off by ``mismatch`` (see MISMATCH)."""
    p = realistic_plant()
    p["b1"] *= 1.0 - mismatch
    p["a1"] *= 1.0 + mismatch
    p["a2"] *= 1.0 + mismatch
    return p


def _compensation_metrics(run, system, result, again):
    import numpy as np

    off = {"plant.hysteresis": False}
    if any(c.name == "compensator" for c in system.components):
        off.update({"compensator.b1": 0.0, "compensator.b0": 0.0})  # u_c = u
    lin = again(off)
    x = np.asarray(result.get("plant.x"))
    x0 = np.interp(result.time, lin.time, np.asarray(lin.get("plant.x")))
    err = float(np.sqrt(np.mean((x - x0) ** 2)))
    return {"hysteresis_error_rms": err,
            "hysteresis_error_rms_relative": err / float(np.ptp(x0)) if np.ptp(x0) else None,
            **limit_metrics(system, result)}


def _compensation() -> Scenario:
    import math

    stop = 20.0
    f = 0.1
    u = dg.signal(waveform=4, amplitude=50.0, offset=50.0, frequency=f, phase=-math.pi / 2,
                  start_time=0.0)
    r = dg.signal(waveform=4, amplitude=15.0 * UNIT, offset=15.0 * UNIT, frequency=f,
                  phase=-math.pi / 2, start_time=0.0)

    def plant() -> Dict[str, object]:
        p: Dict[str, object] = {"hysteresis": True}
        p.update(realistic_plant())
        return p

    def open_loop(comp: Optional[float]) -> Callable[[], System]:
        def make() -> System:
            s = dg.open_loop(u, plant=plant(), description="open-loop realistic actuator, "
                             "0.1 Hz sine 0-100 V (the linear design: x = T u / K)")
            return s if comp is None else dg.with_compensator(s, compensator_parameters(comp))
        return make

    def mimc(comp: Optional[float]) -> Callable[[], System]:
        def make() -> System:
            s = with_stack_range(dg.closed_loop(
                "MIMC", plant=plant(), reference=r,
                description="M-IMC (eq. 8) on the realistic actuator, r = 15 um "
                "(1 - cos 2 pi 0.1 t), u within the stack's range"))
            return s if comp is None else dg.with_compensator(s, compensator_parameters(comp))
        return make

    runs = [Run("open-loop", open_loop(None)), Run("open-loop+comp", open_loop(0.0))]
    runs += [Run(f"open-loop+comp-{int(m * 100)}%", open_loop(m)) for m in MISMATCH]
    runs += [Run("MIMC", mimc(None)), Run("MIMC+comp", mimc(0.0))]
    runs += [Run(f"MIMC+comp-{int(m * 100)}%", mimc(m)) for m in MISMATCH]
    return Scenario(
        id="compensation", title="Inverse Dahl feedforward on the realistic actuator",
        paper="beyond the paper", stop_time=stop, step=0.02, runs=runs,
        coupling="linear+rates",
        windows=[EventWindow("sine", 0.0, stop, "noise", None, 0.0)], primary="sine",
        paper_numbers={},
        paper_claim="The paper compensates nothing; hysteresis is left to the feedback.",
        choices=[Choice("compensator", "HysteresisCompensator between the command (open loop) "
                        "or the controller (MIMC) and the plant, its model the realistic "
                        "preset; mismatch m: its b1 x (1 - m), a1 and a2 x (1 + m)",
                        "u_c = u + F_h/T of the model's own linear response makes the plant "
                        "follow the linear design; a mismatched model cancels part of F_h."),
                 Choice("metric", "hysteresis_error_rms: RMS over the run of plant.x minus "
                        "plant.x of the same diagram with hysteresis off and the compensator "
                        "passing u through",
                        "The part of the error that hysteresis causes, whatever the design's "
                        "own tracking error."),
                 Choice("step", "20 s (two periods) at 20 ms", "With the first-order hold the "
                        "errors with and without compensator agree with those of a 0.1 ms run "
                        "to a small fraction of themselves; the matched compensator's residual "
                        "is the hold's and falls as h^2 (docs/hysteresis.md, section 4, has "
                        "the figures)."),
                 SINE_COUPLING],
        guard_bound=1e-3, growth_test=False, events=[],
        run_metrics=_compensation_metrics)


def _compensation_summary(p, m, ref) -> Tuple[str, str, str]:
    return ("-", "hysteresis error RMS "
            f"{fmt((m.get('hysteresis_error_rms') or 0) / UNIT, '{:.3g}')} um", "-")


def _compensation_explain(m, facts) -> List[str]:
    base = {rn: mm.get("hysteresis_error_rms") for rn, mm in m.items()}
    L = ["- The compensator adds F_h/T of its own model along its linear model's path; with a "
         "matched model the plant follows the linear design but for the first-order hold of "
         "u_c between the communication points, whose residual falls as h^2 "
         "(docs/hysteresis.md): the matched cut measures the step, not the compensator."]
    for rn, e in base.items():
        ref_run = rn.split("+")[0]
        if "+" in rn and e and base.get(ref_run):
            L.append(f"- {rn}: hysteresis error RMS {e / UNIT:.3g} um, {base[ref_run] / e:.3g} "
                     f"times less than {ref_run} ({base[ref_run] / UNIT:.3g} um).")
    return L


def scenario() -> Scenario:
    """The compensation scenario with what the report says of it."""
    return dataclasses.replace(_compensation(), summary=_compensation_summary,
                               explain=_compensation_explain)


SCENARIO = scenario()
