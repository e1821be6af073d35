"""pza-cosim: the orchestration of the piezo-actuator co-simulation.

The layers (docs/architecture.md), each a subpackage that imports only from those below it:

``util``            plumbing with no domain knowledge (atomic files, limits, archives, threads)
``engine``          the system description, the fmpy layer, the master, SSP
``components``      what the project knows of its FMUs: catalogue, build, native loader, PARAMS.json
``paper``           the paper's diagrams, scenarios (one module per figure), references, metrics
``identification``  the section 4 identification from records
``tools``           runner, reproduce, report, sweep, bench, check and its pytest plugin
``cli``             the command line: parses, calls, prints

For a notebook the few names of a first loop are here::

    import orchestration as pza
    scn = pza.get("fig11")
    result = pza.simulate(scn.system("MIMC"), 60.0, 1e-3)
    info = pza.run("fig11", "MIMC", "out")

The module paths of earlier releases (``orchestration.master``, ``orchestration.scenarios``,
``orchestration.runner``, ...) still import, as the modules they moved to.
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

# first: a Ctrl-C while the command line imports its modules is one line, not a traceback
from orchestration.util import interrupts as _interrupts

_interrupts.quiet_interrupt_at_start()

# the event roles of the project's FMUs, for the master (which names no FMU)
from orchestration.components import event_roles as _event_roles  # noqa: F401

__all__ = ["simulate", "System", "get", "SCENARIOS", "run", "reproduce"]

#: name -> (module, attribute) of the face, imported when first asked for
_FACE = {"simulate": ("orchestration.engine.master", "simulate"),
         "System": ("orchestration.engine.system", "System"),
         "get": ("orchestration.paper.scenarios", "get"),
         "SCENARIOS": ("orchestration.paper.scenarios", "SCENARIOS"),
         "run": ("orchestration.tools.runner", "run"),
         "reproduce": ("orchestration.tools.reproduce", "reproduce")}

#: the module paths before the layers (issue 22) -> where the modules are now
MOVED = {"system": "engine.system", "fmu": "engine.fmu", "master": "engine.master",
         "ssp": "engine.ssp", "catalogue": "components.catalogue",
         "build": "components.build", "docs": "components.docs",
         "event_roles": "components.event_roles", "diagrams": "paper.diagrams",
         "metrics": "paper.metrics", "scenario": "paper.scenario",
         "scenarios": "paper.scenarios", "hysteresis_scenarios": "paper.scenarios.hysteresis",
         "readings": "paper.scenarios.readings", "references": "paper.references",
         "presets": "paper.presets", "identify": "identification.fit",
         "identify_readings": "identification.step_readings",
         "experiments": "identification.experiments", "runner": "tools.runner",
         "report": "tools.report", "report_html": "tools.report_html", "sweep": "tools.sweep",
         "bench": "tools.bench", "check": "tools.check", "pytest_plugin": "tools.pytest_plugin",
         "output": "util.output", "limits": "util.limits", "archive": "util.archive",
         "interrupts": "util.interrupts", "threads": "util.threads"}


def __getattr__(name: str):
    if name in _FACE:
        module, attr = _FACE[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'orchestration' has no attribute {name!r}")


class _Moved(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """``import orchestration.master.events`` gives ``orchestration.engine.master.events`` itself
    (the same module object, not a copy), so that old import paths keep working."""

    def find_spec(self, fullname, path=None, target=None):
        parts = fullname.split(".")
        if len(parts) < 2 or parts[0] != __name__ or parts[1] not in MOVED:
            return None
        new = ".".join([__name__, MOVED[parts[1]], *parts[2:]])
        if importlib.util.find_spec(new) is None:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        parts = spec.name.split(".")
        return importlib.import_module(".".join([__name__, MOVED[parts[1]], *parts[2:]]))

    def exec_module(self, module):
        pass  # already executed under its own name


if not any(isinstance(f, _Moved) for f in sys.meta_path):
    sys.meta_path.insert(0, _Moved())  # before the path finder, which would load a copy
