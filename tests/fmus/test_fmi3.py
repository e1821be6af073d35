"""The FMI 3.0 set (``pza-cosim build --fmi 3``) against the FMI 2.0 set built from the same sources.

The FMI 2.0 set is the reference here: its modelDescriptions, its outputs and its scenario
results are tested against independent references elsewhere (test_catalogue, test_scenarios,
test_convergence, ...).  The FMI 3.0 FMUs run the same Python cores through another native layer
(pythonfmu3's) and another fmpy API (FMU3Slave), so the same inputs must give the same outputs to
the last bit, and the modelDescriptions must say the same about every variable.
"""
from __future__ import annotations

import dataclasses
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from orchestration import cli
from orchestration.components import build
from orchestration.engine.fmu import FMUError, FMUPackage
from orchestration.engine.master import VariableStep, simulate
from orchestration.paper.scenarios import SCENARIOS, get
from orchestration.tools.runner import OUTPUT, scenario_algorithm

MODELS = build.available_models()
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


@pytest.fixture(scope="module")
def packages(fmu_dir, fmi3_dir):
    """``packages(model)`` -> (FMI 2.0 package, FMI 3.0 package), extracted once."""
    cache = {}

    def pair(model):
        if model not in cache:
            cache[model] = (FMUPackage(Path(fmu_dir) / f"{model}.fmu"),
                            FMUPackage(Path(fmi3_dir) / f"{model}.fmu"))
        return cache[model]

    yield pair
    for p2, p3 in cache.values():
        p2.cleanup()
        p3.cleanup()


# ====================================================================== the build
def test_every_fmi3_fmu_validates_and_is_fmi3(fmi3_dir, capsys):
    for model in MODELS:
        path = Path(fmi3_dir) / f"{model}.fmu"
        assert validate_fmu(str(path)) == [], model
        md = read_model_description(str(path))
        assert md.fmiVersion == "3.0" and md.modelName == model and md.coSimulation is not None
    # the command looks the model names up in <dir>/fmi3
    assert cli.main(["validate", "--fmi", "3", "--dir", str(Path(fmi3_dir).parent / "x")]) == 1
    capsys.readouterr()


def test_validate_finds_the_fmi3_set_under_fmi3(fmi3_dir, tmp_path, capsys):
    (tmp_path / "fmi3").mkdir()
    (tmp_path / "fmi3" / "Sum.fmu").write_bytes((Path(fmi3_dir) / "Sum.fmu").read_bytes())
    assert cli.main(["validate", "--fmi", "3", "--dir", str(tmp_path), "Sum"]) == 0
    assert "fmi3/Sum.fmu: valid" in capsys.readouterr().out
    assert cli.main(["validate", "--fmi", "4", "--dir", str(tmp_path), "Sum"]) == 2


def test_build_writes_the_fmi3_set_into_fmi3_and_only_when_asked(tmp_path):
    assert cli.main(["build", "Sum", "--out", str(tmp_path)]) == 0
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.fmu")) == \
        ["Sum.fmu"]
    assert cli.main(["build", "Sum", "--fmi", "2,3", "--out", str(tmp_path)]) == 0
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.fmu")) == \
        ["Sum.fmu", "fmi3/Sum.fmu"]
    assert read_model_description(str(tmp_path / "fmi3" / "Sum.fmu")).fmiVersion == "3.0"
    assert read_model_description(str(tmp_path / "Sum.fmu")).fmiVersion == "2.0"
    assert cli.main(["build", "Sum", "--fmi", "3.0", "--out", str(tmp_path)]) == 2


def test_two_fmi3_builds_are_byte_identical(fmi3_dir, tmp_path):
    path = build.build_fmu("Sum", tmp_path, fmi=3)
    assert path.read_bytes() == (Path(fmi3_dir) / "Sum.fmu").read_bytes()


def test_the_two_sets_pack_their_own_runtime_under_different_names(fmu_dir, fmi3_dir):
    """The FMI 2.0 FMU packs neither the shim nor pythonfmu3 (its bytes do not depend on them);
    the FMI 3.0 FMU packs no pythonfmu; the packages' names differ, so both load in one
    process; no top-level pythonfmu or pythonfmu3 that would own the name for the process."""
    for model in MODELS:
        with zipfile.ZipFile(Path(fmu_dir) / f"{model}.fmu") as zf:
            names2 = zf.namelist()
        with zipfile.ZipFile(Path(fmi3_dir) / f"{model}.fmu") as zf:
            names3 = zf.namelist()
        pkg2 = {n.split("/")[1] for n in names2 if n.startswith("resources/pza_")}
        pkg3 = {n.split("/")[1] for n in names3 if n.startswith("resources/pza_")}
        assert len(pkg2) == len(pkg3) == 1 and pkg2 != pkg3, model
        assert not any("/_pythonfmu3/" in n or "/fmi3/" in n or n.endswith("/model.py")
                       for n in names2), model
        assert not any(n.endswith("/fmi2slave.py") for n in names3), model
        assert not any(n.startswith(("resources/pythonfmu/", "resources/pythonfmu3/"))
                       for n in names2 + names3), model
        (p3,) = pkg3
        assert f"resources/{p3}/_pythonfmu3/fmi3slave.py" in names3
        assert f"resources/{p3}/_pythonfmu/model.py" in names3
        assert any(n.startswith("binaries/x86_64-linux/") for n in names3)


# ====================================================================== the modelDescription
def _structure(md, attr):
    return {u.variable.name: sorted(d.name for d in (u.dependencies or []))
            for u in getattr(md, attr)}


@pytest.mark.parametrize("model", MODELS)
def test_the_fmi3_model_description_says_what_the_fmi2_one_says(fmu_dir, fmi3_dir, model):
    md2 = read_model_description(str(Path(fmu_dir) / f"{model}.fmu"))
    md3 = read_model_description(str(Path(fmi3_dir) / f"{model}.fmu"))
    for key in ("description", "author", "version", "license"):
        assert getattr(md3, key) == getattr(md2, key), key
    v3 = {v.name: v for v in md3.modelVariables}
    assert set(v3) == {v.name for v in md2.modelVariables} | {"time"}
    for v in md2.modelVariables:
        w = v3[v.name]
        assert (w.valueReference, w.causality, w.variability, w.unit, w.min, w.max) == \
            (v.valueReference, v.causality, v.variability, v.unit, v.min, v.max), v.name
        assert w.type == FMI3_TYPES[v.type], v.name
        assert w.start == v.start, v.name
        if v.name.endswith("_rate"):  # an FMI 3.0 input derivative of its input
            assert w.derivative is not None and w.derivative.name == v.name[:-5]
            assert w.causality == "input"
        else:
            assert w.description == v.description, v.name
            assert w.derivative is None, v.name
    assert v3["time"].causality == "independent" and v3["time"].unit == "s"
    units2 = {u.name: repr(u.baseUnit) for u in md2.unitDefinitions}
    units3 = {u.name: repr(u.baseUnit) for u in md3.unitDefinitions}
    seconds = units3.pop("s")  # time's unit, in every FMI 3.0 FMU
    assert "s=1" in seconds and seconds == units2.pop("s", seconds)
    assert units3 == units2
    assert _structure(md3, "outputs") == _structure(md2, "outputs")
    assert _structure(md3, "initialUnknowns") == _structure(md2, "initialUnknowns")
    cs = md3.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert cs.canHandleVariableCommunicationStepSize
    assert (md3.defaultExperiment.stopTime, md3.defaultExperiment.stepSize) == \
        (md2.defaultExperiment.stopTime, md2.defaultExperiment.stepSize)


# ====================================================================== one instance
def _drive(pkg, model, name, n_steps=40, h=1e-3, t0=0.0, seed=7):
    """Random inputs for ``n_steps``, outputs after each; get state at half-way, then the
    second half again from the state and from its serialized copy."""
    md = pkg.model_description
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    u = np.random.default_rng(seed).normal(scale=1e-6, size=(n_steps, len(inputs)))
    inst = pkg.instantiate(name)
    try:
        inst.initialize(start_time=t0)

        def run(n0, n1):
            out = []
            for n in range(n0, n1):
                inst.set_values(dict(zip(inputs, u[n])))
                assert inst.do_step(t0 + n * h, h) == 0
                out.append(inst.get(*outputs))
            return out

        first = run(0, n_steps // 2)
        state = inst.get_state()
        second = run(n_steps // 2, n_steps)
        inst.set_state(state)
        again = run(n_steps // 2, n_steps)
        inst.set_state(inst.deserialize_state(inst.serialize_state(state)))
        serialized = run(n_steps // 2, n_steps)
        inst.free_state(state)
    finally:
        inst.close()
    return first + second, again, serialized


@pytest.mark.parametrize("model", MODELS)
def test_same_outputs_as_fmi2_and_bit_exact_state_round_trip(packages, model):
    p2, p3 = packages(model)
    out2, _, _ = _drive(p2, model, f"{model}_2")
    out3, again, serialized = _drive(p3, model, f"{model}_3")
    assert out3 == out2
    assert again == serialized == out3[len(out3) // 2:]


def test_a_start_time_other_than_zero(packages):
    """pythonfmu3 0.3.4 drops fmi3EnterInitializationMode's start time; the FMU takes it from
    its first fmi3DoStep: a step source started at t0 = 5 s behaves as the FMI 2.0 one."""
    p2, p3 = packages("SignalSource")
    outs = []
    for pkg in (p2, p3):
        inst = pkg.instantiate("src")
        try:
            inst.initialize(start_time=5.0, parameters={"waveform": 1, "start_time": 5.5,
                                                        "amplitude": 2.0})
            row = []
            for n in range(10):
                inst.do_step(5.0 + n * 0.1, 0.1)
                row.append(inst.get("y")[0])
            outs.append(row)
        finally:
            inst.close()
    assert outs[0] == outs[1]
    assert outs[1][3] == 0.0 and outs[1][-1] == 2.0


def test_a_state_of_another_fmu_is_refused(packages):
    _, sum3 = packages("Sum")
    _, pid3 = packages("PIDController")
    a, b = sum3.instantiate("sum"), pid3.instantiate("pid")
    try:
        a.initialize()
        b.initialize()
        state = b.deserialize_state(a.serialize_state(a.get_state()))
        with pytest.raises(FMUError) as err:
            b.set_state(state)
        assert "fmi3SetFMUState" in str(err.value)
        assert "'Sum', not of this 'PIDController'" in str(err.value)
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("values,expected", [
    ({"M": 0.0}, "plant: parameter 'M' = 0.0 kg is invalid: must be > 0"),
    ({"a1": -1.0}, "plant: parameter 'a1' = -1.0 1/m is invalid: must be >= 0"),
])
def test_a_bad_parameter_is_an_error_naming_the_variable_and_value(packages, values, expected):
    _, p3 = packages("PiezoActuator")
    inst = p3.instantiate("plant")
    try:
        with pytest.raises(FMUError) as err:
            inst.initialize(parameters=values)
        assert "fmi3SetFloat64" in str(err.value) and expected in str(err.value)
    finally:
        inst.close()


def test_a_non_finite_input_is_an_error_naming_the_variable_and_value(packages):
    _, p3 = packages("PIDController")
    inst = p3.instantiate("controller")
    try:
        inst.initialize()
        with pytest.raises(FMUError) as err:
            inst.set(y=math.nan)
        assert "controller: input 'y' = nan m is invalid: must be finite" in str(err.value)
    finally:
        inst.close()


def test_a_call_out_of_order_names_the_fmi3_calls(packages):
    """slave.py's messages are written with the FMI 2.0 names; the FMI 3.0 FMU says fmi3DoStep,
    fmi3EnterInitializationMode, fmi3Set*/fmi3Get*, fmi3Get/SetFMUState, ..."""
    _, p3 = packages("PIDController")
    inst = p3.instantiate("controller")
    try:
        with pytest.raises(FMUError):
            inst.do_step(0.0, 1e-3)
        (text,) = [m.message for m in inst.messages if "not allowed" in m.message]
        assert text == ("controller: fmi3DoStep is not allowed in the state 'instantiated'; "
                        "allowed there: fmi3EnterInitializationMode, fmi3Set*/fmi3Get* (start "
                        "values), fmi3Get/SetFMUState, fmi3FreeInstance")
    finally:
        inst.close()


def test_an_int64_call_is_refused_with_a_message(packages):
    _, p3 = packages("SignalSource")
    inst = p3.instantiate("src")
    try:
        inst.initialize()
        with pytest.raises(Exception):
            inst._slave.getInt64([p3.variable("seed").valueReference])
        assert any("this FMU has no Int64 variables" in m.message for m in inst.messages)
    finally:
        inst.close()


# ====================================================================== the master
#: (scenario, run, stop [s], algorithm, simulate keywords, output step [s])
RUNS = {
    "fig17/SP-MIMC jacobi-rates": ("fig17", "SP-MIMC", 10.0, lambda: "jacobi",
                                   {"coupling": "linear+rates"}, 0.01),
    "fig11/MIMC variable-step": ("fig11", "MIMC", 25.0, lambda: VariableStep(tolerance=1e-3),
                                 {}, 0.05),
}


def _simulate(system, case, fmu_dir):
    scenario, run, stop, algo, kwargs, step = RUNS[case]
    return simulate(system, stop, step, fmu_dir=fmu_dir, algorithm=algo(), on_message=None,
                    **kwargs)


def _same_bits(a, b):
    assert a.dtype.names == b.dtype.names
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name]), name


@pytest.mark.parametrize("case", list(RUNS))
def test_the_scenarios_give_the_same_bits_with_the_fmi3_set(fmu_dir, fmi3_dir, case):
    system = get(RUNS[case][0]).system(RUNS[case][1])
    r2 = _simulate(system, case, fmu_dir)
    r3 = _simulate(system, case, fmi3_dir)
    assert r2.verdict == r3.verdict == "ok", (r2.error, r3.error)
    _same_bits(r2.data, r3.data)


#: [s] every run is compared up to this long after its scenario's first event (or its start)
#: has gone once through its loop's transport delay
AFTER_EVENT = 1.0
#: [s] where the disturbance starts in the comparison of a loop that is quiet until it starts
#: (fig11 and fig14 and their copies: every signal is 0 until the pulse at 20 s)
EARLY_ONSET = 0.5


def _compared(scn, run):
    """(system, stop [s]) of ``run`` as the comparison runs it: its own diagram, step and
    coupling, over its delay (the ``delay`` instance's, if any) + AFTER_EVENT after the first
    event; a loop quiet until a disturbance pulse at t_e > AFTER_EVENT has the pulse (its
    onset) at EARLY_ONSET instead."""
    first = min(scn.events, default=0.0)
    system = scn.system(run)
    if first > AFTER_EVENT:
        source = next(c for c in system.components if c.name == "disturbance")
        assert source.parameters["start_time"] == first  # the event is the pulse's onset
        system, first = scn.system(run, {"disturbance.start_time": EARLY_ONSET}), EARLY_ONSET
    delay = next((c.parameters.get("delay", 0.0) for c in system.components
                  if c.name == "delay"), 0.0)
    return system, min(scn.stop_of(run), first + delay + AFTER_EVENT)


EVERY_RUN = [(sid, run) for sid, scn in SCENARIOS.items() for run in scn.run_names]


@pytest.mark.parametrize("sid,run", EVERY_RUN, ids=[f"{s}/{r}" for s, r in EVERY_RUN])
def test_every_run_of_every_scenario_gives_the_same_bits_with_the_fmi3_set(fmu_dir, fmi3_dir,
                                                                            sid, run):
    """Every run of :data:`SCENARIOS` as ``pza-cosim run`` makes it (its step, its coupling,
    the guard), shortened by :func:`_compared`; every recorded signal the same to the last bit.
    (Run to their full stop time once, by hand, all 58 were bit-identical: docs/fmus.md.)"""
    scn = get(sid)
    system, stop = _compared(scn, run)
    h = scn.step_of(run)
    results = [simulate(system, stop, h, algorithm=scenario_algorithm(scn, "gauss-seidel"),
                        fmu_dir=d, guard={OUTPUT: scn.guard_bound}, on_message=None)
               for d in (fmu_dir, fmi3_dir)]
    assert [r.verdict for r in results] == ["ok", "ok"], [r.error for r in results]
    assert results[0].data["time"][-1] == pytest.approx(stop)
    assert np.any(results[0].data[OUTPUT] != 0.0), "nothing happens in the window compared"
    _same_bits(results[0].data, results[1].data)


def test_a_mixed_system_of_fmi2_and_fmi3_fmus(fmu_dir, fmi3_dir):
    """fig17/SP-MIMC with the plant and the controller as FMI 3.0 FMUs, the rest FMI 2.0: the
    master drives both kinds in one run, with the same results."""
    case = "fig17/SP-MIMC jacobi-rates"
    system = get("fig17").system("SP-MIMC")
    mixed = dataclasses.replace(system, components=[
        dataclasses.replace(c, fmu=str(Path(fmi3_dir) / f"{c.model}.fmu"))
        if c.name in ("plant", "controller") else c for c in system.components])
    assert {c.name for c in mixed.components if c.fmu} == {"plant", "controller"}
    r2 = _simulate(system, case, fmu_dir)
    rm = _simulate(mixed, case, fmu_dir)
    assert r2.verdict == rm.verdict == "ok", (r2.error, rm.error)
    _same_bits(r2.data, rm.data)
