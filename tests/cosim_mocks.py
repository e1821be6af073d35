"""Small mock slaves with the FMUInstance surface, and hand-made model descriptions.

The model descriptions are real fmpy ``ModelDescription`` objects (the attributes the system
checks and the master read); the slaves implement what the master calls on an
:class:`orchestration.engine.fmu.FMUInstance`: ``vr``, ``set_values``, ``get``, ``get_real``,
``set_real``, ``enter_initialization_mode``, ``exit_initialization_mode``, ``initialize``,
``do_step``, ``close`` and ``messages``.  Every FMI-like call is appended to a shared event log,
so tests can check the order of the calls.
"""
from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

from fmpy.model_description import ModelDescription, ModelVariable, Unknown

from orchestration.engine.fmu import FMUError, LogMessage


def make_md(model: str, inputs: Dict[str, Tuple[float, Optional[str]]] = None,
            outputs: Dict[str, Tuple[Optional[Sequence[str]], Optional[str]]] = None,
            parameters: Dict[str, Tuple[object, Optional[str]]] = None,
            types: Dict[str, str] = None) -> ModelDescription:
    """A model description: ``inputs={name: (start, unit)}``,
    ``outputs={name: (depends_on_inputs or None for 'not declared', unit)}``,
    ``parameters={name: (start, unit)}``; ``types`` overrides the type (default Real)."""
    inputs, outputs, parameters, types = inputs or {}, outputs or {}, parameters or {}, types or {}
    md = ModelDescription(fmiVersion="2.0", modelName=model)
    md.guid = "{mock-" + model + "}"
    variables: Dict[str, ModelVariable] = {}
    vr = 0
    for causality, table in (("parameter", parameters), ("input", inputs), ("output", outputs)):
        for name, spec in table.items():
            start = spec[0] if causality != "output" else None
            unit = spec[1]
            var = ModelVariable(name=name, valueReference=vr, type=types.get(name, "Real"),
                                causality=causality,
                                variability="fixed" if causality == "parameter" else "continuous",
                                start=None if start is None else str(start), unit=unit)
            variables[name] = var
            md.modelVariables.append(var)
            vr += 1
    for name, (deps, _unit) in outputs.items():
        u = Unknown(index=md.modelVariables.index(variables[name]) + 1, variable=variables[name])
        u.dependencies = None if deps is None else [variables[d] for d in deps]
        md.outputs.append(u)
    return md


class MockSlave:
    """Base mock: values by value reference; subclasses give ``outputs()`` and ``advance()``."""

    #: the model description of the mock (a class attribute set by the subclasses)
    md: ModelDescription = None

    def __init__(self, name: str, events: List, on_message=None):
        self.name = name
        self.events = events
        self.on_message = on_message
        self.messages: List[LogMessage] = []
        self.byname = {v.name: v for v in self.md.modelVariables}
        self.values: Dict[int, object] = {}
        for v in self.md.modelVariables:
            if v.start is not None:
                self.values[v.valueReference] = self._cast(v, v.start)
        self.state = "instantiated"
        self.steps: List[Tuple[float, float]] = []
        self.inputs_at_exit: Dict[str, object] = {}
        self.terminated = False
        self.freed = False

    # -------------------------------------------------------- helpers
    @staticmethod
    def _cast(var, value):
        if var.type == "Real":
            return float(value)
        if var.type == "Boolean":
            return value in (True, 1, "true", "1")
        return int(value)

    def v(self, name):
        return self.values[self.byname[name].valueReference]

    def put(self, name, value):
        self.values[self.byname[name].valueReference] = value

    def log(self, status, text):
        msg = LogMessage(self.name, status, "logAll", text)
        self.messages.append(msg)
        if self.on_message is not None:
            self.on_message(msg)

    def _event(self, call, *args):
        if self.events is not None:
            self.events.append((self.name, call) + args)

    def _refresh(self):
        for name, value in self.outputs().items():
            self.put(name, value)

    # -------------------------------------------------------- model (overridden)
    def outputs(self) -> Dict[str, object]:
        return {}

    def advance(self, t: float, h: float) -> int:
        return 0

    def on_exit(self) -> None:
        pass

    # -------------------------------------------------------- FMUInstance surface
    def vr(self, name):
        v = self.byname[name]
        return v.type, v.valueReference

    def set_values(self, values):
        self._event("set_values", dict(values), self.state)
        for name, value in values.items():
            self.put(name, self._cast(self.byname[name], value))

    def get(self, *names):
        self._refresh()
        return [self.v(n) for n in names]

    def get_real(self, vrs):
        self._refresh()
        self._event("get_real", tuple(vrs))
        return [self.values[vr] for vr in vrs]

    def set_real(self, vrs, values):
        vrs, values = list(vrs), list(values)
        self._event("set_real", tuple(vrs), tuple(values))
        for vr, value in zip(vrs, values):
            self.values[vr] = float(value)

    def enter_initialization_mode(self, start_time=0.0, stop_time=None):
        self._event("enter_initialization_mode", start_time)
        self.state = "initialization"
        self.time = start_time

    def exit_initialization_mode(self):
        self._event("exit_initialization_mode")
        self.inputs_at_exit = {v.name: self.v(v.name) for v in self.md.modelVariables
                               if v.causality == "input"}
        self.on_exit()
        self.state = "step"

    def initialize(self, start_time=0.0, stop_time=None, parameters=None):
        self.enter_initialization_mode(start_time, stop_time)
        if parameters:
            self.set_values(parameters)
        self.exit_initialization_mode()

    # fmi2GetFMUstate & co.: the values and the model's own attributes (``x``, ``time``)
    _STATE = ("values", "time", "x")

    def get_state(self):
        self._event("get_state")
        return {k: (dict(v) if isinstance(v, dict) else v)
                for k, v in self.__dict__.items() if k in self._STATE}

    def set_state(self, state):
        self._event("set_state")
        for k, v in state.items():
            setattr(self, k, dict(v) if isinstance(v, dict) else v)

    def free_state(self, state):
        self._event("free_state")

    def do_step(self, t, h):
        self._event("do_step", t, h)
        if self.events is not None:
            self.steps.append((t, h))
        status = self.advance(t, h)
        self.time = t + h
        return status

    def close(self):
        self._event("close")
        if self.state != "instantiated":
            self.terminated = True
        self.freed = True


class Integrator(MockSlave):
    """x' = k*u with the input held over the step (exact for a piecewise constant u)."""

    md = make_md("Integrator", inputs={"u": (0.0, None)}, outputs={"x": ((), None)},
                 parameters={"k": (1.0, None), "x0": (0.0, None)})

    def on_exit(self):
        self.x = self.v("x0")

    def outputs(self):
        return {"x": getattr(self, "x", self.v("x0"))}

    def advance(self, t, h):
        self.x = self.x + h * self.v("k") * self.v("u")
        return 0


class Gain(MockSlave):
    """y = k*u, direct feedthrough, no state."""

    md = make_md("Gain", inputs={"u": (0.0, None)}, outputs={"y": (("u",), None)},
                 parameters={"k": (1.0, None)})

    def outputs(self):
        return {"y": self.v("k") * self.v("u")}


class Constant(MockSlave):
    """y = c."""

    md = make_md("Constant", outputs={"y": ((), None)}, parameters={"c": (1.0, None)})

    def outputs(self):
        return {"y": self.v("c")}


class Faulty(Gain):
    """A gain that fails at its step from ``fail_at`` on: an FMU error, a discard, or Ctrl-C."""

    md = make_md("Faulty", inputs={"u": (0.0, None)}, outputs={"y": (("u",), None)},
                 parameters={"k": (1.0, None), "fail_at": (1e300, None), "mode": (0, None)},
                 types={"mode": "Integer"})

    def advance(self, t, h):
        if t >= self.v("fail_at"):
            mode = self.v("mode")
            if mode == 0:
                self.log("error", f"{self.name}: the mock model broke at t = {t!r}")
                raise FMUError(self.name, f"fmi2DoStep(t={t!r}, h={h!r})", "fmi2Error",
                               [f"[error] {m.message}" for m in self.messages])
            if mode == 1:
                self.log("discard", f"{self.name}: step rejected at t = {t!r}")
                return 2
            raise KeyboardInterrupt
        return 0


class FailingInit(Gain):
    md = make_md("FailingInit", inputs={"u": (0.0, None)}, outputs={"y": (("u",), None)},
                 parameters={"k": (1.0, None)})

    def exit_initialization_mode(self):
        self.log("error", f"{self.name}: cannot initialize")
        raise FMUError(self.name, "fmi2ExitInitializationMode", "fmi2Error",
                       [f"[error] {self.name}: cannot initialize"])


class Chatty(Gain):
    """Logs a message at every step."""

    md = make_md("Chatty", inputs={"u": (0.0, None)}, outputs={"y": (("u",), None)},
                 parameters={"k": (1.0, None)})

    def advance(self, t, h):
        self.log("warning", f"{self.name}: stepping from {t!r}")
        return 0


class Counter(MockSlave):
    """Integer signals: ``n`` counts the steps done, ``twice = 2 * n_in`` (feedthrough)."""

    md = make_md("Counter", inputs={"n_in": (0, None)},
                 outputs={"n": ((), None), "twice": (("n_in",), None)},
                 types={"n_in": "Integer", "n": "Integer", "twice": "Integer"})

    def outputs(self):
        return {"n": len(getattr(self, "_done", ())), "twice": 2 * self.v("n_in")}

    def advance(self, t, h):
        self._done = getattr(self, "_done", []) + [t]
        return 0


MOCKS = {cls.md.modelName: cls
         for cls in (Integrator, Gain, Constant, Faulty, FailingInit, Chatty, Counter)}


class MockFactory:
    """The factory hook of :class:`orchestration.engine.master.Execution`, making mock slaves.

    ``real`` maps model names to an :class:`orchestration.engine.master.FMUFactory` for components that
    are real FMUs (mixed diagrams)."""

    def __init__(self, real=None, log_calls: bool = True):
        self.events: Optional[List] = [] if log_calls else None
        self.made: List[MockSlave] = []
        self.real = real
        self.real_models = set()
        self.closed = False

    def _real(self, component):
        return self.real is not None and component.model not in MOCKS

    def model_description(self, component):
        if self._real(component):
            return self.real.model_description(component)
        return MOCKS[component.model].md

    def instantiate(self, component, on_message=None):
        if self._real(component):
            inst = self.real.instantiate(component, on_message)
            self.made.append(inst)
            return inst
        slave = MOCKS[component.model](component.name, self.events, on_message)
        self.made.append(slave)
        return slave

    def describe(self, component):
        if self._real(component):
            return self.real.describe(component)
        return {"model": component.model, "guid": MOCKS[component.model].md.guid}

    def close(self):
        self.closed = True
        if self.real is not None:
            self.real.close()
