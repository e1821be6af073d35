"""What the SSP modules share: namespaces, the errors, the experiment record, XML helpers."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Tuple

from orchestration.util.archive import UnsafeArchiveError
from orchestration.engine.system import SystemDescriptionError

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

_KINDS = {"input": "input", "output": "output", "parameter": "parameter",
          "calculatedParameter": "calculatedParameter"}
_SSC_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")


#: SSP 1.0 connector types are FMI 2.0's: an FMI 3.0 component's Float64 and Int32 variables
#: are its Real and Integer connectors (as the master names them, orchestration/engine/fmu.py)
_SSP_TYPE_OF_FMI3 = {"Float64": "Real", "Int32": "Integer"}


def _ssp_types(md):
    """``md`` (fmpy's model description) with the variable types under their SSP 1.0 names."""
    if str(md.fmiVersion).startswith("3"):
        for var in md.modelVariables:
            var.type = _SSP_TYPE_OF_FMI3.get(var.type, var.type)
    return md


def _parse_xml(path: Path):
    """Parse an SSP XML file; a file that is not well-formed XML is an :class:`SSPError`."""
    from lxml import etree

    try:
        tree = etree.parse(str(path), _parser())
    except etree.XMLSyntaxError as exc:
        raise SSPError(f"{Path(path).name}: not well-formed XML ({exc})") from None
    except (etree.Error, OSError, ValueError) as exc:
        raise SSPError(f"{Path(path).name}: cannot be read as XML ({type(exc).__name__}: "
                       f"{exc})") from None
    # an SSP file is data: no DTD, so no entities (external ones read files, nested ones
    # expand to gigabytes); refused rather than left unexpanded
    if tree.docinfo.internalDTD is not None or tree.docinfo.doctype:
        raise SSPError(f"{Path(path).name}: has a document type declaration (<!DOCTYPE ...>); "
                       "SSP files may not declare entities")
    return tree


def _validate(schema_file: str, tree, what: str) -> None:
    """Validate ``tree`` against an SSP 1.0 schema of fmpy's; an :class:`SSPError` naming
    ``what`` and the lines when it does not validate (or the validator fails on it)."""
    from lxml import etree

    schema = etree.XMLSchema(file=str(_schema_dir() / schema_file))
    try:
        ok = schema.validate(tree)
    except etree.Error as exc:
        raise SSPError(f"{what}: cannot be validated ({type(exc).__name__}: {exc})") from None
    if not ok:
        raise SSPError(f"{what}: " + "; ".join(f"line {e.line}: {e.message}"
                                               for e in schema.error_log))


class SSPError(SystemDescriptionError):
    """An SSP file that cannot be read or written; the message names the file and element."""


class UnsupportedSSPFeature(SSPError):
    """The SSP file uses a feature this loader does not implement (never silently ignored)."""


class UnsafeArchive(SSPError, UnsafeArchiveError):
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


def _variable_unit(var) -> Optional[str]:
    unit = getattr(var, "unit", None)
    if not unit and getattr(var, "declaredType", None) is not None:
        unit = getattr(var.declaredType, "unit", None)
    return unit or None

def _copy(element):
    from lxml import etree

    return etree.fromstring(etree.tostring(element))

def _parser():
    from lxml import etree

    # no DTDs, no entities, no network: an .ssd is data
    return etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False,
                           huge_tree=False, remove_comments=True)

def _local(el) -> Tuple[str, str]:
    from lxml import etree

    q = etree.QName(el)
    return q.namespace or "", q.localname
