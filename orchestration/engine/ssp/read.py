"""SSP import: ``.ssp`` archives (extracted by :func:`orchestration.util.archive.safe_extract`) and
``.ssd`` files, ours and other tools', read into a :class:`~orchestration.engine.system.System`."""
from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple, Union
from urllib.parse import unquote, urlparse

from orchestration.util import archive as _archive
from orchestration.util import limits as _limits
from orchestration.engine.ssp.common import (FMU_TYPE, OSP_ANNOTATION, OSP_NS, PZA_EXPERIMENT, PZA_NS,
                                      PZA_SYSTEM, SSB_NS, SSC_NS, SSD_NAME, SSD_NS, SSM_NS,
                                      SSV_NS, SSV_TYPE, Experiment, SSPError, UnsafeArchive,
                                      UnsupportedSSPFeature, _KINDS, _SSC_TYPES, _copy, _local,
                                      _parse_xml, _q, _ssp_types, _validate,
                                      _variable_unit)
from orchestration.engine.system import Component, Connection, System, SystemDescriptionError

_IGNORABLE = {  # (namespace, local name) of children that carry no simulation semantics
    (SSD_NS, "Annotations"), (SSD_NS, "ElementGeometry"), (SSD_NS, "ConnectorGeometry"),
    (SSD_NS, "ConnectionGeometry"), (SSD_NS, "SystemGeometry"), (SSD_NS, "GraphicalElements"),
}


class _Reader:
    """Reads one ``.ssd`` (already extracted) into a System; ``root_dir`` bounds the sources
    of an archive (None for a plain ``.ssd`` file)."""

    def __init__(self, ssd_path: Path, root_dir: Optional[Path]):
        self.path = ssd_path
        self.base = ssd_path.parent
        self.root_dir = root_dir.resolve() if root_dir is not None else None

    # -------------------------------------------------------------- helpers
    def where(self, el) -> str:
        return f"{self.path.name} line {el.sourceline}"

    def unsupported(self, el, what: str) -> UnsupportedSSPFeature:
        ns, name = _local(el)
        prefix = {SSD_NS: "ssd", SSC_NS: "ssc", SSV_NS: "ssv", SSM_NS: "ssm",
                  SSB_NS: "ssb"}.get(ns, ns)
        return UnsupportedSSPFeature(
            f"{self.where(el)}: <{prefix}:{name}> is not supported: {what}")

    def resolve(self, el, uri: str, base: Path) -> Path:
        parsed = urlparse(uri)
        if parsed.scheme in ("", "file") and not parsed.netloc:
            rel = unquote(parsed.path)
        elif len(parsed.scheme) == 1:  # a Windows drive letter
            rel = uri
        else:
            raise self.unsupported(el, f"source URI {uri!r} (only relative paths and file: "
                                       "URIs are supported)")
        if parsed.query or parsed.fragment:
            raise self.unsupported(el, f"source URI {uri!r} with a query or fragment")
        target = (base / rel).resolve() if not os.path.isabs(rel) else Path(rel).resolve()
        if self.root_dir is not None and target != self.root_dir and \
                self.root_dir not in target.parents:
            raise UnsafeArchive(f"{self.where(el)}: source {uri!r} points outside the archive")
        if not target.is_file():
            raise SSPError(f"{self.where(el)}: source {uri!r} does not exist ({target})")
        return target

    # -------------------------------------------------------------- parameters
    def parameter_sets(self, binding) -> List[Tuple[Any, str]]:
        """The ``(ssv:ParameterSet element, file name)`` of one ParameterBinding."""
        from lxml import etree

        typ = binding.get("type", SSV_TYPE)
        if typ != SSV_TYPE:
            raise self.unsupported(binding, f"parameter binding type {typ!r} (only {SSV_TYPE})")
        for child in binding:
            key = _local(child)
            if key == (SSD_NS, "ParameterMapping"):
                raise self.unsupported(child, "parameter mappings")
            if key not in ((SSD_NS, "ParameterValues"), (SSD_NS, "Annotations")):
                raise self.unsupported(child, "unknown content of a parameter binding")
        source = binding.get("source")
        values = binding.find(_q(SSD_NS, "ParameterValues"))
        if source:
            if values is not None:
                raise SSPError(f"{self.where(binding)}: a parameter binding has both a source "
                               "and inline ParameterValues")
            if binding.get("sourceBase", "SSD") != "SSD":
                raise self.unsupported(binding, "sourceBase='component' (a parameter file "
                                                "inside the FMU)")
            path = self.resolve(binding, source, self.base)
            tree = _parse_xml(path)
            root = tree.getroot()
            if _local(root) != (SSV_NS, "ParameterSet"):
                raise SSPError(f"{path.name}: root element is not ssv:ParameterSet")
            self.validate_ssv(etree.ElementTree(root), path.name)
            return [(root, path.name)]
        if values is None:
            return []
        sets = []
        for child in values:
            if _local(child) != (SSV_NS, "ParameterSet"):
                raise self.unsupported(child, "inline parameter values other than "
                                              "ssv:ParameterSet")
            self.validate_ssv(etree.ElementTree(_copy(child)),
                              f"{self.path.name} (inline, line {child.sourceline})")
            sets.append((child, self.path.name))
        return sets

    def validate_ssv(self, tree, name: str) -> None:

        _validate("SystemStructureParameterValues.xsd", tree,
                  f"{name}: not a valid SSP 1.0 parameter set")

    def parameter_values(self, pset, prefix: str) -> List[Tuple[str, Any, Any]]:
        """``(name with prefix, value, element)`` of every parameter of a ParameterSet."""
        out = []
        params = pset.find(_q(SSV_NS, "Parameters"))
        for p in (params if params is not None else []):
            if _local(p) != (SSV_NS, "Parameter"):
                continue
            name = prefix + p.get("name")
            typed = [c for c in p if _local(c)[0] == SSV_NS]
            if len(typed) != 1:
                raise SSPError(f"{self.where(p)}: parameter '{name}' has no value")
            v = typed[0]
            kind = _local(v)[1]
            text = v.get("value")
            if kind == "Real":
                value: Any = float(text)
            elif kind == "Integer":
                value = int(text)
            elif kind == "Boolean":
                value = text.strip() in ("true", "1")
            elif kind == "String":
                value = text
            else:
                raise self.unsupported(v, f"parameter '{name}' of type {kind}")
            out.append((name, value, v))
        return out

    # -------------------------------------------------------------- the whole file
    def read(self) -> Tuple[System, Dict[str, Path], Experiment]:
        from fmpy import read_model_description

        tree = _parse_xml(self.path)
        root = tree.getroot()
        if _local(root) != (SSD_NS, "SystemStructureDescription"):
            ns, name = _local(root)
            if name == "SystemStructureDescription":
                raise self.unsupported(root, f"SSP namespace {ns!r} (only SSP 1.0, {SSD_NS})")
            raise SSPError(f"{self.path.name}: root element is {name!r}, not an SSP 1.0 "
                           "ssd:SystemStructureDescription")
        _validate("SystemStructureDescription.xsd", tree,
                  f"{self.path.name}: not a valid SSP 1.0 system structure")
        sys_el = root.find(_q(SSD_NS, "System"))
        for child in root:
            key = _local(child)
            if key == (SSD_NS, "Enumerations"):
                raise self.unsupported(child, "enumerations")
        name = sys_el.get("name") or root.get("name")

        components: List[Component] = []
        fmus: Dict[str, Path] = {}
        descriptions: Dict[str, Any] = {}
        md_cache: Dict[Path, Any] = {}
        comp_els: Dict[str, Any] = {}
        connections: List[Connection] = []
        system_bindings = []
        for child in sys_el:
            key = _local(child)
            if key in _IGNORABLE:
                continue
            if key == (SSD_NS, "Connectors"):
                raise self.unsupported(child, "connectors of the system itself (a system "
                                              "interface); connect the components directly")
            if key == (SSD_NS, "SignalDictionaries"):
                raise self.unsupported(child, "signal dictionaries")
            if key == (SSD_NS, "ParameterBindings"):
                system_bindings.append(child)
                continue
            if key == (SSD_NS, "Elements"):
                for el in child:
                    ekey = _local(el)
                    if ekey == (SSD_NS, "System"):
                        raise self.unsupported(el, f"nested system '{el.get('name')}'")
                    if ekey == (SSD_NS, "SignalDictionaryReference"):
                        raise self.unsupported(el, "signal dictionary references")
                    if ekey != (SSD_NS, "Component"):
                        raise self.unsupported(el, "unknown element")
                    comp = self.component(el, read_model_description, md_cache)
                    components.append(comp)
                    fmus[comp.name] = Path(comp.fmu)
                    descriptions[comp.name] = md_cache[Path(comp.fmu)]
                    comp_els[comp.name] = el
                continue
            if key == (SSD_NS, "Connections"):
                for el in child:
                    if _local(el) != (SSD_NS, "Connection"):
                        raise self.unsupported(el, "unknown content of ssd:Connections")
                    connections.append(self.connection(el, comp_els))
                continue
            raise self.unsupported(child, "unknown content of ssd:System")

        # system-level parameter bindings: names 'instance.parameter' (with the prefix)
        for bindings in system_bindings:
            for binding in bindings:
                if _local(binding) != (SSD_NS, "ParameterBinding"):
                    continue
                prefix = binding.get("prefix", "")
                for pset, _ in self.parameter_sets(binding):
                    for pname, value, v in self.parameter_values(pset, prefix):
                        inst, dot, var = pname.partition(".")
                        if not dot or inst not in comp_els:
                            raise SSPError(
                                f"{self.where(v)}: system parameter '{pname}' names no "
                                f"instance (instances: {', '.join(comp_els)})")
                        self.check_unit(v, descriptions[inst], var, pname)
                        next(c for c in components if c.name == inst).parameters[var] = value

        experiment = Experiment(source=self.path)
        record: List[str] = []
        exp_el = root.find(_q(SSD_NS, "DefaultExperiment"))
        if exp_el is not None:
            if exp_el.get("startTime") is not None:
                experiment.start_time = float(exp_el.get("startTime"))
            if exp_el.get("stopTime") is not None:
                experiment.stop_time = float(exp_el.get("stopTime"))
            for ann in exp_el.iter(_q(SSC_NS, "Annotation")):
                if ann.get("type") == PZA_EXPERIMENT:
                    e = ann.find(_q(PZA_NS, "Experiment"))
                    if e is not None and e.get("step"):
                        experiment.step = float(e.get("step"))
                    if e is not None and e.get("algorithm"):
                        experiment.algorithm = e.get("algorithm")
                elif ann.get("type") == OSP_ANNOTATION and experiment.step is None:
                    fsa = ann.find(f"{_q(OSP_NS, 'Algorithm')}/{_q(OSP_NS, 'FixedStepAlgorithm')}")
                    if fsa is not None and fsa.get("baseStepSize"):
                        experiment.step = float(fsa.get("baseStepSize"))
        anns = root.find(_q(SSD_NS, "Annotations"))
        if anns is not None:
            for ann in anns:
                if ann.get("type") == PZA_SYSTEM:
                    for v in ann.iter(_q(PZA_NS, "Variable")):
                        record.append(v.get("name"))
        system = System(name=name, components=components, connections=connections,
                        record=record, description=sys_el.get("description", ""))
        try:
            system.check(descriptions)
        except SSPError:
            raise
        except SystemDescriptionError as exc:
            raise SSPError(f"{self.path.name}: {exc}") from exc
        return system, fmus, experiment

    def component(self, el, read_model_description, md_cache) -> Component:
        name = el.get("name")
        typ = el.get("type", FMU_TYPE)
        if typ != FMU_TYPE:
            raise self.unsupported(el, f"component '{name}' of type {typ!r} (only FMUs, "
                                       f"{FMU_TYPE})")
        impl = el.get("implementation", "any")
        if impl not in ("any", "CoSimulation"):
            raise self.unsupported(el, f"component '{name}' with implementation {impl!r} "
                                       "(only co-simulation FMUs)")
        fmu = self.resolve(el, el.get("source"), self.base)
        if fmu not in md_cache:
            try:
                md_cache[fmu] = _ssp_types(read_model_description(str(fmu)))
            except Exception as exc:  # noqa: BLE001
                raise SSPError(f"{self.where(el)}: component '{name}': {fmu.name} is not a "
                               f"readable FMU: {exc}") from exc
        md = md_cache[fmu]
        if md.coSimulation is None:
            raise self.unsupported(el, f"component '{name}': {fmu.name} has no co-simulation "
                                       "interface (model exchange only)")
        variables = {v.name: v for v in md.modelVariables}
        comp = Component(name, md.modelName, {}, str(fmu))
        for child in el:
            key = _local(child)
            if key in _IGNORABLE:
                continue
            if key == (SSD_NS, "Connectors"):
                for con in child:
                    if _local(con) != (SSD_NS, "Connector"):
                        continue
                    self.check_connector(con, name, variables)
            elif key == (SSD_NS, "ParameterBindings"):
                for binding in child:
                    if _local(binding) != (SSD_NS, "ParameterBinding"):
                        continue
                    prefix = binding.get("prefix", "")
                    for pset, _ in self.parameter_sets(binding):
                        for pname, value, v in self.parameter_values(pset, prefix):
                            self.check_unit(v, md, pname, f"{name}.{pname}")
                            comp.parameters[pname] = value
            else:
                raise self.unsupported(child, f"unknown content of component '{name}'")
        return comp

    def check_connector(self, con, comp: str, variables) -> None:
        cname = con.get("name")
        var = variables.get(cname)
        if var is None:
            raise SSPError(f"{self.where(con)}: component '{comp}': connector '{cname}' is not "
                           "a variable of its FMU")
        kind = con.get("kind")
        if kind != "inout" and _KINDS.get(var.causality) != kind:
            raise SSPError(f"{self.where(con)}: component '{comp}': connector '{cname}' is of "
                           f"kind {kind} but the FMU variable is a {var.causality}")
        for t in con:
            ns, tname = _local(t)
            if ns == SSC_NS and tname in _SSC_TYPES:
                if tname in ("Binary", "Enumeration"):
                    raise self.unsupported(t, f"connector '{comp}.{cname}' of type {tname}")
                if tname != var.type:
                    raise SSPError(f"{self.where(t)}: connector '{comp}.{cname}' is declared "
                                   f"{tname} but the FMU variable is {var.type}")
                unit = t.get("unit")
                fmu_unit = _variable_unit(var)
                if unit and fmu_unit and unit != fmu_unit:
                    raise self.unsupported(t, f"connector '{comp}.{cname}' in [{unit}] while "
                                              f"its FMU variable is in [{fmu_unit}] (unit "
                                              "conversion)")

    def check_unit(self, v, md, var_name: str, qualified: str) -> None:
        unit = v.get("unit")
        if not unit:
            return
        var = next((x for x in md.modelVariables if x.name == var_name), None)
        fmu_unit = _variable_unit(var) if var is not None else None
        if fmu_unit and unit != fmu_unit:
            raise self.unsupported(v, f"parameter '{qualified}' given in [{unit}] while its FMU "
                                      f"variable is in [{fmu_unit}] (unit conversion)")

    def connection(self, el, comp_els) -> Connection:
        s_el, d_el = el.get("startElement"), el.get("endElement")
        text = (f"connection {s_el or '(system)'}.{el.get('startConnector')} -> "
                f"{d_el or '(system)'}.{el.get('endConnector')}")
        if not s_el or not d_el:
            raise self.unsupported(el, f"{text}: connections to the system's own connectors")
        for e in (s_el, d_el):
            if e not in comp_els:
                raise SSPError(f"{self.where(el)}: {text}: no component '{e}'")
        gain, offset = 1.0, 0.0
        for child in el:
            key = _local(child)
            if key in _IGNORABLE:
                continue
            if key == (SSC_NS, "LinearTransformation"):
                gain = float(child.get("factor", "1.0"))
                offset = float(child.get("offset", "0.0"))
            else:
                raise self.unsupported(child, f"{text}: transformation {key[1]} (only "
                                              "ssc:LinearTransformation)")
        if el.get("suppressUnitConversion") in ("true", "1"):
            pass  # the units must match anyway (System.check); nothing is converted
        return Connection(f"{s_el}.{el.get('startConnector')}",
                          f"{d_el}.{el.get('endConnector')}", gain, offset)


def load_ssp(path: Union[str, Path], workdir: Union[str, Path, None] = None, *,
             max_entries: int = _archive.MAX_ENTRIES, max_bytes: int = _archive.MAX_BYTES
             ) -> Tuple[System, Dict[str, Path], Experiment]:
    """Read an SSP system: an ``.ssp`` archive or an ``.ssd`` file.

    Parameters
    ----------
    path : the ``.ssp`` archive, an ``.ssd`` file or a folder holding ``SystemStructure.ssd``.
    workdir : where an archive is extracted (default: a new temporary folder).
    max_entries, max_bytes : the limits of the extraction (:mod:`orchestration.util.archive`).

    Returns
    -------
    ``(system, {instance: FMU path}, experiment)``; every component of ``system`` references
    its FMU by path (``Component.fmu``) and its model name is the FMU's ``modelName``.  An
    archive's extraction folder is ``experiment.workdir``: delete it when done (on an error it
    is removed here, unless it is the caller's ``workdir``).

    Raises :class:`UnsupportedSSPFeature`, :class:`UnsafeArchive` or :class:`SSPError` (all
    :class:`~orchestration.engine.system.SystemDescriptionError`), :class:`FileNotFoundError`.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"SSP file {path} does not exist")
    if not path.is_dir():  # a FIFO or a device refused before it is opened
        try:
            _limits.check_input_file(path, "SSP file", max_bytes if path.suffix.lower() != ".ssd"
                                     else _limits.MAX_TEXT_BYTES)
        except _limits.InputFileError as exc:
            raise SSPError(str(exc)) from None
    if path.suffix.lower() == ".ssp" or (path.is_file() and zipfile.is_zipfile(path)):
        if path.is_dir() or not zipfile.is_zipfile(path):
            raise SSPError(f"{path} is not an SSP archive (not a zip file)")
        own = workdir is None
        dest = Path(tempfile.mkdtemp(prefix="pza_ssp_")) if own else Path(workdir)
        try:
            _archive.safe_extract(path, dest, max_entries=max_entries, max_bytes=max_bytes,
                                  error=UnsafeArchive)
            ssd = dest / SSD_NAME
            if not ssd.is_file():
                raise SSPError(f"{path}: the archive has no {SSD_NAME} at its root")
            system, fmus, exp = _Reader(ssd, dest).read()
        except BaseException:
            if own:
                shutil.rmtree(dest, ignore_errors=True)
            raise
        exp.workdir, exp.source = dest, path
        return system, fmus, exp
    if path.is_dir():
        path = path / SSD_NAME
    return _Reader(path, None).read()
