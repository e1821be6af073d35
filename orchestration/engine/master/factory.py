"""Factories: where an :class:`~orchestration.engine.master.execution.Execution` gets its slaves.

:class:`FMUFactory` loads real FMUs (each file once); tests pass factories of mock slaves the
same way (libcosim's ``model`` / ``slave`` split).
"""
from __future__ import annotations

import atexit
import hashlib
import logging
from pathlib import Path
from typing import Any, Dict, Union

from orchestration.engine.fmu import FMUPackage, LogMessage
from orchestration.engine.system import Component, SystemDescriptionError
from orchestration.util.paths import DEFAULT_FMU_DIR

log = logging.getLogger("orchestration.engine.master")


_LEVELS = {"ok": logging.DEBUG, "pending": logging.DEBUG, "warning": logging.WARNING,
           "discard": logging.WARNING, "error": logging.ERROR, "fatal": logging.ERROR}


def log_message(msg: LogMessage) -> None:
    """The default ``on_message``: an FMU's log message to the ``orchestration.engine.master`` logger."""
    log.log(_LEVELS.get(msg.status, logging.INFO), "%s", msg)


class FMUFactory:
    """Makes :class:`~orchestration.engine.fmu.FMUInstance` objects; each FMU file is loaded once.

    The FMU of a component is ``component.fmu`` when given, else ``<fmu_dir>/<model>.fmu``.
    A factory is the hook through which an :class:`Execution` gets its slaves: any object with
    ``model_description(component)``, ``instantiate(component, on_message)``,
    ``describe(component)`` and ``close()`` will do (the tests inject mock slaves this way).

    Parameters
    ----------
    fmu_dir : str or Path
        The folder of ``<model>.fmu`` (default: the repository's ``fmus/``).
    """

    def __init__(self, fmu_dir: Union[str, Path] = DEFAULT_FMU_DIR):
        self.fmu_dir = Path(fmu_dir)
        self._packages: Dict[Path, FMUPackage] = {}

    def path(self, component: Component) -> Path:
        """The FMU file of ``component``."""
        return Path(component.fmu) if component.fmu else self.fmu_dir / f"{component.model}.fmu"

    def package(self, component: Component) -> FMUPackage:
        path = self.path(component).resolve()
        if path not in self._packages:
            if not path.is_file():
                raise FileNotFoundError(
                    f"instance '{component.name}': FMU file {path} does not exist "
                    f"(build it with `pza-cosim build {component.model}`)")
            pkg = FMUPackage(path)
            if pkg.model_name != component.model:
                raise SystemDescriptionError(
                    f"instance '{component.name}': {path} holds model '{pkg.model_name}', "
                    f"not '{component.model}'")
            self._packages[path] = pkg
        return self._packages[path]

    def model_description(self, component: Component):
        return self.package(component).model_description

    def instantiate(self, component: Component, on_message=None):
        return self.package(component).instantiate(component.name, on_message=on_message)

    def describe(self, component: Component) -> Dict[str, Any]:
        pkg = self.package(component)
        digest = hashlib.sha256(pkg.path.read_bytes()).hexdigest()
        return {"model": pkg.model_name, "guid": pkg.guid, "fmu": str(pkg.path), "sha256": digest,
                "generationTool": getattr(pkg.model_description, "generationTool", None)}

    def close(self) -> None:
        for pkg in self._packages.values():
            pkg.cleanup()
        self._packages.clear()


class SharedFMUFactory(FMUFactory):
    """An :class:`FMUFactory` whose FMU files stay loaded after a run.

    ``close`` keeps them (they are removed at exit, or by :meth:`release`): a process that
    makes many runs of the same FMUs (a worker of ``reproduce``) extracts and loads each FMU
    once, not once per run.
    """

    def close(self) -> None:
        pass

    def release(self) -> None:
        """Unload every FMU file (what :meth:`FMUFactory.close` does)."""
        super().close()


_SHARED: Dict[str, SharedFMUFactory] = {}


def shared_factory(fmu_dir: Union[str, Path] = DEFAULT_FMU_DIR) -> SharedFMUFactory:
    """The process's :class:`SharedFMUFactory` of ``fmu_dir``.

    Parameters
    ----------
    fmu_dir : str or Path
        The folder of the FMU files.

    Returns
    -------
    SharedFMUFactory
        The same object for every call with the same folder.
    """
    key = str(Path(fmu_dir).resolve())
    if key not in _SHARED:
        _SHARED[key] = SharedFMUFactory(fmu_dir)
        atexit.register(_SHARED[key].release)
    return _SHARED[key]
