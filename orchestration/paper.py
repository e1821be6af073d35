"""The paper's constants for the tools: ``pza_fmu_src/core/paper.py``, the one place they are
written, loaded under a name of its own.

Importing ``pza_fmu_src`` itself would put the FMUs' package into the host process, and an FMU
instantiated there would then import its model from the source tree instead of the copy it
packs (docs/pythonfmu-workarounds.md, "One module of a name per process").  The constants
module imports only the standard library, so it is loaded alone, as ``orchestration._paper``.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

_PATH = Path(__file__).resolve().parent.parent / "pza_fmu_src" / "core" / "paper.py"
_spec = importlib.util.spec_from_file_location("orchestration._paper", _PATH)
_module = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_module)

__all__ = list(_module.__all__)
globals().update({name: getattr(_module, name) for name in __all__})
