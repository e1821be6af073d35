"""Contract tests over the whole FMU catalogue: what every pza-cosim FMU must satisfy."""
from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from orchestration.components import build, docs

from orchestration import cli

MODELS = build.available_models()
GENERIC = "unit as connected"  # generic signal ports carry the unit of what they are wired to


def test_catalogue_is_complete():
    assert sorted(MODELS) == sorted(build.SCRIPTS), "every FMU of DESIGN.md has its source"


@pytest.mark.parametrize("model", MODELS)
def test_validates_clean(fmu_dir, model):
    assert build.validate(fmu_dir / f"{model}.fmu") == []


@pytest.mark.parametrize("model", MODELS)
def test_model_description_is_complete(fmu_dir, model):
    md = read_model_description(str(fmu_dir / f"{model}.fmu"))
    assert md.modelName == model and md.description
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    defined = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, f"{model}.{v.name} has no description"
        if v.type == "Real":
            if v.unit is None:
                assert GENERIC in v.description, f"{model}.{v.name} has no unit"
            else:
                assert v.unit in defined
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert {u.variable.name for u in md.outputs} == {v.name for v in outputs}
    for unknown in md.outputs:  # explicit dependencies, each an input
        assert unknown.dependencies is not None
        assert all(d.causality == "input" for d in unknown.dependencies)
    assert {u.variable.name for u in md.initialUnknowns} >= {v.name for v in outputs}


def test_builds_are_byte_identical(tmp_path):
    first = build.build_all(tmp_path / "a", MODELS)
    second = build.build_all(tmp_path / "b", MODELS)
    for a, b in zip(first, second):
        assert a.read_bytes() == b.read_bytes(), f"{a.name} differs between two builds"


def test_guid_follows_the_content(tmp_path, fmu_dir):
    """Changing a parameter default must give another GUID; a rebuild the same one."""
    guid = read_model_description(str(fmu_dir / "Sum.fmu")).guid
    assert guid.startswith("{") and len(guid) == 38
    with zipfile.ZipFile(fmu_dir / "Sum.fmu") as src:
        entries = {info.filename: src.read(info) for info in src.infolist()}
    entries["modelDescription.xml"] = entries["modelDescription.xml"].replace(
        b'start="1"', b'start="2"', 1)
    build.write_fmu(entries, tmp_path / "Sum.fmu")
    assert read_model_description(str(tmp_path / "Sum.fmu")).guid != guid


def test_validate_command_fails_on_a_broken_fmu(tmp_path, fmu_dir, capsys):
    broken = tmp_path / "Broken.fmu"
    src = zipfile.ZipFile(fmu_dir / "Sum.fmu")
    with zipfile.ZipFile(broken, "w") as out:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":  # an output no longer listed in Outputs
                data = data.replace(b'<Unknown index="7" dependencies="1 2 3"/>', b"", 1)
            out.writestr(info, data)
    assert cli.main(["validate", str(broken)]) == 1
    assert "problem" in capsys.readouterr().out
    assert cli.main(["validate", str(fmu_dir / "Sum.fmu")]) == 0


@pytest.mark.parametrize("model", MODELS)
def test_state_round_trip_is_bit_exact(fmu_package, model):
    """get state, step N, set state, step N again: the same outputs to the last bit."""
    pkg = fmu_package(model)
    md = pkg.model_description
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    rng = np.random.default_rng(7)
    u = rng.normal(scale=1e-6, size=(40, len(inputs)))
    inst = pkg.instantiate(f"{model}_rt")
    try:
        inst.initialize()
        h = 1e-3

        def run(n0):
            out = []
            for n in range(n0, n0 + 20):
                inst.set_values(dict(zip(inputs, u[n])))
                assert inst.do_step(n * h, h) == 0
                out.append(inst.get(*outputs))
            return out

        run(0)
        state = inst.get_state()
        first = run(20)
        inst.set_state(state)
        again = run(20)
        inst.set_state(inst.deserialize_state(inst.serialize_state(state)))
        serialized = run(20)
        inst.free_state(state)
    finally:
        inst.close()
    assert first == again == serialized


def test_variable_table_in_docs_is_current(fmu_dir):
    assert docs.DOC.read_text() == docs.generate(fmu_dir), \
        "docs/fmu-variables.md is stale: run `python -m orchestration.components.docs`"
