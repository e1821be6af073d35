"""Jacobi with libcosim's transfer convention, to compare with libcosim exactly."""
from __future__ import annotations

from orchestration.engine.master.algorithms.base import Algorithm, register
from orchestration.engine.master.execution import Execution


@register
class JacobiSingleTransfer(Algorithm):
    """Jacobi with libcosim's transfer convention (its fixed-step algorithm).

    Before each step the inputs are set once from the outputs read right after the previous
    step, with no propagation through direct feedthrough at the communication points, so a
    feedthrough output is recorded as read right after the step and each feedthrough link in
    a loop adds one step of lag.  :class:`~orchestration.engine.master.algorithms.jacobi.Jacobi`
    instead propagates along the feedthrough graph, so that the values recorded at ``t_n`` are
    consistent; this class exists to compare with libcosim exactly (``tests/test_libcosim.py``).
    """

    name = "jacobi-single-transfer"
    summary = "Jacobi with libcosim's single transfer per step (one step of lag per feedthrough)"

    def prepare(self, execution: Execution) -> None:
        self.execution = execution
        self.transfer = execution.plan(range(len(execution.system.connections)))
        self.first = True  # the values at the start were propagated by the initialization
        self.steps = [(c.name, execution.slaves[c.name].do_step)
                      for c in execution.system.components]

    def step(self, t: float, h: float) -> float:
        if not self.first:
            self.transfer()
        self.first = False
        for name, do_step in self.steps:
            status = do_step(t, h)
            if status:
                self.execution.step_failed(name, status, t, h)
        return h
