"""SSP 1.0 exchange (orchestration.engine.ssp): schema validity, determinism, bit-for-bit round trip,
archive safety, unsupported features, .ssv parameter files, linear transformations, CLI.

The references are independent of the exporter: the SSP 1.0 XSDs shipped with fmpy (applied
with lxml here, not through the module's helper), hand-written ``.ssd``/``.ssv`` files in the
style of other tools, and arithmetic done by hand for the Sum/SignalSource diagrams.
"""
from __future__ import annotations

import io
import shutil
import stat
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from orchestration.paper import scenarios as sc
from orchestration.cli import main
from orchestration.engine.master import read_csv, simulate
from orchestration.engine.ssp import (SSD_NAME, SSPError, UnsafeArchive, UnsupportedSSPFeature,
                               export_ssp, load_ssp, run_ssp)
from orchestration.engine.system import Component, Connection, System

import fmpy

SCHEMA = Path(fmpy.__file__).resolve().parent / "ssp" / "schema"
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


def _ssd_of(path: Path) -> bytes:
    with zipfile.ZipFile(path) as zf:
        return zf.read(SSD_NAME)


def _source_sum_system() -> System:
    """reference (constant 3) -> output.u1 with gain 2, offset 0.5; y = 1.5 u1 (k1)."""
    return System("lin", [Component("reference", "SignalSource",
                                    {"waveform": 0, "amplitude": 3.0, "offset": 0.0}),
                          Component("output", "Sum", {"k1": 1.5, "k2": 0.0, "k3": 0.0})],
                  [Connection("reference.y", "output.u1", gain=2.0, offset=0.5)],
                  record=["reference.y", "output.y"])


@pytest.fixture(scope="module")
def fig11_ssp(fmu_dir, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("ssp") / "fig11_MIMC.ssp"
    return export_ssp(sc.get("fig11").system("MIMC"), path, step=0.01, stop_time=22.0,
                      fmu_dir=fmu_dir)


# ---------------------------------------------------------------------- schema and layout
@pytest.mark.parametrize("scenario,run", [("fig11", "MIMC"), ("fig11", "IMC"),
                                          ("fig17", "SP-MIMC"), ("fig17", "PID")])
def test_exported_ssd_validates_against_the_ssp10_xsd(fmu_dir, tmp_path, scenario, run):
    path = export_ssp(sc.get(scenario).system(run), tmp_path / "x.ssp", step=1e-3,
                      stop_time=10.0, fmu_dir=fmu_dir)
    root = etree.fromstring(_ssd_of(path))
    ssd_schema = etree.XMLSchema(file=str(SCHEMA / "SystemStructureDescription.xsd"))
    assert ssd_schema.validate(root), ssd_schema.error_log
    # the ssd schema takes inline parameter sets as xs:any: validate them on their own
    ssv_schema = etree.XMLSchema(file=str(SCHEMA / "SystemStructureParameterValues.xsd"))
    psets = root.findall(".//ssv:ParameterSet", NS)
    assert psets, "the parameters are bound inline"
    for pset in psets:
        assert ssv_schema.validate(etree.fromstring(etree.tostring(pset))), ssv_schema.error_log


def test_ssd_content(fmu_dir, tmp_path):
    system = _source_sum_system()
    path = export_ssp(system, tmp_path / "lin.ssp", step=0.25, stop_time=1.0, fmu_dir=fmu_dir)
    with zipfile.ZipFile(path) as zf:
        assert zf.namelist() == [SSD_NAME, "resources/SignalSource.fmu", "resources/Sum.fmu"]
        assert zf.read("resources/Sum.fmu") == (fmu_dir / "Sum.fmu").read_bytes()
    root = etree.fromstring(_ssd_of(path))
    comps = root.findall("ssd:System/ssd:Elements/ssd:Component", NS)
    assert [(c.get("name"), c.get("source")) for c in comps] == [
        ("reference", "resources/SignalSource.fmu"), ("output", "resources/Sum.fmu")]
    kinds = {c.get("name"): c.get("kind") for c in comps[1].findall(".//ssd:Connector", NS)}
    assert kinds == {"u1": "input", "u2": "input", "u3": "input", "k1": "parameter",
                     "k2": "parameter", "k3": "parameter", "y": "output"}
    width = comps[0].find("ssd:Connectors/ssd:Connector[@name='width']/ssc:Real", NS)
    assert width.get("unit") == "s"
    units = {u.get("name"): u for u in root.findall("ssd:Units/ssc:Unit", NS)}
    assert units["s"].find("ssc:BaseUnit", NS).get("s") == "1"
    lt = root.find("ssd:System/ssd:Connections/ssd:Connection/ssc:LinearTransformation", NS)
    assert (float(lt.get("factor")), float(lt.get("offset"))) == (2.0, 0.5)
    exp = root.find("ssd:DefaultExperiment", NS)
    assert (float(exp.get("startTime")), float(exp.get("stopTime"))) == (0.0, 1.0)
    seed = comps[0].find(".//ssv:Parameter[@name='waveform']/ssv:Integer", NS)
    assert seed.get("value") == "0"


def test_archive_is_deterministic(fmu_dir, tmp_path):
    system = sc.get("fig17").system("SP-MIMC")
    a = export_ssp(system, tmp_path / "a.ssp", 1e-3, 100.0, fmu_dir=fmu_dir).read_bytes()
    b = export_ssp(system, tmp_path / "b.ssp", 1e-3, 100.0, fmu_dir=fmu_dir).read_bytes()
    assert a == b
    with zipfile.ZipFile(io.BytesIO(a)) as zf:
        names = zf.namelist()
        assert names == sorted(names)
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}


# ---------------------------------------------------------------------- round trip
def test_round_trip_reproduces_the_run_bit_for_bit(fmu_dir, fig11_ssp):
    """Export, import, run: the same Result data as the original system (pulse at t = 20 s
    inside the run), for both algorithms."""
    original = sc.get("fig11").system("MIMC")
    loaded, fmus, exp = load_ssp(fig11_ssp)
    try:
        assert (exp.start_time, exp.stop_time, exp.step) == (0.0, 22.0, 0.01)
        assert loaded.to_dict()["connections"] == original.to_dict()["connections"]
        assert loaded.record == original.record
        assert [c.name for c in loaded.components] == [c.name for c in original.components]
        for a, b in zip(original.components, loaded.components):
            assert b.model == a.model and b.parameters == a.parameters
            assert Path(b.fmu) == fmus[b.name] and fmus[b.name].is_file()
        for algorithm in ("gauss-seidel", "jacobi"):
            r0 = simulate(original, exp.stop_time, exp.step, algorithm=algorithm,
                          fmu_dir=fmu_dir)
            r1 = simulate(loaded, exp.stop_time, exp.step, algorithm=algorithm)
            assert r0.ok and r1.ok
            assert r1.data.dtype == r0.data.dtype
            assert r1.data.tobytes() == r0.data.tobytes()
            assert np.ptp(r0.get("output.y")) > 0  # the pulse is inside the run
    finally:
        shutil.rmtree(exp.workdir)


def test_run_ssp_writes_csv_and_provenance(fmu_dir, fig11_ssp, tmp_path):
    result = run_ssp(fig11_ssp, out=tmp_path, stop_time=1.0)
    data = read_csv(tmp_path / "fig11_MIMC.csv")
    assert data.dtype.names[0] == "time" and "output.y" in data.dtype.names
    assert len(data) == 101 and result.ok
    prov = (tmp_path / "fig11_MIMC.json").read_text()
    assert "sha256" in prov and "fig11_MIMC.ssp" in prov


def test_cli_export_and_run(fmu_dir, tmp_path):
    ssp = tmp_path / "fig17_SP.ssp"
    assert main(["export-ssp", "fig17", "--run", "SP-MIMC", "-o", str(ssp), "--step", "0.01",
                 "--stop", "2", "--fmu-dir", str(fmu_dir)]) == 0
    assert main(["run", str(ssp), "--out", str(tmp_path / "out")]) == 0
    data = read_csv(tmp_path / "out" / "fig17_SP-MIMC.csv")
    assert data["time"][-1] == pytest.approx(2.0) and "delay.y" in data.dtype.names
    assert main(["export-ssp", "fig17", "-o", str(ssp), "--fmu-dir", str(fmu_dir)]) == 2
    assert main(["export-ssp", "fig99", "--run", "PID", "-o", str(ssp)]) == 2


# ---------------------------------------------------------------------- hand-written files
def _other_tool_layout(tmp_path: Path, fmu_dir: Path) -> Path:
    (tmp_path / "fmus").mkdir()
    for model in ("SignalSource", "Sum"):
        shutil.copy(fmu_dir / f"{model}.fmu", tmp_path / "fmus" / f"{model}.fmu")
    return tmp_path


OTHER_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="Other"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssd:System name="Root">
    <ssd:ParameterBindings>
      <ssd:ParameterBinding prefix="gain.">
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="gains">
            <ssv:Parameters>
              <ssv:Parameter name="k1"><ssv:Real value="2.5"/></ssv:Parameter>
              <ssv:Parameter name="k2"><ssv:Real value="0"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="src" source="fmus/SignalSource.fmu">
        <ssd:Connectors>
          <ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ElementGeometry x1="0" y1="0" x2="10" y2="10"/>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="params/src.ssv"/>
        </ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="gain" source="fmus/Sum.fmu" type="application/x-fmu-sharedlibrary"/>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="src" startConnector="y" endElement="gain" endConnector="u1">
        {transformation}
      </ssd:Connection>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="1"/>
</ssd:SystemStructureDescription>
"""

SRC_SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet version="1.0" name="src"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssv:Parameters>
    <ssv:Parameter name="waveform"><ssv:Integer value="0"/></ssv:Parameter>
    <ssv:Parameter name="amplitude"><ssv:Real value="3"/></ssv:Parameter>
    <ssv:Parameter name="offset"><ssv:Real value="0.25"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def _write_other(tmp_path, fmu_dir, transformation="") -> Path:
    root = _other_tool_layout(tmp_path, fmu_dir)
    (root / "params").mkdir()
    (root / "params" / "src.ssv").write_text(SRC_SSV)
    ssd = root / "Other.ssd"
    ssd.write_text(OTHER_SSD.replace("{transformation}", transformation))
    return ssd


def test_ssv_file_and_system_level_binding_are_read(fmu_dir, tmp_path):
    """Another tool's layout: FMUs in fmus/, parameters in an .ssv file (component binding)
    and inline on the system with a prefix; no step in the file.  y = 2.5 (3 + 0.25)."""
    ssd = _write_other(tmp_path, fmu_dir)
    system, fmus, exp = load_ssp(ssd)
    assert system.component("src").parameters == {"waveform": 0, "amplitude": 3.0,
                                                   "offset": 0.25}
    assert system.component("gain").parameters == {"k1": 2.5, "k2": 0.0}
    assert system.component("gain").model == "Sum"
    assert exp.step is None and exp.stop_time == 1.0
    with pytest.raises(SSPError, match="no communication step"):
        run_ssp(ssd)
    r = run_ssp(ssd, step=0.5)
    np.testing.assert_array_equal(r.get("gain.y"), [8.125, 8.125, 8.125])


def test_linear_transformation_is_applied(fmu_dir, tmp_path):
    """dst = factor*src + offset: y = 2.5 (2 * 3.25 - 1) = 13.75 (exact in binary)."""
    ssd = _write_other(tmp_path, fmu_dir,
                       '<ssc:LinearTransformation factor="2" offset="-1"/>')
    system, _, _ = load_ssp(ssd)
    assert (system.connections[0].gain, system.connections[0].offset) == (2.0, -1.0)
    r = run_ssp(ssd, step=0.5)
    np.testing.assert_array_equal(r.get("gain.y"), [13.75] * 3)


def test_linear_transformation_round_trip(fmu_dir, tmp_path):
    system = _source_sum_system()
    path = export_ssp(system, tmp_path / "lin.ssp", step=0.25, stop_time=1.0, fmu_dir=fmu_dir)
    r = run_ssp(path)
    np.testing.assert_array_equal(r.get("output.y"), [1.5 * (2.0 * 3.0 + 0.5)] * 5)


# ---------------------------------------------------------------------- unsupported features
def _edit_ssd(src: Path, dest: Path, edit) -> Path:
    """A copy of the archive ``src`` whose ssd went through ``edit(root)``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == SSD_NAME:
                root = etree.fromstring(data)
                edit(root)
                data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
            zout.writestr(info, data)
    return dest


def _q(prefix, tag):
    return f"{{{NS[prefix]}}}{tag}"


def _nested_system(root):
    el = root.find("ssd:System/ssd:Elements", NS)
    etree.SubElement(el, _q("ssd", "System"), name="inner")


def _signal_dictionary(root):
    sys_el = root.find("ssd:System", NS)
    dicts = etree.Element(_q("ssd", "SignalDictionaries"))
    etree.SubElement(dicts, _q("ssd", "SignalDictionary"), name="bus", source="bus.ssb")
    sys_el.find("ssd:Connections", NS).addnext(dicts)


def _other_component_type(root):
    root.find(".//ssd:Component", NS).set("type", "application/x-ssp-package")


def _model_exchange(root):
    root.find(".//ssd:Component", NS).set("implementation", "ModelExchange")


def _boolean_mapping(root):
    con = root.find(".//ssd:Connection", NS)
    m = etree.SubElement(con, _q("ssc", "BooleanMappingTransformation"))
    etree.SubElement(m, _q("ssc", "MapEntry"), source="true", target="false")


def _parameter_mapping(root):
    binding = root.find(".//ssd:ParameterBinding", NS)
    etree.SubElement(binding, _q("ssd", "ParameterMapping"), source="map.ssm")


def _system_connector(root):
    sys_el = root.find("ssd:System", NS)
    cons = etree.Element(_q("ssd", "Connectors"))
    etree.SubElement(cons, _q("ssd", "Connector"), name="y", kind="output")
    sys_el.insert(0, cons)


def _enumerations(root):
    enums = etree.Element(_q("ssd", "Enumerations"))
    e = etree.SubElement(enums, _q("ssc", "Enumeration"), name="mode")
    etree.SubElement(e, _q("ssc", "Item"), name="a", value="1")
    root.find("ssd:System", NS).addnext(enums)


@pytest.mark.parametrize("edit,element", [
    (_nested_system, "<ssd:System>"),
    (_signal_dictionary, "<ssd:SignalDictionaries>"),
    (_other_component_type, "<ssd:Component>"),
    (_model_exchange, "<ssd:Component>"),
    (_boolean_mapping, "<ssc:BooleanMappingTransformation>"),
    (_parameter_mapping, "<ssd:ParameterMapping>"),
    (_system_connector, "<ssd:Connectors>"),
    (_enumerations, "<ssd:Enumerations>"),
], ids=lambda v: getattr(v, "__name__", "").strip("_") or None)
def test_unsupported_feature_is_a_clear_error(fig11_ssp, tmp_path, edit, element):
    bad = _edit_ssd(fig11_ssp, tmp_path / "bad.ssp", edit)
    with pytest.raises(UnsupportedSSPFeature) as info:
        load_ssp(bad, workdir=tmp_path / "x")
    assert element in str(info.value) and "not supported" in str(info.value)


def test_unknown_parameter_is_an_error(fig11_ssp, tmp_path):
    def edit(root):
        p = root.find(".//ssv:Parameter", NS)
        p.set("name", "no_such_parameter")
    bad = _edit_ssd(fig11_ssp, tmp_path / "bad.ssp", edit)
    with pytest.raises(SSPError, match="no_such_parameter"):
        load_ssp(bad, workdir=tmp_path / "x")


def test_invalid_ssd_is_refused(fig11_ssp, tmp_path):
    def edit(root):
        root.find(".//ssd:Connector", NS).set("kind", "sideways")
    bad = _edit_ssd(fig11_ssp, tmp_path / "bad.ssp", edit)
    with pytest.raises(SSPError, match="not a valid SSP 1.0"):
        load_ssp(bad, workdir=tmp_path / "x")


# ---------------------------------------------------------------------- archive safety
def _zip_with(tmp_path: Path, fig11_ssp: Path, name: str, symlink: bool = False) -> Path:
    bad = tmp_path / "evil.ssp"
    with zipfile.ZipFile(fig11_ssp) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info))
        info = zipfile.ZipInfo(name)
        if symlink:
            info.create_system = 3
            info.external_attr = (stat.S_IFLNK | 0o777) << 16
            zout.writestr(info, "/etc/passwd")
        else:
            zout.writestr(info, "print('pwned')\n")
    return bad


@pytest.mark.parametrize("name,symlink", [
    ("../evil.py", False), ("resources/../../evil.py", False), ("/tmp/pza_evil.py", False),
    ("C:/evil.py", False), ("..\\evil.py", False), ("resources/link", True)],
    ids=["dotdot", "nested-dotdot", "absolute", "drive", "backslash", "symlink"])
def test_archive_escaping_its_folder_is_refused_before_extraction(fig11_ssp, tmp_path, name,
                                                                   symlink):
    bad = _zip_with(tmp_path, fig11_ssp, name, symlink)
    dest = tmp_path / "work" / "x"
    with pytest.raises(UnsafeArchive, match="not extracted"):
        load_ssp(bad, workdir=dest)
    assert not dest.exists()  # not a single entry was written
    assert not (tmp_path / "work" / "evil.py").exists()
    assert not (tmp_path / "evil.py").exists()
