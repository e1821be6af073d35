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

__all__ = ["ParamsError", "read_params", "write_params", "as_overrides"]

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
        if not path.is_file():
            raise ParamsError(f"{path}: no such file" if not path.exists()
                              else f"{path}: not a regular file")
        with path.open("rb") as fh:
            raw = fh.read(MAX_BYTES + 1)
        if len(raw) > MAX_BYTES:
            raise ParamsError(f"{path}: larger than {MAX_BYTES} bytes, not a parameter file")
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
    atomic_write_text(Path(path), json.dumps(dict(params), indent=2) + "\n")
    return Path(path)
