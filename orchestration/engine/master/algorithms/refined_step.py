"""Fixed steps, refined after the events that the master knows of (source edges, their echoes)."""
from __future__ import annotations

import bisect
import math
from typing import Any, Dict, Union

from orchestration.engine.master.algorithms.base import Algorithm, make_algorithm, register
from orchestration.engine.master.algorithms.gauss_seidel import GaussSeidel
from orchestration.engine.master.coupling import Coupling
from orchestration.engine.master.events import breakpoints, source_edges
from orchestration.engine.master.execution import Execution


@register
class RefinedStep(Algorithm):
    """The communication step, but substeps of at most ``h_fine`` for ``window`` seconds
    after every breakpoint (:func:`~orchestration.engine.master.events.breakpoints`: the sources'
    edges and their echoes through the delays).

    At an edge a controller with a derivative filter kicks (``Kd/Tf`` times the jump, decaying
    in ``Tf``); a delay replays the kick later.  Held over a whole step the kick is an error
    of the order of the step; resolved by substeps over a few ``Tf`` it is not.  Unlike
    :class:`~orchestration.engine.master.algorithms.variable_step.VariableStep` nothing is estimated
    or rolled back: the schedule is known before the run.

    Parameters
    ----------
    h_fine : float
        The largest substep within a window [s] (taken from the ladder ``h/2^k``).
    window : float
        How long after each breakpoint the substeps last [s].
    base : str, Algorithm or None
        The fixed-step algorithm of every (sub)step; default Gauss-Seidel (exact-delay order)
        with ``coupling``.
    coupling : Coupling, str or None
        The coupling of the default base (default the zero-order hold; ``"linear+rates"`` is
        more accurate away from the edges and costs more, docs/performance.md).
    """

    name = "refined-step"
    summary = ("fixed steps, refined to h_fine after every source edge and its echoes "
               "through the delays (no roll-back)")

    def __init__(self, h_fine: float = 2.5e-3, window: float = 0.03,
                 base: Union[None, str, Algorithm] = None,
                 coupling: Union[None, str, Coupling] = None):
        for name, v in (("h_fine", h_fine), ("window", window)):
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} = {v!r} s must be > 0 and finite")
        self.h_fine = float(h_fine)
        self.window = float(window)
        if base is not None and coupling is not None:
            raise ValueError("give the coupling to the base algorithm, not beside it")
        self._base = None if base is None else make_algorithm(base)
        self.coupling = coupling

    def prepare(self, execution: Execution) -> None:
        self.execution = execution
        self.base = self._base or GaussSeidel(coupling=self.coupling)
        self.base.prepare(execution)
        stop = execution.stop_time
        self._bps = breakpoints(execution, stop) if stop is not None else \
            source_edges(execution, math.inf)
        self.stats = {"steps": 0, "substeps": 0, "breakpoints": len(self._bps)}

    def _refined(self, t: float, t_end: float) -> bool:
        """True when ``[t, t_end)`` meets ``[b, b + window)`` of a breakpoint ``b``."""
        # breakpoints before the step's end (one at the end starts the next step's window)
        i = bisect.bisect_left(self._bps, t_end - 1e-9 * max(1.0, abs(t_end)))
        return i > 0 and self._bps[i - 1] + self.window > t

    def step(self, t: float, h: float) -> float:
        base = self.base
        if not self._refined(t, t + h) or h <= self.h_fine:
            self.stats["steps"] += 1
            return base.step(t, h)
        k = 2 ** max(0, math.ceil(math.log2(h / self.h_fine) - 1e-9))
        dt = h / k
        for j in range(k):
            base.step(t + j * dt, dt)
        self.stats["substeps"] += k
        return h

    def describe(self) -> Dict[str, Any]:
        base = self.base.describe() if hasattr(self, "base") else {"name": "gauss-seidel"}
        return {"name": self.name, "h_fine": self.h_fine, "window": self.window, "base": base,
                "stats": dict(getattr(self, "stats", {}))}
