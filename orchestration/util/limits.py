"""The stated limits of a run and of a sweep, and the checks of times and counts against them.

They are checked before anything is loaded or written, so that a request beyond them is refused
at once (docs/reliability.md, "Limits") instead of failing after minutes, or after asking for
terabytes.  Every check raises :class:`LimitError` (a ``ValueError``) naming the value.
"""
from __future__ import annotations

import math
import os
import stat
from pathlib import Path
from typing import Optional, Tuple, Union

__all__ = ["MAX_STEPS", "MAX_GRID_VALUES", "MAX_SWEEP_POINTS", "INT32_MIN", "INT32_MAX",
           "MAX_INPUT_BYTES", "MAX_TEXT_BYTES", "MAX_WORKERS",
           "LimitError", "InputFileError", "check_times", "check_points", "check_int32",
           "check_input_file", "file_kind", "read_input", "cap_workers"]

#: the most bytes of an input record (a CSV of 10^6 samples of a few columns is ~60 MB)
MAX_INPUT_BYTES = 256 << 20
#: the most bytes of a text input: a check spec, a PARAMS.json, an SSP's .ssd
MAX_TEXT_BYTES = 16 << 20
#: the most worker processes of one command, whatever the cores
MAX_WORKERS = 64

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


class InputFileError(LimitError):
    """An input file that is missing, not a regular file (a FIFO, a device, a folder) or
    larger than its limit; the message names the file."""


def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is that is not a regular file, as a message names it
    ("a folder", "a FIFO (named pipe)", ...): the one wording of the input and output checks."""
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_input_file(path: Union[str, Path], what: str = "",
                     max_bytes: int = MAX_INPUT_BYTES) -> Path:
    """``path`` as an input: a regular file (a symbolic link to one is fine) of at most
    ``max_bytes``.  A FIFO or a device is refused *before* it is opened (opening a FIFO
    blocks until a writer comes; ``/dev/zero`` never ends), so are a folder and a file beyond
    the limit: :class:`InputFileError` naming the path."""
    p = Path(path)
    label = f"{what} {p}".strip()
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise InputFileError(f"{label}: no such file") from None
    except OSError as exc:
        raise InputFileError(f"{label}: cannot be read ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise InputFileError(f"{label}: is {file_kind(st.st_mode)}, not a regular file")
    if st.st_size > max_bytes:
        raise InputFileError(f"{label}: {st.st_size} bytes, more than the limit of {max_bytes}")
    return p


def read_input(path: Union[str, Path], what: str = "",
               max_bytes: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of the input file ``path`` (:func:`check_input_file`), read with the bound
    applied to what is read as well (a file that grows is cut off and refused)."""
    p = check_input_file(path, what, max_bytes)
    fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    try:
        with os.fdopen(fd, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise InputFileError(f"{what} {p}: cannot be read ({exc.strerror})".strip()) from None
    if len(raw) > max_bytes:
        raise InputFileError(f"{what} {p}: more than the limit of {max_bytes} bytes".strip())
    return raw


def cap_workers(requested: int, tasks: int, what: str = "--workers") -> int:
    """The worker processes to start for ``tasks`` independent tasks when ``requested`` were
    asked for: at most one per task and one per core (never more than :data:`MAX_WORKERS`);
    ``requested`` <= 1 is returned as it is (in-process)."""
    if requested <= 1:
        return requested
    cores = os.cpu_count() or 1
    return max(1, min(requested, max(tasks, 1), cores, MAX_WORKERS))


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
