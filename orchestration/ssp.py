"""SSP 1.0 exchange: a :class:`~orchestration.system.System` as a System Structure Package.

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
would unpack outside their folder (absolute paths, ``..``, links) are refused before anything is
extracted.
"""
from __future__ import annotations

import hashlib
import math
import os
import posixpath
import re
import shutil
import stat
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union
from urllib.parse import unquote, urlparse

from orchestration.system import Component, Connection, System, SystemDescriptionError, run_times

__all__ = ["export_ssp", "load_ssp", "ssd_bytes", "validate_ssd", "run_ssp", "Experiment",
           "SSPError", "UnsupportedSSPFeature", "UnsafeArchive", "SSD_NAME"]

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
SSM_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
SSB_NS = "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary"
PZA_NS = "https://pza-cosim.example.org/ssp/1.0"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
# every namespace is declared on the root: libcosim's annotation reader takes an attribute
# (such as a namespace declaration) on osp:Algorithm for an algorithm
NSMAP = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_NS, "pza": PZA_NS}

#: the name of every component's inline parameter set: one name for all, so that an engine that
#: applies one named set to the whole system (ecos: ``init(parameter_set="parameters")``) gets
#: every value, as libcosim and fmpy do whatever the name
PARAMETER_SET = "parameters"
PZA_EXPERIMENT = "org.pza-cosim.experiment"
PZA_SYSTEM = "org.pza-cosim.system"
OSP_ANNOTATION = "com.opensimulationplatform"
FMU_TYPE = "application/x-fmu-sharedlibrary"
SSV_TYPE = "application/x-ssp-parameter-set"
SSD_NAME = "SystemStructure.ssd"

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_KINDS = {"input": "input", "output": "output", "parameter": "parameter",
          "calculatedParameter": "calculatedParameter"}
_SSC_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")


def _parse_xml(path: Path):
    """Parse an SSP XML file; a file that is not well-formed XML is an :class:`SSPError`."""
    from lxml import etree

    try:
        return etree.parse(str(path), _parser())
    except etree.XMLSyntaxError as exc:
        raise SSPError(f"{Path(path).name}: not well-formed XML ({exc})") from None


class SSPError(SystemDescriptionError):
    """An SSP file that cannot be read or written; the message names the file and element."""


class UnsupportedSSPFeature(SSPError):
    """The SSP file uses a feature this loader does not implement (never silently ignored)."""


class UnsafeArchive(SSPError):
    """An archive entry would unpack outside the extraction folder; nothing was extracted."""


@dataclass
class Experiment:
    """The ``ssd:DefaultExperiment`` of a system: times in s; ``step`` and ``algorithm`` come
    from our annotation (or the step from libcosim's), None when the file gives none."""

    start_time: float = 0.0
    stop_time: Optional[float] = None
    step: Optional[float] = None
    algorithm: Optional[str] = None
    #: where the FMUs of an ``.ssp`` were extracted (the caller may delete it after the run)
    workdir: Optional[Path] = None
    source: Optional[Path] = None


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _num(value: float) -> str:
    """A float as XML text that reads back to the same double (``repr``)."""
    value = float(value)
    if not math.isfinite(value):
        raise SSPError(f"{value!r} cannot be written to an SSP file (not finite)")
    return repr(value)


def _schema_dir() -> Path:
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "ssp" / "schema"


# ====================================================================== export
def _variable_unit(var) -> Optional[str]:
    unit = getattr(var, "unit", None)
    if not unit and getattr(var, "declaredType", None) is not None:
        unit = getattr(var.declaredType, "unit", None)
    return unit or None


def _unit_definitions(descriptions: Mapping[str, Any]) -> Dict[str, Any]:
    units: Dict[str, Any] = {}
    for md in descriptions.values():
        for u in getattr(md, "unitDefinitions", None) or []:
            units.setdefault(u.name, u)
    return units


def ssd_bytes(system: System, descriptions: Mapping[str, Any], sources: Mapping[str, str],
              step: float, stop_time: float, start_time: float = 0.0,
              algorithm: Optional[str] = None) -> bytes:
    """The ``SystemStructure.ssd`` of ``system`` (UTF-8 bytes).

    ``descriptions`` maps instance names to fmpy model descriptions and ``sources`` instance
    names to the component ``source`` URIs (``resources/<Model>.fmu``).
    """
    from lxml import etree

    from orchestration.system import _check_value_type

    step, stop_time, start_time = run_times(step, stop_time, start_time, SSPError)
    system.check(descriptions)  # a broken diagram is never exported
    units_defined = _unit_definitions(descriptions)
    units_used: List[str] = []

    def use_unit(unit: Optional[str], where: str) -> None:
        if unit is None:
            return
        if unit not in units_defined:
            raise SSPError(f"{where}: unit '{unit}' has no UnitDefinition in its FMU")
        if unit not in units_used:
            units_used.append(unit)

    try:
        from importlib.metadata import version
        tool = f"pza-cosim {version('pza-cosim')}"
    except Exception:  # noqa: BLE001 - running from a source tree
        tool = "pza-cosim"
    root = etree.Element(_q(SSD_NS, "SystemStructureDescription"), nsmap=NSMAP)
    root.set("version", "1.0")
    root.set("name", system.name)
    root.set("generationTool", tool)
    sys_el = etree.SubElement(root, _q(SSD_NS, "System"), name=system.name)
    if system.description:
        sys_el.set("description", system.description)
    elements = etree.SubElement(sys_el, _q(SSD_NS, "Elements"))
    for comp in system.components:
        md = descriptions[comp.name]
        el = etree.SubElement(elements, _q(SSD_NS, "Component"), name=comp.name,
                              type=FMU_TYPE, source=sources[comp.name],
                              implementation="CoSimulation")
        connectors = etree.SubElement(el, _q(SSD_NS, "Connectors"))
        variables = {}
        for var in md.modelVariables:
            kind = _KINDS.get(var.causality)
            if kind is None or var.variability == "constant":
                continue
            variables[var.name] = var
            con = etree.SubElement(connectors, _q(SSD_NS, "Connector"), name=var.name, kind=kind)
            if var.description:
                con.set("description", var.description)
            if var.type == "Enumeration":
                etree.SubElement(con, _q(SSC_NS, "Enumeration"),
                                 name=getattr(var.declaredType, "name", ""))
                raise SSPError(f"instance '{comp.name}': Enumeration variable '{var.name}' "
                               "cannot be exported (no enumerations in this catalogue)")
            typ = etree.SubElement(con, _q(SSC_NS, var.type))
            if var.type == "Real":
                unit = _variable_unit(var)
                use_unit(unit, f"instance '{comp.name}', variable '{var.name}'")
                if unit:
                    typ.set("unit", unit)
        if comp.parameters:
            bindings = etree.SubElement(el, _q(SSD_NS, "ParameterBindings"))
            binding = etree.SubElement(bindings, _q(SSD_NS, "ParameterBinding"))
            values = etree.SubElement(binding, _q(SSD_NS, "ParameterValues"))
            pset = etree.SubElement(values, _q(SSV_NS, "ParameterSet"), version="1.0",
                                    name=PARAMETER_SET)
            params = etree.SubElement(pset, _q(SSV_NS, "Parameters"))
            for pname, value in comp.parameters.items():
                var = variables[pname]
                _check_value_type(f"parameter {comp.name}.{pname}", var, value)
                p = etree.SubElement(params, _q(SSV_NS, "Parameter"), name=pname)
                if var.type == "Real":
                    v = etree.SubElement(p, _q(SSV_NS, "Real"), value=_num(value))
                    unit = _variable_unit(var)
                    if unit:
                        v.set("unit", unit)
                elif var.type == "Integer":
                    etree.SubElement(p, _q(SSV_NS, "Integer"), value=str(int(value)))
                elif var.type == "Boolean":
                    etree.SubElement(p, _q(SSV_NS, "Boolean"),
                                     value="true" if bool(value) else "false")
                elif var.type == "String":
                    etree.SubElement(p, _q(SSV_NS, "String"), value=str(value))
                else:  # pragma: no cover - check() allows no other type
                    raise SSPError(f"parameter {comp.name}.{pname}: type {var.type}")
            units_here = [u for u in units_used if any(
                _variable_unit(variables[n]) == u for n in comp.parameters
                if variables[n].type == "Real")]
            if units_here:  # an .ssv is self-contained: its units are defined in it
                _write_units(etree, etree.SubElement(pset, _q(SSV_NS, "Units")),
                             units_here, units_defined)
    if system.connections:
        cons = etree.SubElement(sys_el, _q(SSD_NS, "Connections"))
        for c in system.connections:
            s_inst, _, s_var = c.src.partition(".")
            d_inst, _, d_var = c.dst.partition(".")
            el = etree.SubElement(cons, _q(SSD_NS, "Connection"), startElement=s_inst,
                                  startConnector=s_var, endElement=d_inst, endConnector=d_var)
            if not c.is_identity:
                etree.SubElement(el, _q(SSC_NS, "LinearTransformation"), factor=_num(c.gain),
                                 offset=_num(c.offset))
    if units_used:
        _write_units(etree, etree.SubElement(root, _q(SSD_NS, "Units")), units_used,
                     units_defined)
    exp = etree.SubElement(root, _q(SSD_NS, "DefaultExperiment"), startTime=_num(start_time),
                           stopTime=_num(stop_time))
    anns = etree.SubElement(exp, _q(SSD_NS, "Annotations"))
    ann = etree.SubElement(anns, _q(SSC_NS, "Annotation"), type=PZA_EXPERIMENT)
    pza = etree.SubElement(ann, _q(PZA_NS, "Experiment"),
                           step=_num(step))
    if algorithm:
        pza.set("algorithm", str(algorithm))
    ann = etree.SubElement(anns, _q(SSC_NS, "Annotation"), type=OSP_ANNOTATION)
    osp = etree.SubElement(ann, _q(OSP_NS, "Algorithm"))
    etree.SubElement(osp, _q(OSP_NS, "FixedStepAlgorithm"), baseStepSize=_num(step))
    if system.record:
        anns = etree.SubElement(root, _q(SSD_NS, "Annotations"))
        ann = etree.SubElement(anns, _q(SSC_NS, "Annotation"), type=PZA_SYSTEM)
        rec = etree.SubElement(ann, _q(PZA_NS, "Record"))
        for name in system.record:
            etree.SubElement(rec, _q(PZA_NS, "Variable"), name=name)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _write_units(etree, parent, names: Sequence[str], defined: Mapping[str, Any]) -> None:
    for name in names:
        u = etree.SubElement(parent, _q(SSC_NS, "Unit"), name=name)
        base = etree.SubElement(u, _q(SSC_NS, "BaseUnit"))
        bu = defined[name].baseUnit
        if bu is None:
            continue
        for attr in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
            e = int(getattr(bu, attr, 0) or 0)
            if e:
                base.set(attr, str(e))
        if float(bu.factor) != 1.0:
            base.set("factor", _num(bu.factor))
        if float(bu.offset) != 0.0:
            base.set("offset", _num(bu.offset))


def validate_ssd(data: Union[bytes, str, Path]) -> List[str]:
    """The problems fmpy's SSP 1.0 XSDs find in an ``.ssd`` (bytes or path); [] when valid.

    The ssd schema admits any content in ``ssd:ParameterValues`` (XML Schema 1.0 cannot say
    more); every inline ``ssv:ParameterSet`` is validated against the ssv schema as well.
    """
    from lxml import etree

    if isinstance(data, (str, Path)):
        data = Path(data).read_bytes()
    root = etree.fromstring(data, _parser())
    problems = []
    ssd_schema = etree.XMLSchema(file=str(_schema_dir() / "SystemStructureDescription.xsd"))
    if not ssd_schema.validate(root):
        problems += [f"ssd line {e.line}: {e.message}" for e in ssd_schema.error_log]
    ssv_schema = etree.XMLSchema(file=str(_schema_dir() / "SystemStructureParameterValues.xsd"))
    for pset in root.iter(_q(SSV_NS, "ParameterSet")):
        if not ssv_schema.validate(etree.ElementTree(_copy(pset))):
            problems += [f"ssv (line {pset.sourceline}) line {e.line}: {e.message}"
                         for e in ssv_schema.error_log]
    return problems


def _copy(element):
    from lxml import etree

    return etree.fromstring(etree.tostring(element))


def _deterministic_zip(path: Path, entries: Mapping[str, bytes]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w") as zf:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
            # an FMU is already compressed; the ssd is text
            info.compress_type = zipfile.ZIP_STORED if name.endswith(".fmu") else \
                zipfile.ZIP_DEFLATED
            info.external_attr = (stat.S_IFREG | 0o644) << 16
            info.create_system = 3
            zf.writestr(info, entries[name])
    tmp.replace(path)


def export_ssp(system: System, path: Union[str, Path], step: float, stop_time: float,
               start_time: float = 0.0, fmu_dir: Union[str, Path, None] = None,
               algorithm: Optional[str] = None) -> Path:
    """Write ``system`` as an SSP 1.0 archive at ``path`` and return the path.

    The FMU of an instance is ``component.fmu`` when given, else ``<fmu_dir>/<model>.fmu``
    (``fmu_dir`` defaults to the project's ``fmus/``).  Instances of the same FMU file share
    one ``resources/<Model>.fmu``; a different file of the same model gets
    ``resources/<Model>_<instance>.fmu``.  The ``.ssd`` is validated against the SSP 1.0 XSDs
    before the archive is written.
    """
    from fmpy import read_model_description

    from orchestration.master import DEFAULT_FMU_DIR

    fmu_dir = Path(fmu_dir) if fmu_dir is not None else DEFAULT_FMU_DIR
    path = Path(path)
    descriptions: Dict[str, Any] = {}
    sources: Dict[str, str] = {}
    resources: Dict[str, bytes] = {}
    md_cache: Dict[str, Any] = {}
    for comp in system.components:
        fmu = Path(comp.fmu) if comp.fmu else fmu_dir / f"{comp.model}.fmu"
        if not fmu.is_file():
            raise FileNotFoundError(f"instance '{comp.name}': FMU file {fmu} does not exist "
                                    f"(build it with `pza-cosim build {comp.model}`)")
        data = fmu.read_bytes()
        digest = hashlib.sha256(data).hexdigest()
        if digest not in md_cache:
            md_cache[digest] = read_model_description(str(fmu))
        md = md_cache[digest]
        if md.modelName != comp.model:
            raise SSPError(f"instance '{comp.name}': {fmu} holds model '{md.modelName}', "
                           f"not '{comp.model}'")
        descriptions[comp.name] = md
        name = f"resources/{comp.model}.fmu"
        if name in resources and resources[name] != data:
            name = f"resources/{comp.model}_{comp.name}.fmu"
        resources[name] = data
        sources[comp.name] = name
    xml = ssd_bytes(system, descriptions, sources, step, stop_time, start_time, algorithm)
    problems = validate_ssd(xml)
    if problems:  # pragma: no cover - a bug of this module
        raise SSPError(f"the SystemStructure.ssd of '{system.name}' does not validate: "
                       + "; ".join(problems))
    path.parent.mkdir(parents=True, exist_ok=True)
    _deterministic_zip(path, {SSD_NAME: xml, **resources})
    return path


# ====================================================================== import
def _parser():
    from lxml import etree

    # no DTDs, no entities, no network: an .ssd is data
    return etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False,
                           huge_tree=False, remove_comments=True)


def _unsafe_reason(info: zipfile.ZipInfo) -> Optional[str]:
    name = info.filename
    if not name or "\x00" in name:
        return "an empty or NUL-containing name"
    if name.startswith(("/", "\\")) or PureWindowsPath(name).drive or \
            re.match(r"^[A-Za-z]:", name):
        return "an absolute path"
    parts = re.split(r"[\\/]+", name)
    if ".." in parts:
        return "a '..' component"
    mode = info.external_attr >> 16
    if info.create_system == 3 and stat.S_IFMT(mode) and not (
            stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        return "a link or special file"
    return None


def safe_extract(archive: Union[str, Path], dest: Union[str, Path]) -> Path:
    """Extract ``archive`` into ``dest`` after checking *every* entry; raises
    :class:`UnsafeArchive` (nothing extracted) when one would land outside ``dest``."""
    archive, dest = Path(archive), Path(dest)
    with zipfile.ZipFile(archive) as zf:
        infos = zf.infolist()
        root = dest.resolve()
        for info in infos:
            reason = _unsafe_reason(info)
            if reason is None:
                target = (root / info.filename).resolve()
                if target != root and root not in target.parents:
                    reason = "a path outside the folder"
            if reason is not None:
                raise UnsafeArchive(f"{archive}: entry {info.filename!r} has {reason}; "
                                    "the archive was not extracted")
        dest.mkdir(parents=True, exist_ok=True)
        for info in infos:
            target = root / info.filename
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            with zf.open(info) as src, open(target, "wb") as out:
                shutil.copyfileobj(src, out)
    return dest


def _local(el) -> Tuple[str, str]:
    from lxml import etree

    q = etree.QName(el)
    return q.namespace or "", q.localname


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
        from lxml import etree

        schema = etree.XMLSchema(file=str(_schema_dir() / "SystemStructureParameterValues.xsd"))
        if not schema.validate(tree):
            raise SSPError(f"{name}: not a valid SSP 1.0 parameter set: "
                           + "; ".join(f"line {e.line}: {e.message}" for e in schema.error_log))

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
        from lxml import etree

        tree = _parse_xml(self.path)
        root = tree.getroot()
        if _local(root) != (SSD_NS, "SystemStructureDescription"):
            ns, name = _local(root)
            if name == "SystemStructureDescription":
                raise self.unsupported(root, f"SSP namespace {ns!r} (only SSP 1.0, {SSD_NS})")
            raise SSPError(f"{self.path.name}: root element is {name!r}, not an SSP 1.0 "
                           "ssd:SystemStructureDescription")
        schema = etree.XMLSchema(file=str(_schema_dir() / "SystemStructureDescription.xsd"))
        if not schema.validate(tree):
            raise SSPError(f"{self.path.name}: not a valid SSP 1.0 system structure: "
                           + "; ".join(f"line {e.line}: {e.message}" for e in schema.error_log))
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
                md_cache[fmu] = read_model_description(str(fmu))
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


def load_ssp(path: Union[str, Path], workdir: Union[str, Path, None] = None
             ) -> Tuple[System, Dict[str, Path], Experiment]:
    """Read an SSP system: an ``.ssp`` archive or an ``.ssd`` file.

    Returns ``(system, {instance: FMU path}, experiment)``; every component of ``system``
    references its FMU by path (``Component.fmu``) and its model name is the FMU's
    ``modelName``.  An archive is extracted into ``workdir`` (a new temporary folder by
    default, kept in ``experiment.workdir``: delete it when done) after every entry has been
    checked.  Raises :class:`UnsupportedSSPFeature`, :class:`UnsafeArchive` or
    :class:`SSPError` (all :class:`~orchestration.system.SystemDescriptionError`).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"SSP file {path} does not exist")
    if path.suffix.lower() == ".ssp" or (path.is_file() and zipfile.is_zipfile(path)):
        if not zipfile.is_zipfile(path):
            raise SSPError(f"{path} is not an SSP archive (not a zip file)")
        dest = Path(workdir) if workdir is not None else Path(
            tempfile.mkdtemp(prefix="pza_ssp_"))
        safe_extract(path, dest)
        ssd = dest / SSD_NAME
        if not ssd.is_file():
            raise SSPError(f"{path}: the archive has no {SSD_NAME} at its root")
        system, fmus, exp = _Reader(ssd, dest).read()
        exp.workdir, exp.source = dest, path
        return system, fmus, exp
    if path.is_dir():
        path = path / SSD_NAME
    return _Reader(path, None).read()


# ====================================================================== run
def run_ssp(path: Union[str, Path], out: Union[str, Path, None] = None,
            step: Optional[float] = None, stop_time: Optional[float] = None,
            algorithm: Optional[str] = None, **kwargs):
    """Load and co-simulate an SSP system; write ``<out>/<name>.csv`` and ``.json``.

    ``step`` and ``stop_time`` default to the file's experiment; a file without a step needs
    ``step``.  Returns the :class:`~orchestration.master.Result`.
    """
    from orchestration.master import simulate

    system, _, exp = load_ssp(path)
    try:
        h = step if step is not None else exp.step
        stop = stop_time if stop_time is not None else exp.stop_time
        if h is None:
            raise SSPError(f"{path}: the file gives no communication step; pass one (--step)")
        if stop is None:
            raise SSPError(f"{path}: the file gives no stop time; pass one (--stop)")
        csv_path = None
        if out is not None:
            out = Path(out)
            out.mkdir(parents=True, exist_ok=True)
            csv_path = out / f"{_safe_name(system.name)}.csv"
        result = simulate(system, stop, h, start_time=exp.start_time,
                          algorithm=algorithm or exp.algorithm or "gauss-seidel",
                          csv_path=csv_path, **kwargs)
        result.provenance["ssp"] = {"file": str(Path(path).resolve()),
                                    "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest()
                                    if Path(path).is_file() else None}
        if csv_path is not None:
            result.write_provenance(csv_path.with_suffix(".json"))
        return result
    finally:
        if exp.workdir is not None:
            shutil.rmtree(exp.workdir, ignore_errors=True)


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "system"


def run_ssp_command(args) -> int:
    """The command line's ``run FILE.ssp|FILE.ssd`` (``args.scenario``, ``out``, ``step``,
    ``stop``, ``algorithm``): writes ``<out>/<system>.csv`` and its provenance ``.json``."""
    import sys

    try:
        result = run_ssp(args.scenario, out=getattr(args, "out", None) or ".",
                         step=getattr(args, "step", None), stop_time=getattr(args, "stop", None),
                         algorithm=getattr(args, "algorithm", None), progress=True)
    except (SystemDescriptionError, FileNotFoundError) as exc:
        print(f"pza-cosim run: {exc}", file=sys.stderr)
        return 2
    print(f"{result.system.name}: {result.verdict}, t = {result.end_time!r} s -> "
          f"{result.csv_path}")
    return 0 if result.verdict != "error" else 1
