"""The execution: the instances of a system, their connections and their life cycle.

:class:`Execution` owns the instances made by a factory, sets their parameters, initializes
them with the start values and initial outputs propagated along the connections, transfers
values between them (:class:`TransferPlan`, precompiled) and terminates and frees every
instance on every path.  The communication points are ``t_n = start + n*h``; at each of them
the values are propagated level by level along the direct-feedthrough graph, so that the
inputs and outputs recorded at ``t_n`` are consistent.
"""
from __future__ import annotations

import logging
from functools import partial
from operator import itemgetter
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from orchestration.engine.fmu import FMUError, LogMessage
from orchestration.engine.master.factory import FMUFactory, log_message
from orchestration.engine.system import System, SystemGraph

log = logging.getLogger("orchestration.engine.master")


class RunError(RuntimeError):
    """A run that cannot go on, for a reason of the master's (not an FMU's): the run's verdict
    becomes ``"error"`` with this message, and its partial result is kept."""


def real_reader(slave, vrs) -> Callable[[], List[float]]:
    """``read() -> values`` of ``vrs``: the instance's precompiled fmi2GetReal when it has one."""
    vrs = list(vrs)
    fast = getattr(slave, "real_reader", None)
    if fast is not None:
        return fast(vrs)
    return partial(slave.get_real, vrs)


def real_setter(slave, vrs) -> Callable[[Sequence[float]], None]:
    """``set(values)`` for ``vrs``: the instance's precompiled fmi2SetReal when it has one."""
    vrs = list(vrs)
    fast = getattr(slave, "real_writer", None)
    if fast is not None:
        return fast(vrs)
    return partial(slave.set_real, vrs)


def stepper(slave) -> Callable[[float, float], int]:
    """``step(t, h) -> status``: the instance's precompiled fmi2DoStep when it has one."""
    fast = getattr(slave, "stepper", None)
    return fast() if fast is not None else slave.do_step


def typed_reader(slave, names) -> Callable[[], List]:
    """``read() -> values`` of the non-Real variables ``names``."""
    get = slave.get
    names = tuple(names)
    return partial(get, *names)


class TransferPlan:
    """A precompiled batch of transfers: read outputs (grouped per instance), then set inputs
    (grouped per instance).  Value references, gains and offsets are resolved once."""

    def __init__(self, execution: "Execution", connection_indices: Sequence[int]):
        self.indices = list(connection_indices)
        ex = execution
        cons = [ex.system.connections[i] for i in self.indices]
        # reads: group the sources per (instance, kind); buffer position of each connection
        read_groups: Dict[Tuple[str, bool], List[str]] = {}
        for con in cons:
            inst, var = con.src_port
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
                self.reads.append(real_reader(slave, [ex.vr(inst, n) for n in names]))
            else:
                self.reads.append(typed_reader(slave, names))
            for n in names:
                pos[f"{inst}.{n}"] = k
                k += 1
        # writes: group the destinations per (instance, kind)
        write_groups: Dict[Tuple[str, bool], List[Tuple[str, int, float, float]]] = {}
        for con in cons:
            inst, var = con.dst_port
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
                self.writes.append(_real_writer(real_setter(slave, vrs), idx, gains, offsets))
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

    Parameters
    ----------
    system : System
        The system description; it is analysed against the FMUs' model descriptions here.
    factory : FMUFactory or None
        Makes the slaves (default: an :class:`~orchestration.engine.master.factory.FMUFactory`); any
        object with its four methods will do (mock slaves in the tests).
    start_time, stop_time : float
        The experiment, as passed to fmi2SetupExperiment [s] (``stop_time`` may be None).
    on_message : callable or None
        Receives every FMU log message (default: the ``orchestration.engine.master`` logger).
    """

    def __init__(self, system: System, factory=None, *, start_time: float = 0.0,
                 stop_time: Optional[float] = None,
                 on_message: Optional[Callable[[LogMessage], None]] = log_message):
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
        self.levels: List[TransferPlan] = []

    # ------------------------------------------------------------------ set-up
    def vr(self, instance: str, name: str) -> int:
        """The value reference of ``instance.name``."""
        key = (instance, name)
        if key not in self._vrs:
            self._vrs[key] = self.graph.variables[instance][name].valueReference
        return self._vrs[key]

    def instantiate(self) -> None:
        """Instantiate every component (logging on) and set its parameters."""
        for comp in self.system.components:
            self.slaves[comp.name] = self.factory.instantiate(comp, self.on_message)
        for comp in self.system.components:
            if comp.parameters:
                self.slaves[comp.name].set_values(dict(comp.parameters))
        self.levels = [TransferPlan(self, level) for level in self.graph.levels]

    def plan(self, connection_indices: Sequence[int]) -> TransferPlan:
        """A precompiled transfer of the given connections (for algorithms)."""
        return TransferPlan(self, connection_indices)

    def initialize(self) -> None:
        """Initialization mode for every instance, with the values propagated until they settle."""
        for comp in self.system.components:
            self.slaves[comp.name].enter_initialization_mode(self.start_time, self.stop_time)
        self._settle("initialization mode")
        for comp in self.system.components:
            self.slaves[comp.name].exit_initialization_mode()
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
        """fmi2FreeFMUstate of every state :meth:`get_states` returned."""
        for name, state in states.items():
            self.slaves[name].free_state(state)

    # ------------------------------------------------------------------ stepping
    def step_failed(self, name: str, status: int, t: float, h: float) -> None:
        """Raise the :class:`~orchestration.engine.fmu.FMUError` of a doStep that returned ``status``
        (nothing for fmi2Warning: the step was done), quoting the FMU's last messages."""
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

