r"""Test signals of the paper's experiments: constant, step, pulse, band-limited white noise, sine.

Every waveform is a pure function of time and the parameters, so a source has no state but the
time, and any communication step gives the same values at the same times.

=========  ==============  =====================================================================
waveform   name            y(t)
=========  ==============  =====================================================================
0          constant        offset + amplitude, for all t
1          step            offset for t < start_time; offset + amplitude for t >= start_time
2          pulse           offset + amplitude for start_time <= t < start_time + width, else
                           offset (the paper's "impulse of width 20 at t = 20": start_time = 20,
                           width = 20, amplitude = 1)
3          noise           band-limited white noise as Simulink's block: offset for
                           t < start_time, then offset + sqrt(noise_power / sample_time) * N_k,
                           N_k ~ N(0, 1) held on [start_time + k Ts, start_time + (k+1) Ts)
                           (Ts = sample_time); amplitude is not used
4          sine            offset for t < start_time, then
                           offset + amplitude * sin(2 pi frequency (t - start_time) + phase)
=========  ==============  =====================================================================

Event edges (start_time, start_time + width, start_time + k * sample_time) are right-continuous:
at the edge the signal has its value after the edge.  A master computes its communication
points as ``t0 + n * h`` and an FMU sees ``t + h``; neither is exactly the edge in floating point
(``399 * 0.1 + 0.1 = 40.00000000000001``).  A time within :func:`snap_tolerance` =
1e-9 * max(1 s, |edge|) of an edge is therefore taken to be *at* the edge.

The noise sample ``N_k`` is drawn from ``numpy.random.default_rng([seed, k])``: a fresh generator
seeded from the pair (seed, sample index) through NumPy's ``SeedSequence``.  The sequence is
reproducible, random access (no generator state to carry, save or restore), independent of the
communication step, and different for a different seed.
"""
from __future__ import annotations

import math
from enum import IntEnum
from typing import Optional, Tuple

import numpy as np

from .delay import SNAP_RELATIVE, snap_tolerance
from .paper import NOISE_SAMPLE_TIME, NOISE_SEED

__all__ = ["Waveform", "SignalSourceCore", "noise_sample", "snap_tolerance", "SNAP_RELATIVE"]


class Waveform(IntEnum):
    """The ``waveform`` parameter of a signal source."""

    CONSTANT = 0
    STEP = 1
    PULSE = 2
    NOISE = 3
    SINE = 4


def noise_sample(seed: int, index: int) -> float:
    """The standard normal sample number ``index`` (>= 0) of the noise with ``seed`` (>= 0)."""
    return float(np.random.default_rng([int(seed), int(index)]).standard_normal())


def _at_or_after(t: float, edge: float) -> bool:
    """``t >= edge``, with a time within the snap tolerance of the edge counting as at it."""
    return t >= edge - snap_tolerance(edge)


class SignalSourceCore:
    """A test signal ``y(t)``; see the module docstring for the waveforms and edge convention.

    Parameters
    ----------
    waveform : int or Waveform
        0 constant, 1 step, 2 pulse, 3 band-limited white noise, 4 sine.
    amplitude, offset : float
        Level added to ``offset`` when the signal is "on" (and the sine's amplitude).
    start_time : float
        Step time, pulse start, noise and sine start [s].
    width : float
        Pulse width [s], >= 0.
    frequency : float
        Sine frequency [Hz], >= 0.
    phase : float
        Sine phase [rad] at ``start_time``.
    noise_power : float
        Height of the noise's power spectral density (Simulink's "noise power"), >= 0.
    sample_time : float
        Noise sample (hold) time [s], > 0.
    seed : int
        Noise seed, >= 0.
    """

    def __init__(self, waveform: int = Waveform.STEP, amplitude: float = 1.0, offset: float = 0.0,
                 start_time: float = 0.0, width: float = 1.0, frequency: float = 1.0,
                 phase: float = 0.0, noise_power: float = 0.1,
                 sample_time: float = NOISE_SAMPLE_TIME, seed: int = NOISE_SEED):
        try:
            self.waveform = Waveform(int(waveform))
        except ValueError:
            raise ValueError(f"waveform = {waveform!r} is invalid: must be one of "
                             + ", ".join(f"{w.value} ({w.name.lower()})" for w in Waveform)) from None
        values = dict(amplitude=amplitude, offset=offset, start_time=start_time, width=width,
                      frequency=frequency, phase=phase, noise_power=noise_power,
                      sample_time=sample_time)
        for name, value in values.items():
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f"{name} = {value!r} is invalid: must be finite")
            setattr(self, name, value)
        for name in ("width", "frequency", "noise_power"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} = {getattr(self, name)!r} is invalid: must be >= 0")
        if not self.sample_time > 0.0:
            raise ValueError(f"sample_time = {self.sample_time!r} s is invalid: must be > 0")
        if int(seed) != seed or seed < 0:
            raise ValueError(f"seed = {seed!r} is invalid: must be an integer >= 0")
        self.seed = int(seed)
        self.end_time = self.start_time + self.width
        self.noise_gain = math.sqrt(self.noise_power / self.sample_time)
        self._omega = 2.0 * math.pi * self.frequency
        self._noise_cache: Tuple[int, float] = (-1, 0.0)  # (sample index, sample): derived data
        self._evaluate = {
            Waveform.CONSTANT: self._constant,
            Waveform.STEP: self._step,
            Waveform.PULSE: self._pulse,
            Waveform.NOISE: self._noise,
            Waveform.SINE: self._sine,
        }[self.waveform]

    def __call__(self, t: float) -> float:
        """The signal at time ``t`` [s]."""
        return self._evaluate(t)

    # ------------------------------------------------------------------ waveforms
    def _constant(self, t: float) -> float:
        return self.offset + self.amplitude

    def _step(self, t: float) -> float:
        return self.offset + self.amplitude if _at_or_after(t, self.start_time) else self.offset

    def _pulse(self, t: float) -> float:
        on = _at_or_after(t, self.start_time) and not _at_or_after(t, self.end_time)
        return self.offset + self.amplitude if on else self.offset

    def _sine(self, t: float) -> float:
        if not _at_or_after(t, self.start_time):
            return self.offset
        return self.offset + self.amplitude * math.sin(self._omega * (t - self.start_time) + self.phase)

    def noise_index(self, t: float) -> Optional[int]:
        """Index k of the noise sample held at ``t`` (None before ``start_time``)."""
        if not _at_or_after(t, self.start_time):
            return None
        x = (t - self.start_time) / self.sample_time
        k = round(x)
        edge = self.start_time + k * self.sample_time
        if not (k >= 0 and abs(t - edge) <= snap_tolerance(edge)):
            k = math.floor(x)
        return max(int(k), 0)

    def _noise(self, t: float) -> float:
        k = self.noise_index(t)
        if k is None:
            return self.offset
        cached_k, value = self._noise_cache
        if k != cached_k:
            value = self.noise_gain * noise_sample(self.seed, k)
            self._noise_cache = (k, value)
        return self.offset + value
