"""Jacobi: every instance steps with its inputs from the previous communication point."""
from __future__ import annotations

from typing import Any, Dict

from orchestration.engine.master.algorithms.base import SweepAlgorithm, register
from orchestration.engine.master.coupling import Sweep
from orchestration.engine.master.execution import Execution


@register
class Jacobi(SweepAlgorithm):
    """Every instance steps with its inputs from the previous communication point; then every
    connection is propagated along the feedthrough graph.

    No connection is passed on within a step, so every input is a "backward" one for the
    coupling: with ``coupling="linear"`` every input is set, for the step, to the
    extrapolation of its past values to the end of the step; with ``"linear+rates"`` the inputs
    keep their values at the start and their rate inputs get the slope towards the
    extrapolated end value.  Delays are exact (a TransportDelay receives its input at ``t``).

    Parameters
    ----------
    coupling
        See :class:`~orchestration.engine.master.algorithms.base.SweepAlgorithm`.
    """

    name = "jacobi"
    summary = "every instance steps from the previous point's inputs (parallel, exact delays)"

    def sweep(self, execution: Execution) -> Sweep:
        order = [c.name for c in execution.system.components]
        return Sweep(execution, order, [[] for _ in order], execution.propagate)

    def describe(self) -> Dict[str, Any]:
        out: Dict[str, Any] = {"name": self.name}
        if hasattr(self, "_sweep"):
            out.update(self._describe_coupling(
                "end of the step", "rate inputs: slope from the value at t to the extrapolated "
                "end value", backward=False))
        return out
