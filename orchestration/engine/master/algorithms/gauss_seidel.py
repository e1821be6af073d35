"""Gauss-Seidel: the instances step one after the other, passing their new outputs on."""
from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Union

from orchestration.engine.master.algorithms.base import SweepAlgorithm, register
from orchestration.engine.master.coupling import Coupling, Sweep, coupling_argument
from orchestration.engine.master.events import exact_delay_order
from orchestration.engine.master.execution import Execution
from orchestration.engine.system import SystemDescriptionError

#: the named orders of :class:`GaussSeidel`
ORDERS = ("feedthrough", "exact-delay")


@register
class GaussSeidel(SweepAlgorithm):
    """Instances step one after the other; each one's new outputs are passed on to the
    instances after it before they step.

    Parameters
    ----------
    order : sequence of str, ``"exact-delay"`` or ``"feedthrough"``
        ``"feedthrough"``: from the FMUs' output dependencies
        (:meth:`orchestration.engine.system.System.analyse`), an instance whose outputs feeding others
        do not depend directly on its inputs (a plant) first.  ``"exact-delay"`` (default):
        that order changed by :func:`~orchestration.engine.master.events.exact_delay_order`, so that
        no delay is shortened and no source edge comes a step early (in the feedthrough order
        a transport delay after its feeder is one step short).  Or the instance names in
        stepping order.
    coupling
        See :class:`~orchestration.engine.master.algorithms.base.SweepAlgorithm`: the backward
        connections (to an instance that stepped earlier) only have their value at ``t``; the
        forward ones have the source's new value.
    extrapolation, input_rates
        Deprecated spellings of ``coupling`` (a :class:`DeprecationWarning`).
    """

    name = "gauss-seidel"
    summary = "instances step in turn, each passing its new outputs on (exact-delay order)"

    def __init__(self, order: Union[None, str, Sequence[str]] = None,
                 coupling: Union[None, str, Coupling] = None, *,
                 extrapolation: Optional[str] = None, input_rates: bool = False):
        # the deprecated keywords resolved here, so that their warning names the caller
        super().__init__(coupling_argument(coupling, extrapolation, input_rates,
                                           where=type(self).__name__))
        if order is None:
            order = "exact-delay"
        if isinstance(order, str):
            if order not in ORDERS:
                raise ValueError(f"Gauss-Seidel order {order!r}: a list of instance names or "
                                 f"one of {', '.join(ORDERS)}")
            self.requested_order: Union[str, List[str]] = order
        else:
            self.requested_order = list(order)

    def _order(self, execution: Execution) -> List[str]:
        if self.requested_order == "feedthrough":
            return list(execution.graph.order)
        if self.requested_order == "exact-delay":
            return exact_delay_order(execution)
        order = list(self.requested_order)
        names = [c.name for c in execution.system.components]
        if sorted(order) != sorted(names):
            raise SystemDescriptionError(
                f"Gauss-Seidel order {order} is not a permutation of the instances {names}")
        return order

    def sweep(self, execution: Execution) -> Sweep:
        order = self._order(execution)
        position = {name: k for k, name in enumerate(order)}
        forward: List[List[int]] = [[] for _ in order]
        for i, con in enumerate(execution.system.connections):
            s, _ = con.src_port
            d, _ = con.dst_port
            if position[d] > position[s]:
                forward[position[s]].append(i)
        closing = closing_connections(execution, forward)
        plans = [execution.plan([i for i in level if i in closing])
                 for level in execution.graph.levels]
        plans = [p for p in plans if p.indices]

        def close() -> None:
            for plan in plans:
                plan()
        return Sweep(execution, order, forward, close)

    def describe(self) -> Dict[str, Any]:
        out: Dict[str, Any] = {"name": self.name, "order": list(getattr(self, "order", []))}
        if hasattr(self, "_sweep"):
            out.update(self._describe_coupling(
                "backward inputs: end of the step; forward inputs: middle of the step",
                "rate inputs: slope from the value at t to the actual (forward) or "
                "extrapolated (backward) value at t + h", backward=True))
        return out


def closing_connections(execution: Execution, forward: Sequence[Sequence[int]]) -> set:
    """The connections a Gauss-Seidel sweep must transfer once more at its end.

    A forward connection was transferred right after its source stepped, and nothing sets the
    source's inputs after that within the sweep, so its value is final -- unless the end of the
    sweep changes one of those inputs.  The end of the sweep transfers the backward connections
    (to an instance that stepped earlier) and, transitively, every connection whose source
    output depends directly on an input set there.  Transferring these, level by level, leaves
    every input and output as consistent as a full propagation, with fewer FMI calls.
    """
    cons = execution.system.connections
    done = {i for f in forward for i in f}
    closing = {i for i in range(len(cons)) if i not in done}
    deps = execution.graph.dependencies
    changed = {cons[i].dst for i in closing}
    grew = True
    while grew:
        grew = False
        for i, con in enumerate(cons):
            if i in closing:
                continue
            inst, var = con.src_port
            if any(f"{inst}.{inp}" in changed for inp in deps[inst].get(var, ())):
                closing.add(i)
                changed.add(con.dst)
                grew = True
    return closing
