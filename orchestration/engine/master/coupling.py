"""How the inputs are coupled over a communication step: strategies that any sweep takes.

An FMI 2.0 slave holds each input constant over ``[t, t + h]``.  What it is held at is the
master's choice, independent of the order in which the instances step (the algorithm):

* :class:`ZeroOrderHold` -- the value at ``t`` (or, for a Gauss-Seidel forward connection, the
  source's new value at ``t + h``);
* :class:`Extrapolation` -- the polynomial extrapolation of the inputs that only have their
  value at ``t`` to the end of the step (:class:`InputExtrapolator`), and the interpolation
  over the step of the forward ones (:class:`ForwardHold`);
* :class:`FirstOrderHold` -- each input at its value at ``t`` with a ramp through the FMU's
  ``X_rate`` input towards the value at ``t + h`` (:class:`InputRates`).

An algorithm describes its sweep once (:class:`Sweep`: who steps in which order and which
connections are passed on within the sweep); :meth:`Coupling.bind` turns that into the
function that makes one step.  Where the history shows a jump (:func:`is_jump`) every
strategy falls back to what is exact for an edge at the end of the step.
"""
from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple

from orchestration.engine.master.execution import Execution, TransferPlan, real_setter
from orchestration.engine.system import split_name
from orchestration.engine.master.execution import stepper

#: the names :func:`make_coupling` accepts for ``extrapolation``, and the polynomial degree
EXTRAPOLATIONS = {None: 0, "none": 0, "zoh": 0, "linear": 1, "quadratic": 2}

#: last difference / previous difference above which the last point is a jump
JUMP = 4.0


def extrapolation_degree(extrapolation: Optional[str]) -> int:
    """The polynomial degree of an extrapolation name (``None``, ``"linear"``, ``"quadratic"``).

    Raises
    ------
    ValueError
        For an unknown name.
    """
    key = extrapolation.lower() if isinstance(extrapolation, str) else extrapolation
    try:
        return EXTRAPOLATIONS[key]
    except KeyError:
        raise ValueError(f"unknown extrapolation {extrapolation!r}; known: None, 'linear', "
                         "'quadratic'") from None


def is_jump(prev: float, old: float, new: float) -> bool:
    """True when ``new - old`` is more than :data:`JUMP` times ``old - prev`` (plus round-off).

    A jump (a source's step or pulse edge, passed on by a controller's proportional part) is
    what no polynomial through the history can follow: extrapolating through it would add the
    jump once more, and a ramp across it would spread it over the whole step.
    """
    return abs(new - old) > JUMP * abs(old - prev) + 1e-14 * (abs(new) + abs(old))


def lagrange_weights(times: Sequence[float], t: float) -> List[float]:
    """Weights ``w_j`` with ``p(t) = sum_j w_j y_j`` for the polynomial through
    ``(times[j], y_j)`` (any spacing: a variable-step master uses the same code)."""
    w = []
    for j, tj in enumerate(times):
        v = 1.0
        for k, tk in enumerate(times):
            if k != j:
                v *= (t - tk) / (tj - tk)
        w.append(v)
    return w



class InputExtrapolator:
    """Predicts the inputs an FMU holds over a step from their past values.

    An FMI 2.0 slave holds each input constant over ``[t, t + h]``.  An input fed from an
    instance that has not stepped yet (every input with Jacobi; the backward connections of a
    Gauss-Seidel sweep, e.g. controller -> plant) only has its value at ``t``: held, it lags by
    a step, the first-order error of the zero-order hold.  Set instead to the polynomial
    extrapolation (degree 1: linear, 2: quadratic, through the values at the last communication
    points) of its value at the *end* of the step, it lags by ``O(h^(p+1))``.  The end, not
    the midpoint, because the instances that receive these inputs here are the plant, whose
    dynamics (ms) are much faster than any communication step: what it outputs at ``t + h`` is
    its quasi-static response to the input held last.

    Caution: the extrapolation amplifies what alternates from step to step (gain 3 for linear,
    7 for quadratic at the Nyquist frequency): a loop whose high-frequency gain is above 1/3 or
    1/7 becomes unstable (docs/performance.md: fig11/PID with quadratic extrapolation).

    After the step the algorithm transfers the true values again, so that the inputs and
    outputs recorded at ``t + h`` stay consistent; the predicted values exist only during the
    step.  Where there is no history to extrapolate (the first step, and after a jump, see
    :meth:`ready`) the algorithm makes a predictor-corrector step instead: it steps with the
    held values, takes the values the inputs then receive at ``t + h``, rolls every FMU back
    (fmi2SetFMUstate) and steps again with those.
    """

    def __init__(self, execution: "Execution", plans: Sequence["TransferPlan"],
                 connections: Iterable[int], degree: int):
        self.degree = int(degree)
        wanted = set(connections)
        ex = execution
        #: (plan, buffer position, gain, offset) of each extrapolated connection
        self.sources: List[Tuple[TransferPlan, int, float, float]] = []
        by_instance: Dict[str, List[Tuple[int, int]]] = {}
        for plan in plans:
            for i, k, g, o in plan.received:
                con = ex.system.connections[i]
                inst, var = con.dst_port
                if i in wanted and ex.graph.variables[inst][var].type == "Real":
                    by_instance.setdefault(inst, []).append((len(self.sources), ex.vr(inst, var)))
                    self.sources.append((plan, k, g, o))
        self.writers = [(real_setter(ex.slaves[inst], [vr for _, vr in items]),
                         [j for j, _ in items]) for inst, items in by_instance.items()]
        self.instances = list(by_instance)
        self._by_instance = by_instance
        self._ex = ex
        #: connection index -> position in :attr:`sources`
        self.connection_index: Dict[int, int] = {}
        j = 0
        for plan in plans:
            for i, k, g, o in plan.received:
                con = ex.system.connections[i]
                inst, var = con.dst_port
                if i in wanted and ex.graph.variables[inst][var].type == "Real":
                    self.connection_index[i] = j
                    j += 1
        self._subsets: Dict[Any, List] = {}
        self.history: List[Tuple[float, List[float]]] = []
        self.active = bool(self.sources) and self.degree > 0
        self._restart = False

    def writers_for(self, positions: Sequence[int]) -> List:
        """Precompiled setters of the destinations of the given positions, per instance."""
        keep = set(positions)
        out = []
        for inst, items in self._by_instance.items():
            sel = [(j, vr) for j, vr in items if j in keep]
            if sel:
                out.append((real_setter(self._ex.slaves[inst], [vr for _, vr in sel]),
                            [j for j, _ in sel]))
        return out

    def _subset(self, only):
        if only is None:
            return None, self.writers
        key = id(only)
        if key not in self._subsets:
            js = sorted(self.connection_index[i] for i in only if i in self.connection_index)
            self._subsets[key] = (js, self.writers_for(js))
        return self._subsets[key]

    def observe(self, t: float) -> None:
        """Remember what the destinations received at the communication point ``t``."""
        if not self.active:
            return
        values = [g * plan.last[k] + o for plan, k, g, o in self.sources]
        hist = self.history
        if self._restart:
            self._restart = False
            hist.clear()
        if hist and hist[-1][0] == t:  # a repeated point (a retried step): replace it
            hist[-1] = (t, values)
        else:
            hist.append((t, values))
            if len(hist) > self.degree + 2:  # one more than the polynomial: the jump test
                del hist[0]

    def rollback(self, t: float) -> None:
        """Forget the points after ``t`` (a variable-step master went back)."""
        while self.history and self.history[-1][0] > t:
            self.history.pop()

    def predict(self, t_end: float) -> List[float]:
        hist = self.history[-(self.degree + 1):]
        times = [p[0] for p in hist]
        w = lagrange_weights(times, t_end)
        n = len(self.sources)
        return [sum(wj * hist[j][1][i] for j, wj in enumerate(w)) for i in range(n)]

    def ready(self, only=None) -> bool:
        """True when the history can be extrapolated: two points or more and no jump.

        At a jump (:func:`is_jump`) the history restarts at the last point, and the coupling
        makes a predictor-corrector step instead (:func:`extrapolated_step`)."""
        hist = self.history
        if len(hist) < 2:
            return False
        if len(hist) >= 3:
            js, _ = self._subset(only)
            (_, a), (_, b), (_, c) = hist[-3:]
            for j in (range(len(a)) if js is None else js):
                if is_jump(a[j], b[j], c[j]):
                    # the point after the jump may still hold a fast transient (a derivative
                    # filter's kick): the history restarts after it
                    del hist[:-1]
                    self._restart = True
                    return False
        return True

    JUMP = JUMP  # kept as an attribute for callers that read it here

    def current(self) -> List[float]:
        """The values the destinations received at the last transfer."""
        return [g * plan.last[k] + o for plan, k, g, o in self.sources]

    def write(self, values: Sequence[float], only=None) -> None:
        for write, js in self._subset(only)[1]:
            write([values[j] for j in js])

    def apply(self, t_end: float, only=None) -> None:
        """Set the extrapolated inputs (valid for the step that ends at ``t_end``)."""
        if not self.active or len(self.history) < 2:
            return
        self.write(self.predict(t_end), only)

    def describe(self) -> Dict[str, Any]:
        return {"degree": self.degree, "target": "end of the step",
                "inputs": len(self.sources), "instances": self.instances}



def extrapolation_restarts(values: Sequence[Sequence[float]], degree: int = 1) -> List[int]:
    """The steps at which :class:`InputExtrapolator` cannot extrapolate, replayed from a record.

    ``values[n]``: what the connections whose history the jump test reads received at the
    communication point ``t_n`` (Jacobi: every connection; Gauss-Seidel: the backward ones).
    Returns each ``n`` whose step ``[t_n, t_n+1]`` the coupling makes as a predictor-corrector
    step (:func:`extrapolated_step`, :meth:`InputRates.step`): the first, and the two after
    every jump (:meth:`InputExtrapolator.ready` restarts the history at the point after it,
    :meth:`InputExtrapolator.observe` then clears it once).  The same rule as those methods,
    for a fixed-step run that was not rolled back; ``pza-cosim identify`` reads a run's input
    with it (a smooth output at its extremum can look like a jump: the last difference more
    than :data:`JUMP` times the one before)."""
    hist: List[int] = [0]
    restart = False
    out: List[int] = []
    for n in range(len(values) - 1):
        ready = len(hist) >= 2
        if len(hist) >= 3:
            a, b, c = (values[i] for i in hist[-3:])
            if any(is_jump(a[j], b[j], c[j]) for j in range(len(a))):
                del hist[:-1]
                restart, ready = True, False
        if not ready:
            out.append(n)
        if restart:
            restart = False
            hist.clear()
        hist.append(n + 1)
        del hist[:-(degree + 2)]
    return out


def extrapolated_step(execution: "Execution", ext: "InputExtrapolator", sweep, t: float,
                       h: float, only=None) -> None:
    """One step with extrapolated inputs (those of the connections in ``only``, default all),
    or a predictor-corrector step where the history cannot be extrapolated
    (:meth:`InputExtrapolator.ready`)."""
    if ext.ready(only):
        ext.apply(t + h, only)
        sweep(t, h)
    else:
        states = execution.get_states()
        try:
            sweep(t, h)  # predictor: the inputs held
            end = ext.current()
            execution.set_states(states)
        finally:
            execution.free_states(states)
        ext.write(end, only)  # corrector: the values they received at t + h
        sweep(t, h)
    ext.observe(t + h)


class ForwardHold:
    """Gauss-Seidel with extrapolation: after a forward transfer, the receiving inputs are set
    to the interpolation of their values at ``t`` and ``t + h`` at the middle of the step
    (linear: the mean; quadratic: with the value at ``t - h`` too), the value a slowly varying
    input has on average over the step -- but to the value at ``t`` when the new value is a
    jump (a source's edge at ``t + h``: before it the input had its old value)."""

    def __init__(self, ext: "InputExtrapolator", plan: "TransferPlan"):
        self.ext = ext
        self.plan = plan
        # the extrapolator's index of each connection of this plan
        self.items = []
        cons = ext.connection_index
        for i, k, g, o in plan.received:
            if i in cons:
                self.items.append((cons[i], k, g, o))
        self.writers = ext.writers_for([j for j, _, _, _ in self.items])

    def __call__(self) -> None:
        hist = self.ext.history
        if not hist:
            return
        last = hist[-1][1]
        prev = hist[-2][1] if len(hist) >= 2 else None
        quad = self.ext.degree >= 2 and prev is not None
        buf = self.plan.last
        held: Dict[int, float] = {}
        for j, k, g, o in self.items:
            new = g * buf[k] + o
            old = last[j]
            if prev is not None and is_jump(prev[j], old, new):
                held[j] = old
            elif quad:
                held[j] = (-prev[j] + 6.0 * old + 3.0 * new) / 8.0
            else:
                held[j] = 0.5 * (old + new)
        for write, js in self.writers:
            write([held[j] for j in js])


class InputRates:
    """First-order hold through the FMUs' rate inputs (``X_rate`` beside an input ``X``).

    FMI 2.0's way to give a slave more than a held input is ``fmi2SetRealInputDerivatives``,
    which pythonfmu 0.7.0 does not implement; our FMUs with dynamics have a Real input
    ``X_rate`` [unit of X per s] beside each input ``X`` instead: over a doStep from ``t_n`` they
    integrate with ``X(t) = X + X_rate (t - t_n)``.  For a step this class leaves every input at
    its true value at ``t_n`` (as the propagation at ``t_n`` set it) and sets the rate of each
    connection whose target has one to ``(Y_end - y(t_n))/h``: ``Y_end`` is the source's actual
    value at ``t + h`` where the source has stepped already (Gauss-Seidel, forward connections),
    else its polynomial extrapolation (:meth:`InputExtrapolator.predict`: Jacobi, Gauss-Seidel's
    backward connections).  Where the history shows a jump (:meth:`InputExtrapolator.ready`;
    for an actual end value, a last difference more than ``JUMP`` times the one before) the
    rate is 0: the input is held over the step, which is exact for an edge at ``t + h``.

    Connections whose target has no rate input (a Sum, a TransportDelay, which interpolates its
    input linearly anyway) are transferred as without extrapolation.  Nothing is rolled back
    and the values recorded at the communication points are the true ones (the propagation at
    ``t + h`` sets every input again, which restarts its ramp).
    """

    def __init__(self, execution: "Execution", ext: "InputExtrapolator"):
        self.ext = ext
        ex = execution
        cons = ex.system.connections
        #: extrapolator position -> (instance, value reference of the rate input)
        self.rated: Dict[int, Tuple[str, int]] = {}
        self.rated_connections: List[int] = []
        for i, j in sorted(ext.connection_index.items()):
            inst, var = split_name(cons[i].dst)
            rate = ex.graph.variables[inst].get(var + "_rate")
            if rate is not None and rate.causality == "input" and rate.type == "Real":
                self.rated[j] = (inst, ex.vr(inst, var + "_rate"))
                self.rated_connections.append(i)
        self._ex = ex
        self._writers: Dict[Any, List] = {}

    def writers(self, positions: Iterable[int]) -> List[Tuple[Callable, List[int]]]:
        """Precompiled setters of the rate inputs of the given positions, per instance."""
        keep = sorted(j for j in set(positions) if j in self.rated)
        key = tuple(keep)
        if key not in self._writers:
            groups: Dict[str, List[Tuple[int, int]]] = {}
            for j in keep:
                inst, vr = self.rated[j]
                groups.setdefault(inst, []).append((j, vr))
            self._writers[key] = [(real_setter(self._ex.slaves[inst], [vr for _, vr in items]),
                                   [j for j, _ in items]) for inst, items in groups.items()]
        return self._writers[key]

    def set(self, h: float, positions: Iterable[int], end: Optional[Sequence[float]]) -> None:
        """Set the rates of ``positions`` towards ``end`` (``None``: rate 0, held)."""
        writers = self.writers(positions)
        if end is None:
            for write, js in writers:
                write([0.0] * len(js))
            return
        start = self.ext.history[-1][1]
        inv = 1.0 / h
        for write, js in writers:
            write([(end[j] - start[j]) * inv for j in js])

    def step(self, execution: "Execution", sweep, held_sweep, t: float, h: float,
             positions: Sequence[int], only=None) -> None:
        """One step with the rates of ``positions`` towards their extrapolated end values, or,
        where the history cannot be extrapolated (the first step, after a jump), a
        predictor-corrector step.

        Predictor: every rate 0 and two half steps of ``held_sweep`` (a zero-order-hold sweep
        ending with the full propagation), which give the values the inputs receive at
        ``t + h/2`` and ``t + h``; every FMU is rolled back.  Corrector: the inputs of
        ``positions`` are set to the line through those two values (value at ``t``, slope).
        The line through the step's second half and not the chord from ``t``: the value at a
        jump may hold a fast transient (a derivative filter's kick, decaying in ``Tf`` = 0.1 ms)
        that a ramp from it would spread over the whole step (an error growing as ``1/h``)."""
        ext = self.ext
        if ext.ready(only):
            self.set(h, positions, ext.predict(t + h))
            sweep(t, h)
        else:
            self.set(h, self.rated, None)
            states = execution.get_states()
            half = 0.5 * h
            try:
                held_sweep(t, half)
                mid = ext.current()
                held_sweep(t + half, h - half)
                end = ext.current()
                execution.set_states(states)
            finally:
                execution.free_states(states)
            key = ("values",) + tuple(positions)
            if key not in self._writers:
                self._writers[key] = ext.writers_for([j for j in positions if j in self.rated])
            inv = 2.0 / h
            for write, js in self._writers[key]:
                write([2.0 * mid[j] - end[j] for j in js])
            for write, js in self.writers(positions):
                write([(end[j] - mid[j]) * inv for j in js])
            sweep(t, h)
        ext.observe(t + h)

    def describe(self) -> Dict[str, Any]:
        cons = self._ex.system.connections
        return {"rated": [str(cons[i]) for i in self.rated_connections]}


class ForwardRates:
    """Gauss-Seidel with input rates: after an instance stepped, its forward connections with a
    rate input at the target get the rate ``(y(t + h) - y(t))/h`` (0 across a jump) and keep
    their value at ``t``; the others are transferred as usual."""

    def __init__(self, execution: "Execution", rates: InputRates, indices: Sequence[int]):
        ext = rates.ext
        rated = {i for i in indices if ext.connection_index.get(i) in rates.rated}
        plain = [i for i in indices if i not in rated]
        self.plain = execution.plan(plain) if plain else None
        self.plan = execution.plan(sorted(rated)) if rated else None
        self.items: List[Tuple[int, int, float, float]] = []
        if self.plan is not None:
            for i, k, g, o in self.plan.received:
                self.items.append((ext.connection_index[i], k, g, o))
        self.writers = rates.writers([j for j, _, _, _ in self.items])
        self.ext = ext

    def __call__(self, h: float) -> None:
        if self.plain is not None:
            self.plain()
        if self.plan is None:
            return
        buf = self.plan.read()
        hist = self.ext.history
        last = hist[-1][1]
        prev = hist[-2][1] if len(hist) >= 2 else None
        inv = 1.0 / h
        rate: Dict[int, float] = {}
        for j, k, g, o in self.items:
            new = g * buf[k] + o
            old = last[j]
            if prev is not None and is_jump(prev[j], old, new):
                rate[j] = 0.0
            else:
                rate[j] = (new - old) * inv
        for write, js in self.writers:
            write([rate[j] for j in js])




# ====================================================================== strategies
class Sweep:
    """An algorithm's sweep as a coupling sees it.

    Parameters
    ----------
    execution : Execution
        The prepared execution.
    order : sequence of str
        The instances in the order they step.
    forward : sequence of sequences of int
        For each instance of ``order``, the connections transferred right after it stepped
        (Gauss-Seidel's forward connections; empty for Jacobi).
    close : callable
        The transfer that ends a zero-order-hold sweep (every connection not passed on within
        the sweep, and what depends on them): afterwards the values at ``t + h`` are consistent.
    """

    def __init__(self, execution: Execution, order: Sequence[str],
                 forward: Sequence[Sequence[int]], close: Callable[[], None]):

        self.execution = execution
        self.order = list(order)
        self.forward = [list(f) for f in forward]
        self.position = {name: k for k, name in enumerate(self.order)}
        self.stages = [(name, stepper(execution.slaves[name]),
                        execution.plan(f) if f else None)
                       for name, f in zip(self.order, self.forward)]
        n = len(execution.system.connections)
        passed = {i for f in self.forward for i in f}
        #: the connections whose target only has the source's value at ``t``
        self.backward = [i for i in range(n) if i not in passed]
        self.close = close
        self.failed = execution.step_failed

    def held(self, hooks: Optional[Sequence[Optional[Callable[[], None]]]] = None
             ) -> Callable[[float, float], None]:
        """The sweep ending with the full propagation; ``hooks[k]`` (when given) runs after the
        forward transfer of instance ``k``."""
        stages, failed, propagate = self.stages, self.failed, self.execution.propagate
        hooks = list(hooks) if hooks is not None else [None] * len(stages)

        def sweep(t: float, h: float) -> None:
            for (name, do_step, plan), hook in zip(stages, hooks):
                status = do_step(t, h)
                if status:
                    failed(name, status, t, h)
                if plan is not None:
                    plan()
                    if hook is not None:
                        hook()
            propagate()
        return sweep


class Coupling(ABC):
    """How the inputs are held over a step; :meth:`bind` makes the step function of a sweep."""

    name: str = "?"
    #: the polynomial degree of the extrapolation (0: none)
    degree: int = 0

    @abstractmethod
    def bind(self, sweep: Sweep) -> Callable[[float, float], None]:
        """The function ``step(t, h)`` that advances the sweep's execution by one step."""

    def describe(self) -> Dict[str, Any]:
        """What the provenance records of the coupling."""
        return {"name": self.name}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.degree if self.degree else ''})"


class ZeroOrderHold(Coupling):
    """Every input held at the value it was set to (FMI 2.0's own coupling)."""

    name = "zoh"

    def bind(self, sweep: Sweep) -> Callable[[float, float], None]:
        self.extrapolator = self.rates = None
        stages, failed, close = sweep.stages, sweep.failed, sweep.close

        def step(t: float, h: float) -> None:
            for name, do_step, plan in stages:
                status = do_step(t, h)
                if status:
                    failed(name, status, t, h)
                if plan is not None:
                    plan()
            close()
        return step


class Extrapolation(Coupling):
    """Constant inputs extrapolated to the end of the step (backward) or interpolated over it
    (forward): :class:`InputExtrapolator`, :class:`ForwardHold`.

    Parameters
    ----------
    degree : int
        1 (linear) or 2 (quadratic).
    """

    def __init__(self, degree: int = 1):
        if degree not in (1, 2):
            raise ValueError(f"extrapolation degree {degree!r}: 1 (linear) or 2 (quadratic)")
        self.degree = int(degree)
        self.name = {1: "linear", 2: "quadratic"}[self.degree]

    def _extrapolator(self, sweep: Sweep) -> "InputExtrapolator":
        ex = sweep.execution
        n = len(ex.system.connections)
        # every connection, as the full propagation at a communication point passes it
        ext = InputExtrapolator(ex, ex.levels, range(n), self.degree)
        ext.observe(ex.start_time)
        self.extrapolator = ext
        self.only = None if len(sweep.backward) == n else set(sweep.backward)
        return ext

    def bind(self, sweep: Sweep) -> Callable[[float, float], None]:
        ext = self._extrapolator(sweep)
        self.rates = None
        ex, only = sweep.execution, self.only
        held = sweep.held([ForwardHold(ext, plan) if plan is not None else None
                           for _, _, plan in sweep.stages])

        def step(t: float, h: float) -> None:
            extrapolated_step(ex, ext, held, t, h, only)
        return step


class FirstOrderHold(Extrapolation):
    """Inputs at their values at ``t`` with a ramp through the FMUs' ``X_rate`` inputs towards
    the value at ``t + h``: actual where the source has stepped (Gauss-Seidel's forward
    connections), else extrapolated with ``degree`` (:class:`InputRates`).

    Parameters
    ----------
    degree : int
        The extrapolation of the end values that are not known yet: 1 or 2.
    """

    def __init__(self, degree: int = 1):
        super().__init__(degree)
        self.name = f"{self.name}+rates"

    def bind(self, sweep: Sweep) -> Callable[[float, float], None]:
        ext = self._extrapolator(sweep)
        ex, only = sweep.execution, self.only
        cons = ex.system.connections
        self.rates = rates = InputRates(ex, ext)
        cindex = ext.connection_index
        backward_rated = [cindex[i] for i in sweep.backward if i in cindex]
        # a forward connection to an input without a rate is transferred right after its
        # target has stepped, not before: the target steps with the value at t (a
        # TransportDelay stores its input at doStep as the sample at t) and its outputs read
        # after it see the value at t + h
        rated = {i for i in range(len(cons)) if cindex.get(i) in rates.rated}
        into: Dict[int, List[int]] = {}
        for f in sweep.forward:
            for i in f:
                if i not in rated:
                    d, _ = split_name(cons[i].dst)
                    into.setdefault(sweep.position[d], []).append(i)
        passes = []
        for k, (name, do_step, _) in enumerate(sweep.stages):
            fwd = [i for i in sweep.forward[k] if i in rated]
            passes.append((name, do_step, ex.plan(into[k]) if k in into else None,
                           ForwardRates(ex, rates, fwd) if fwd else None))
        failed, propagate = sweep.failed, ex.propagate

        def rate_pass(t: float, h: float) -> None:
            for name, do_step, after, forward in passes:
                status = do_step(t, h)
                if status:
                    failed(name, status, t, h)
                if after is not None:
                    after()
                if forward is not None:
                    forward(h)
            propagate()
        plain = sweep.held()

        def step(t: float, h: float) -> None:
            rates.step(ex, rate_pass, plain, t, h, backward_rated, only)
        return step


#: the couplings by name, each with one line for ``--help``
COUPLINGS: Dict[str, Tuple[Callable[[], Coupling], str]] = {
    "zoh": (ZeroOrderHold, "zero-order hold: inputs held at their value at the step's start"),
    "linear": (lambda: Extrapolation(1), "backward inputs extrapolated linearly to the step's "
               "end, forward ones at its middle"),
    "quadratic": (lambda: Extrapolation(2), "as linear, through three points"),
    "linear+rates": (lambda: FirstOrderHold(1), "first-order hold through the FMUs' X_rate "
                     "inputs, towards the actual or extrapolated end value"),
    "quadratic+rates": (lambda: FirstOrderHold(2), "as linear+rates, extrapolated through "
                        "three points"),
}


def legacy_coupling(extrapolation: Optional[str] = None,
                    input_rates: bool = False) -> Optional[str]:
    """The name in :data:`COUPLINGS` that the deprecated keywords spell, or None when neither
    is given: ``extrapolation="linear", input_rates=True`` is ``"linear+rates"``,
    ``extrapolation="quadratic"`` is ``"quadratic"``, ``extrapolation=None`` the zero-order hold.

    Raises
    ------
    ValueError
        For an unknown extrapolation, or ``input_rates`` without an extrapolation.
    """
    degree = extrapolation_degree(extrapolation)
    if input_rates and not degree:
        raise ValueError("input_rates=True needs extrapolation 'linear' or 'quadratic' (the "
                         "slope of an input whose source has not stepped is taken towards its "
                         "extrapolated end value); give coupling='linear+rates' instead")
    if extrapolation is None and not input_rates:
        return None
    name = {0: "zoh", 1: "linear", 2: "quadratic"}[degree]
    return f"{name}+rates" if input_rates else name


def coupling_argument(coupling: Any = None, extrapolation: Optional[str] = None,
                      input_rates: bool = False, *, where: str = "",
                      stacklevel: int = 3) -> Any:
    """The one spelling of a coupling: ``coupling`` as given (a :class:`Coupling`, a name of
    :data:`COUPLINGS` or None), or the name that the deprecated keywords ``extrapolation`` and
    ``input_rates`` spell (:func:`legacy_coupling`), with a :class:`DeprecationWarning` that
    names the replacement (``coupling='linear+rates'``).

    Every function that still takes the old keywords (``simulate``, ``run``, the sweep
    algorithms, :func:`make_coupling`) passes them through here and nowhere else.

    Parameters
    ----------
    where : str
        The function's name, for the messages.
    stacklevel : int
        Of the warning: 3 points at the caller of the function that calls this one.

    Raises
    ------
    ValueError
        For both spellings at once, an unknown extrapolation, or ``input_rates`` without an
        extrapolation.
    """
    old = legacy_coupling(extrapolation, input_rates)
    if old is None:
        return coupling
    given = ", ".join(f"{k}={v!r}" for k, v in (("extrapolation", extrapolation),
                                                ("input_rates", input_rates)) if v)
    prefix = f"{where}: " if where else ""
    if coupling is not None:
        raise ValueError(f"{prefix}give coupling={coupling!r} or {given}, not both "
                         f"({given} is the deprecated spelling of coupling={old!r})")
    warnings.warn(f"{prefix}{given} is deprecated: give coupling={old!r}", DeprecationWarning,
                  stacklevel=stacklevel)
    return old


def make_coupling(coupling: Any = None, *, extrapolation: Optional[str] = None,
                  input_rates: bool = False) -> Coupling:
    """A :class:`Coupling` from a name of :data:`COUPLINGS`.

    Parameters
    ----------
    coupling : Coupling, str or None
        A coupling (returned as it is), or its name (``"zoh"``, ``"linear"``, ``"quadratic"``,
        ``"linear+rates"``, ``"quadratic+rates"``); ``None``: the zero-order hold.
    extrapolation, input_rates
        Deprecated (a :class:`DeprecationWarning`): the older spelling of ``coupling``
        (:func:`legacy_coupling`).

    Returns
    -------
    Coupling

    Raises
    ------
    ValueError
        For an unknown name, both spellings at once, or ``input_rates`` without an
        extrapolation.
    """
    coupling = coupling_argument(coupling, extrapolation, input_rates, where="make_coupling")
    if isinstance(coupling, Coupling):
        return coupling
    if coupling is None:
        return ZeroOrderHold()
    key = str(coupling).lower()
    if key not in COUPLINGS:
        raise ValueError(f"unknown coupling {coupling!r}; known: {', '.join(COUPLINGS)}")
    return COUPLINGS[key][0]()
