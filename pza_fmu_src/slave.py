"""The FMI plumbing shared by every pza-cosim FMU, written once.

pythonfmu 0.7.0 exports a Python class as an FMI 2.0 co-simulation FMU but leaves out much of
what a good modelDescription carries and what a robust FMU does.  :class:`PzaSlave` adds it, so
that each FMU file only declares its variables and calls its numerical core:

* every variable is declared once with a :class:`Var` (name, causality, unit, range,
  description, which inputs an output depends on directly);
* the modelDescription gets ``UnitDefinitions``, units, min/max, ``InitialUnknowns`` and the
  output dependencies (pythonfmu writes none of them);
* every value set by the host is checked (finite, in range, the variable's own rule) and a bad
  one ends in an exception whose message names the instance, the variable and the value.  The
  message is also put in the FMU log; pythonfmu turns the exception into ``fmi2Fatal`` and
  passes its text to the host's logger when logging is on;
* the FMU state holds every registered variable *and* the core's internal state
  (``get_state``/``set_state``), so ``fmi2GetFMUstate``/``fmi2SetFMUstate`` and their
  serialized form give bit-identical continuations.

Only the standard library and pythonfmu are imported here: the module is packed into each FMU.
"""
from __future__ import annotations

import copy
import ctypes
import functools
import math
import os
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Dict, Optional, Sequence, Tuple
from xml.etree.ElementTree import Element, SubElement

try:  # a built FMU packs pythonfmu's runtime inside this package (docs/pythonfmu-workarounds.md)
    from ._pythonfmu import (Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave,
                             Fmi2Variability, Integer, Real)
    from ._pythonfmu.enums import Fmi2Initial, Fmi2Status
except ImportError:  # the source tree: the installed pythonfmu
    from pythonfmu import (Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability,
                           Integer, Real)
    from pythonfmu.enums import Fmi2Initial, Fmi2Status

__all__ = ["Var", "PzaSlave", "FMUInputError", "UNITS", "positive", "nonnegative", "finite",
           "with_rates", "RATE_SUFFIX"]


class FMUInputError(ValueError):
    """A value given to an FMU (parameter or input) that it cannot use."""


# SI base-unit exponents of every unit the FMUs use (FMI 2.0 spec, section 2.2.2).
# kg, m, s, A; the factor converts to the SI base units.
UNITS: Dict[str, Dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "s2": {"s": 2},
    "Hz": {"s": -1},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N/m": {"kg": 1, "s": -2},
    "N/m2": {"kg": 1, "m": -1, "s": -2},
    "N/V": {"s": 1, "A": 1, "m": -1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "V/s": {"kg": 1, "m": 2, "s": -4, "A": -1},
    "m/V": {"kg": -1, "m": -1, "s": 3, "A": 1},
    "V/m": {"kg": 1, "m": 1, "s": -3, "A": -1},
    "V/(m.s)": {"kg": 1, "m": 1, "s": -4, "A": -1},
    "V.s/m": {"kg": 1, "m": 1, "s": -2, "A": -1},
    "V.s2/m": {"kg": 1, "m": 1, "s": -1, "A": -1},
    "rad": {"rad": 1},
    "1/m": {"m": -1},
    "1/m2": {"m": -2},
    "1/V": {"kg": -1, "m": -2, "s": 3, "A": 1},
}

def _guarded(method):
    """Let an exception leave a pythonfmu callback without corrupting the host: one extra
    reference to the instance, its class and its log queue per escaping exception balances
    pythonfmu 0.7.0's double release (docs/pythonfmu-workarounds.md, "An exception becomes
    fmi2Fatal, and its references are released twice")."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except BaseException:
            for obj in (self, type(self), self.log_queue):
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
            raise
    return wrapper


#: the methods pythonfmu's native layer calls on a slave
_NATIVE_CALLBACKS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
                     "do_step", "terminate", "get_integer", "get_real", "get_boolean",
                     "get_string", "set_integer", "set_real", "set_boolean", "set_string",
                     "_get_fmu_state", "_set_fmu_state", "_get_log_queue")

#: the FMI calls each phase of an instance allows (FMI 2.0 co-simulation state machine,
#: section 4.2.4), quoted in the message of a call made out of order
_ALLOWED = {
    "instantiated": "fmi2SetupExperiment, fmi2Set*/fmi2Get* (start values), "
                    "fmi2Get/SetFMUstate, fmi2FreeInstance",
    "experiment set up": "fmi2EnterInitializationMode, fmi2Set*/fmi2Get*, "
                         "fmi2Get/SetFMUstate, fmi2FreeInstance",
    "initialization mode": "fmi2ExitInitializationMode, fmi2Set*/fmi2Get*, "
                           "fmi2Get/SetFMUstate, fmi2FreeInstance",
    "step complete": "fmi2DoStep, fmi2Set* (inputs, tunable parameters), fmi2Get*, "
                     "fmi2Get/SetFMUstate, fmi2Terminate, fmi2FreeInstance",
    "terminated": "fmi2Get*, fmi2Get/SetFMUstate, fmi2FreeInstance",
}
#: the format tag of a pza-cosim FMU state (checked, with the model and its build, on set)
STATE_FORMAT = "pza-cosim-fmu-state/1"
_REFUSED = "__pza_refused__"


@functools.lru_cache(maxsize=None)
def _source_fingerprint(folder: str) -> str:
    """A digest of the Python sources of the package in ``folder``: which build a state is of."""
    import hashlib

    h = hashlib.sha256()
    for root, dirs, files in sorted(os.walk(folder)):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(root, name)
                h.update(os.path.relpath(path, folder).encode() + b"\0")
                try:
                    with open(path, "rb") as f:
                        h.update(f.read())
                except OSError:
                    pass
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=None)
def _fmu_guid(resources: Optional[str]) -> Optional[str]:
    """The GUID of the FMU whose ``resources`` folder this is (its modelDescription.xml is one
    level up), or None outside an FMU."""
    import re

    if not resources:
        return None
    path = str(resources)
    if path.startswith("file:"):
        from urllib.parse import unquote, urlparse
        path = unquote(urlparse(path).path)
    try:
        with open(os.path.join(os.path.dirname(os.path.normpath(path)), "modelDescription.xml"),
                  "rb") as f:
            m = re.search(rb'guid="([^"]*)"', f.read(65536))
    except OSError:
        return None
    return m.group(1).decode(errors="replace") if m else None

Check = Tuple[Callable[[Any], bool], str]
positive: Check = (lambda v: v > 0, "must be > 0")
nonnegative: Check = (lambda v: v >= 0, "must be >= 0")
finite: Check = (lambda v: math.isfinite(v), "must be finite")


@dataclass(frozen=True)
class Var:
    """One FMI scalar variable of a :class:`PzaSlave`.

    ``depends`` (outputs only) names the inputs the output depends on *directly* (within the
    same communication point); an empty tuple means the output is a function of the FMU's state
    only.  ``getter`` names a method of the slave that computes the value (outputs and
    calculated parameters); otherwise the value is the slave attribute of the same name.
    """

    name: str
    causality: str  # parameter, calculatedParameter, input, output, local
    type: str = "Real"  # Real, Integer, Boolean
    start: Any = None
    unit: Optional[str] = None
    description: str = ""
    min: Optional[float] = None
    max: Optional[float] = None
    checks: Tuple[Check, ...] = ()
    depends: Tuple[str, ...] = ()
    getter: Optional[str] = None
    variability: Optional[str] = None

    @staticmethod
    def parameter(name, start, unit=None, description="", *, type="Real", min=None, max=None,
                  checks=(), variability="fixed") -> "Var":
        return Var(name, "parameter", type, start, unit, description, min, max, tuple(checks),
                   variability=variability)

    @staticmethod
    def input(name, start=0.0, unit=None, description="", *, type="Real") -> "Var":
        return Var(name, "input", type, start, unit, description)

    @staticmethod
    def output(name, unit=None, description="", *, depends=(), getter=None, type="Real") -> "Var":
        return Var(name, "output", type, None, unit, description, depends=tuple(depends),
                   getter=getter)

    @staticmethod
    def calculated(name, unit=None, description="", *, getter=None) -> "Var":
        return Var(name, "calculatedParameter", "Real", None, unit, description, getter=getter,
                   variability="fixed")

    @property
    def fmi_variability(self) -> Fmi2Variability:
        if self.variability:
            return Fmi2Variability[self.variability]
        if self.causality in ("input", "output", "local"):
            return Fmi2Variability.continuous if self.type == "Real" else Fmi2Variability.discrete
        return Fmi2Variability.fixed


_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}

#: ``X_rate`` is the slope of the input ``X`` over the coming communication step
RATE_SUFFIX = "_rate"
_RATE_DESCRIPTION = ("slope of {x} over the coming communication step (first-order hold: "
                     "{x}(t) = {x} + {x}_rate (t - t_n)); 0 holds {x} (the FMI 2.0 default). "
                     "Stands in for fmi2SetRealInputDerivatives, which pythonfmu 0.7.0 does not "
                     "implement")


def with_rates(variables: Sequence[Var], *inputs: str) -> Tuple[Var, ...]:
    """``variables`` followed by an input ``X_rate`` for each named input ``X``.

    Over a doStep from ``t_n`` to ``t_n + h`` the FMU integrates with ``X(t) = X + X_rate
    (t - t_n)``; the outputs at the end of the step (direct feedthrough) see ``X + X_rate h``
    until the host sets ``X`` again (a next step without a new ``X`` continues from there).
    Every rate at 0 (the start value) is the zero-order hold of FMI 2.0 without input
    derivatives, bit for bit.  The rate inputs come after every other variable, so the value
    references of the others do not move.
    """
    by_name = {v.name: v for v in variables}
    rates = []
    for name in inputs:
        var = by_name[name]
        if var.causality != "input" or var.type != "Real":
            raise ValueError(f"'{name}' is not a Real input: it can have no rate")
        unit = f"{var.unit}/s" if var.unit else None
        rates.append(Var.input(name + RATE_SUFFIX, 0.0, unit,
                               _RATE_DESCRIPTION.format(x=name)))
    return tuple(variables) + tuple(rates)


def _fmt(value: float) -> str:
    return f"{value:.16g}"


_ATOMIC = (float, int, bool, str, type(None))


def _copy_state(obj):
    """A deep copy of a core's JSON-like state (dicts, lists, tuples of numbers and strings),
    several times faster than :func:`copy.deepcopy` (no memo: a state has no shared parts);
    anything else goes to :func:`copy.deepcopy`."""
    t = type(obj)
    if t is list:
        if obj and type(obj[0]) is float and all(type(v) is float for v in obj):
            return obj[:]
        return [v if type(v) in _ATOMIC else _copy_state(v) for v in obj]
    if t is dict:
        return {k: v if type(v) in _ATOMIC else _copy_state(v) for k, v in obj.items()}
    if t is tuple:
        return tuple(v if type(v) in _ATOMIC else _copy_state(v) for v in obj)
    if t in _ATOMIC:
        return obj
    return copy.deepcopy(obj)


class PzaSlave(Fmi2Slave):
    """Base of every pza-cosim FMU.

    A subclass sets ``modelName``-like class attributes (``description``), the tuple
    ``variables`` and implements:

    * :attr:`core_parameters` and :meth:`make_core` -- the numerical core, built from the
      (checked) parameters when they are known: on demand in initialization mode, when it is
      left, and after a tunable parameter changed (unchanged parameters keep the core);
    * :meth:`step` -- advance the core from ``t`` by ``h`` with the current inputs.

    The core's ``get_state()``/``set_state()`` (JSON-able data) become part of the FMU state.

    :meth:`check_parameters` may add rules that involve several parameters.
    """

    author = "pza-cosim developers"
    license = "MIT"
    version = "0.1.0"
    variables: ClassVar[Tuple[Var, ...]] = ()
    #: what a host runs when it is given nothing else: 1 s at the 1 ms step of the paper's loops
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = type(self).__name__
        self._specs: Dict[str, Var] = {}
        self._ready = False  # set when initialization mode has been left
        self._phase = "instantiated"  # where the instance is in FMI's state machine
        self._stale = True  # the core does not reflect the parameters yet (before _ready)
        self.time = 0.0
        names = {v.name for v in self.variables}
        # inputs with a rate companion, and how far each has ramped since the host set it
        self._rated = [v.name for v in self.variables if v.causality == "input"
                       and v.name + RATE_SUFFIX in names]
        self._ramp: Dict[str, float] = {name: 0.0 for name in self._rated}
        for var in self.variables:
            self._specs[var.name] = var
            if var.start is not None:
                setattr(self, var.name, var.start)
            getter = None
            if var.getter is not None:
                method = getattr(self, var.getter)
                getter = method
            elif var.causality in ("output", "calculatedParameter"):
                setattr(self, var.name, 0.0 if var.type == "Real" else var.start)
            setter = None
            if var.causality in ("parameter", "input"):
                setter = self._make_setter(var)
            cls = _TYPES[var.type]
            kw = dict(causality=Fmi2Causality[var.causality], description=var.description or None,
                      variability=var.fmi_variability, getter=getter, setter=setter)
            if var.causality == "calculatedParameter":
                kw["initial"] = Fmi2Initial.calculated
            self.register_variable(cls(var.name, **kw))
        self._param_names = [v.name for v in self.variables if v.causality == "parameter"]
        # the value references fmi2Set<Type> may name: parameters and inputs of that type
        self._settable = {t: frozenset(vr for vr, v in self.vars.items()
                                       if self._specs[v.name].causality in ("parameter", "input")
                                       and self._specs[v.name].type == t)
                          for t in ("Real", "Integer", "Boolean")}
        # the getter and setter of every Real variable by value reference: fmi2GetReal and
        # fmi2SetReal call them straight (pythonfmu's loop checks each variable's type)
        self._real_get = {vr: v.getter for vr, v in self.vars.items()
                          if self._specs[v.name].type == "Real"}
        self._real_set = {vr: self.vars[vr].setter for vr in self._settable["Real"]}
        # (name, reader) of every Real output, for the finite check after each step
        self._real_outputs = [
            (v.name, getattr(self, v.getter) if v.getter else
             (lambda name=v.name: getattr(self, name)))
            for v in self.variables if v.causality == "output" and v.type == "Real"]

    # ------------------------------------------------------------------ checks and errors
    def fail(self, message: str) -> None:
        """Log ``message`` as an FMI error and raise it (pythonfmu makes it fmi2Fatal)."""
        text = f"{self.instance_name}: {message}"
        self.log(text, Fmi2Status.error)
        raise FMUInputError(text)

    def _invalid(self, var: Var, value: Any, reason: str) -> None:
        unit = f" {var.unit}" if var.unit and var.unit != "1" else ""
        self.fail(f"{var.causality} '{var.name}' = {value!r}{unit} is invalid: {reason}")

    def check_value(self, var: Var, value: Any) -> Any:
        """Convert ``value`` to the variable's type and check it; raise with a clear message."""
        if var.type == "Real":
            try:
                value = float(value)
            except (TypeError, ValueError):
                self._invalid(var, value, "not a number")
            if not math.isfinite(value):
                self._invalid(var, value, "must be finite")
        elif var.type == "Integer":
            value = int(value)
        else:
            value = bool(value)
        if var.min is not None and value < var.min:
            self._invalid(var, value, f"must be >= {_fmt(var.min)}")
        if var.max is not None and value > var.max:
            self._invalid(var, value, f"must be <= {_fmt(var.max)}")
        for predicate, reason in var.checks:
            if not predicate(value):
                self._invalid(var, value, reason)
        return value

    def _make_setter(self, var: Var):
        ramp = self._ramp if var.name in self._ramp else None

        def setter(value, var=var):
            value = self.check_value(var, value)
            if ramp is not None:  # a new value of a rated input: its ramp starts again
                ramp[var.name] = 0.0
            if var.causality == "parameter" and self._ready:
                if var.fmi_variability != Fmi2Variability.tunable:
                    self.fail(f"parameter '{var.name}' is fixed and cannot change after initialization")
                setattr(self, var.name, value)
                self._configure()
            else:
                setattr(self, var.name, value)
                if var.causality == "parameter":
                    self._stale = True
        return setter

    def check_parameters(self) -> None:
        """Rules that involve several parameters; call :meth:`fail` on a violation."""

    def _configure(self) -> None:
        self.check_parameters()
        try:
            self.setup()
        except (ValueError, ArithmeticError) as exc:
            # a core's own rule (a derived gain or matrix that overflowed, ...) may name no
            # variable the host can set: name the parameters the model was built from
            if not isinstance(exc, FMUInputError) or \
                    not any(f"'{name}'" in str(exc) for name in self._param_names):
                self.fail(f"the parameters give no usable model ({exc}); "
                          f"{self._values_text(('parameter',))}")
            raise

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for name in _NATIVE_CALLBACKS:  # a subclass's own callbacks get the guard too
            if name in cls.__dict__:
                setattr(cls, name, _guarded(cls.__dict__[name]))

    # ------------------------------------------------------------------ FMI life cycle
    def _require(self, call: str, *phases: str) -> None:
        """Refuse ``call`` unless the instance is in one of ``phases``, saying what the phase
        it is in allows (a host that calls out of order gets an FMI error, never an
        AttributeError from inside the model)."""
        if self._phase not in phases:
            self.fail(f"{call} is not allowed in the state '{self._phase}'; allowed there: "
                      f"{_ALLOWED[self._phase]}")

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self._require("fmi2SetupExperiment", "instantiated", "experiment set up")
        start = float(start_time)
        if not math.isfinite(start):
            self.fail(f"fmi2SetupExperiment: start time = {start_time!r} s must be finite")
        if stop_time is not None and not (float(stop_time) >= start):
            self.fail(f"fmi2SetupExperiment: stop time = {stop_time!r} s must not be before "
                      f"the start time {start!r} s")
        self.time = start
        self._phase = "experiment set up"

    def enter_initialization_mode(self):
        self._require("fmi2EnterInitializationMode", "experiment set up")
        self._phase = "initialization mode"

    def exit_initialization_mode(self):
        self._require("fmi2ExitInitializationMode", "initialization mode")
        self._configure()
        self._stale = False
        self._ready = True
        self._phase = "step complete"

    def terminate(self):
        self._require("fmi2Terminate", "step complete", "initialization mode")
        self._phase = "terminated"

    def _check_set(self, typ: str, vrs) -> None:
        """Every value reference of an fmi2Set<typ> names a parameter or input of that type,
        and the instance is not terminated."""
        if self._phase == "terminated":
            self._require(f"fmi2Set{typ}", "step complete")
        if self._settable[typ].issuperset(vrs):
            return
        for vr in vrs:
            var = self.vars.get(vr)
            if var is None:
                self.fail(f"fmi2Set{typ}: no variable has the value reference {vr}")
            spec = self._specs[var.name]
            if spec.type != typ:
                self.fail(f"fmi2Set{typ}: '{var.name}' (value reference {vr}) is a {spec.type} "
                          f"variable; use fmi2Set{spec.type}")
            if spec.causality not in ("parameter", "input"):
                self.fail(f"fmi2Set{typ}: '{var.name}' is an {spec.causality} and can only be "
                          f"read (fmi2Get{typ}); only parameters and inputs can be set")

    def _check_get(self, typ: str, vrs) -> None:
        for vr in vrs:
            var = self.vars.get(vr)
            if var is None:
                self.fail(f"fmi2Get{typ}: no variable has the value reference {vr}")
            if self._specs[var.name].type != typ:
                self.fail(f"fmi2Get{typ}: '{var.name}' (value reference {vr}) is a "
                          f"{self._specs[var.name].type} variable; use "
                          f"fmi2Get{self._specs[var.name].type}")

    def set_real(self, vrs, values):
        if self._phase == "terminated" or not self._settable["Real"].issuperset(vrs):
            self._check_set("Real", vrs)  # refuses, naming the variable and why
        setters = self._real_set
        for vr, value in zip(vrs, values):
            setters[vr](value)

    def set_integer(self, vrs, values):
        if self._phase == "terminated" or not self._settable["Integer"].issuperset(vrs):
            self._check_set("Integer", vrs)  # refuses, naming the variable and why
        return Fmi2Slave.set_integer(self, vrs, values)

    def set_boolean(self, vrs, values):
        if self._phase == "terminated" or not self._settable["Boolean"].issuperset(vrs):
            self._check_set("Boolean", vrs)  # refuses, naming the variable and why
        return Fmi2Slave.set_boolean(self, vrs, values)

    def set_string(self, vrs, values):
        self.fail(f"fmi2SetString: this FMU has no String variables (value references "
                  f"{list(vrs)})")

    def _fresh(self) -> None:
        """Before initialization is done, build the core on demand so that outputs can be read
        in initialization mode (FMI 2.0 allows it; masters propagate initial outputs)."""
        if self._stale and not self._ready:
            self._configure()
            self._stale = False

    def get_real(self, vrs):
        if self._stale and not self._ready:
            self._fresh()
        getters = self._real_get
        try:
            return [float(getters[vr]()) for vr in vrs]
        except (KeyError, TypeError):
            self._check_get("Real", vrs)
            raise

    def get_integer(self, vrs):
        self._fresh()
        try:
            return super().get_integer(vrs)
        except (KeyError, TypeError):
            self._check_get("Integer", vrs)
            raise

    def get_boolean(self, vrs):
        self._fresh()
        try:
            return super().get_boolean(vrs)
        except (KeyError, TypeError):
            self._check_get("Boolean", vrs)
            raise

    def get_string(self, vrs):
        self.fail(f"fmi2GetString: this FMU has no String variables (value references "
                  f"{list(vrs)})")

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._phase != "step complete":
            self._require("fmi2DoStep", "step complete")
        if not (math.isfinite(step_size) and step_size > 0.0):
            self.fail(f"communication step size = {step_size!r} s is invalid: must be > 0 and finite")
        if current_time != self.time:
            # a communication point must be where the last step ended (t + h), up to rounding
            # of t0 + n h against an accumulated time; going back needs fmi2SetFMUstate
            tol = min(1e-9 * max(abs(current_time), abs(self.time), 1.0), 0.5 * step_size)
            if not abs(current_time - self.time) <= tol:
                self.fail(f"fmi2DoStep: communication point t = {current_time!r} s does not "
                          f"follow the last one (the FMU is at t = {self.time!r} s): each "
                          "step starts where the previous ended (t + h); to go back, restore "
                          "an FMU state first")
        self.step(current_time, step_size)
        self.time = current_time + step_size
        for name in self._rated:
            rate = getattr(self, name + RATE_SUFFIX)
            if rate != 0.0:
                self._ramp[name] += rate * step_size
        for name, read in self._real_outputs:
            value = read()
            if not math.isfinite(value):
                self.fail(f"output '{name}' became {value!r} at t = {self.time!r} s "
                          f"(the model diverged) with {self._values_text()}")
        return True

    def now(self, name: str) -> float:
        """The rated input ``name`` at the current time: the value the host set plus its ramp
        since (``X + X_rate h`` after a step, until the host sets ``X`` again)."""
        ramp = self._ramp[name]
        value = getattr(self, name)
        return value + ramp if ramp else value

    def _values_text(self, causalities=("input", "parameter")) -> str:
        """The inputs and parameters with their values, so that a divergence names its cause."""
        parts = []
        for causality in causalities:
            items = [f"'{v.name}' = {getattr(self, v.name)!r}" for v in self.variables
                     if v.causality == causality]
            if items:
                parts.append(f"{causality}s " + ", ".join(items))
        return "; ".join(parts) or "no inputs or parameters"

    # ------------------------------------------------------------------ the numerical core
    #: the parameters the core is built from; the core is rebuilt only when one of them changed,
    #: so restoring an FMU state keeps the core and its caches (discretizations per step size)
    core_parameters: ClassVar[Tuple[str, ...]] = ()
    _core: Any = None
    _core_key: Any = None

    def make_core(self) -> Any:
        """Build the numerical core from the parameters (None: the FMU has no core).

        A ``ValueError`` of the core (a rule the variable checks cannot express) becomes an FMI
        error naming the instance."""
        return None

    def setup(self) -> None:
        key = tuple(getattr(self, name) for name in self.core_parameters)
        if self._core is not None and key == self._core_key:
            return
        try:
            self._core = self.make_core()
        except ValueError as exc:
            self.fail(str(exc))
        self._core_key = key

    def step(self, t: float, h: float) -> None:  # pragma: no cover - every FMU overrides it
        raise NotImplementedError

    def get_state(self) -> Dict[str, Any]:
        """The core's internal state, as plain JSON-able data (lists, floats, ints)."""
        return self._core.get_state() if self._core is not None else {}

    def set_state(self, state: Dict[str, Any]) -> None:
        """Restore what :meth:`get_state` returned."""
        if self._core is not None:
            self._core.set_state(state)

    # ------------------------------------------------------------------ FMU state
    def _state_header(self) -> Dict[str, Any]:
        """What a state says about the FMU it is of: model, build (GUID and source digest)."""
        header = getattr(self, "_header", None)
        if header is None:
            header = {"format": STATE_FORMAT, "model": type(self).__name__,
                      "guid": _fmu_guid(self.resources),
                      "sources": _source_fingerprint(os.path.dirname(os.path.abspath(__file__)))}
            self._header = header
        return header

    def _get_fmu_state(self) -> Dict[str, Any]:
        values = {v.name: getattr(self, v.name) for v in self.variables
                  if v.causality in ("parameter", "input")}
        return {"fmu": self._state_header(), "phase": self._phase,
                "values": values, "time": self.time, "ready": self._ready,
                "ramp": dict(self._ramp),
                "core": _copy_state(self.get_state()) if self._ready else None}

    def _refuse_state(self, state: Any) -> None:
        """Fail unless ``state`` is a state of this FMU (same model, same build)."""
        if not isinstance(state, dict):
            self.fail(f"fmi2SetFMUstate: the state is not an FMU state of this FMU "
                      f"({type(state).__name__})")
        if _REFUSED in state:
            self.fail(f"fmi2SetFMUstate: the state was refused when it was deserialized: "
                      f"{state[_REFUSED]}")
        header = state.get("fmu")
        if not isinstance(header, dict) or header.get("format") != STATE_FORMAT:
            fmt = header.get("format") if isinstance(header, dict) else None
            self.fail("fmi2SetFMUstate: the state is not a pza-cosim FMU state of this "
                      f"version (format {fmt!r}, this FMU writes {STATE_FORMAT!r})")
        mine = self._state_header()
        if header.get("model") != mine["model"]:
            self.fail(f"fmi2SetFMUstate: the state is of the FMU model "
                      f"{header.get('model')!r}, not of this {mine['model']!r}")
        for key, what in (("guid", "GUID"), ("sources", "source digest")):
            if header.get(key) and mine[key] and header[key] != mine[key]:
                self.fail(f"fmi2SetFMUstate: the state is of another build of "
                          f"{mine['model']} ({what} {header[key]}, this FMU {mine[key]}); "
                          "a state can only be set in the FMU that made it")
        if not isinstance(state.get("values"), dict) or \
                not isinstance(state.get("time"), (int, float)) or \
                set(state["values"]) != {v.name for v in self.variables
                                         if v.causality in ("parameter", "input")}:
            self.fail("fmi2SetFMUstate: the state is damaged (its values do not match the "
                      "variables of this FMU)")

    @staticmethod
    def _fmu_state_to_bytes(state: Dict[str, Any]) -> bytes:
        # called by pythonfmu's native layer on the class: it must never raise (an exception
        # here would release the instance's references once too often, see _guarded)
        import json

        try:
            return json.dumps(state).encode("utf-8")
        except Exception as exc:  # noqa: BLE001
            return json.dumps({_REFUSED: f"the state could not be serialized "
                                         f"({type(exc).__name__}: {exc})"}).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> Dict[str, Any]:
        # never raises, for the reason above; bytes that are no state become a marker that
        # fmi2SetFMUstate refuses with the reason (the first call that has the instance's log)
        import json

        try:
            state = json.loads(bytes(data).decode("utf-8"))
        except Exception as exc:  # noqa: BLE001
            return {_REFUSED: f"the {len(data)} bytes are not a serialized FMU state of "
                              f"pza-cosim ({type(exc).__name__}: {exc})"}
        if not isinstance(state, dict):
            return {_REFUSED: f"the bytes hold a {type(state).__name__}, not an FMU state"}
        return state

    def _set_fmu_state(self, state: Dict[str, Any]):
        self._refuse_state(state)
        was_ready = self._ready
        before = {name: getattr(self, name) for name in self._param_names}
        for name, value in state["values"].items():
            setattr(self, name, value)
        self.time = state["time"]
        self._ready = state["ready"]
        self._phase = state.get("phase", "step complete" if self._ready else "instantiated")
        self._ramp.update(state.get("ramp", {}))
        if self._ready:
            # a roll-back with the same parameters keeps the core (and its cached
            # discretizations); only its state is restored
            if not (was_ready and all(before[n] == state["values"].get(n, before[n])
                                      for n in self._param_names)):
                self._configure()
            self.set_state(_copy_state(state["core"]))

    # ------------------------------------------------------------------ modelDescription
    def to_xml(self, model_options: Dict[str, str] = dict()) -> Element:
        root = super().to_xml(model_options)
        root.attrib.pop("generationDateAndTime", None)  # reproducible builds
        # UnitDefinitions goes before LogCategories (FMI 2.0 schema order)
        units = sorted({v.unit for v in self.variables if v.unit})
        if units:
            defs = Element("UnitDefinitions")
            for name in units:
                unit = SubElement(defs, "Unit", name=name)
                SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNITS[name].items()})
            root.insert(list(root).index(root.find("CoSimulation")) + 1, defs)
        # units, ranges and descriptions on every variable
        index = {}
        for i, node in enumerate(root.find("ModelVariables")):
            var = self._specs[node.get("name")]
            index[var.name] = i + 1
            typed = node[0]
            if var.unit:
                typed.set("unit", var.unit)
            if var.min is not None:
                typed.set("min", _fmt(var.min) if var.type == "Real" else str(int(var.min)))
            if var.max is not None:
                typed.set("max", _fmt(var.max) if var.type == "Real" else str(int(var.max)))
            if var.type == "Boolean" and "start" in typed.attrib:
                typed.set("start", "true" if var.start else "false")
        # ModelStructure with dependencies and InitialUnknowns
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = [v for v in self.variables if v.causality == "output"]
        calculated = [v for v in self.variables if v.causality == "calculatedParameter"]
        params = [index[v.name] for v in self.variables if v.causality == "parameter"]
        if outputs:
            node = SubElement(structure, "Outputs")
            for v in outputs:
                deps = [index[d] for d in v.depends]
                SubElement(node, "Unknown", index=str(index[v.name]),
                           dependencies=" ".join(map(str, deps)))
        if outputs or calculated:
            node = SubElement(structure, "InitialUnknowns")
            for v in sorted(outputs + calculated, key=lambda v: index[v.name]):
                deps = sorted(set(params) | {index[d] for d in v.depends})
                SubElement(node, "Unknown", index=str(index[v.name]),
                           dependencies=" ".join(map(str, deps)))
        return root


# Every method pythonfmu's native layer calls on a slave, guarded against the double release.
for _name in _NATIVE_CALLBACKS:
    setattr(PzaSlave, _name, _guarded(getattr(PzaSlave, _name)))
del _name
