"""The event roles of this project's FMUs, as the master needs them (its engine names none).

Imported by :mod:`orchestration` itself, so every use of the master sees them:

* ``SignalSource``: its edges by waveform (step and sine start, pulse start and end, every
  sample time of the band-limited noise);
* ``TransportDelay``: replays its input ``delay`` later and stores its input at doStep as the
  sample at the step's start;
* ``SmithPredictorMIMC``: replays its own output ``model_delay`` later (its internal model).
"""
from __future__ import annotations

import math
from typing import Callable, List

from orchestration.master.events import MAX_BREAKPOINTS, ROLES
from pza_fmu_src.core.signals import Waveform


def signal_source_edges(value: Callable[[str], float], start: float, stop: float) -> List[float]:
    """The times at which a SignalSource's output jumps or kinks (may lie outside the span)."""
    wave = int(value("waveform"))
    t0 = value("start_time")
    if wave in (Waveform.STEP, Waveform.SINE):
        return [t0]
    if wave == Waveform.PULSE:
        return [t0, t0 + value("width")]
    if wave == Waveform.NOISE:
        ts = value("sample_time")
        k0 = max(0, math.ceil((start - t0) / ts - 1e-9))
        n = int(math.floor((stop - t0) / ts + 1e-9)) - k0 + 1
        return [t0 + k * ts for k in range(k0, k0 + min(max(n, 0), MAX_BREAKPOINTS))]
    return []


ROLES.source("SignalSource", signal_source_edges)
ROLES.delay("TransportDelay", "delay", samples_input=True)
ROLES.delay("SmithPredictorMIMC", "model_delay")
