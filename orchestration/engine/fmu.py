"""A thin, name-based layer over fmpy's ``FMU2Slave`` (FMI 2.0) and ``FMU3Slave`` (FMI 3.0) for
one FMU instance.

It owns what every user of an FMU instance needs: the model description, the variables by name,
instantiation with logging on (the FMU's messages are kept and can be forwarded), typed get/set
by name, FMU state, and a ``close`` that always terminates and frees.  An FMU call that fails
raises :class:`FMUError` carrying the instance name and the FMU's own logged messages.

FMI 3.0 co-simulation FMUs are driven through the same methods: their ``Float64`` and ``Int32``
variables are presented as FMI 2.0's ``Real`` and ``Integer`` (:attr:`FMUPackage.variables`; the
master and the system descriptions speak FMI 2.0's type names), the calls are fmi3's
(fmi3GetFloat64, fmi3DoStep, ...), and the error messages name them.
"""
from __future__ import annotations

import atexit
import re
import shutil
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from orchestration.util.archive import MAX_BYTES, check_archive, extract_fmu
from orchestration.util.limits import InputFileError, check_input_file

INT32_MIN, INT32_MAX = -2**31, 2**31 - 1  # fmi2Integer is a C int

__all__ = ["FMUError", "FMUFileError", "FMUInstance", "FMUPackage", "LogMessage"]

_STATUS = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}
#: the calls that change no output (the others advance FMUInstance.generation)
_READ_ONLY_CALLS = ("fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString",
                    "fmi2GetFMUstate", "fmi2FreeFMUstate", "fmi2SerializeFMUstate",
                    "fmi2DeSerializeFMUstate",
                    "fmi3GetFloat64", "fmi3GetInt32", "fmi3GetBoolean", "fmi3GetString",
                    "fmi3GetFMUState", "fmi3FreeFMUState", "fmi3SerializeFMUState",
                    "fmi3DeserializeFMUState")
#: FMI 3.0 types presented under the FMI 2.0 name the rest of the engine uses
_FMI2_TYPE = {"Float64": "Real", "Int32": "Integer"}
#: the FMI call of each operation, by FMI version (the names in messages and in ``_call``)
_CALLS = {
    "2": dict(setReal="fmi2SetReal", setInteger="fmi2SetInteger", setBoolean="fmi2SetBoolean",
              setString="fmi2SetString", getReal="fmi2GetReal", getInteger="fmi2GetInteger",
              getBoolean="fmi2GetBoolean", getString="fmi2GetString",
              instantiate="fmi2Instantiate", doStep="fmi2DoStep",
              getFMUState="fmi2GetFMUstate", setFMUState="fmi2SetFMUstate",
              freeFMUState="fmi2FreeFMUstate", serializeFMUState="fmi2SerializeFMUstate",
              deserializeFMUState="fmi2DeSerializeFMUstate",
              enterInitializationMode="fmi2EnterInitializationMode",
              exitInitializationMode="fmi2ExitInitializationMode"),
    "3": dict(setReal="fmi3SetFloat64", setInteger="fmi3SetInt32", setBoolean="fmi3SetBoolean",
              setString="fmi3SetString", getReal="fmi3GetFloat64", getInteger="fmi3GetInt32",
              getBoolean="fmi3GetBoolean", getString="fmi3GetString",
              instantiate="fmi3InstantiateCoSimulation", doStep="fmi3DoStep",
              getFMUState="fmi3GetFMUState", setFMUState="fmi3SetFMUState",
              freeFMUState="fmi3FreeFMUState", serializeFMUState="fmi3SerializeFMUState",
              deserializeFMUState="fmi3DeserializeFMUState",
              enterInitializationMode="fmi3EnterInitializationMode",
              exitInitializationMode="fmi3ExitInitializationMode"),
}


#: pythonfmu 0.7.0's own text for an exception that left a callback; the reason is the message
#: the FMU logged before it (docs/reliability.md, "One error path")
_PYTHONFMU_BOILERPLATE = ("Fatal py exception encountered", "unknown error")


def _reason(messages: Sequence[str]) -> Optional[str]:
    """The FMU's own reason among its logged lines (``"[status] text"``): the last error or
    fatal line the model logged itself, else the exception pythonfmu quotes after its
    boilerplate, else the last line of any status."""
    texts = [m for m in messages if m.strip()]
    quoted = None
    for m in reversed(texts):
        body = m.split("] ", 1)[-1]
        if body.startswith(_PYTHONFMU_BOILERPLATE):
            rest = body.split("\n", 1)[1].strip() if "\n" in body else ""
            if quoted is None and rest and rest != "unknown error":
                quoted = rest
            continue
        if m.startswith(("[error]", "[fatal]", "[discard]")):
            return body
    if quoted is not None:
        return quoted
    for m in reversed(texts):
        body = m.split("] ", 1)[-1]
        if not body.startswith(_PYTHONFMU_BOILERPLATE):
            return body
    return None


class FMUFileError(ValueError):
    """A file that is not a readable FMU; the message names the file."""


class FMUError(RuntimeError):
    """An FMU call failed; the message names the instance and gives the FMU's logged reason.

    ``str(exc)`` is one line, ``FMU instance 'plant': fmi2SetReal failed: <the FMU's reason>``
    (the FMI status when the FMU logged nothing); ``messages`` keeps the tail of the FMU's log
    and :attr:`log_text` shows it.
    """

    def __init__(self, instance: str, call: str, detail: str, messages: Sequence[str] = ()):
        self.instance = instance
        self.call = call
        self.detail = detail
        self.messages = list(messages)
        self.reason = _reason(self.messages)
        text = f"FMU instance '{instance}': {call} failed"
        if self.reason:
            # fmpy's "fmi2SetReal failed with status 4 (fatal)." -> "fatal"; a short detail of
            # the master's ("the FMU discarded the step (fmi2Discard)") is kept as it is
            m = re.match(r"^\w+ failed with status \d+ \((\w+)\)", str(detail))
            status = m.group(1) if m else detail if len(str(detail)) <= 80 else None
            text += (f" ({status})" if status else "") + ": " + " ".join(self.reason.split())
        else:
            text += ": " + " ".join(str(detail).split())
        super().__init__(text)

    @property
    def log_text(self) -> str:
        """The status and the FMU's log, several lines (for ``--debug`` and the provenance)."""
        out = f"{self.call}: {self.detail}"
        if self.messages:
            out += "\n  FMU log:\n    " + "\n    ".join(self.messages)
        return out


@dataclass(frozen=True)
class LogMessage:
    instance: str
    status: str
    category: str
    message: str

    def __str__(self) -> str:
        return f"[{self.status}] {self.instance}: {self.message}" if not self.message.startswith(
            self.instance + ":") else f"[{self.status}] {self.message}"


class FMUPackage:
    """An FMU file: its model description and one extracted copy shared by its instances."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"FMU file {self.path} does not exist")
        try:  # a FIFO, a device or a folder named *.fmu: refused before it is opened
            check_input_file(self.path, "FMU file", MAX_BYTES)
        except InputFileError as exc:
            raise FMUFileError(str(exc)) from None
        if zipfile.is_zipfile(self.path):  # its limits before fmpy reads anything of it
            check_archive(self.path, error=FMUFileError)
        try:
            self.model_description = read_model_description(str(self.path))
        except Exception as exc:  # noqa: BLE001 - not a zip, no modelDescription.xml, bad XML
            raise FMUFileError(f"{self.path}: not a readable FMU ({type(exc).__name__}: "
                               f"{' '.join(str(exc).split())})") from None
        #: "2" or "3": the FMI major version
        self.fmi_major = str(self.model_description.fmiVersion).split(".")[0]
        if self.fmi_major not in _CALLS:
            raise FMUFileError(f"{self.path}: FMI version {self.model_description.fmiVersion} "
                               "is not supported (FMI 2.0 and 3.0 co-simulation are)")
        if self.fmi_major == "3":
            for v in self.model_description.modelVariables:
                v.type = _FMI2_TYPE.get(v.type, v.type)
        self.variables = {v.name: v for v in self.model_description.modelVariables}
        self._unzip_dir: Optional[str] = None

    @property
    def model_name(self) -> str:
        return self.model_description.modelName

    @property
    def guid(self) -> str:
        return self.model_description.guid

    @property
    def unzip_dir(self) -> str:
        if self._unzip_dir is None:  # with the limits of every extraction (util/archive.py)
            self._unzip_dir = extract_fmu(self.path, error=FMUFileError)
        return self._unzip_dir

    def cleanup(self) -> None:
        """Remove the extracted copy -- at exit, if Python modules were imported from it (the
        package an FMU packs serves every later instance of the same FMU in the process, and a
        submodule may be imported lazily; docs/pythonfmu-workarounds.md, "One module of a name
        per process")."""
        if self._unzip_dir is not None:
            d = self._unzip_dir
            self._unzip_dir = None
            root = str(Path(d).resolve())
            # only a package's folder is needed later (its submodules are imported lazily);
            # a plain module imported from here is in sys.modules already
            in_use = any(str(entry).startswith(root)
                         for m in list(sys.modules.values())
                         for entry in (getattr(m, "__path__", None) or ()))
            if in_use:
                atexit.register(shutil.rmtree, d, True)
            else:
                shutil.rmtree(d, ignore_errors=True)

    def variable(self, name: str):
        try:
            return self.variables[name]
        except KeyError:
            raise KeyError(f"FMU {self.model_name} has no variable '{name}' "
                           f"(it has {', '.join(self.variables)})") from None

    def instantiate(self, instance_name: str, **kwargs) -> "FMUInstance":
        return FMUInstance(self, instance_name, **kwargs)


def _added_resources_entry(n_before: int, unzip_dir: str) -> Optional[str]:
    """The entry an instantiation inserted at ``sys.path[0]`` (pythonfmu: the FMU's resources
    folder), or None when it inserted none."""
    if len(sys.path) != n_before + 1:
        return None
    entry = sys.path[0]
    try:
        if Path(entry).resolve() == (Path(unzip_dir) / "resources").resolve():
            return entry
    except (OSError, TypeError, ValueError):
        pass
    return None


class FMUInstance:
    """One instantiated co-simulation slave, addressed by variable names."""

    def __init__(self, package: FMUPackage, instance_name: str,
                 on_message: Optional[Callable[[LogMessage], None]] = None):
        self.package = package
        self.name = instance_name
        self.messages: List[LogMessage] = []
        self._on_message = on_message
        cs = package.model_description.coSimulation
        if cs is None:
            raise FMUError(instance_name, "loading", f"{package.path} has no co-simulation "
                                                      "interface (model exchange only)")
        self._v3 = package.fmi_major == "3"
        self._names = _CALLS[package.fmi_major]
        try:
            self._slave = (FMU3Slave if self._v3 else FMU2Slave)(
                guid=package.guid, unzipDirectory=package.unzip_dir,
                modelIdentifier=cs.modelIdentifier, instanceName=instance_name)
        except Exception as exc:  # noqa: BLE001 - a missing or broken shared library
            raise FMUError(instance_name, "loading its shared library",
                           f"{package.path.name}: {type(exc).__name__}: {exc}") from exc
        self._alive = False
        self._initialized = False
        self._sys_path_entry: Optional[str] = None
        self._vr_cache: Dict[str, Tuple[str, int]] = {}
        #: counts the calls that may change the instance's outputs (every call but the
        #: fmi2Get* ones, fmi2GetFMUstate and state (de)serialization); a Real output read at
        #: the current generation is still the output's value (:meth:`cached_real_reader`)
        self.generation = 0
        self._seen: Dict[int, Tuple[int, float]] = {}
        self._instantiate()

    # ---------------------------------------------------------------- plumbing
    def _instantiate(self) -> None:
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
            fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
        from fmpy import calloc, free

        def logger(component, instance, status, category, message):
            msg = LogMessage(instance.decode(errors="replace") if instance else self.name,
                             _STATUS.get(status, str(status)),
                             category.decode(errors="replace") if category else "",
                             message.decode(errors="replace") if message else "")
            self.messages.append(msg)
            if self._on_message is not None:
                self._on_message(msg)

        if self._v3:  # fmi3's logger has no instance name (this instance's environment)
            self._instantiate_with(lambda: self._slave.instantiate(
                loggingOn=True, logMessage=lambda env, status, category, message: logger(
                    None, None, status, category, message)))
            return
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = callbacks  # keep the ctypes callbacks alive as long as the instance
        self._instantiate_with(lambda: self._slave.instantiate(loggingOn=True,
                                                               callbacks=callbacks))

    def _instantiate_with(self, instantiate) -> None:
        n_path = len(sys.path)
        try:
            instantiate()
        except Exception as exc:
            self._sys_path_entry = _added_resources_entry(n_path, self.package.unzip_dir)
            self._release_sys_path_entry()
            raise FMUError(self.name, self._names["instantiate"], str(exc),
                           self._log_tail()) from exc
        self._sys_path_entry = _added_resources_entry(n_path, self.package.unzip_dir)
        self._alive = True

    def _release_sys_path_entry(self) -> None:
        """Take back the ``sys.path`` entry pythonfmu inserted for this instance (one
        occurrence: other live instances of the same extraction keep theirs).

        See docs/pythonfmu-workarounds.md, "The resources folder is put on sys.path".
        """
        entry, self._sys_path_entry = self._sys_path_entry, None
        if entry is None:
            return
        try:
            sys.path.remove(entry)
        except ValueError:
            return  # someone else removed it
        if entry not in sys.path:
            sys.path_importer_cache.pop(entry, None)

    def _log_tail(self, n: int = 10) -> List[str]:
        return [f"[{m.status}] {m.message}" for m in self.messages[-n:]]

    def _call(self, call: str, fn, *args):
        if not call.startswith(_READ_ONLY_CALLS):
            self.generation += 1
        try:
            return fn(*args)
        except FMICallException as exc:
            raise FMUError(self.name, call, str(exc), self._log_tail()) from exc

    def vr(self, name: str) -> Tuple[str, int]:
        try:
            return self._vr_cache[name]
        except KeyError:
            v = self.package.variable(name)
            self._vr_cache[name] = (v.type, v.valueReference)
            return self._vr_cache[name]

    # ---------------------------------------------------------------- FMI calls by name
    def set(self, **values) -> None:
        self.set_values(values)

    def set_values(self, values: Dict[str, object]) -> None:
        groups: Dict[str, Tuple[List[int], List]] = {}
        for name, value in values.items():
            typ, vr = self.vr(name)
            vrs, vals = groups.setdefault(typ, ([], []))
            vrs.append(vr)
            vals.append(value)
        s, n = self._slave, self._names
        v3 = self._v3
        for typ, (vrs, vals) in groups.items():
            if typ == "Real":
                self._call(n["setReal"], s.setFloat64 if v3 else s.setReal, vrs,
                           [float(v) for v in vals])
            elif typ in ("Integer", "Enumeration"):
                ints = [int(v) for v in vals]
                for v, x in zip(vrs, ints):  # ctypes would wrap it to 32 bits silently
                    if not INT32_MIN <= x <= INT32_MAX:
                        name = next(n for n, (_, r) in self._vr_cache.items() if r == v)
                        raise FMUError(self.name, n["setInteger"],
                                       f"'{name}' = {x!r} does not fit an FMI Integer "
                                       f"(32 bits: {INT32_MIN} .. {INT32_MAX})")
                self._call(n["setInteger"], s.setInt32 if v3 else s.setInteger, vrs, ints)
            elif typ == "Boolean":
                self._call(n["setBoolean"], s.setBoolean, vrs, [bool(v) for v in vals])
            elif typ == "String":
                self._call(n["setString"], s.setString, vrs, [str(v) for v in vals])
            else:
                raise TypeError(f"instance '{self.name}': variables of type {typ} are not supported")

    def get(self, *names: str) -> List:
        out = []
        s, n = self._slave, self._names
        v3 = self._v3
        for name in names:
            typ, vr = self.vr(name)
            if typ == "Real":
                out.append(self._call(n["getReal"], s.getFloat64 if v3 else s.getReal, [vr])[0])
            elif typ in ("Integer", "Enumeration"):
                out.append(self._call(n["getInteger"], s.getInt32 if v3 else s.getInteger,
                                      [vr])[0])
            elif typ == "Boolean":
                out.append(bool(self._call(n["getBoolean"], s.getBoolean, [vr])[0]))
            else:
                out.append(self._call(n["getString"], s.getString, [vr])[0])
        return out

    def get_real(self, vrs: Sequence[int]) -> List[float]:
        s = self._slave
        return self._call(self._names["getReal"], s.getFloat64 if self._v3 else s.getReal,
                          list(vrs))

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        s = self._slave
        self._call(self._names["setReal"], s.setFloat64 if self._v3 else s.setReal, list(vrs),
                   list(values))

    # ---------------------------------------------------------------- precompiled fast calls
    # A master's inner loop calls the same fmi2GetReal/fmi2SetReal with the same value
    # references at every step.  These closures make the identical FMI calls straight through
    # the shared library's ctypes functions, with the value-reference and value arrays built
    # once: fmpy's Python layer (new ctypes arrays and a logging check per call) costs more
    # than the call itself.  A status above fmi2Warning raises FMUError as before.
    def _real_call(self, vrs: Sequence[int], op: str):
        """What a precompiled fmi2GetReal or fmi2SetReal (``op`` "getReal" or "setReal") of
        ``vrs`` calls: ``(fn, component, c_vrs, n, values, call)``, ``fn(component, c_vrs, n,
        values)`` the shared library's function (FMI 3.0: fmi3GetFloat64 / fmi3SetFloat64, whose
        extra nValues argument is n), ``values`` the array it reads or fills, ``call`` the
        function's name in an :class:`FMUError`."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        n = len(vrs)
        c_vrs = (fmi2ValueReference * n)(*vrs)
        values = (fmi2Real * n)()
        dll = self._slave.dll
        if self._v3:  # fmi3GetFloat64 / fmi3SetFloat64(instance, vrs, nvr, values, nValues)
            f3 = dll.fmi3GetFloat64 if op == "getReal" else dll.fmi3SetFloat64

            def fn(component, c_vrs, n, values):
                return f3(component, c_vrs, n, values, n)
        else:
            fn = dll.fmi2GetReal if op == "getReal" else dll.fmi2SetReal
        return fn, self._slave.component, c_vrs, n, values, self._names[op]

    def real_reader(self, vrs: Sequence[int]) -> Callable[[], List[float]]:
        """``read()`` -> the values of ``vrs`` (one fmi2GetReal per call)."""
        fn, component, c_vrs, n, values, call = self._real_call(vrs, "getReal")
        seen = self._seen
        pairs = list(enumerate(vrs))

        def read() -> List[float]:
            status = fn(component, c_vrs, n, values)
            if status > 1:
                raise FMUError(self.name, call, _STATUS.get(status, str(status)),
                               self._log_tail())
            out = values[:]
            g = self.generation
            for k, vr in pairs:
                seen[vr] = (g, out[k])
            return out
        return read

    def cached_real_reader(self, vrs: Sequence[int]) -> Callable[[], List[float]]:
        """``read()`` -> the values of ``vrs``, taken from the last fmi2GetReal of each when
        nothing that may change an output was called on the instance since (no fmi2DoStep,
        no fmi2Set*, no fmi2SetFMUstate: :attr:`generation`), else one fmi2GetReal.

        A master reads every output it passes along a connection after the instance stepped
        or received inputs; recording the same outputs at the communication point then costs
        no second call (reading has no side effect in FMI, and an output only changes
        through calls on its own instance).
        """
        vrs = list(vrs)
        fresh = self.real_reader(vrs)
        seen = self._seen

        def read() -> List[float]:
            g = self.generation
            out = []
            for vr in vrs:
                e = seen.get(vr)
                if e is None or e[0] != g:
                    return fresh()
                out.append(e[1])
            return out
        return read

    def real_writer(self, vrs: Sequence[int]) -> Callable[[Sequence[float]], None]:
        """``write(values)``: one fmi2SetReal of ``vrs``."""
        fn, component, c_vrs, n, values, call = self._real_call(vrs, "setReal")

        def write(vals: Sequence[float]) -> None:
            values[:] = vals
            self.generation += 1
            status = fn(component, c_vrs, n, values)
            if status > 1:
                raise FMUError(self.name, call, _STATUS.get(status, str(status)),
                               self._log_tail())
        return write

    def stepper(self) -> Callable[[float, float], int]:
        """``step(t, h)`` -> FMI status of fmi2DoStep (0 ok, 1 warning, 2 discard); raises
        :class:`FMUError` on error or fatal, like :meth:`do_step`."""
        component = self._slave.component
        call = self._names["doStep"]
        if self._v3:
            # fmi3DoStep(instance, t, h, noSetFMUStatePriorToCurrentPoint, *eventHandlingNeeded,
            # *terminateSimulation, *earlyReturn, *lastSuccessfulTime); a master may roll back
            from ctypes import byref
            from fmpy.fmi3 import fmi3Boolean, fmi3Float64

            flags = [fmi3Boolean() for _ in range(3)]
            last = fmi3Float64()
            refs = [byref(f) for f in flags] + [byref(last)]
            do3 = self._slave.dll.fmi3DoStep

            def fn(component, t, h, _):
                return do3(component, t, h, False, *refs)
        else:
            fn = self._slave.dll.fmi2DoStep

        def step(t: float, h: float) -> int:
            self.generation += 1
            status = fn(component, t, h, 1)
            if status > 2 and status != 5:
                raise FMUError(self.name, f"{call}(t={t!r}, h={h!r})",
                               _STATUS.get(status, str(status)), self._log_tail())
            return status
        return step

    def initialize(self, start_time: float = 0.0, stop_time: Optional[float] = None,
                   parameters: Optional[Dict[str, object]] = None) -> None:
        """setupExperiment, set ``parameters``, enter and exit initialization mode (FMI 3.0:
        set ``parameters``, enter initialization mode with the experiment, exit)."""
        if self._v3:
            if parameters:
                self.set_values(parameters)
            self._enter3(start_time, stop_time)
        else:
            self._call("fmi2SetupExperiment", self._slave.setupExperiment, None, start_time,
                       stop_time)
            if parameters:
                self.set_values(parameters)
            self._call("fmi2EnterInitializationMode", self._slave.enterInitializationMode)
        self.exit_initialization_mode()

    def _enter3(self, start_time: float, stop_time) -> None:
        self._call("fmi3EnterInitializationMode", self._slave.enterInitializationMode, None,
                   start_time, stop_time)

    def enter_initialization_mode(self, start_time: float = 0.0, stop_time=None) -> None:
        if self._v3:
            self._enter3(start_time, stop_time)
            return
        self._call("fmi2SetupExperiment", self._slave.setupExperiment, None, start_time, stop_time)
        self._call("fmi2EnterInitializationMode", self._slave.enterInitializationMode)

    def exit_initialization_mode(self) -> None:
        self._call(self._names["exitInitializationMode"], self._slave.exitInitializationMode)
        self._initialized = True

    def do_step(self, t: float, h: float) -> int:
        """fmi2DoStep; returns the FMI status (0 ok, 2 discard); raises on error or fatal."""
        self.generation += 1
        try:
            if self._v3:
                self._slave.doStep(t, h, noSetFMUStatePriorToCurrentPoint=False)
                return 0
            return self._slave.fmi2DoStep(self._slave.component, t, h, True)
        except FMICallException as exc:
            if getattr(exc, "status", None) == 2:
                return 2
            raise FMUError(self.name, f"{self._names['doStep']}(t={t!r}, h={h!r})", str(exc),
                           self._log_tail()) from exc

    def _state_call(self, op: str, fmi2_method: str, *args):
        s = self._slave
        return self._call(self._names[op], getattr(s, op if self._v3 else fmi2_method), *args)

    def get_state(self):
        return self._state_call("getFMUState", "getFMUstate")

    def set_state(self, state) -> None:
        self._state_call("setFMUState", "setFMUstate", state)

    def free_state(self, state) -> None:
        self._state_call("freeFMUState", "freeFMUstate", state)

    def serialize_state(self, state) -> bytes:
        return bytes(self._state_call("serializeFMUState", "serializeFMUstate", state))

    def deserialize_state(self, data: bytes):
        return self._state_call("deserializeFMUState", "deSerializeFMUstate", data)

    def close(self) -> None:
        """Terminate (when initialized) and free the instance; safe to call more than once."""
        if not self._alive:
            return
        self._alive = False
        try:
            if self._initialized:
                try:
                    self._slave.terminate()
                except FMICallException:
                    pass  # an instance in error cannot terminate; it is still freed
        finally:
            try:
                self._slave.freeInstance()
            finally:
                self._release_sys_path_entry()

    def __enter__(self) -> "FMUInstance":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
