"""The FMU entry scripts' side of pythonfmu 0.7.0's instantiation.

The script pythonfmu runs (written by ``orchestration.components.build``) defines nothing: it imports the
model class through :func:`bind` from the package this FMU packs, whose name carries a digest
of its content, so that no other FMU's or the host's modules can stand in for it.  pythonfmu
re-evaluates the script at every instantiation and releases the script module's namespace once
more than it took it; :func:`bind` balances that (docs/pythonfmu-workarounds.md, "entry").

Only the standard library is imported here: the module is packed into each FMU.
"""
from __future__ import annotations

import ctypes
import importlib
from typing import Any, Dict

__all__ = ["bind"]

#: set in an entry script's namespace by its first execution (its import)
_BOUND = "__pza_entry_bound__"


def bind(namespace: Dict[str, Any], module_name: str, class_name: str) -> type:
    """The model class ``module_name.class_name`` for the entry script whose namespace is
    ``namespace``; it is also bound in that namespace, where pythonfmu looks it up."""
    if namespace.get(_BOUND):
        # pythonfmu's re-evaluation of the script (not its first import, which sets the
        # marker): it releases this namespace once after it, without owning it.  First, so
        # that it holds whatever happens below.  (A list of pinned namespaces would be freed
        # at interpreter exit and release them all once too often: a double free.)
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))
    namespace[_BOUND] = True
    cls = getattr(importlib.import_module(module_name), class_name)
    namespace[class_name] = cls
    return cls
