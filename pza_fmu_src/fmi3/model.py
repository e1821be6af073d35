"""The FMI 3.0 face of a pza-cosim model class (docs/fmus.md, "FMI 3.0").

:func:`fmi3_model` derives, from a :class:`pza_fmu_src.slave.PzaSlave` subclass built on this
package's :class:`Fmi2Slave`, the class that pythonfmu3's native layer instantiates.  It adds
only what FMI 3.0 or pythonfmu3 0.3.4 does differently from FMI 2.0 and pythonfmu 0.7.0:

* there is no fmi3SetupExperiment, and pythonfmu3 0.3.4 drops the start time of
  fmi3EnterInitializationMode: the instance enters the experiment at that call and takes the
  time of its first fmi3DoStep as its start;
* the modelDescription is FMI 3.0's (``Float64``/``Int32``/``Boolean`` elements with their unit,
  min and max, ``ModelStructure`` by value reference); :meth:`to_xml` adds what pythonfmu3
  leaves out (units, ranges, output dependencies, initial unknowns, the FMU's description) from
  the same ``Var`` declarations the FMI 2.0 build uses, and declares each rate input ``X_rate``
  as the derivative of ``X`` (FMI 3.0's input derivatives are such variables);
* FMI 3.0 wants one ``independent`` variable: ``time`` [s], the instance's time, registered
  after every other variable (the value references of the others are those of FMI 2.0);
* the fmi3Get/SetInt64/UInt64 calls (no such variables here) are refused with a message, never
  an unguarded exception;
* the messages of the shared ``slave.py`` name the FMI 2.0 calls; :func:`fmi3_names` renames
  them (``fmi2DoStep is not allowed ...`` is ``fmi3DoStep is not allowed ...`` here).

Imported by the FMU's entry script, after the model (so after ``..slave``).
"""
from __future__ import annotations

import re
from typing import Dict
from xml.etree.ElementTree import Element, SubElement

from . import Float64, Fmi3Causality, Fmi3SlaveBase, Fmi3Variability
from ..slave import RATE_SUFFIX, UNITS, Var, _guarded

__all__ = ["fmi3_model", "fmi3_names"]

_CLASSES: Dict[type, type] = {}
#: an FMI 3.0 input derivative: a variable with the derivative attribute
_RATE_DESCRIPTION = ("derivative of the input {x} over the coming communication step (FMI 3.0 "
                     "input derivative, first-order hold: {x}(t) = {x} + {x}_rate (t - t_n)); "
                     "0 holds {x}")
_TIME = Var("time", "independent", unit="s", description="simulation time (the independent "
            "variable)")


#: the FMI 2.0 calls of slave.py's messages whose FMI 3.0 name is not fmi3 + the rest
_FMI3_CALL = {"fmi2SetupExperiment": "fmi3EnterInitializationMode",  # the experiment's start
              "fmi2SetReal": "fmi3SetFloat64", "fmi2GetReal": "fmi3GetFloat64",
              "fmi2SetInteger": "fmi3SetInt32", "fmi2GetInteger": "fmi3GetInt32",
              "fmi2GetFMUstate": "fmi3GetFMUState", "fmi2SetFMUstate": "fmi3SetFMUState",
              "fmi2FreeFMUstate": "fmi3FreeFMUState",
              "fmi2DeSerializeFMUstate": "fmi3DeserializeFMUState"}
_FMI2_CALL = re.compile(r"fmi2[A-Za-z]*")


def fmi3_names(message: str) -> str:
    """``message`` with each FMI 2.0 call named as FMI 3.0 names it (``fmi2Get/SetFMUstate``:
    ``fmi3Get/SetFMUState``; ``fmi2Set*``: ``fmi3Set*``)."""
    message = _FMI2_CALL.sub(lambda m: _FMI3_CALL.get(m.group(0), "fmi3" + m.group(0)[4:]),
                             message)
    return message.replace("/SetFMUstate", "/SetFMUState")


def _num(value) -> str:
    return f"{value:.16g}"


def _unwrapped(cls: type, name: str):
    method = getattr(cls, name)
    return getattr(method, "__wrapped__", method)


def fmi3_model(model: type) -> type:
    """The FMI 3.0 class of ``model`` (one class per model and process)."""
    if model in _CLASSES:
        return _CLASSES[model]
    setup = _unwrapped(model, "setup_experiment")
    enter = _unwrapped(model, "enter_initialization_mode")
    step = _unwrapped(model, "do_step")

    def __init__(self, **kwargs):
        model.__init__(self, **kwargs)
        # pythonfmu3 sets these on the instance (None), hiding the class's
        for key in ("description", "author", "license", "version", "default_experiment"):
            setattr(self, key, getattr(model, key, None))
        var = Float64("time", causality=Fmi3Causality.independent,
                      variability=Fmi3Variability.continuous, description=_TIME.description,
                      getter=lambda: self.time)
        self.register_variable(var)
        self._specs[_TIME.name] = _TIME
        self._real_get[var.value_reference] = var.getter

    def enter_initialization_mode(self):
        if self._phase == "instantiated":  # no fmi3SetupExperiment; the start time comes later
            setup(self, 0.0)
            self._start_pending = True
        enter(self)

    def do_step(self, current_time, step_size):
        if getattr(self, "_start_pending", False):
            self._start_pending = False
            self.time = current_time  # the start time pythonfmu3 0.3.4 does not pass on
        return step(self, current_time, step_size)

    def fail(self, message):
        model.fail(self, fmi3_names(message))

    def refuse(typ):
        def refused(self, vrs, values=None):
            self.fail(f"fmi3Get/Set{typ}: this FMU has no {typ} variables (value references "
                      f"{list(vrs)}); its variables are Float64, Int32 and Boolean")
        return _guarded(refused)

    namespace = {"__init__": __init__, "enter_initialization_mode": enter_initialization_mode, "do_step": do_step, "fail": fail,
                 "to_xml": _to_xml, "__module__": model.__module__,
                 "__qualname__": model.__qualname__, "__doc__": model.__doc__}
    cls = type(model.__name__, (model,), namespace)  # guards its own callbacks (slave.py)
    for name in ("get_int64", "set_int64", "get_uint64", "set_uint64"):
        setattr(cls, name, refuse(name[4:].replace("int", "Int").replace("uInt", "UInt")))
    _CLASSES[model] = cls
    return cls


def _to_xml(self, model_options: Dict[str, str] = dict()) -> Element:
    """pythonfmu3's FMI 3.0 modelDescription with what it leaves out (see the module)."""
    root = Fmi3SlaveBase.to_xml(self, model_options)
    root.attrib.pop("generationDateAndTime", None)  # reproducible builds
    cs = root.find("CoSimulation")
    # pythonfmu3 0.3.4 writes canHandleVariableCommunicationStepSize from another option
    cs.set("canHandleVariableCommunicationStepSize", "true")
    units = sorted({v.unit for v in self._specs.values() if v.unit})
    if units:
        old = root.find("UnitDefinitions")
        if old is not None:
            root.remove(old)
        defs = Element("UnitDefinitions")
        for name in units:
            unit = SubElement(defs, "Unit", name=name)
            SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNITS[name].items()})
        root.insert(list(root).index(cs) + 1, defs)
    vr = {}
    for node in root.find("ModelVariables"):
        var = self._specs[node.get("name")]
        vr[var.name] = int(node.get("valueReference"))
        if var.unit and var.type == "Real":
            node.set("unit", var.unit)
        if var.min is not None:
            node.set("min", _num(var.min) if var.type == "Real" else str(int(var.min)))
        if var.max is not None:
            node.set("max", _num(var.max) if var.type == "Real" else str(int(var.max)))
        if var.type == "Boolean" and "start" in node.attrib:
            node.set("start", "true" if var.start else "false")
    for node in root.find("ModelVariables"):
        name = node.get("name")
        if name.endswith(RATE_SUFFIX) and name[:-len(RATE_SUFFIX)] in vr:
            x = name[:-len(RATE_SUFFIX)]
            node.set("derivative", str(vr[x]))
            node.set("description", _RATE_DESCRIPTION.format(x=x))
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = [v for v in self.variables if v.causality == "output"]
    calculated = [v for v in self.variables if v.causality == "calculatedParameter"]
    params = [vr[v.name] for v in self.variables if v.causality == "parameter"]
    for v in outputs:
        SubElement(structure, "Output", valueReference=str(vr[v.name]),
                   dependencies=" ".join(str(vr[d]) for d in v.depends))
    for v in sorted(outputs + calculated, key=lambda v: vr[v.name]):
        deps = sorted(set(params) | {vr[d] for d in v.depends})
        SubElement(structure, "InitialUnknown", valueReference=str(vr[v.name]),
                   dependencies=" ".join(map(str, deps)))
    return root
