r"""Exact transport delay of a signal known by its samples at communication points.

The block implements

.. math::

    y(t) = \begin{cases} y_\mathrm{start} & t < t_0 + T_d \\ u(t - T_d) & t \ge t_0 + T_d \end{cases}

for any delay :math:`T_d \ge 0` (including 0 and delays shorter than one communication step) and
any sequence of communication steps.  A co-simulation block sees its input only as samples at the
communication points, so "exact" means: exact to round-off for inputs that are linear between
communication points.  Between samples the input is taken to be the straight line through them,
and :math:`u(t - T_d)` is the linear interpolation of the stored samples.

Call sequence (Gauss-Seidel or Jacobi master)::

    set u(t_n); get y(t_n); doStep(t_n, h); set u(t_n+1); get y(t_n+1); doStep(t_n+1, h') ...

* :meth:`TransportDelayCore.step` (``doStep(t_n, h)``) commits the input at the start of the step,
  ``(t_n, u(t_n))``, to the buffer: it is the sample of the input at ``t_n``;
* :meth:`TransportDelayCore.output` gives ``y(t)`` at the current communication point from the
  committed samples *and* the current input ``u(t)``, which is the sample at ``t`` not yet
  committed.  When :math:`T_d` is shorter than the step just taken, ``t - T_d`` lies inside that
  step and the output needs ``u(t)``: the output depends directly on the input.  With
  :math:`T_d = 0` the output *is* the current input.

Memory is bounded by the delay: after a commit at ``t_n`` the buffer keeps the last sample at or
before ``t_n+1 - T_d`` (the left end of the interval that the next outputs interpolate in) and the
samples after it, at most :math:`T_d / h_\min + 2` samples.

Event-time convention (the same as the signal sources'): a delayed time ``t - T_d`` within
:func:`snap_tolerance` = 1e-9 * max(1 s, |t_k|) of a sample time ``t_k`` is taken to be ``t_k``.
So the switch from ``y_start`` to ``u(t_0)`` happens at ``t = t_0 + T_d`` as computed in floating
point by the master (``t0 + n * h``, or ``t + h`` repeated), and a delay that is a multiple of the
step reproduces the input samples exactly (a delayed step is a clean step, without a 1e-13 ramp
sample from round-off in ``t - T_d``).  Away from the samples (farther than the tolerance) the
output is the plain linear interpolation.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Any, Deque, Dict, Optional, Tuple

__all__ = ["TransportDelayCore", "snap_tolerance", "SNAP_RELATIVE"]

#: relative tolerance within which a time is taken to be at an event edge
SNAP_RELATIVE = 1e-9


def snap_tolerance(edge: float) -> float:
    """Distance within which a time counts as *at* ``edge``: 1e-9 * max(1 s, |edge|)."""
    return SNAP_RELATIVE * max(1.0, abs(edge))


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} is invalid: must be finite")
    return value


def _interpolate(tau: float, ta: float, ua: float, tb: float, ub: float) -> float:
    """u(tau) on the line through (ta, ua) and (tb, ub), ta <= tau <= tb; a tau within the snap
    tolerance of an end gives that end's sample exactly."""
    if tau - ta <= snap_tolerance(ta):
        return ua
    if tb - tau <= snap_tolerance(tb):
        return ub
    return ua + (ub - ua) * ((tau - ta) / (tb - ta))


class TransportDelayCore:
    """Transport delay ``y(t) = u(t - delay)`` over a bounded buffer of input samples.

    Parameters
    ----------
    delay : float
        The delay :math:`T_d` [s], finite and >= 0.
    y_start : float
        The output before :math:`t_0 + T_d` (:math:`t_0`: time of the first committed sample).
    """

    def __init__(self, delay: float, y_start: float = 0.0):
        delay = _finite("delay", delay)
        if delay < 0.0:
            raise ValueError(f"delay = {delay!r} s is invalid: must be >= 0")
        self.delay = delay
        self.y_start = _finite("y_start", y_start)
        self._samples: Deque[Tuple[float, float]] = deque()
        self._t_start: Optional[float] = None

    # ------------------------------------------------------------------ stepping
    def step(self, t: float, h: float, u: float) -> None:
        """``doStep(t, h)``: commit the input ``u`` at the step's start ``t``; prune the buffer."""
        u = _finite("u", u)
        samples = self._samples
        if samples and not t > samples[-1][0]:
            raise ValueError(f"step from t = {t!r} s: the input was already sampled at "
                             f"t = {samples[-1][0]!r} s (time must increase)")
        if self._t_start is None:
            self._t_start = float(t)
        samples.append((float(t), u))
        # the outputs from now on are at times >= t + h, i.e. at delayed times >= threshold
        threshold = (t + h) - self.delay
        while len(samples) >= 2 and samples[1][0] <= threshold:
            samples.popleft()

    def output(self, t: float, u: float) -> float:
        """``y(t)`` at the current communication point ``t``, given the current input ``u(t)``."""
        delay = self.delay
        if delay == 0.0:
            return u
        samples = self._samples
        t_start = self._t_start
        if t_start is None:  # no sample yet: t is the start time, and t - delay < t0
            return self.y_start
        tau = t - delay
        if tau < t_start:
            if t_start - tau > snap_tolerance(t_start):
                return self.y_start
            tau = t_start
        # find the last sample at or before tau; the interval ends at the next sample, or at the
        # current input (t, u) when tau is after the last committed sample.  After the pruning in
        # step() this loop stops at the first or second sample.
        prev = None
        for ts, us in samples:
            if ts > tau:
                if prev is None:  # older than the buffer: only after an inconsistent master
                    return us
                return _interpolate(tau, prev[0], prev[1], ts, us)
            prev = (ts, us)
        return _interpolate(tau, prev[0], prev[1], t, u)

    # ------------------------------------------------------------------ introspection, state
    def __len__(self) -> int:
        """Number of samples held in the buffer."""
        return len(self._samples)

    @property
    def t_start(self) -> Optional[float]:
        """Time of the first committed sample (None before the first step)."""
        return self._t_start

    def get_state(self) -> Dict[str, Any]:
        """The buffer as JSON-able data: the sample times and values as two flat lists of
        floats (a master that rolls back saves the state at every step, and the FMU copies
        flat float lists in one slice, a list of pairs element by element)."""
        samples = self._samples
        return {"t_start": self._t_start, "times": [s[0] for s in samples],
                "values": [s[1] for s in samples]}

    def set_state(self, state: Dict[str, Any]) -> None:
        """Restore what :meth:`get_state` returned (also the older ``samples`` pairs)."""
        t_start = state["t_start"]
        self._t_start = None if t_start is None else float(t_start)
        if "samples" in state:
            self._samples = deque((float(ts), float(us)) for ts, us in state["samples"])
        else:
            self._samples = deque(zip(map(float, state["times"]), map(float, state["values"])))
