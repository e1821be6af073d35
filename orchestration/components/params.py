"""PARAMS.json: PiezoActuator parameters keyed by their FMU names, the one reader and writer.

``pza-cosim identify`` writes it, ``run --params``, ``check``'s ``params`` key and the presets
read it.  The file is one JSON object: each key a parameter of the PiezoActuator FMU (``M``,
``a1``, ...) with a finite number, and an optional ``_meta`` object (how the parameters were
obtained), which the reader leaves out.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Dict, Mapping, Union

from orchestration.util.output import atomic_write_text
from orchestration.util.limits import InputFileError, read_input
from pza_fmu_src.fmu_piezo_actuator import PiezoActuator

__all__ = ["ParamsError", "read_params", "write_params", "as_overrides", "plant_range_problem"]

#: the PiezoActuator FMU's own parameters: name -> its variable (min, max, checks)
_PLANT_VARIABLES = {v.name: v for v in PiezoActuator.variables if v.causality == "parameter"}


def plant_range_problem(name: str, value: float) -> str:
    """Why the PiezoActuator FMU would refuse ``name = value`` (its declared ``min``/``max``
    and the checks it runs at fmi2SetReal), or ``""`` when it accepts it, or the name is not
    one of its parameters."""
    var = _PLANT_VARIABLES.get(name)
    if var is None or var.type != "Real":
        return ""
    if var.min is not None and value < var.min:
        return f"must be >= {var.min:g}"
    if var.max is not None and value > var.max:
        return f"must be <= {var.max:g}"
    for check, why in var.checks:
        if not check(value):
            return why
    return ""


#: a PARAMS.json larger than this is not a parameter file [bytes]
MAX_BYTES = 1 << 20


class ParamsError(ValueError):
    """A PARAMS.json that cannot be read; the message names the file, the key and the value."""


#: PiezoActuator parameters that are FMI Integers (read as int, everything else as float)
INTEGER_PARAMETERS = frozenset({"hysteresis_law"})


def read_params(path: Union[str, Path]) -> Dict[str, float]:
    """The parameters of a PARAMS.json file, keyed by PiezoActuator names (``_meta`` left out).

    Raises
    ------
    ParamsError
        For a missing, unreadable, oversized or non-JSON file, a file that is not an object, or
        a parameter whose value is not a finite number (naming the file, the key and the value).
    """
    path = Path(path)
    try:
        try:  # a FIFO or a device refused by its kind, before it is opened
            raw = read_input(path, "", MAX_BYTES)
        except InputFileError as exc:
            raise ParamsError(str(exc)) from None
        data = json.loads(raw.decode("utf-8"))
    except ParamsError:
        raise
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ParamsError(f"{path}: not a JSON file ({exc})") from None
    if not isinstance(data, dict):
        raise ParamsError(f"{path}: expected an object keyed by PiezoActuator parameter names, "
                          f"got {type(data).__name__}")
    out = {}
    for name, value in data.items():
        if name.startswith("_"):
            continue  # _meta: how the parameters were identified
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ParamsError(f"{path}: parameter {name!r} = {value!r} is not a finite number")
        if name in INTEGER_PARAMETERS:  # PiezoActuator's FMI Integers
            if value != int(value):
                raise ParamsError(f"{path}: parameter {name!r} = {value!r} is not an integer")
            out[name] = int(value)
            continue
        bad = plant_range_problem(name, float(value))
        if bad:  # refused here, before any FMU, rather than by the plant mid-run (exit 1)
            raise ParamsError(f"{path}: parameter {name!r} = {value!r} is outside "
                              f"PiezoActuator's range: {bad}")
        out[name] = float(value)
    return out


def as_overrides(params: Mapping[str, float], instance: str = "plant") -> Dict[str, float]:
    """``{"M": ...}`` -> ``{"plant.M": ...}``: the parameters as start values of an instance."""
    return {f"{instance}.{name}": value for name, value in params.items()}


def write_params(path: Union[str, Path], params: Mapping[str, Any]) -> Path:
    """Write ``params`` (parameter names to finite numbers, and an optional ``_meta``)
    atomically as PARAMS.json.

    Raises
    ------
    ParamsError
        For a parameter whose value is not a finite number (naming it and the value).
    """
    for name, value in params.items():
        if name.startswith("_"):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ParamsError(f"{path}: parameter {name!r} = {value!r} is not a finite number")
        bad = plant_range_problem(name, float(value))
        if bad:  # a file that `run --params` would refuse is never written
            raise ParamsError(f"{path}: parameter {name!r} = {value!r} is outside "
                              f"PiezoActuator's range: {bad}; nothing was written")
    atomic_write_text(Path(path), json.dumps(dict(params), indent=2) + "\n")
    return Path(path)
