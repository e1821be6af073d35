"""SSP export: a :class:`~orchestration.engine.system.System` as an ``.ssp`` archive (see the package
docstring for what the ``.ssd`` holds); the archive is written by
:func:`orchestration.util.archive.write_deterministic_zip`."""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

from orchestration.util.archive import write_deterministic_zip
from orchestration.engine.ssp.common import (FMU_TYPE, NSMAP, OSP_ANNOTATION, OSP_NS, PARAMETER_SET,
                                      PZA_EXPERIMENT,
                                      PZA_NS, PZA_SYSTEM, SSC_NS, SSD_NAME, SSD_NS, SSV_NS,
                                      SSPError, _KINDS, _copy, _num, _parser, _q, _schema_dir,
                                      _ssp_types, _variable_unit)
from orchestration.engine.system import System, run_times
from orchestration.engine.system import check_value_type
from orchestration.engine.master import DEFAULT_FMU_DIR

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
                check_value_type(f"parameter {comp.name}.{pname}", var, value)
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
            (s_inst, s_var), (d_inst, d_var) = c.src_port, c.dst_port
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
            md_cache[digest] = _ssp_types(read_model_description(str(fmu)))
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
    # an FMU is already compressed; the ssd is text
    write_deterministic_zip(path, {SSD_NAME: xml, **resources},
                            compress=lambda name: not name.endswith(".fmu"))
    return path
