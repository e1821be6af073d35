"""Where the project's files go when no path is given: one rule for the build and the master."""
from __future__ import annotations

from pathlib import Path

__all__ = ["CHECKOUT", "DEFAULT_FMU_DIR"]

#: the source checkout this package runs from, or None for an installed package (a wheel)
CHECKOUT = Path(__file__).resolve().parents[2]
if not (CHECKOUT / "pyproject.toml").is_file() or not (CHECKOUT / "pza_fmu_src").is_dir():
    CHECKOUT = None

#: where ``pza-cosim build`` writes ``<model>.fmu`` and the master looks for them: the
#: checkout's ``fmus/``, or ``fmus/`` in the working directory for an installed package (never
#: inside site-packages)
DEFAULT_FMU_DIR = CHECKOUT / "fmus" if CHECKOUT is not None else Path("fmus")
