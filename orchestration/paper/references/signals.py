"""The SignalSource waveforms as the references evaluate them (left and right limits at the
edges), independent of the FMU's core."""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

def _at_or_after(t: float, edge: float, side: str) -> bool:
    tol = 1e-9 * max(1.0, abs(edge))
    return t >= edge - tol if side == "right" else t > edge + tol


def signal_value(p: Mapping[str, float], t: float, side: str = "right") -> float:
    """A SignalSource's value at ``t`` (``side``: right or left limit), from the documented
    waveform definitions; the noise follows the documented rule of the catalogue (variance
    noise_power/sample_time, sample k drawn from ``numpy.random.default_rng([seed, k])``)."""
    w = int(p["waveform"])
    off, amp, t0 = p["offset"], p["amplitude"], p["start_time"]
    if w == 0:
        return off + amp
    if w == 1:
        return off + amp if _at_or_after(t, t0, side) else off
    if w == 2:
        on = _at_or_after(t, t0, side) and not _at_or_after(t, t0 + p["width"], side)
        return off + amp if on else off
    if w == 3:
        if not _at_or_after(t, t0, side):
            return off
        ts = p["sample_time"]
        k = (t - t0) / ts
        kk = int(math.floor(k + 1e-9)) if side == "right" else int(math.ceil(k - 1e-9)) - 1
        kk = max(kk, 0)
        n = float(np.random.default_rng([int(p["seed"]), kk]).standard_normal())
        return off + math.sqrt(p["noise_power"] / ts) * n
    if w == 4:
        if not _at_or_after(t, t0, side):
            return off
        return off + amp * math.sin(2 * math.pi * p["frequency"] * (t - t0) + p["phase"])
    raise ValueError(f"unknown waveform {w}")


def signal_values(p: Mapping[str, float], times, side: str = "right") -> np.ndarray:
    """:func:`signal_value` on an array of times (the same rules, evaluated with numpy: the
    reference needs every source on its whole grid, 10^5 points and more)."""
    t = np.asarray(times, dtype=float)
    w = int(p["waveform"])
    off, amp, t0 = p["offset"], p["amplitude"], p["start_time"]

    def after(edge: float) -> np.ndarray:
        tol = 1e-9 * max(1.0, abs(edge))
        return t >= edge - tol if side == "right" else t > edge + tol

    if w == 0:
        return np.full(t.shape, off + amp)
    if w == 1:
        return np.where(after(t0), off + amp, off)
    if w == 2:
        return np.where(after(t0) & ~after(t0 + p["width"]), off + amp, off)
    if w == 3:
        on = after(t0)
        out = np.full(t.shape, float(off))
        if not on.any():
            return out
        ts = p["sample_time"]
        k = (t[on] - t0) / ts
        kk = np.floor(k + 1e-9) if side == "right" else np.ceil(k - 1e-9) - 1
        kk = np.maximum(kk, 0).astype(np.int64)
        samples, index = np.unique(kk, return_inverse=True)
        draws = np.array([np.random.default_rng([int(p["seed"]), int(q)]).standard_normal()
                          for q in samples])
        out[on] = off + math.sqrt(p["noise_power"] / ts) * draws[index]
        return out
    if w == 4:
        wave = off + amp * np.sin(2 * math.pi * p["frequency"] * (t - t0) + p["phase"])
        return np.where(after(t0), wave, off)
    raise ValueError(f"unknown waveform {w}")
