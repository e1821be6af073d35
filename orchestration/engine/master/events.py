"""Events the master can know of: the sources' edges, the delays that replay them, breakpoints.

The engine knows no FMU by name.  What it needs of the catalogue is *injected* through
:data:`ROLES` (an :class:`EventRoles`), which the application fills
(:mod:`orchestration.components.event_roles` for this project's FMUs):

* a **source** model with a function giving the times at which its output jumps or kinks;
* a **delay** model with the parameter by which it replays its input (or its own output)
  later, and whether it stores its input at doStep as the sample at the step's start (a
  transport delay: it must step before the instance that feeds it to be exact).

Every function here takes ``roles`` (default :data:`ROLES`), so a test or another catalogue
passes its own.
"""
from __future__ import annotations

from typing import Callable, Dict, List, Optional, Set

from orchestration.engine.master.execution import Execution
from orchestration.engine.system import Component, SystemDescriptionError

#: at most this many breakpoints (the earliest) and source edges per source
MAX_BREAKPOINTS = 100_000

#: ``edges(value, start, stop) -> times``: ``value(name)`` is the block's parameter ``name``
EdgeFunction = Callable[[Callable[[str], float], float, float], List[float]]


class EventRoles:
    """The event roles of the catalogue's models (see the module docstring)."""

    def __init__(self) -> None:
        self.sources: Dict[str, EdgeFunction] = {}
        self.delays: Dict[str, str] = {}
        self.sampling: Set[str] = set()

    def source(self, model: str, edges: EdgeFunction) -> None:
        """Register ``model`` as a source whose edges ``edges`` gives.

        Parameters
        ----------
        model : str
            The FMU's model name.
        edges : callable
            ``edges(value, start, stop)``: the times in ``[start, stop]`` at which the output
            jumps or kinks, ``value(name)`` giving the block's parameters.
        """
        self.sources[model] = edges

    def delay(self, model: str, parameter: str, samples_input: bool = False) -> None:
        """Register ``model`` as a block that replays a signal later by its ``parameter``.

        Parameters
        ----------
        model : str
            The FMU's model name.
        parameter : str
            The parameter holding the delay [s].
        samples_input : bool
            True when the block stores its input at doStep as the sample at the step's start
            (a transport delay): :func:`exact_delay_order` steps it before its feeder.
        """
        self.delays[model] = parameter
        if samples_input:
            self.sampling.add(model)
        else:
            self.sampling.discard(model)

    def samples_input(self, model: str) -> bool:
        """True for a delay registered with ``samples_input``."""
        return model in self.sampling


#: the roles the master uses unless given others; filled by the application
ROLES = EventRoles()


def parameter(execution: Execution, comp: Component, name: str) -> float:
    """The value of ``comp``'s parameter ``name``: as set in the system, else its start value."""
    if name in comp.parameters:
        return float(comp.parameters[name])
    var = execution.graph.variables[comp.name].get(name)
    if var is None or var.start is None:
        raise SystemDescriptionError(f"{comp.name}: no value for parameter {name!r}")
    return float(var.start)


def source_edges(execution: Execution, stop: float, roles: Optional[EventRoles] = None
                 ) -> List[float]:
    """The times in ``[start, stop]`` at which the system's sources jump or kink.

    Parameters
    ----------
    execution : Execution
        An execution of the system (its instances need not exist).
    stop : float
        The last time of interest [s].
    roles : EventRoles or None
        Default :data:`ROLES`.

    Returns
    -------
    list of float
        Sorted, repeats kept.
    """
    roles = ROLES if roles is None else roles
    start = execution.start_time
    edges: List[float] = []
    for comp in execution.system.components:
        fn = roles.sources.get(comp.model)
        if fn is not None:
            edges += fn(lambda name, comp=comp: parameter(execution, comp, name), start, stop)
    return sorted(e for e in edges if start - 1e-12 <= e <= stop)


def event_delays(execution: Execution, roles: Optional[EventRoles] = None) -> List[float]:
    """The delays (> 0, without repeats, sorted) of the system's blocks that replay a signal."""
    roles = ROLES if roles is None else roles
    out: List[float] = []
    for comp in execution.system.components:
        name = roles.delays.get(comp.model)
        if name is not None:
            d = parameter(execution, comp, name)
            if d > 0.0 and all(abs(d - e) > 1e-12 * max(1.0, d) for e in out):
                out.append(d)
    return sorted(out)


def breakpoints(execution: Execution, stop: float, roles: Optional[EventRoles] = None
                ) -> List[float]:
    """Where the signals of the loop have kinks the master can know of.

    The sources' edges and these edges shifted by every sum of the delays (a delay replays the
    edge, and in a loop its echo is replayed again), up to ``stop``; at most
    :data:`MAX_BREAKPOINTS` (the earliest).

    Parameters
    ----------
    execution : Execution
        An execution of the system.
    stop : float
        The last time of interest [s].
    roles : EventRoles or None
        Default :data:`ROLES`.

    Returns
    -------
    list of float
        Sorted; times closer than 1 ns are one.
    """
    edges = source_edges(execution, stop, roles)
    delays = event_delays(execution, roles)
    key = lambda t: round(t * 1e9)  # noqa: E731 - times closer than 1 ns are one
    found = {key(t): t for t in edges}
    frontier = list(found.values())
    while frontier and len(found) < MAX_BREAKPOINTS:
        nxt = []
        for t in frontier:
            for d in delays:
                s = t + d
                if s <= stop and key(s) not in found:
                    found[key(s)] = s
                    nxt.append(s)
        frontier = nxt
    return sorted(found.values())[:MAX_BREAKPOINTS]


def exact_delay_order(execution: Execution, roles: Optional[EventRoles] = None) -> List[str]:
    """A Gauss-Seidel order in which no delay is shortened and no source edge comes early.

    The default (feedthrough) order, with

    * every delay that stores its input at doStep (``samples_input``) moved to just before the
      instance that feeds it, so that it commits its input at the *start* of the step.  After
      its source it would commit the source's value at the end of the step as the sample at
      its start: one step short, an O(h) error that no step-size control sees (it shows up one
      delay later).  Before its source it is exact, as under Jacobi;
    * every instance without a connected input (the signal sources) moved to the end, so that
      the others hold the sources' values at the start of the step.  Ahead of the others, a
      source passes on its value at the *end* of the step, and a step that ends on an edge
      holds the value after the edge over the whole step: the edge comes a step early.

    The rest keeps Gauss-Seidel's order (the controller sees the plant's new output).

    Parameters
    ----------
    execution : Execution
        An execution of the system.
    roles : EventRoles or None
        Default :data:`ROLES`.

    Returns
    -------
    list of str
        The instance names in stepping order.
    """
    roles = ROLES if roles is None else roles
    cons = execution.system.connections
    order = list(execution.graph.order)
    fed = {c.dst_port[0] for c in cons}
    sources = [name for name in order if name not in fed]
    order = [name for name in order if name in fed] + sources
    for comp in execution.system.components:
        if not roles.samples_input(comp.model):
            continue
        feeders = [c.src_port[0] for c in cons if c.dst_port[0] == comp.name]
        feeders = [f for f in feeders if f in order and f != comp.name]
        if not feeders:
            continue
        first = min(order.index(f) for f in feeders)
        if order.index(comp.name) > first:
            order.remove(comp.name)
            order.insert(first, comp.name)
    return order
