"""Section 4: the sinusoidal identification tests, open loop (the x(u) loops)."""
from __future__ import annotations

from typing import Any, Callable, Dict, Tuple

import numpy as np
from pza_fmu_src.core import paper

from orchestration.engine.system import System
from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import HYSTERESIS_CHOICE, SINE_COUPLING, UNIT


def scenario() -> Scenario:
    """The sinusoidal identification tests of section 4 (1 and 10 Hz, 10 and 50 V peak to
    peak), open loop: the plot is the hysteresis loop x against u."""
    import math

    stop = 2.0

    def build(f: float, vpp: float) -> Callable[[], System]:
        # u = Vpp/2 (1 - cos 2 pi f t): unipolar, from rest, as a piezo amplifier drives it
        u = dg.signal(waveform=4, amplitude=vpp / 2, offset=vpp / 2, frequency=f,
                      phase=-math.pi / 2, start_time=0.0)
        return lambda: dg.open_loop(u, plant={"hysteresis": True},
                                    description=f"open-loop plant, {f:g} Hz {vpp:g} V pp sine")

    runs = [Run(f"{f:g}Hz-{vpp:g}Vpp", build(f, vpp), f"u = {vpp / 2:g} V (1 - cos 2 pi {f:g} t)")
            for f, vpp in paper.SINE_TESTS]
    return Scenario(
        id="sine", title="Sinusoidal identification tests: x(u), a phase-lag loop of the linear "
                         "dynamics (the paper's Dahl force is too weak to show; see 'hysteresis')",
        paper="section 4, eq. 31 (the experiments behind it)", stop_time=stop, step=1e-3,
        coupling="linear+rates",
        runs=runs, windows=[EventWindow("sine", 0.0, stop, "noise", None, 0.0)],
        primary="sine", paper_numbers={},
        paper_claim="The paper identifies M, D, K, T of eq. 31 from 1 Hz and 10 Hz sines of "
                    "10 V and 50 V peak to peak; it shows no loop, so there is no number to "
                    "compare.",
        choices=[HYSTERESIS_CHOICE,
                 Choice("sine form", "u = Vpp/2 (1 - cos 2 pi f t) from t = 0, 2 s recorded "
                        "at 1 ms", "A piezo is driven unipolar from rest; the paper gives "
                        "only the frequencies and the peak-to-peak amplitudes."),
                 SINE_COUPLING],
        guard_bound=1e-3, growth_test=False, events=[], extra_metrics=_sine_travel,
        summary=_sine_summary, plot="loops")


def _sine_travel(t: np.ndarray, x: np.ndarray) -> Dict[str, Any]:
    """Peak-to-peak displacement over the last second (a whole number of periods of the 1 and
    10 Hz sines): how far the actuator travels."""
    last = t >= t[-1] - 1.0
    return {"x_peak_to_peak": float(np.ptp(x[last])) if np.any(last) else None}


def _sine_summary(p, m, ref) -> Tuple[str, str, str]:
    return ("(no loop shown)",
            f"x peak to peak {fmt((m.get('x_peak_to_peak') or 0) / UNIT, '{:.3f}')} um",
            "linear model")


SCENARIO = scenario()
