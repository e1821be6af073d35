"""The co-simulation master: execution, algorithms and observers, kept apart.

Roles, as in libcosim:

* :class:`Execution` owns the instances of a :class:`~orchestration.system.System`: it makes them
  through a *factory* (:class:`FMUFactory` for real FMUs; tests pass mock slaves the same way),
  sets the parameters, initializes them with the start values and initial outputs propagated
  along the connections, transfers values between them, and terminates and frees every instance
  on every path.
* An :class:`Algorithm` advances the execution by one communication step: :class:`GaussSeidel`
  (default) and :class:`Jacobi`, optionally with input extrapolation
  (:class:`InputExtrapolator`: constant extrapolated inputs; :class:`InputRates`: a first-order
  hold through the FMUs' ``X_rate`` inputs).  A new algorithm is one new subclass registered in
  :data:`ALGORITHMS`.
* Observers receive the values sampled at every communication point: :class:`ArrayRecorder`
  (NumPy structured array, first field ``time``), :class:`CSVRecorder` (streams to disk in
  chunks, repr-exact floats) and :class:`Guard` (stops an unstable run).

The communication points are ``t_n = start + n*h`` (never accumulated).  At each of them the
values are propagated level by level along the direct-feedthrough graph, so that the inputs and
outputs recorded at ``t_n`` are consistent.

:func:`simulate` puts the pieces together and returns a :class:`Result`.
"""
from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import io
import json
import logging
import math
import platform
import sys
import time as _time
from abc import ABC, abstractmethod
import functools
from functools import partial
from operator import itemgetter
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from orchestration.fmu import FMUError, FMUPackage, LogMessage
from orchestration.system import (Component, System, SystemDescriptionError, SystemGraph,
                                  run_times, split_name)

__all__ = [
    "simulate", "check_system", "Result", "Execution", "Algorithm", "GaussSeidel", "Jacobi",
    "VariableStep", "InputExtrapolator", "InputRates", "ALGORITHMS",
    "FMUFactory", "Observer", "ArrayRecorder", "CSVRecorder", "Guard", "Unstable",
    "DEFAULT_FMU_DIR", "package_versions", "read_csv",
]

log = logging.getLogger("orchestration.master")

DEFAULT_FMU_DIR = Path(__file__).resolve().parent.parent / "fmus"

_LEVELS = {"ok": logging.DEBUG, "pending": logging.DEBUG, "warning": logging.WARNING,
           "discard": logging.WARNING, "error": logging.ERROR, "fatal": logging.ERROR}


def _log_message(msg: LogMessage) -> None:
    log.log(_LEVELS.get(msg.status, logging.INFO), "%s", msg)


# ====================================================================== factories
class FMUFactory:
    """Makes :class:`~orchestration.fmu.FMUInstance` objects; each FMU file is loaded once.

    The FMU of a component is ``component.fmu`` when given, else ``<fmu_dir>/<model>.fmu``.
    A factory is the hook through which an :class:`Execution` gets its slaves: any object with
    ``model_description(component)``, ``instantiate(component, on_message)``,
    ``describe(component)`` and ``close()`` will do (the tests inject mock slaves this way).
    """

    def __init__(self, fmu_dir: Union[str, Path] = DEFAULT_FMU_DIR):
        self.fmu_dir = Path(fmu_dir)
        self._packages: Dict[Path, FMUPackage] = {}

    def path(self, component: Component) -> Path:
        return Path(component.fmu) if component.fmu else self.fmu_dir / f"{component.model}.fmu"

    def package(self, component: Component) -> FMUPackage:
        path = self.path(component).resolve()
        if path not in self._packages:
            if not path.is_file():
                raise FileNotFoundError(
                    f"instance '{component.name}': FMU file {path} does not exist "
                    f"(build it with `pza-cosim build {component.model}`)")
            pkg = FMUPackage(path)
            if pkg.model_name != component.model:
                raise SystemDescriptionError(
                    f"instance '{component.name}': {path} holds model '{pkg.model_name}', "
                    f"not '{component.model}'")
            self._packages[path] = pkg
        return self._packages[path]

    def model_description(self, component: Component):
        return self.package(component).model_description

    def instantiate(self, component: Component, on_message=None):
        return self.package(component).instantiate(component.name, on_message=on_message)

    def describe(self, component: Component) -> Dict[str, Any]:
        pkg = self.package(component)
        digest = hashlib.sha256(pkg.path.read_bytes()).hexdigest()
        return {"model": pkg.model_name, "guid": pkg.guid, "fmu": str(pkg.path), "sha256": digest,
                "generationTool": getattr(pkg.model_description, "generationTool", None)}

    def close(self) -> None:
        for pkg in self._packages.values():
            pkg.cleanup()
        self._packages.clear()


class SharedFMUFactory(FMUFactory):
    """An :class:`FMUFactory` whose FMU files stay loaded after a run (``close`` keeps them;
    they are removed at exit): a process that makes many runs of the same FMUs (a worker of
    ``reproduce``) extracts and loads each FMU once, not once per run (0.2 s per run)."""

    def close(self) -> None:
        pass

    def release(self) -> None:
        super().close()


_SHARED: Dict[str, SharedFMUFactory] = {}


def shared_factory(fmu_dir: Union[str, Path] = DEFAULT_FMU_DIR) -> SharedFMUFactory:
    """The process's :class:`SharedFMUFactory` of ``fmu_dir``."""
    key = str(Path(fmu_dir).resolve())
    if key not in _SHARED:
        import atexit

        _SHARED[key] = SharedFMUFactory(fmu_dir)
        atexit.register(_SHARED[key].release)
    return _SHARED[key]


# ====================================================================== execution
class Unstable(Exception):
    """Raised by a guard to stop the run; the verdict becomes ``"unstable"``."""


def _real_reader(slave, vrs):
    vrs = list(vrs)
    fast = getattr(slave, "real_reader", None)  # FMUInstance: the same fmi2GetReal, precompiled
    if fast is not None:
        return fast(vrs)
    return partial(slave.get_real, vrs)


def _real_setter(slave, vrs):
    """``set(values)`` for ``vrs``: the instance's precompiled fmi2SetReal when it has one."""
    vrs = list(vrs)
    fast = getattr(slave, "real_writer", None)
    if fast is not None:
        return fast(vrs)
    return partial(slave.set_real, vrs)


def _stepper(slave):
    """``step(t, h) -> status``: the instance's precompiled fmi2DoStep when it has one."""
    fast = getattr(slave, "stepper", None)
    return fast() if fast is not None else slave.do_step


def _typed_reader(slave, names):
    get = slave.get
    names = tuple(names)
    return partial(get, *names)


class _TransferPlan:
    """A precompiled batch of transfers: read outputs (grouped per instance), then set inputs
    (grouped per instance).  Value references, gains and offsets are resolved once."""

    def __init__(self, execution: "Execution", connection_indices: Sequence[int]):
        self.indices = list(connection_indices)
        ex = execution
        cons = [ex.system.connections[i] for i in self.indices]
        # reads: group the sources per (instance, kind); buffer position of each connection
        read_groups: Dict[Tuple[str, bool], List[str]] = {}
        for con in cons:
            inst, var = split_name(con.src)
            real = ex.graph.variables[inst][var].type == "Real"
            names = read_groups.setdefault((inst, real), [])
            if var not in names:
                names.append(var)
        self.reads: List[Callable[[], List]] = []
        pos: Dict[str, int] = {}
        k = 0
        for (inst, real), names in read_groups.items():
            slave = ex.slaves[inst]
            if real:
                self.reads.append(_real_reader(slave, [ex.vr(inst, n) for n in names]))
            else:
                self.reads.append(_typed_reader(slave, names))
            for n in names:
                pos[f"{inst}.{n}"] = k
                k += 1
        # writes: group the destinations per (instance, kind)
        write_groups: Dict[Tuple[str, bool], List[Tuple[str, int, float, float]]] = {}
        for con in cons:
            inst, var = split_name(con.dst)
            real = ex.graph.variables[inst][var].type == "Real"
            write_groups.setdefault((inst, real), []).append((var, pos[con.src], con.gain,
                                                              con.offset))
        self.writes: List[Callable[[List], None]] = []
        for (inst, real), items in write_groups.items():
            slave = ex.slaves[inst]
            names = [it[0] for it in items]
            idx = [it[1] for it in items]
            if real:
                vrs = [ex.vr(inst, n) for n in names]
                gains = [float(it[2]) for it in items]
                offsets = [float(it[3]) for it in items]
                self.writes.append(_real_writer(_real_setter(slave, vrs), idx, gains, offsets))
            else:
                self.writes.append(_typed_writer(slave.set_values, names, idx))
        #: (connection index, buffer position, gain, offset): what each destination received
        self.received = [(i, pos[c.src], float(c.gain), float(c.offset))
                         for i, c in zip(self.indices, cons)]
        self.last: List = []

    def read(self) -> List:
        """Read the sources only (nothing is set); ``last`` is not changed."""
        buf: List = []
        for read in self.reads:
            buf.extend(read())
        return buf

    def values(self) -> List:
        """Run the plan and return the values read (initialization uses it to see settling)."""
        buf: List = []
        for read in self.reads:
            buf.extend(read())
        for write in self.writes:
            write(buf)
        self.last = buf
        return buf

    __call__ = values  # running the plan is the same work; callers that don't need the values ignore them


def _real_writer(set_values, idx, gains, offsets):
    identity = all(g == 1.0 for g in gains) and all(o == 0.0 for o in offsets)
    if identity:
        if len(idx) == 1:
            i0 = idx[0]
            return lambda buf: set_values([buf[i0]])
        pick = itemgetter(*idx)
        return lambda buf: set_values(pick(buf))
    triples = list(zip(idx, gains, offsets))
    return lambda buf: set_values([g * buf[i] + o for i, g, o in triples])


def _typed_writer(set_values, names, idx):
    pairs = list(zip(names, idx))
    return lambda buf: set_values({n: buf[i] for n, i in pairs})


class Execution:
    """The instances of a system, their connections, and their life cycle.

    Use as a context manager (or call :meth:`close`): every instance is terminated and freed,
    whatever happens, and the factory releases its FMU files.
    """

    def __init__(self, system: System, factory=None, *, start_time: float = 0.0,
                 stop_time: Optional[float] = None,
                 on_message: Optional[Callable[[LogMessage], None]] = _log_message,
                 check: bool = True):
        self.system = system
        self.factory = factory if factory is not None else FMUFactory()
        self.start_time = float(start_time)
        self.stop_time = stop_time
        self.on_message = on_message
        self.slaves: Dict[str, Any] = {}
        self._vrs: Dict[Tuple[str, str], int] = {}
        self._closed = False
        try:
            descriptions = {c.name: self.factory.model_description(c) for c in system.components}
            self.graph: SystemGraph = system.analyse(descriptions)
        except BaseException:
            self.factory.close()
            raise
        self.warnings = list(self.graph.warnings)
        for w in self.warnings:
            log.info("%s: %s", system.name, w)
        self.levels: List[_TransferPlan] = []

    # ------------------------------------------------------------------ set-up
    def vr(self, instance: str, name: str) -> int:
        key = (instance, name)
        if key not in self._vrs:
            self._vrs[key] = self.graph.variables[instance][name].valueReference
        return self._vrs[key]

    def instantiate(self) -> None:
        """Instantiate every component (logging on) and set its parameters."""
        for comp in self.system.components:
            forward = None
            if self.on_message is not None:
                forward = self.on_message
            self.slaves[comp.name] = self.factory.instantiate(comp, forward)
        for comp in self.system.components:
            if comp.parameters:
                self.slaves[comp.name].set_values(dict(comp.parameters))
        self.levels = [_TransferPlan(self, level) for level in self.graph.levels]

    def plan(self, connection_indices: Sequence[int]) -> _TransferPlan:
        """A precompiled transfer of the given connections (for algorithms)."""
        return _TransferPlan(self, connection_indices)

    def initialize(self) -> None:
        """Initialization mode for every instance, with the values propagated until they settle."""
        for comp in self.system.components:
            self.slaves[comp.name].enter_initialization_mode(self.start_time, self.stop_time)
        self._settle("initialization mode")
        for comp in self.system.components:
            self.slaves[comp.name].exit_initialization_mode()
        # once more in step mode: the FMUs have computed their initial outputs on exit
        self._settle("the start time")

    def _settle(self, when: str) -> None:
        if not self.levels:
            return
        previous = None
        passes = len(self.system.connections) + 1
        for _ in range(passes):
            values = [v for plan in self.levels for v in plan.values()]
            if values == previous:
                return
            previous = values
        log.warning("%s: the values of the connections did not settle at %s after %d passes",
                    self.system.name, when, passes)

    def propagate(self) -> None:
        """Transfer every connection, level by level (consistent values at this point)."""
        for plan in self.levels:
            plan()

    # ------------------------------------------------------------------ FMU states (roll back)
    def get_states(self) -> Dict[str, Any]:
        """fmi2GetFMUstate of every instance (free them with :meth:`free_states`)."""
        return {name: slave.get_state() for name, slave in self.slaves.items()}

    def set_states(self, states: Mapping[str, Any]) -> None:
        """fmi2SetFMUstate of every instance: back to the point :meth:`get_states` saw."""
        for name, state in states.items():
            self.slaves[name].set_state(state)

    def free_states(self, states: Mapping[str, Any]) -> None:
        for name, state in states.items():
            self.slaves[name].free_state(state)

    # ------------------------------------------------------------------ stepping
    def step_instance(self, name: str, t: float, h: float) -> None:
        status = self.slaves[name].do_step(t, h)
        if status:
            self.step_failed(name, status, t, h)

    def step_failed(self, name: str, status: int, t: float, h: float) -> None:
        if status == 1:  # fmi2Warning: the step was done
            return
        slave = self.slaves[name]
        tail = [f"[{m.status}] {m.message}" for m in list(getattr(slave, "messages", []))[-10:]]
        what = {2: "the FMU discarded the step (fmi2Discard)",
                5: "the FMU returned fmi2Pending (asynchronous steps are not supported)"}
        raise FMUError(name, f"fmi2DoStep(t={t!r}, h={h!r})",
                       what.get(status, f"status {status}"), tail)

    # ------------------------------------------------------------------ teardown
    def close(self) -> None:
        """Terminate and free every instance (each one, even if another fails), then the FMUs."""
        if self._closed:
            return
        self._closed = True
        errors = []
        for name, slave in list(self.slaves.items())[::-1]:
            try:
                slave.close()
            except BaseException as exc:  # noqa: BLE001 - keep closing the others
                errors.append(f"{name}: {exc}")
        try:
            self.factory.close()
        except Exception as exc:  # noqa: BLE001
            errors.append(f"factory: {exc}")
        for e in errors:
            log.error("%s: closing failed: %s", self.system.name, e)

    def __enter__(self) -> "Execution":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ====================================================================== algorithms
class Algorithm(ABC):
    """Advances an execution by one communication step, ``t -> t + h``.

    :meth:`prepare` is called once after initialization (precompute what the loop needs);
    :meth:`step` must leave the inputs and outputs consistent at ``t + h`` (usually by ending
    with ``execution.propagate()``).
    """

    name: str = "?"

    @abstractmethod
    def prepare(self, execution: Execution) -> None: ...

    @abstractmethod
    def step(self, t: float, h: float) -> None: ...

    def describe(self) -> Dict[str, Any]:
        return {"name": self.name}


#: the names :func:`simulate` accepts for ``extrapolation``, and the polynomial degree
EXTRAPOLATIONS = {None: 0, "none": 0, "zoh": 0, "linear": 1, "quadratic": 2}


def extrapolation_degree(extrapolation: Optional[str]) -> int:
    key = extrapolation.lower() if isinstance(extrapolation, str) else extrapolation
    try:
        return EXTRAPOLATIONS[key]
    except KeyError:
        raise ValueError(f"unknown extrapolation {extrapolation!r}; known: None, 'linear', "
                         "'quadratic'") from None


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

    def __init__(self, execution: "Execution", plans: Sequence["_TransferPlan"],
                 connections: Iterable[int], degree: int):
        self.degree = int(degree)
        wanted = set(connections)
        ex = execution
        #: (plan, buffer position, gain, offset) of each extrapolated connection
        self.sources: List[Tuple[_TransferPlan, int, float, float]] = []
        by_instance: Dict[str, List[Tuple[int, int]]] = {}
        for plan in plans:
            for i, k, g, o in plan.received:
                con = ex.system.connections[i]
                inst, var = split_name(con.dst)
                if i in wanted and ex.graph.variables[inst][var].type == "Real":
                    by_instance.setdefault(inst, []).append((len(self.sources), ex.vr(inst, var)))
                    self.sources.append((plan, k, g, o))
        self.writers = [(_real_setter(ex.slaves[inst], [vr for _, vr in items]),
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
                inst, var = split_name(con.dst)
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
                out.append((_real_setter(self._ex.slaves[inst], [vr for _, vr in sel]),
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

        A jump (a source's step or pulse edge passed on by a controller's proportional part)
        is a last difference more than :attr:`JUMP` times the one before (plus round-off):
        extrapolating through it would add the jump once more.  The history then restarts at
        the last point, and the algorithm does a corrector step instead (see
        :meth:`GaussSeidel.step`)."""
        hist = self.history
        if len(hist) < 2:
            return False
        if len(hist) >= 3:
            js, _ = self._subset(only)
            (_, a), (_, b), (_, c) = hist[-3:]
            for j in (range(len(a)) if js is None else js):
                x0, x1, x2 = a[j], b[j], c[j]
                d1, d2 = x1 - x0, x2 - x1
                if abs(d2) > self.JUMP * abs(d1) + 1e-14 * (abs(x2) + abs(x1)):
                    # the point after the jump may still hold a fast transient (a derivative
                    # filter's kick): the history restarts after it
                    del hist[:-1]
                    self._restart = True
                    return False
        return True

    #: last difference / previous difference above which the last point is a jump
    JUMP = 4.0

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


def _extrapolated_step(execution: "Execution", ext: "InputExtrapolator", sweep, t: float,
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


class _ForwardHold:
    """Gauss-Seidel with extrapolation: after a forward transfer, the receiving inputs are set
    to the interpolation of their values at ``t`` and ``t + h`` at the middle of the step
    (linear: the mean; quadratic: with the value at ``t - h`` too), the value a slowly varying
    input has on average over the step -- but to the value at ``t`` when the new value is a
    jump (a source's edge at ``t + h``: before it the input had its old value)."""

    def __init__(self, ext: "InputExtrapolator", plan: "_TransferPlan"):
        self.ext = ext
        self.plan = plan
        ex_index = {}
        for j, (src_plan, k, g, o) in enumerate(ext.sources):
            ex_index[(id(src_plan), k, g, o)] = j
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
            d_new = new - old
            if prev is not None and abs(d_new) > InputExtrapolator.JUMP * abs(old - prev[j]) \
                    + 1e-14 * (abs(new) + abs(old)):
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
            self._writers[key] = [(_real_setter(self._ex.slaves[inst], [vr for _, vr in items]),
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


class _ForwardRates:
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
        jump = InputExtrapolator.JUMP
        rate: Dict[int, float] = {}
        for j, k, g, o in self.items:
            new = g * buf[k] + o
            old = last[j]
            d_new = new - old
            if prev is not None and abs(d_new) > jump * abs(old - prev[j]) \
                    + 1e-14 * (abs(new) + abs(old)):
                rate[j] = 0.0
            else:
                rate[j] = d_new * inv
        for write, js in self.writers:
            write([rate[j] for j in js])


class Jacobi(Algorithm):
    """Every instance steps with its inputs from the previous communication point.

    ``extrapolation`` (``None``, ``"linear"``, ``"quadratic"``): every input is set, for the
    step, to the extrapolation of its past values to the end of the step
    (:class:`InputExtrapolator`); with ``input_rates=True`` the inputs keep their values at the
    start of the step and their rate inputs get the slope towards the extrapolated end value
    instead (:class:`InputRates`, a first-order hold).
    """

    name = "jacobi"

    def __init__(self, extrapolation: Optional[str] = None, input_rates: bool = False):
        self.extrapolation = extrapolation
        self.input_rates = bool(input_rates)

    def prepare(self, execution: Execution) -> None:
        self.execution = execution
        self.order = [c.name for c in execution.system.components]
        self._steps = [(name, _stepper(execution.slaves[name])) for name in self.order]
        self._propagate = execution.propagate
        self._failed = execution.step_failed
        degree = extrapolation_degree(self.extrapolation)
        self.extrapolator = None
        self.rates = None
        _check_rates(self)
        if degree:
            self.extrapolator = InputExtrapolator(
                execution, execution.levels, range(len(execution.system.connections)), degree)
            self.extrapolator.observe(execution.start_time)
            if self.input_rates:
                self.rates = InputRates(execution, self.extrapolator)
                self._rated = list(self.rates.rated)

    def _sweep(self, t: float, h: float) -> None:
        for name, do_step in self._steps:
            status = do_step(t, h)
            if status:
                self._failed(name, status, t, h)
        self._propagate()

    def step(self, t: float, h: float) -> None:
        if self.extrapolator is None:
            self._sweep(t, h)
        elif self.rates is not None:
            self.rates.step(self.execution, self._sweep, self._sweep, t, h, self._rated)
        else:
            _extrapolated_step(self.execution, self.extrapolator, self._sweep, t, h)

    def describe(self) -> Dict[str, Any]:
        out: Dict[str, Any] = {"name": self.name}
        if self.extrapolator is not None:
            out["extrapolation"] = self.extrapolator.describe()
            if self.rates is not None:
                out["extrapolation"].update(self.rates.describe(), target="rate inputs: slope "
                                            "from the value at t to the extrapolated end value")
        return out


class JacobiSingleTransfer(Algorithm):
    """Jacobi with libcosim's transfer convention (its fixed-step algorithm): before each step
    the inputs are set once from the outputs read right after the previous step, with no
    propagation through direct feedthrough at the communication points, so a feedthrough
    output is recorded as read right after the step and each feedthrough link in a loop adds
    one step of lag.  :class:`Jacobi` instead propagates along the feedthrough graph, so that
    the values recorded at ``t_n`` are consistent; this class exists to compare with libcosim
    exactly (``tests/test_libcosim.py``)."""

    name = "jacobi-single-transfer"

    def prepare(self, execution: Execution) -> None:
        self.execution = execution
        self.transfer = execution.plan(range(len(execution.system.connections)))
        self.first = True  # the values at the start were propagated by the initialization
        self.steps = [(c.name, execution.slaves[c.name].do_step)
                      for c in execution.system.components]

    def step(self, t: float, h: float) -> None:
        if not self.first:
            self.transfer()
        self.first = False
        for name, do_step in self.steps:
            status = do_step(t, h)
            if status:
                self.execution.step_failed(name, status, t, h)


class GaussSeidel(Algorithm):
    """Instances step one after the other in the feedthrough order; each one's new outputs are
    passed on to the instances after it before they step.

    The order comes from the FMUs' output dependencies (see
    :meth:`orchestration.system.System.analyse`): an instance whose outputs feeding others do
    not depend directly on its inputs (a plant) steps first.  ``order`` overrides it.

    ``extrapolation`` (``"linear"``, ``"quadratic"``): see :class:`InputExtrapolator` and
    :class:`_ForwardHold`; with ``input_rates=True`` a first-order hold through the FMUs' rate
    inputs instead (:class:`InputRates`): the forward connections get the slope to the
    source's actual new value, the backward ones the slope to their extrapolated end value.
    """

    name = "gauss-seidel"

    def __init__(self, order: Optional[Sequence[str]] = None,
                 extrapolation: Optional[str] = None, input_rates: bool = False):
        self.requested_order = list(order) if order is not None else None
        self.extrapolation = extrapolation
        self.input_rates = bool(input_rates)

    def prepare(self, execution: Execution) -> None:
        self.execution = execution
        names = [c.name for c in execution.system.components]
        order = self.requested_order or list(execution.graph.order)
        if sorted(order) != sorted(names):
            raise SystemDescriptionError(
                f"Gauss-Seidel order {order} is not a permutation of the instances {names}")
        self.order = order
        position = {name: k for k, name in enumerate(order)}
        forward: List[List[int]] = [[] for _ in order]
        for i, con in enumerate(execution.system.connections):
            s, _ = split_name(con.src)
            d, _ = split_name(con.dst)
            if position[d] > position[s]:
                forward[position[s]].append(i)
        self._steps = []
        for k, name in enumerate(order):
            plan = execution.plan(forward[k]) if forward[k] else None
            self._steps.append((name, _stepper(execution.slaves[name]), plan))
        self.closing = _closing_connections(execution, forward)
        plans = [execution.plan([i for i in level if i in self.closing])
                 for level in execution.graph.levels]
        plans = [p for p in plans if p.indices]

        def propagate() -> None:
            for plan in plans:
                plan()
        self._propagate = propagate
        self._failed = execution.step_failed
        self._plans = plans
        self.backward = sorted(set(range(len(execution.system.connections)))
                               - {i for f in forward for i in f})
        degree = extrapolation_degree(self.extrapolation)
        self.extrapolator = None
        self.rates = None
        _check_rates(self)
        if degree:
            # every connection, as the full propagation at a communication point passes it
            every = range(len(execution.system.connections))
            self.extrapolator = InputExtrapolator(execution, execution.levels, every, degree)
            self.extrapolator.observe(execution.start_time)
            self._forward = [(k, _ForwardHold(self.extrapolator, plan)) if plan else (k, None)
                             for k, (_, _, plan) in enumerate(self._steps)]
            self._backward_set = set(self.backward)
            if self.input_rates:
                self.rates = rates = InputRates(execution, self.extrapolator)
                cindex = self.extrapolator.connection_index
                self._backward_rated = [cindex[i] for i in self.backward if i in cindex]
                # a forward connection to an input without a rate is transferred right after
                # its target has stepped, not before: the target steps with the value at t
                # (a TransportDelay stores its input at doStep as the sample at t) and its
                # outputs read after it see the value at t + h
                rated = {i for i in range(len(execution.system.connections))
                         if cindex.get(i) in rates.rated}
                into: Dict[int, List[int]] = {}
                for f in forward:
                    for i in f:
                        if i not in rated:
                            d, _ = split_name(execution.system.connections[i].dst)
                            into.setdefault(position[d], []).append(i)
                self._rate_steps = []
                for k, (name, do_step, _) in enumerate(self._steps):
                    fwd = [i for i in forward[k] if i in rated]
                    self._rate_steps.append(
                        (name, do_step, execution.plan(into[k]) if k in into else None,
                         _ForwardRates(execution, rates, fwd) if fwd else None))

    def _step_in_order(self, t: float, h: float) -> None:
        """Each FMU in the sweep order, each forward connection after its source has stepped."""
        for name, do_step, plan in self._steps:
            status = do_step(t, h)
            if status:
                self._failed(name, status, t, h)
            if plan is not None:
                plan()

    def _sweep(self, t: float, h: float) -> None:
        self._step_in_order(t, h)
        self._propagate()

    def _held_sweep(self, t: float, h: float) -> None:
        """The sweep with the forward inputs held at their interpolation over the step, then
        every connection transferred with its true value at ``t + h``."""
        for (name, do_step, plan), (_, hold) in zip(self._steps, self._forward):
            status = do_step(t, h)
            if status:
                self._failed(name, status, t, h)
            if plan is not None:
                plan()
                hold()
        self.execution.propagate()

    def step(self, t: float, h: float) -> None:
        ext = self.extrapolator
        if ext is None:
            self._sweep(t, h)
            return
        if self.rates is not None:
            self._rate_sweep(t, h)
            return
        _extrapolated_step(self.execution, ext, self._held_sweep, t, h,
                           only=self._backward_set)

    def _rate_sweep(self, t: float, h: float) -> None:
        """The sweep with a first-order hold through the rate inputs (:class:`InputRates`),
        then every connection transferred with its true value at ``t + h``."""
        self.rates.step(self.execution, self._rate_pass, self._plain_sweep, t, h,
                        self._backward_rated, self._backward_set)

    def _plain_sweep(self, t: float, h: float) -> None:
        """The zero-order-hold sweep, ending with the full propagation."""
        self._step_in_order(t, h)
        self.execution.propagate()

    def _rate_pass(self, t: float, h: float) -> None:
        for name, do_step, after, forward in self._rate_steps:
            status = do_step(t, h)
            if status:
                self._failed(name, status, t, h)
            if after is not None:
                after()
            if forward is not None:
                forward(h)
        self.execution.propagate()

    def describe(self) -> Dict[str, Any]:
        out: Dict[str, Any] = {"name": self.name, "order": list(getattr(self, "order", []))}
        if getattr(self, "extrapolator", None) is not None:
            out["extrapolation"] = dict(self.extrapolator.describe(),
                                        target="backward inputs: end of the step; forward "
                                               "inputs: middle of the step",
                                        backward=[str(self.execution.system.connections[i])
                                                  for i in self.backward])
            if self.rates is not None:
                out["extrapolation"].update(
                    self.rates.describe(), target="rate inputs: slope from the value at t to "
                    "the actual (forward) or extrapolated (backward) value at t + h")
        return out


def _check_rates(algorithm) -> None:
    if algorithm.input_rates and not extrapolation_degree(algorithm.extrapolation):
        raise ValueError(f"{algorithm.name}: input_rates=True needs extrapolation 'linear' or "
                         "'quadratic' (the slope of a backward or Jacobi input is taken towards "
                         "its extrapolated end value)")


#: the catalogue's event sources and delays, as the master sees them in a system description:
#: a SignalSource's edges (by waveform), and the parameter of each block that replays its
#: input (or its own output) later by that parameter's value
_EVENT_DELAYS = {"TransportDelay": "delay", "SmithPredictorMIMC": "model_delay"}
_MAX_BREAKPOINTS = 100_000


def _parameter(execution: "Execution", comp: Component, name: str) -> float:
    if name in comp.parameters:
        return float(comp.parameters[name])
    var = execution.graph.variables[comp.name].get(name)
    if var is None or var.start is None:
        raise SystemDescriptionError(f"{comp.name}: no value for parameter {name!r}")
    return float(var.start)


def source_edges(execution: "Execution", stop: float) -> List[float]:
    """The times at which the SignalSources of the system jump or kink (in ``[start, stop]``):
    step and sine start, pulse start and end, every sample time of a noise source."""
    start = execution.start_time
    edges: List[float] = []
    for comp in execution.system.components:
        if comp.model != "SignalSource":
            continue
        wave = int(_parameter(execution, comp, "waveform"))
        t0 = _parameter(execution, comp, "start_time")
        if wave in (1, 4):
            edges.append(t0)
        elif wave == 2:
            edges += [t0, t0 + _parameter(execution, comp, "width")]
        elif wave == 3:
            ts = _parameter(execution, comp, "sample_time")
            k0 = max(0, math.ceil((start - t0) / ts - 1e-9))
            n = int(math.floor((stop - t0) / ts + 1e-9)) - k0 + 1
            edges += [t0 + k * ts for k in range(k0, k0 + min(max(n, 0), _MAX_BREAKPOINTS))]
    return sorted(e for e in edges if start - 1e-12 <= e <= stop)


def event_delays(execution: "Execution") -> List[float]:
    """The delays of the blocks that replay a signal later (TransportDelay ``delay``,
    SmithPredictorMIMC ``model_delay``), > 0, without repeats."""
    out: List[float] = []
    for comp in execution.system.components:
        name = _EVENT_DELAYS.get(comp.model)
        if name is not None:
            d = _parameter(execution, comp, name)
            if d > 0.0 and all(abs(d - e) > 1e-12 * max(1.0, d) for e in out):
                out.append(d)
    return sorted(out)


def breakpoints(execution: "Execution", stop: float) -> List[float]:
    """Where the signals of the loop have kinks the master can know of: the sources' edges and
    these edges shifted by every sum of the delays (a delay replays the edge, and in a loop
    its echo is replayed again), up to ``stop``.  At most 100 000 (the earliest)."""
    edges = source_edges(execution, stop)
    delays = event_delays(execution)
    key = lambda t: round(t * 1e9)  # noqa: E731 - times closer than 1 ns are one
    found = {key(t): t for t in edges}
    frontier = list(found.values())
    while frontier and len(found) < _MAX_BREAKPOINTS:
        nxt = []
        for t in frontier:
            for d in delays:
                s = t + d
                if s <= stop and key(s) not in found:
                    found[key(s)] = s
                    nxt.append(s)
        frontier = nxt
    return sorted(found.values())[:_MAX_BREAKPOINTS]


def exact_delay_order(execution: "Execution") -> List[str]:
    """The Gauss-Seidel order of :class:`VariableStep`'s substeps: the default order with

    * every TransportDelay moved to just before the instance that feeds it, so that it steps
      with (and commits) its input at the *start* of the step.  In the default order the delay
      steps after its source and commits the source's value at the end of the step as the
      sample at its start: the delay is one step short, an O(h) error that no step-size
      control sees (it shows up one delay later).  Moved before its source, the delay is exact
      (as under Jacobi);
    * every instance without a connected input (the signal sources) moved to the end, so that
      the others hold the sources' values at the start of the step.  Ahead of the others, a
      source passes its value at the *end* of the step on, and a step that ends on an edge
      holds the value after the edge over the whole step: the edge comes a step early, an
      error of the step's length times the size of the edge that shows in no local estimate
      (a shifted response).  Held from the start, a piecewise-constant source is exact when
      the steps end on its edges (the breakpoints).

    The rest of the sweep keeps Gauss-Seidel's order (the controller sees the plant's new
    output).
    """
    cons = execution.system.connections
    order = list(execution.graph.order)
    fed = {split_name(c.dst)[0] for c in cons}
    sources = [name for name in order if name not in fed]
    order = [name for name in order if name in fed] + sources
    for comp in execution.system.components:
        if comp.model != "TransportDelay":
            continue
        feeders = [split_name(c.src)[0] for c in cons if split_name(c.dst)[0] == comp.name]
        feeders = [f for f in feeders if f in order and f != comp.name]
        if not feeders:
            continue
        first = min(order.index(f) for f in feeders)
        if order.index(comp.name) > first:
            order.remove(comp.name)
            order.insert(first, comp.name)
    return order


class VariableStep(Algorithm):
    """Adaptive communication steps between the output points, with step-doubling error
    control and roll-back through the FMU states (fmi2GetFMUstate/fmi2SetFMUstate).

    :meth:`step` is asked to go from ``t`` to ``t + H`` (``H``: the output interval of
    :func:`simulate`).  It does so in substeps ``dt <= H`` of the ``base`` algorithm.  For each
    substep it saves every FMU state, makes one step of ``dt`` and, from the saved state, two of
    ``dt/2``; the error of the step is the larger of

    * the difference of the two results (step doubling), each output relative to the largest
      magnitude it has had so far (at least its ``scales`` entry: ``{"plant.x": 1e-6}``, the
      size the error is measured against while the output is still near zero; with the
      response's size for every output the tolerance is an error per unit of response), and
    * for the outputs that feed a TransportDelay (``dense``), a quarter of the distance of the
      value at the middle of the step from the mean of its ends: the delay replays its input
      as the straight line through the samples it received, and this is the error of that
      line over the half steps kept (it shows up one delay later, where no local estimate of
      that later step can see it).

    When the error is at most ``tolerance`` the two half steps are kept (the more accurate
    solution, and the finer history for the delays), otherwise every FMU is rolled back and
    the substep retried smaller.  The next ``dt`` is ``dt * 0.9 sqrt(tolerance/err)`` (the
    local error of a zero-order-hold step is ``O(dt^2)``), between ``dt/5`` and ``2 dt``, at
    least ``h_min`` and at most ``H`` (and ``h_max``), on the ladder ``H/2^k`` (so the FMUs'
    cached discretizations are reused).

    Substeps end exactly on the output points and on the *breakpoints* (``breakpoints=True``:
    the sources' edges, and these edges shifted by every sum of the system's delays, up to the
    stop time: see :func:`breakpoints`; or a list of times), and restart there with ``h_restart``
    (a delay replays an edge, and the controllers' kicks at it, at a time the master knows).

    ``base``: the fixed-step algorithm of the substeps; by default Gauss-Seidel in the order of
    :func:`exact_delay_order` (every TransportDelay steps before the instance that feeds it,
    so that it is exact).

    ``stats`` counts the accepted and rejected substeps and the FMU sweeps (one sweep = every
    instance stepped once) they cost.
    """

    name = "variable-step"

    def __init__(self, tolerance: float = 1e-4, h_min: float = 1e-6,
                 h_init: Optional[float] = None, base: Union[None, str, Algorithm] = None,
                 h_max: Optional[float] = None,
                 breakpoints: Union[bool, Sequence[float]] = True,
                 h_restart: float = 1e-4, dense: bool = True,
                 scales: Optional[Mapping[str, float]] = None):
        if not (tolerance > 0 and math.isfinite(tolerance)):
            raise ValueError(f"tolerance = {tolerance!r} must be > 0 and finite")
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
        self.base = self._base or GaussSeidel(order=exact_delay_order(execution))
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
        self._reads = [_real_reader(execution.slaves[inst],
                                    [execution.vr(*split_name(n)) for n in names])
                       for inst, names in groups.items()]
        delayed_inputs = {c.dst for c in execution.system.connections
                          if execution.system.component(split_name(c.dst)[0]).model
                          == "TransportDelay"}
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

    def step(self, t: float, h: float) -> None:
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
                accept = err <= self.tolerance or step <= self.h_min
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

    def describe(self) -> Dict[str, Any]:
        base = self.base.describe() if self.base is not None else {"name": "gauss-seidel",
                                                                      "order": "exact delay"}
        return {"name": self.name, "tolerance": self.tolerance, "h_min": self.h_min,
                "h_max": self.h_max, "h_restart": self.h_restart, "dense": self.dense,
                "breakpoints": (len(self._bps) if hasattr(self, "_bps") else
                                self.breakpoints if isinstance(self.breakpoints, bool) else
                                len(self.breakpoints)),
                "base": base, "stats": dict(getattr(self, "stats", {}))}


def _closing_connections(execution: Execution, forward: Sequence[Sequence[int]]) -> set:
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
            inst, var = split_name(con.src)
            if any(f"{inst}.{inp}" in changed for inp in deps[inst].get(var, ())):
                closing.add(i)
                changed.add(con.dst)
                grew = True
    return closing


ALGORITHMS: Dict[str, Callable[[], Algorithm]] = {
    "gauss-seidel": GaussSeidel,
    "jacobi": Jacobi,
    "jacobi-single-transfer": JacobiSingleTransfer,
    "variable-step": VariableStep,
}


def make_algorithm(algorithm: Union[str, Algorithm]) -> Algorithm:
    if isinstance(algorithm, Algorithm):
        return algorithm
    key = str(algorithm).lower().replace("_", "-")
    if key in ("gaussseidel", "gs"):
        key = "gauss-seidel"
    try:
        return ALGORITHMS[key]()
    except KeyError:
        raise ValueError(f"unknown algorithm {algorithm!r}; known: {', '.join(ALGORITHMS)}") from None


# ====================================================================== observers
class Observer:
    """Receives the sampled values at every communication point ``n`` (time ``t``).

    ``row`` holds the values of ``names`` (given to :meth:`start`) in that order.
    """

    def start(self, names: Sequence[str], types: Sequence[str], n_max: int) -> None: ...

    def sample(self, n: int, t: float, row: Sequence) -> None: ...

    def finish(self) -> None: ...


_DTYPES = {"Real": np.float64, "Integer": np.int32, "Enumeration": np.int32, "Boolean": np.bool_}


class ArrayRecorder(Observer):
    """Keeps every sample; :meth:`result` is a structured array, first field ``time``."""

    def start(self, names, types, n_max):
        self.names = list(names)
        self.types = list(types)
        self._buf = np.empty((n_max + 1, len(self.names) + 1), dtype=np.float64)
        self._n = 0

    def sample(self, n, t, row):
        buf = self._buf[self._n]
        buf[0] = t
        buf[1:] = row
        self._n += 1

    def result(self) -> np.ndarray:
        dtype = [("time", np.float64)] + [(name, _DTYPES.get(typ, np.float64))
                                          for name, typ in zip(self.names, self.types)]
        data = np.empty(self._n, dtype=dtype)
        data["time"] = self._buf[:self._n, 0]
        for j, name in enumerate(self.names):
            data[name] = self._buf[:self._n, j + 1]
        return data


def _formatter(typ: str):
    if typ == "Real":
        return float.__repr__
    if typ == "Boolean":
        return lambda v: "1" if v else "0"
    return lambda v: str(int(v))


class CSVRecorder(Observer):
    """Streams the samples to a CSV file in chunks; memory stays flat however long the run.

    Header ``time,<instance>.<variable>,...``; floats written with ``repr`` (shortest string
    that reads back to the same double), so two runs compare bit for bit.
    """

    def __init__(self, path: Union[str, Path], chunk_rows: int = 4096):
        self.path = Path(path)
        self.chunk_rows = int(chunk_rows)
        self.rows_written = 0
        self.max_buffered = 0
        self._file = None

    def start(self, names, types, n_max):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", newline="", encoding="utf-8")
        self._file.write(",".join(["time", *names]) + "\n")
        self._fmts = [_formatter(t) for t in types]
        self._all_real = all(t == "Real" for t in types)
        self._lines: List[str] = []

    def sample(self, n, t, row):
        if self._all_real:
            line = ",".join([float.__repr__(t), *map(float.__repr__, row)])
        else:
            line = ",".join([float.__repr__(t), *[f(v) for f, v in zip(self._fmts, row)]])
        lines = self._lines
        lines.append(line)
        if len(lines) >= self.chunk_rows:
            self.flush()

    def flush(self):
        if self._lines and self._file is not None:
            self.max_buffered = max(self.max_buffered, len(self._lines))
            self._file.write("\n".join(self._lines) + "\n")
            self.rows_written += len(self._lines)
            self._lines = []

    def finish(self):
        if self._file is not None:
            self.flush()
            self._file.close()
            self._file = None


class Guard(Observer):
    """Stops the run when a value leaves its bound (or is not finite): verdict ``unstable``.

    ``bounds`` maps ``"instance.variable"`` to the largest allowed absolute value; ``check``
    is a callable ``check(t, values) -> bool | str`` with ``values`` a dict of every sampled
    variable, returning a true value (a string is taken as the reason) to stop.
    """

    def __init__(self, bounds: Optional[Mapping[str, float]] = None,
                 check: Optional[Callable[[float, Dict[str, Any]], Any]] = None):
        self.bounds = dict(bounds or {})
        self.check = check
        self.reason: Optional[str] = None

    @property
    def needs(self) -> List[str]:
        return list(self.bounds)

    def start(self, names, types, n_max):
        self.names = list(names)
        self._pos = [(self.names.index(name), float(bound), name)
                     for name, bound in self.bounds.items()]

    def sample(self, n, t, row):
        for j, bound, name in self._pos:
            v = row[j]
            if not abs(v) <= bound:  # also catches NaN
                self.reason = f"|{name}| = {abs(v)!r} exceeds {bound!r} at t = {t!r} s"
                raise Unstable(self.reason)
        if self.check is not None:
            verdict = self.check(t, dict(zip(self.names, row)))
            if verdict:
                self.reason = verdict if isinstance(verdict, str) else \
                    f"the stop condition was met at t = {t!r} s"
                raise Unstable(self.reason)


class _Sampler:
    """Reads the observed variables at a communication point, grouped per instance."""

    def __init__(self, execution: Execution, names: Sequence[str]):
        self.names = list(names)
        groups: Dict[Tuple[str, bool], List[Tuple[int, str]]] = {}
        self.types = []
        for j, qualified in enumerate(self.names):
            inst, var = split_name(qualified)
            v = execution.graph.variables[inst][var]
            self.types.append(v.type)
            groups.setdefault((inst, v.type == "Real"), []).append((j, var))
        self.reads = []
        order = []
        for (inst, real), items in groups.items():
            slave = execution.slaves[inst]
            if real:
                self.reads.append(_real_reader(slave, [execution.vr(inst, n) for _, n in items]))
            else:
                self.reads.append(_typed_reader(slave, [n for _, n in items]))
            order.extend(j for j, _ in items)
        # raw position k holds column order[k]: a permutation back to the column order
        inverse = [0] * len(order)
        for k, j in enumerate(order):
            inverse[j] = k
        self.permute = None if inverse == list(range(len(order))) else (
            itemgetter(*inverse) if len(inverse) > 1 else None)

    def __call__(self) -> List:
        raw: List = []
        for read in self.reads:
            raw.extend(read())
        if self.permute is not None:
            return list(self.permute(raw))
        return raw


# ====================================================================== result
def read_csv(path: Union[str, Path]) -> np.ndarray:
    """A CSV written by :class:`CSVRecorder` as a structured array (names kept as written)."""
    path = Path(path)
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    values = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    data = np.empty(values.shape[0], dtype=[(n, np.float64) for n in header])
    for j, n in enumerate(header):
        data[n] = values[:, j]
    return data


class Result:
    """What a run gives: the data, how it ended, and where it came from.

    ``verdict`` is ``"ok"`` (reached the stop time), ``"unstable"`` (a guard stopped it; not an
    error) or ``"error"`` (an FMU error or discard stopped it: ``partial`` is True and ``error``
    holds the message, naming the instance and quoting the FMU's log).
    """

    def __init__(self, system: System, names: List[str], data: Optional[np.ndarray],
                 csv_path: Optional[Path], provenance: Dict[str, Any], *, partial: bool = False,
                 error: Optional[str] = None, exception: Optional[BaseException] = None,
                 verdict: str = "ok", reason: Optional[str] = None, end_time: float = 0.0,
                 warnings: Sequence[str] = ()):
        self.system = system
        self.names = names
        self.data = data
        self.csv_path = csv_path
        self.provenance = provenance
        self.partial = partial
        self.error = error
        self.exception = exception
        self.verdict = verdict
        self.reason = reason
        self.end_time = end_time
        self.warnings = list(warnings)
        self._loaded: Optional[np.ndarray] = None

    def __repr__(self) -> str:
        n = len(self._array()) if (self.data is not None or self.csv_path) else 0
        return (f"<Result {self.system.name}: {self.verdict}, {n} samples to t={self.end_time!r}"
                f"{', partial' if self.partial else ''}>")

    @property
    def ok(self) -> bool:
        return self.verdict == "ok"

    def _array(self) -> np.ndarray:
        if self.data is not None:
            return self.data
        if self.csv_path is not None:
            if self._loaded is None:
                self._loaded = read_csv(self.csv_path)
            return self._loaded
        raise ValueError("this result kept no data (record_array=False and no csv_path)")

    @property
    def time(self) -> np.ndarray:
        return self._array()["time"]

    def get(self, name: str) -> np.ndarray:
        data = self._array()
        if name not in data.dtype.names:
            raise KeyError(f"'{name}' was not recorded (recorded: {', '.join(self.names)})")
        return data[name]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.get(name)

    def raise_for_error(self) -> "Result":
        if self.exception is not None:
            raise self.exception
        return self

    def to_csv(self, path: Union[str, Path], provenance: bool = True) -> Path:
        """Write the data as CSV (same format as the streaming recorder) and ``<stem>.json``."""
        path = Path(path)
        data = self._array()
        rec = CSVRecorder(path)
        types = [self._type(n) for n in self.names]
        rec.start(self.names, types, len(data))
        cols = [data[n].tolist() for n in self.names]
        for k, t in enumerate(data["time"].tolist()):
            rec.sample(k, t, [c[k] for c in cols])
        rec.finish()
        if provenance:
            self.write_provenance(path.with_suffix(".json"))
        return path

    def _type(self, name: str) -> str:
        kind = self._array().dtype[name].kind
        return {"f": "Real", "i": "Integer", "b": "Boolean"}.get(kind, "Real")

    def write_provenance(self, path: Union[str, Path]) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.provenance, indent=2, default=str) + "\n", encoding="utf-8")
        return path


def package_versions() -> Dict[str, Optional[str]]:
    """The versions of the packages a result depends on, for its provenance (read once per
    process: ``importlib.metadata`` scans every ``sys.path`` entry on each lookup)."""
    return dict(_package_versions())


@functools.lru_cache(maxsize=1)
def _package_versions() -> Dict[str, Optional[str]]:
    from importlib import metadata

    out: Dict[str, Optional[str]] = {"python": sys.version.split()[0]}
    for dist in ("fmpy", "pythonfmu", "numpy", "scipy", "control", "pza-cosim"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


# ====================================================================== simulate
def check_system(system: System, fmu_dir: Union[str, Path] = DEFAULT_FMU_DIR,
                 factory=None) -> List[str]:
    """:meth:`System.check` against the FMUs in ``fmu_dir`` (no instance is made)."""
    factory = factory if factory is not None else FMUFactory(fmu_dir)
    try:
        return system.check({c.name: factory.model_description(c) for c in system.components})
    finally:
        factory.close()


def _n_steps(start: float, stop: float, h: float) -> int:
    span = stop - start
    n = int(round(span / h))
    if abs(start + n * h - stop) > 1e-9 * max(1.0, abs(stop), abs(start)):
        n = int(math.floor(span / h))
        log.warning("stop time %r is not start + n*step (step %r); the run ends at %r",
                    stop, h, start + n * h)
    return n


def simulate(system: System, stop_time: float, step: float, start_time: float = 0.0,
             algorithm: Union[str, Algorithm] = "gauss-seidel",
             fmu_dir: Union[str, Path] = DEFAULT_FMU_DIR,
             csv_path: Optional[Union[str, Path]] = None, record_array: bool = True,
             guard: Union[None, Mapping[str, float], Callable, Guard] = None,
             progress: Union[bool, Callable[[int, int], None]] = False,
             on_message: Optional[Callable[[LogMessage], None]] = _log_message,
             factory=None, observers: Sequence[Observer] = (), raise_on_error: bool = False,
             csv_chunk_rows: int = 4096, extrapolation: Optional[str] = None,
             input_rates: bool = False) -> Result:
    """Co-simulate ``system`` from ``start_time`` to ``stop_time`` with the fixed step ``step``.

    Parameters
    ----------
    algorithm : ``"gauss-seidel"`` (default), ``"jacobi"`` or an :class:`Algorithm`.
    fmu_dir : where ``<model>.fmu`` are found (ignored when ``factory`` is given).
    csv_path : stream the recorded values to this CSV (and the provenance to ``<stem>.json``).
    record_array : keep the values in memory as ``Result.data`` (structured array).
    guard : ``{"instance.variable": bound}``, a callable ``guard(t, values) -> bool | str`` or a
        :class:`Guard`; when it trips the run stops with ``Result.verdict == "unstable"``.
    progress : True for a tqdm bar, or a callable ``progress(n, n_total)``.
    on_message : receives every FMU log message (:class:`~orchestration.fmu.LogMessage`, with
        the instance name); by default they go to the ``orchestration.master`` logger.
    factory : makes the slaves (default :class:`FMUFactory` on ``fmu_dir``); the hook for mocks.
    raise_on_error : raise the :class:`~orchestration.fmu.FMUError` instead of returning the
        partial result (the CSV and provenance are written first either way).
    extrapolation : ``None`` (zero-order hold of the inputs, default), ``"linear"`` or
        ``"quadratic"``: the inputs that only have their value at the start of a step (Jacobi:
        all; Gauss-Seidel: the backward connections) are set to their polynomial extrapolation
        to the end of the step (:class:`InputExtrapolator`).
    input_rates : with ``extrapolation``, a first-order hold instead of constant extrapolated
        inputs, through the ``X_rate`` inputs of the FMUs that have them (:class:`InputRates`):
        each input keeps its value at ``t`` and ramps towards the source's value at ``t + h``
        (actual where the source has stepped, else extrapolated).  Second order where the
        constant extrapolation is first order (docs/performance.md, section 3a).
    """
    step, stop_time, start_time = run_times(step, stop_time, start_time)
    algo = make_algorithm(algorithm)
    if extrapolation is not None:
        extrapolation_degree(extrapolation)  # a bad name is an error before any FMU is loaded
        if not hasattr(algo, "extrapolation"):
            raise ValueError(f"algorithm {algo.name!r} does not extrapolate its inputs")
        algo.extrapolation = extrapolation
    if input_rates:
        if extrapolation is None and not extrapolation_degree(getattr(algo, "extrapolation",
                                                                      None)):
            raise ValueError("input_rates=True needs extrapolation='linear' or 'quadratic'")
        if not hasattr(algo, "input_rates"):
            raise ValueError(f"algorithm {algo.name!r} has no input rates")
        algo.input_rates = True
    n_total = _n_steps(start_time, stop_time, step)
    if isinstance(guard, Guard):
        guard_obs = guard
    elif callable(guard):
        guard_obs = Guard(check=guard)
    elif guard:
        guard_obs = Guard(bounds=guard)
    else:
        guard_obs = None
    csv_path = Path(csv_path) if csv_path is not None else None

    execution = Execution(system, factory if factory is not None else FMUFactory(fmu_dir),
                          start_time=start_time, stop_time=stop_time, on_message=on_message)
    try:
        recorded = system.recorded(execution.graph)
        observed = list(recorded)
        if guard_obs is not None:
            for name in guard_obs.needs:
                inst, var = split_name(name, "guarded variable")
                if var not in execution.graph.variables.get(inst, {}):
                    raise SystemDescriptionError(
                        f"system '{system.name}': guarded variable {name!r} does not exist")
                if name not in observed:
                    observed.append(name)
        n_rec = len(recorded)
        types = [execution.graph.variable(name).type for name in observed]

        array_rec = ArrayRecorder() if record_array else None
        csv_rec = CSVRecorder(csv_path, csv_chunk_rows) if csv_path is not None else None
        recorders: List[Observer] = [o for o in (array_rec, csv_rec) if o is not None]
        recorders += list(observers)

        provenance: Dict[str, Any] = {
            "system": system.name,
            "description": system.description,
            "algorithm": algo.name,
            "start_time": start_time,
            "stop_time": stop_time,
            "step": step,
            "n_steps": n_total,
            "components": {},
            "parameters": {f"{c.name}.{k}": v for c in system.components
                           for k, v in c.parameters.items()},
            "seeds": {f"{c.name}.{k}": v for c in system.components
                      for k, v in c.parameters.items() if "seed" in k.lower()},
            "connections": [{"src": c.src, "dst": c.dst, "gain": c.gain, "offset": c.offset}
                            for c in system.connections],
            "recorded": recorded,
            "guard": ({"bounds": guard_obs.bounds, "callable": guard_obs.check is not None}
                      if guard_obs is not None else None),
            "versions": package_versions(),
            "platform": platform.platform(),
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        }
        for comp in system.components:
            entry = {"model": comp.model, "parameters": dict(comp.parameters)}
            describe = getattr(execution.factory, "describe", None)
            if describe is not None:
                entry.update(describe(comp))
            provenance["components"][comp.name] = entry
    except BaseException:
        execution.close()
        raise

    partial_run, error, exc_kept, verdict, reason = False, None, None, "ok", None
    n_done = 0
    interrupted: Optional[BaseException] = None
    bar = None
    try:
        try:
            for obs in recorders:
                obs.start(recorded, types[:n_rec], n_total)
            if guard_obs is not None:
                guard_obs.start(observed, types, n_total)
            execution.instantiate()
            execution.initialize()
            algo.prepare(execution)
            provenance["algorithm_details"] = algo.describe()
            sampler = _Sampler(execution, observed) if (recorders or guard_obs) else None
            rec_samples = [o.sample for o in recorders]
            guard_sample = guard_obs.sample if guard_obs is not None else None
            trim = n_rec < len(observed)

            # progress reporting every ~0.5 %
            report = None
            if progress is True:
                try:
                    from tqdm import tqdm
                    bar = tqdm(total=n_total, desc=system.name, unit="step", leave=False)
                    report = lambda n, total: bar.update(n - bar.n)  # noqa: E731
                except ImportError:  # pragma: no cover
                    log.warning("tqdm is not installed: no progress bar")
            elif callable(progress):
                report = progress
            every = max(1, n_total // 200)
            next_report = every if report is not None else n_total + 1

            def observe(n: int, t: float) -> None:
                if sampler is None:
                    return
                row = sampler()
                rec_row = row[:n_rec] if trim else row
                for s in rec_samples:
                    s(n, t, rec_row)
                if guard_sample is not None:
                    guard_sample(n, t, row)

            observe(0, start_time)
            algo_step = algo.step
            h = step
            t0 = start_time
            for n in range(n_total):
                algo_step(t0 + n * h, h)
                n1 = n + 1
                n_done = n1
                if sampler is not None:
                    observe(n1, t0 + n1 * h)
                if n1 >= next_report:
                    report(n1, n_total)
                    next_report += every
        except Unstable as exc:
            verdict, reason = "unstable", str(exc)
            log.info("%s: stopped, unstable: %s", system.name, reason)
        except FMUError as exc:
            partial_run, error, exc_kept, verdict = True, str(exc), exc, "error"
            log.error("%s: run stopped at t = %r s: %s", system.name,
                      start_time + n_done * step, exc)
        except KeyboardInterrupt as exc:
            partial_run, error, verdict = True, "interrupted (KeyboardInterrupt)", "error"
            interrupted = exc
        finally:
            if bar is not None:
                bar.close()
            for obs in recorders:
                try:
                    obs.finish()
                except Exception as exc:  # noqa: BLE001
                    log.error("%s: observer %r failed to finish: %s", system.name, obs, exc)
    finally:
        execution.close()

    end_time = start_time + n_done * step
    if "algorithm_details" in provenance:
        provenance["algorithm_details"] = algo.describe()  # with what the run counted
    provenance.update({"verdict": verdict, "partial": partial_run, "error": error,
                       "reason": reason, "end_time": end_time, "steps_done": n_done,
                       "warnings": execution.warnings})
    result = Result(system, recorded, array_rec.result() if array_rec is not None else None,
                    csv_path, provenance, partial=partial_run, error=error, exception=exc_kept,
                    verdict=verdict, reason=reason, end_time=end_time,
                    warnings=execution.warnings)
    if csv_path is not None:
        result.write_provenance(csv_path.with_suffix(".json"))
    if interrupted is not None:
        interrupted.result = result  # type: ignore[attr-defined]
        raise interrupted
    if exc_kept is not None and raise_on_error:
        exc_kept.result = result  # type: ignore[attr-defined]
        raise exc_kept
    return result
