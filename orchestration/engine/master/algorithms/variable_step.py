"""The variable step: adaptive substeps with step-doubling error control and roll-back."""
from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

from orchestration.engine.master.algorithms.base import Algorithm, make_algorithm, register
from orchestration.engine.master.algorithms.gauss_seidel import GaussSeidel
from orchestration.engine.master.events import ROLES, breakpoints, source_edges
from orchestration.engine.master.execution import Execution, RunError, real_reader
from orchestration.engine.system import SystemDescriptionError, split_name


@register
class VariableStep(Algorithm):
    """Adaptive substeps within each communication interval, with step-doubling error control
    and roll-back through the FMU states (fmi2GetFMUstate/fmi2SetFMUstate).

    Asked to go from ``t`` to ``t + H``, it takes substeps ``dt <= H`` of the ``base``
    algorithm.  For each it saves every FMU state, makes one step of ``dt`` and, from the saved
    state, two of ``dt/2``.  The error is the larger of the difference of the two results (each
    output relative to the largest magnitude it has had, at least its ``scales`` entry) and,
    for the outputs that feed a delay that samples its input (``dense``), a quarter of the
    distance of the midpoint value from the mean of the ends (the error of the straight line
    the delay replays later).  At most ``tolerance``: the two half steps are kept; otherwise
    the substep is retried smaller.  The next ``dt`` is ``dt * 0.9 sqrt(tolerance/err)``
    (within ``[dt/5, 2 dt]``, ``[h_min, min(H, h_max)]``, on the ladder ``H/2^k``).  Substeps
    end on the output points and on the breakpoints (:func:`~orchestration.engine.master.events.breakpoints`),
    and restart there with ``h_restart``.

    Parameters
    ----------
    tolerance : float
        The accepted local error, relative to each output's size (> 0).
    h_min : float
        The smallest substep [s]; a substep this small is accepted whatever its error.
    h_init : float or None
        The first substep [s] (default: the communication step).
    base : str, Algorithm or None
        The fixed-step algorithm of the substeps; default Gauss-Seidel in the exact-delay order.
    h_max : float or None
        The largest substep [s] (default: the communication step).
    breakpoints : bool or sequence of float
        True: the sources' edges and their echoes through the delays; False: none; or the times.
    h_restart : float
        The substep after a breakpoint [s].
    dense : bool
        Control the error of the line a delay replays (see above).
    scales : mapping of str to float or None
        ``{"instance.output": size}``: the size an output's error is measured against while it
        is still near zero.

    Notes
    -----
    ``stats`` counts the accepted and rejected substeps and the FMU sweeps (one sweep = every
    instance stepped once) they cost.
    """

    #: substeps in a row at ``h_min`` whose error is above the tolerance before the run stops
    MAX_FORCED = 100
    #: the smallest tolerance accepted: 100 times the double's relative round-off
    SMALLEST_TOLERANCE = 100 * 2.0 ** -52

    name = "variable-step"
    summary = "adaptive substeps with step-doubling error control and roll-back (--tolerance)"

    def __init__(self, tolerance: float = 1e-4, h_min: float = 1e-6,
                 h_init: Optional[float] = None, base: Union[None, str, Algorithm] = None,
                 h_max: Optional[float] = None,
                 breakpoints: Union[bool, Sequence[float]] = True,
                 h_restart: float = 1e-4, dense: bool = True,
                 scales: Optional[Mapping[str, float]] = None):
        if not (tolerance > 0 and math.isfinite(tolerance)):
            raise ValueError(f"tolerance = {tolerance!r} must be > 0 and finite")
        if tolerance < self.SMALLEST_TOLERANCE:
            raise ValueError(f"tolerance = {tolerance!r} cannot be met: it is below "
                             f"{self.SMALLEST_TOLERANCE!r}, a hundred times the relative "
                             "round-off of a double")
        if not (h_min > 0 and math.isfinite(h_min)):
            raise ValueError(f"h_min = {h_min!r} s must be > 0 and finite")
        if not (h_restart > 0 and math.isfinite(h_restart)):
            raise ValueError(f"h_restart = {h_restart!r} s must be > 0 and finite")
        self.tolerance = float(tolerance)
        self.h_min = float(h_min)
        self.h_init = h_init
        self.h_max = h_max
        self.h_restart = float(h_restart)
        self.dense = bool(dense)
        self.scales = {str(k): float(v) for k, v in (scales or {}).items()}
        for k, v in self.scales.items():
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"scales[{k!r}] = {v!r} must be > 0 and finite")
        self.breakpoints = breakpoints if isinstance(breakpoints, bool) else \
            sorted(float(t) for t in breakpoints)
        self._base = None if base is None else make_algorithm(base)
        self.base = self._base
        if isinstance(self.base, VariableStep):
            raise ValueError("the base of a variable-step algorithm must be a fixed-step one")

    def prepare(self, execution: Execution) -> None:
        self.execution = execution
        # the default base is made for each run: its order is the system's
        self.base = self._base or GaussSeidel(order="exact-delay")
        self.base.prepare(execution)
        sources: List[str] = []
        for con in execution.system.connections:
            if con.src not in sources and execution.graph.variable(con.src).type == "Real":
                sources.append(con.src)
        groups: Dict[str, List[str]] = {}
        for name in sources:
            inst, var = split_name(name)
            groups.setdefault(inst, []).append(name)
        self.sources = [n for names in groups.values() for n in names]  # in reading order
        self._reads = [real_reader(execution.slaves[inst],
                                   [execution.vr(*split_name(n)) for n in names])
                       for inst, names in groups.items()]
        delayed_inputs = {c.dst for c in execution.system.connections
                          if ROLES.samples_input(
                              execution.system.component(c.dst_port[0]).model)}
        self._dense = [j for j, n in enumerate(self.sources)
                       if any(c.src == n and c.dst in delayed_inputs
                              for c in execution.system.connections)] if self.dense else []
        unknown = sorted(set(self.scales) - set(self.sources))
        if unknown:
            raise SystemDescriptionError(
                f"VariableStep scales: {', '.join(unknown)} not among the connected outputs "
                f"({', '.join(self.sources)})")
        # the peaks start at the given scales: the error is relative to max(peak, scale)
        self.peak = [self.scales.get(n, 0.0) for n in self.sources]
        self._now = self._read()
        if self.breakpoints is True:
            stop = execution.stop_time
            self._bps = breakpoints(execution, stop) if stop is not None else \
                source_edges(execution, math.inf)
        elif self.breakpoints is False:
            self._bps = []
        else:
            self._bps = list(self.breakpoints)
        self._bp_next = 0
        self._forced = 0
        self.dt = self.h_init
        self._skip_breakpoints(execution.start_time)
        self.stats = {"accepted": 0, "rejected": 0, "sweeps": 0, "min_step": math.inf,
                      "max_step": 0.0, "breakpoints": len(self._bps)}

    def _skip_breakpoints(self, t: float) -> bool:
        """Move past the breakpoints at or before ``t``; True if one was at ``t``."""
        bps, i, hit = self._bps, self._bp_next, False
        while i < len(bps) and bps[i] <= t + 1e-9 * max(1.0, abs(t)):
            hit = hit or bps[i] >= t - 1e-9 * max(1.0, abs(t))
            i += 1
        self._bp_next = i
        if hit:
            self.dt = min(self.dt, self.h_restart) if self.dt else self.h_restart
        return hit

    def _read(self) -> List[float]:
        out: List[float] = []
        for read in self._reads:
            out.extend(read())
        return out

    def _error(self, a: Sequence[float], b: Sequence[float]) -> float:
        err = 0.0
        peak = self.peak
        for j, (x, y) in enumerate(zip(a, b)):
            m = max(peak[j], abs(x), abs(y))
            if m > 0.0:
                err = max(err, abs(x - y) / m)
        return err

    def _dense_error(self, start: Sequence[float], mid: Sequence[float],
                     end: Sequence[float]) -> float:
        err = 0.0
        peak = self.peak
        for j in self._dense:
            m = max(peak[j], abs(start[j]), abs(mid[j]), abs(end[j]))
            if m > 0.0:
                err = max(err, 0.25 * abs(mid[j] - 0.5 * (start[j] + end[j])) / m)
        return err

    def step(self, t: float, h: float) -> float:
        ex, base, stats = self.execution, self.base, self.stats
        t_end = t + h
        h_top = min(h, self.h_max) if self.h_max else h
        dt = min(self.dt or h_top, h_top)
        tcur = t
        bps = self._bps
        eps = 1e-12 * max(1.0, abs(t_end))
        while True:
            if t_end - tcur <= eps:
                break
            target = t_end
            if self._bp_next < len(bps) and bps[self._bp_next] < t_end - eps:
                target = bps[self._bp_next]
            left = target - tcur
            # substeps from the ladder h/2^k, so that the FMUs' cached discretizations of
            # each step size are reused
            dt = h / 2.0 ** max(0, math.ceil(math.log2(h / dt) - 1e-9))
            last = dt >= left * (1 - 1e-9)
            step = left if last else dt
            states = ex.get_states()
            try:
                base.step(tcur, step)
                whole = self._read()
                ex.set_states(states)
                half = 0.5 * step
                base.step(tcur, half)
                mid = self._read() if self._dense else None
                base.step(tcur + half, step - half if last else half)
                halves = self._read()
                stats["sweeps"] += 3
                err = self._error(whole, halves)
                if mid is not None:
                    err = max(err, self._dense_error(self._now, mid, halves))
                accept = err <= self.tolerance
                if not accept and step <= self.h_min:
                    # at h_min the step is taken whatever its error (an edge's kick), but not
                    # for ever: a tolerance that cannot be met stops the run
                    self._forced += 1
                    if self._forced > self.MAX_FORCED:
                        raise RunError(
                            f"variable-step: the tolerance {self.tolerance!r} cannot be met "
                            f"above the minimum step h_min = {self.h_min!r} s: "
                            f"{self._forced} substeps in a row at h_min, the last with an "
                            f"error of {err:.3g} at t = {tcur!r} s")
                    accept = True
                elif accept:
                    self._forced = 0
                if not accept:
                    ex.set_states(states)
            finally:
                ex.free_states(states)
            factor = 2.0 if err == 0.0 else min(2.0, max(0.2, 0.9 * math.sqrt(
                self.tolerance / err)))
            if accept:
                stats["accepted"] += 1
                stats["min_step"] = min(stats["min_step"], step)
                stats["max_step"] = max(stats["max_step"], step)
                self.peak = [max(p, abs(v)) for p, v in zip(self.peak, halves)]
                self._now = halves
                tcur = target if last else tcur + step
                dt = max(self.h_min, min(h_top, step * factor))
                self.dt = dt
                if self._skip_breakpoints(tcur):
                    dt = self.dt
            else:
                stats["rejected"] += 1
                dt = max(self.h_min, step * factor)
        self.dt = dt
        return h

    def describe(self) -> Dict[str, Any]:
        base = self.base.describe() if self.base is not None else {"name": "gauss-seidel",
                                                                      "order": "exact delay"}
        return {"name": self.name, "tolerance": self.tolerance, "h_min": self.h_min,
                "h_max": self.h_max, "h_restart": self.h_restart, "dense": self.dense,
                "breakpoints": (len(self._bps) if hasattr(self, "_bps") else
                                self.breakpoints if isinstance(self.breakpoints, bool) else
                                len(self.breakpoints)),
                "base": base, "stats": dict(getattr(self, "stats", {}))}
