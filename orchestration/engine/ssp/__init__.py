"""SSP 1.0 exchange: a :class:`~orchestration.engine.system.System` as a System Structure Package.

The package keeps its roles apart, as FMPy does (``ssp/ssd.py`` reads, ``ssp/simulation.py``
runs): :mod:`~orchestration.engine.ssp.export` writes, :mod:`~orchestration.engine.ssp.read` reads,
:mod:`~orchestration.engine.ssp.simulation` co-simulates; the zip side (deterministic writing, safe
extraction with limits) is :mod:`orchestration.util.archive`, shared with the FMU build.

:func:`export_ssp` writes an ``.ssp`` archive that other SSP tools (libcosim, OMSimulator, FMPy)
can open::

    SystemStructure.ssd     the diagram: components, connectors, connections, parameters
    resources/<Model>.fmu   the FMUs it instantiates

The ``.ssd`` holds

* one ``ssd:Component`` per instance (``source="resources/<Model>.fmu"``), with a connector for
  every input, output, parameter and calculated parameter of its FMU (``kind``, ``ssc:Real``/
  ``ssc:Integer``/``ssc:Boolean``/``ssc:String`` and ``unit``), and the instance's parameter
  values as an inline ``ssv:ParameterSet`` in its ``ssd:ParameterBindings``;
* ``ssd:Connections``, with an ``ssc:LinearTransformation`` (``factor``, ``offset``) where the
  connection is not the identity;
* ``ssd:Units``: an ``ssc:Unit`` with its SI base-unit exponents for every unit a connector or
  parameter names, taken from the FMUs' ``UnitDefinitions``;
* ``ssd:DefaultExperiment`` with ``startTime``/``stopTime``; the communication step is given in
  two annotations: ours (``org.pza-cosim.experiment``: step, algorithm) and the Open Simulation
  Platform's (``com.opensimulationplatform``: ``osp:FixedStepAlgorithm baseStepSize``), which
  libcosim reads;
* a root annotation ``org.pza-cosim.system`` with the variables the system records (so that a
  round trip records the same columns; another tool ignores it).

The archive is deterministic: entries sorted, fixed timestamps and permissions, no creation date.

:func:`load_ssp` reads ``.ssp`` archives and ``.ssd`` files, ours and other tools', within the
usual subset: FMU co-simulation components, connections between their connectors (with optional
linear transformations), parameter bindings with inline values or ``.ssv`` files (on components,
or on the system with ``instance.`` names or a ``prefix``).  Anything else that changes what is
simulated (nested systems, signal dictionaries, other component types, parameter mappings,
boolean/integer/enumeration mapping transformations, system-level connectors, parameter units
other than the FMU's) raises :class:`UnsupportedSSPFeature` naming the element; graphical
information and foreign annotations are ignored, as the standard allows.  Archive entries that
would unpack outside their folder (absolute paths, ``..``, links, names too long, a file and a
folder of one name, duplicate entries) or beyond the limits of :mod:`orchestration.util.archive` are
refused before anything is extracted.
"""
from orchestration.util.archive import safe_extract
from orchestration.engine.ssp.common import (PARAMETER_SET, SSD_NAME, Experiment, SSPError,
                                      UnsafeArchive, UnsupportedSSPFeature)
from orchestration.engine.ssp.export import export_ssp, ssd_bytes, validate_ssd
from orchestration.engine.ssp.read import load_ssp
from orchestration.engine.ssp.simulation import run_ssp, run_ssp_command

__all__ = ["export_ssp", "load_ssp", "ssd_bytes", "validate_ssd", "run_ssp", "Experiment",
           "SSPError", "UnsupportedSSPFeature", "UnsafeArchive", "SSD_NAME", "safe_extract",
           "run_ssp_command", "PARAMETER_SET"]
