"""The stated limits of a run and of a sweep, and the checks of times and counts against them.

They are checked before anything is loaded or written, so that a request beyond them is refused
at once (docs/reliability.md, "Limits") instead of failing after minutes, or after asking for
terabytes.  Every check raises :class:`LimitError` (a ``ValueError``) naming the value.
"""
from __future__ import annotations

import math
from typing import Optional, Tuple

__all__ = ["MAX_STEPS", "MAX_GRID_VALUES", "MAX_SWEEP_POINTS", "INT32_MIN", "INT32_MAX",
           "LimitError", "check_times", "check_points", "check_int32"]

#: the most communication steps of one run (100 times the longest paper scenario at its own
#: step; a recorded Real column of this length is 80 MB)
MAX_STEPS = 10_000_000
#: the most values of one ``--grid`` axis
MAX_GRID_VALUES = 100_000
#: the most points of one sweep (grid product times samples)
MAX_SWEEP_POINTS = 1_000_000
#: the range of an FMI 2.0 ``fmi2Integer`` (a C ``int``: 32 bits)
INT32_MIN, INT32_MAX = -2**31, 2**31 - 1


class LimitError(ValueError):
    """A time, step or count outside what a run or sweep accepts; the message names it."""


def _number(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise LimitError(f"{what} = {value!r} is not a number") from None
    if not math.isfinite(v):
        raise LimitError(f"{what} = {value!r} must be finite")
    return v


def check_times(step: Optional[float], stop: Optional[float], start: float = 0.0, *,
                max_steps: int = MAX_STEPS, step_name: str = "--step",
                stop_name: str = "--stop") -> Tuple[Optional[float], Optional[float]]:
    """Check a step and a stop time given by a user (None: not given, the default applies).

    Parameters
    ----------
    step, stop : the communication step and the stop time [s], or None.
    start : the start time [s].
    max_steps : the most steps the two may ask for together.
    step_name, stop_name : how the message calls them (the command line's options).

    Returns
    -------
    ``(step, stop)`` as floats (None kept).  Raises :class:`LimitError` when the step is not
    > 0 and finite, the stop time not finite and after ``start``, the step longer than the
    run, or the step count above ``max_steps``.
    """
    h = None if step is None else _number(step, step_name)
    t = None if stop is None else _number(stop, stop_name)
    if h is not None and not h > 0:
        raise LimitError(f"{step_name} = {step!r} s must be > 0 (a communication step)")
    if t is not None and not t > start:
        raise LimitError(f"{stop_name} = {stop!r} s must be after the start time {start!r} s")
    if h is not None and t is not None:
        check_steps(h, t, start, max_steps=max_steps, step_name=step_name, stop_name=stop_name)
    return h, t


def check_steps(step: float, stop: float, start: float = 0.0, *, max_steps: int = MAX_STEPS,
                step_name: str = "step", stop_name: str = "stop time") -> int:
    """The number of steps from ``start`` to ``stop``; a step longer than the run, or more
    than ``max_steps`` steps, is a :class:`LimitError`."""
    span = stop - start
    if step > span * (1 + 1e-12):
        raise LimitError(f"{step_name} = {step!r} s is longer than the run ({stop_name} "
                         f"{stop!r} s after a start at {start!r} s): not one step would end "
                         "inside it")
    n = span / step
    if not n <= max_steps:
        raise LimitError(f"{stop_name} {stop!r} s at {step_name} {step!r} s is {n:.4g} steps, "
                         f"more than the limit of {max_steps} (docs/reliability.md)")
    return int(round(n))


def check_points(n: int, what: str = "the sweep", limit: int = MAX_SWEEP_POINTS) -> int:
    """``n`` if it is at most ``limit``, else a :class:`LimitError` naming ``what``."""
    if n > limit:
        raise LimitError(f"{what} has {n} points, more than the limit of {limit} "
                         "(docs/reliability.md)")
    return n


def check_int32(value: int, what: str) -> int:
    """An ``fmi2Integer`` value: ``value`` if within 32 bits, else a :class:`LimitError`."""
    if not INT32_MIN <= value <= INT32_MAX:
        raise LimitError(f"{what} = {value!r} does not fit an FMI Integer (32 bits: "
                         f"{INT32_MIN} .. {INT32_MAX})")
    return value
