"""The FMU entry scripts' side of pythonfmu 0.7.0's instantiation.

pythonfmu 0.7.0's native ``fmi2Instantiate`` finds the slave class by evaluating the FMU's script
again, in the namespace of the script module, on every instantiation, and then

* keeps every class the evaluation *defines* alive (it walks each class's ``__mro__`` through a
  list it never releases): one copy of the FMU class, ~8 kB, per instance, for the life of the
  process; and
* releases the script module's namespace once more than it took it (a borrowed reference is
  ``Py_DECREF``-ed): the classes' methods, kept alive by the first leak, happened to hold that
  reference.

So the entry script that ``orchestration.build`` writes into each FMU defines nothing: it imports
the model class from the packed package (the same class object every time, no copy) through
:func:`bind`, which takes one reference to the namespace per re-evaluation to balance the
extra release (without it the namespace is freed after a few instantiations and the host
crashes),
and checks that the class it imports comes from the sources the FMU was built from.  A
module that Python has imported once serves every later import in the process, so a host that
imported another version of ``pza_fmu_src`` first would otherwise run that version's model
with this FMU's model description.

Only the standard library is imported here: the module is packed into each FMU.
"""
from __future__ import annotations

import ctypes
import hashlib
import importlib
from pathlib import Path
from typing import Any, Dict, Tuple

__all__ = ["bind", "source_digest"]

#: set in an entry script's namespace by its first execution (its import)
_BOUND = "__pza_entry_bound__"
_DIGESTS: Dict[Tuple[str, str], str] = {}


def source_digest(package_dir: Path, module_file: str) -> str:
    """SHA-256 of the sources a model runs: its module, the plumbing, the shared controller
    declarations and the cores."""
    package_dir = Path(package_dir)
    files = [package_dir / module_file, package_dir / "slave.py", package_dir / "plant_model.py"]
    files += sorted((package_dir / "core").glob("*.py"))
    digest = hashlib.sha256()
    for path in files:
        digest.update(path.relative_to(package_dir).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


def bind(namespace: Dict[str, Any], module_name: str, class_name: str, digest: str) -> type:
    """The model class ``module_name.class_name`` for the entry script whose namespace is
    ``namespace``; ``digest``: :func:`source_digest` of the sources the FMU was built from."""
    if namespace.get(_BOUND):
        # pythonfmu's re-evaluation of the script (not its first import, which defines the
        # marker): it releases this namespace once after it, without owning it.  First, so
        # that it holds whatever happens below.  (A list of pinned namespaces would be freed
        # at interpreter exit and release them all once too often: a double free.)
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))
    namespace[_BOUND] = True
    module = importlib.import_module(module_name)
    path = Path(module.__file__).resolve()
    key = (str(path.parent), path.name)
    if key not in _DIGESTS:
        _DIGESTS[key] = source_digest(path.parent, path.name)
    if _DIGESTS[key] == digest:
        cls = getattr(module, class_name)
    else:
        cls = _refusal(class_name, (
            f"FMU model {class_name}: this process has imported {module_name} from {path.parent}, "
            f"whose sources differ from the ones the FMU was built from (digest "
            f"{_DIGESTS[key][:12]} instead of {digest[:12]}); a module imported once serves the "
            f"whole process, so the FMU would run other code than its model description "
            f"describes. Rebuild the FMU from that source tree (pza-cosim build), or load it in "
            f"a process that has not imported another pza_fmu_src"))
    # pythonfmu takes the class from the script *module* (the namespace of its first import),
    # not from this evaluation: the binding is made there too
    namespace[class_name] = cls
    return cls


def _refusal(class_name: str, message: str) -> type:
    """A slave class whose instantiation fails with ``message``: an exception raised while
    pythonfmu evaluates the script is lost, one raised by the class's constructor reaches the
    host's logger."""
    from pythonfmu import Fmi2Slave

    def __init__(self, **kwargs):
        raise ImportError(message)

    def do_step(self, current_time, step_size):  # pragma: no cover - never instantiated
        return False

    return type(class_name, (Fmi2Slave,), {"__init__": __init__, "do_step": do_step,
                                           "__module__": __name__})
