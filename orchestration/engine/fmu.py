"""A thin, name-based layer over fmpy's ``FMU2Slave`` for one FMU instance.

It owns what every user of an FMU instance needs: the model description, the variables by name,
instantiation with logging on (the FMU's messages are kept and can be forwarded), typed get/set
by name, FMU state, and a ``close`` that always terminates and frees.  An FMU call that fails
raises :class:`FMUError` carrying the instance name and the FMU's own logged messages.
"""
from __future__ import annotations

import atexit
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

INT32_MIN, INT32_MAX = -2**31, 2**31 - 1  # fmi2Integer is a C int

__all__ = ["FMUError", "FMUFileError", "FMUInstance", "FMUPackage", "LogMessage"]

_STATUS = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}
#: the calls that change no output (the others advance FMUInstance.generation)
_READ_ONLY_CALLS = ("fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString",
                    "fmi2GetFMUstate", "fmi2FreeFMUstate", "fmi2SerializeFMUstate",
                    "fmi2DeSerializeFMUstate")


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
        if not self.path.is_file():
            raise FileNotFoundError(f"FMU file {self.path} does not exist")
        try:
            self.model_description = read_model_description(str(self.path))
        except Exception as exc:  # noqa: BLE001 - not a zip, no modelDescription.xml, bad XML
            raise FMUFileError(f"{self.path}: not a readable FMU ({type(exc).__name__}: "
                               f"{' '.join(str(exc).split())})") from None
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
        if self._unzip_dir is None:
            self._unzip_dir = extract(str(self.path))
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
        try:
            self._slave = FMU2Slave(guid=package.guid, unzipDirectory=package.unzip_dir,
                                    modelIdentifier=cs.modelIdentifier,
                                    instanceName=instance_name)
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

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = callbacks  # keep the ctypes callbacks alive as long as the instance
        n_path = len(sys.path)
        try:
            self._slave.instantiate(loggingOn=True, callbacks=callbacks)
        except Exception as exc:
            self._sys_path_entry = _added_resources_entry(n_path, self.package.unzip_dir)
            self._release_sys_path_entry()
            raise FMUError(self.name, "fmi2Instantiate", str(exc), self._log_tail()) from exc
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
        for typ, (vrs, vals) in groups.items():
            if typ == "Real":
                self._call("fmi2SetReal", self._slave.setReal, vrs, [float(v) for v in vals])
            elif typ in ("Integer", "Enumeration"):
                ints = [int(v) for v in vals]
                for v, x in zip(vrs, ints):  # ctypes would wrap it to 32 bits silently
                    if not INT32_MIN <= x <= INT32_MAX:
                        name = next(n for n, (_, r) in self._vr_cache.items() if r == v)
                        raise FMUError(self.name, "fmi2SetInteger",
                                       f"'{name}' = {x!r} does not fit an FMI Integer "
                                       f"(32 bits: {INT32_MIN} .. {INT32_MAX})")
                self._call("fmi2SetInteger", self._slave.setInteger, vrs, ints)
            elif typ == "Boolean":
                self._call("fmi2SetBoolean", self._slave.setBoolean, vrs, [bool(v) for v in vals])
            elif typ == "String":
                self._call("fmi2SetString", self._slave.setString, vrs, [str(v) for v in vals])
            else:
                raise TypeError(f"instance '{self.name}': variables of type {typ} are not supported")

    def get(self, *names: str) -> List:
        out = []
        for name in names:
            typ, vr = self.vr(name)
            if typ == "Real":
                out.append(self._call("fmi2GetReal", self._slave.getReal, [vr])[0])
            elif typ in ("Integer", "Enumeration"):
                out.append(self._call("fmi2GetInteger", self._slave.getInteger, [vr])[0])
            elif typ == "Boolean":
                out.append(bool(self._call("fmi2GetBoolean", self._slave.getBoolean, [vr])[0]))
            else:
                out.append(self._call("fmi2GetString", self._slave.getString, [vr])[0])
        return out

    def get_real(self, vrs: Sequence[int]) -> List[float]:
        return self._call("fmi2GetReal", self._slave.getReal, list(vrs))

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        self._call("fmi2SetReal", self._slave.setReal, list(vrs), list(values))

    # ---------------------------------------------------------------- precompiled fast calls
    # A master's inner loop calls the same fmi2GetReal/fmi2SetReal with the same value
    # references at every step.  These closures make the identical FMI calls straight through
    # the shared library's ctypes functions, with the value-reference and value arrays built
    # once: fmpy's Python layer (new ctypes arrays and a logging check per call) costs more
    # than the call itself.  A status above fmi2Warning raises FMUError as before.
    def real_reader(self, vrs: Sequence[int]) -> Callable[[], List[float]]:
        """``read()`` -> the values of ``vrs`` (one fmi2GetReal per call)."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        n = len(vrs)
        c_vrs = (fmi2ValueReference * n)(*vrs)
        values = (fmi2Real * n)()
        fn = self._slave.dll.fmi2GetReal
        component = self._slave.component

        seen = self._seen
        pairs = list(enumerate(vrs))

        def read() -> List[float]:
            status = fn(component, c_vrs, n, values)
            if status > 1:
                raise FMUError(self.name, "fmi2GetReal", _STATUS.get(status, str(status)),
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
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        n = len(vrs)
        c_vrs = (fmi2ValueReference * n)(*vrs)
        values = (fmi2Real * n)()
        fn = self._slave.dll.fmi2SetReal
        component = self._slave.component

        def write(vals: Sequence[float]) -> None:
            values[:] = vals
            self.generation += 1
            status = fn(component, c_vrs, n, values)
            if status > 1:
                raise FMUError(self.name, "fmi2SetReal", _STATUS.get(status, str(status)),
                               self._log_tail())
        return write

    def stepper(self) -> Callable[[float, float], int]:
        """``step(t, h)`` -> FMI status of fmi2DoStep (0 ok, 1 warning, 2 discard); raises
        :class:`FMUError` on error or fatal, like :meth:`do_step`."""
        fn = self._slave.dll.fmi2DoStep
        component = self._slave.component

        def step(t: float, h: float) -> int:
            self.generation += 1
            status = fn(component, t, h, 1)
            if status > 2 and status != 5:
                raise FMUError(self.name, f"fmi2DoStep(t={t!r}, h={h!r})",
                               _STATUS.get(status, str(status)), self._log_tail())
            return status
        return step

    def initialize(self, start_time: float = 0.0, stop_time: Optional[float] = None,
                   parameters: Optional[Dict[str, object]] = None) -> None:
        """setupExperiment, set ``parameters``, enter and exit initialization mode."""
        self._call("fmi2SetupExperiment", self._slave.setupExperiment, None, start_time, stop_time)
        if parameters:
            self.set_values(parameters)
        self._call("fmi2EnterInitializationMode", self._slave.enterInitializationMode)
        self._call("fmi2ExitInitializationMode", self._slave.exitInitializationMode)
        self._initialized = True

    def enter_initialization_mode(self, start_time: float = 0.0, stop_time=None) -> None:
        self._call("fmi2SetupExperiment", self._slave.setupExperiment, None, start_time, stop_time)
        self._call("fmi2EnterInitializationMode", self._slave.enterInitializationMode)

    def exit_initialization_mode(self) -> None:
        self._call("fmi2ExitInitializationMode", self._slave.exitInitializationMode)
        self._initialized = True

    def do_step(self, t: float, h: float) -> int:
        """fmi2DoStep; returns the FMI status (0 ok, 2 discard); raises on error or fatal."""
        self.generation += 1
        try:
            return self._slave.fmi2DoStep(self._slave.component, t, h, True)
        except FMICallException as exc:
            if getattr(exc, "status", None) == 2:
                return 2
            raise FMUError(self.name, f"fmi2DoStep(t={t!r}, h={h!r})", str(exc),
                           self._log_tail()) from exc

    def get_state(self):
        return self._call("fmi2GetFMUstate", self._slave.getFMUstate)

    def set_state(self, state) -> None:
        self._call("fmi2SetFMUstate", self._slave.setFMUstate, state)

    def free_state(self, state) -> None:
        self._call("fmi2FreeFMUstate", self._slave.freeFMUstate, state)

    def serialize_state(self, state) -> bytes:
        return bytes(self._call("fmi2SerializeFMUstate", self._slave.serializeFMUstate, state))

    def deserialize_state(self, data: bytes):
        return self._call("fmi2DeSerializeFMUstate", self._slave.deSerializeFMUstate, data)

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
