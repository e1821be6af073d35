"""Reliability: bad values, random valid parameters, malformed systems and SSP archives,
faults during a run, leaks, determinism, a long streamed run, mid-run FMU state of whole loops
and an unstable loop.  The figures are published in docs/reliability.md.

The bad-value matrix is generated from the FMUs' model descriptions (every parameter and input
of every catalogue FMU, causality and type from the XML) plus the known cross-parameter rules;
the per-FMU bad-parameter tests of test_fmu_*.py check chosen cases in depth, this file checks
them all, and that the host survives every one.
"""
from __future__ import annotations

import gc
import math
import os
import re
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from orchestration.paper import diagrams as dg
from orchestration.components.build import SCRIPTS, build_script
from orchestration.engine.fmu import FMUError, FMUInstance, FMUPackage
from orchestration.engine.master import (Execution, FMUFactory, GaussSeidel, Observer, read_csv,
                                  simulate)
from orchestration.engine.system import Component, Connection, System, SystemDescriptionError

MODELS = list(SCRIPTS)
HERE = Path(__file__).resolve().parents[1]  # tests/: faulty_fmu/

# ====================================================================== bad-value matrix
REAL_BAD = [("neg", -1.0), ("zero", 0.0), ("-huge", -1e308), ("huge", 1e308),
            ("nan", math.nan), ("+inf", math.inf), ("-inf", -math.inf)]
INT_BAD = [("neg", -1), ("zero", 0), ("int32max", 2**31 - 1), ("int32min", -2**31)]

#: a typical value of each input while the bad case runs (so that gains multiply something)
TYPICAL_INPUT = {"PiezoActuator": {"u": 10.0, "u_rate": 100.0},
                 "Sum": {"u1": 1.0, "u2": -2.0, "u3": 0.5}, "TransportDelay": {"u": 1e-6},
                 "HysteresisCompensator": {"u": 10.0, "u_rate": 100.0}}
_CONTROLLER_INPUTS = {"r": 1e-6, "y": 2e-7, "r_rate": 1e-6, "y_rate": -2e-6}

#: rules that involve several parameters (the models' own documentation)
RULE_CASES = [
    ("PIDController", {"u_min": 1.0, "u_max": -1.0}, ("u_min", "u_max"), "u_min>u_max"),
    ("PIDController", {"Kd": 1.0, "Tf": 0.0}, ("Tf",), "Kd!=0,Tf=0"),
    ("IMCController", {"filter_order": 1}, ("filter_order",), "improper_filter"),
    ("IMCController", {"tau_prod": 0.0, "tau_sum": 0.0}, ("tau_prod", "tau_sum"),
     "zero_model_dynamics"),
    ("SignalSource", {"waveform": 3, "sample_time": 0.0}, ("sample_time",), "noise_sample_0"),
    ("PiezoActuator", {"M": 0.0}, ("M",), "massless"),
]


def _fmu_variables(model):
    """(name, type, causality) of every settable variable, read from the built FMU's XML
    (the matrix is generated from the model descriptions; the cases are fixed at collection
    time from the FMU sources through a throw-away build would cost seconds, so the
    description is read from the class itself and cross-checked against the FMU below)."""
    import importlib

    module = importlib.import_module(f"pza_fmu_src.{SCRIPTS[model][:-3]}")
    cls = getattr(module, model)
    return [(v.name, v.type, v.causality) for v in cls.variables
            if v.causality in ("parameter", "input")]


def _bad_cases():
    cases = []
    for model in MODELS:
        for name, typ, causality in _fmu_variables(model):
            values = REAL_BAD if typ == "Real" else INT_BAD if typ == "Integer" else []
            for label, value in values:
                cases.append(pytest.param(model, causality, name, value,
                                          id=f"{model}-{causality}-{name}={label}"))
    return cases


BAD_CASES = _bad_cases()


def _typical_inputs(model, md):
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    table = TYPICAL_INPUT.get(model, _CONTROLLER_INPUTS)
    return {n: table[n] for n in inputs}


def _readable(md):
    return [v.name for v in md.modelVariables
            if v.causality in ("output", "calculatedParameter") and v.type == "Real"]


def _run_case(pkg, name, parameters, bad_input=None, steps=20, h=1e-3):
    """Instantiate, set ``parameters`` in initialization mode (and ``bad_input`` after), step.

    Returns ``("accepted", outputs)`` or ``("error", FMUError)``; the instance is freed."""
    md = pkg.model_description
    inst = pkg.instantiate(name)
    try:
        try:
            inst.enter_initialization_mode(0.0)
            inst.set_values(_typical_inputs(pkg.model_name, md))
            inst.set_values(parameters)
            inst.exit_initialization_mode()
            if bad_input:
                inst.set_values(bad_input)
            outs = []
            for n in range(steps):
                status = inst.do_step(n * h, h)
                assert status == 0, f"status {status}"
                outs.append(inst.get(*_readable(md)))
            return "accepted", outs
        except FMUError as exc:
            return "error", exc
    finally:
        inst.close()


def _host_alive(pkg):
    """A fresh instance of the same FMU still runs with its defaults."""
    verdict, outs = _run_case(pkg, "fresh", {}, steps=3)
    assert verdict == "accepted", outs
    assert all(math.isfinite(v) for row in outs for v in row)


def test_bad_value_matrix_is_generated_from_the_model_descriptions(fmu_package):
    """The classes the matrix was generated from declare what the built FMUs declare."""
    for model in MODELS:
        md = fmu_package(model).model_description
        from_xml = [(v.name, v.type, v.causality) for v in md.modelVariables
                    if v.causality in ("parameter", "input")]
        assert sorted(from_xml) == sorted(_fmu_variables(model)), model


def _check_outcome(model, names, verdict, outcome):
    if verdict == "error":
        text = str(outcome)
        assert any(f"'{n}'" in text or f" {n} = " in text for n in names), \
            f"{model}: the FMU error does not name {names}:\n{text}"
    else:
        bad = [v for row in outcome for v in row if not math.isfinite(v)]
        assert not bad, f"{model}: accepted, but outputs are not finite: {bad[:5]}"


@pytest.mark.parametrize("model,causality,name,value", BAD_CASES)
def test_bad_value_is_accepted_finitely_or_an_error_naming_it(fmu_package, model, causality,
                                                              name, value):
    pkg = fmu_package(model)
    if causality == "parameter":
        verdict, outcome = _run_case(pkg, "bad", {name: value})
    else:
        verdict, outcome = _run_case(pkg, "bad", {}, bad_input={name: value})
    if isinstance(value, float) and not math.isfinite(value):
        assert verdict == "error", f"{model}.{name} = {value!r} was accepted"
    _check_outcome(model, [name], verdict, outcome)
    _host_alive(pkg)


@pytest.mark.parametrize("model,params,names", [pytest.param(m, p, n, id=f"{m}-{i}")
                                                for m, p, n, i in RULE_CASES])
def test_cross_parameter_rule_is_an_error_naming_a_variable(fmu_package, model, params, names):
    pkg = fmu_package(model)
    verdict, outcome = _run_case(pkg, "rule", params)
    assert verdict == "error", f"{model} {params} was accepted"
    _check_outcome(model, names, verdict, outcome)
    _host_alive(pkg)


# ====================================================================== property tests
PAPER_PLANT = {"M": 0.1828, "D": 190.154, "K": 119206.85, "T": 0.0336}


def _l1_gain(M, D, K):
    """||g||_1 of g = impulse response of 1/(M s^2 + D s + K), the worst-case peak |x| per unit
    of bounded force.  Underdamped (zeta < 1): the step response peaks at t_k = k pi/omega_d
    with s(t_k) = (1 - (-q)^k)/K, q = exp(-pi zeta/sqrt(1 - zeta^2)); the lobes of g have areas
    (1+q)/K, (q+q^2)/K, ..., which sum to (1+q)/((1-q) K).  Otherwise g >= 0 and the sum is 1/K."""
    zeta = D / (2.0 * math.sqrt(K * M))
    if zeta >= 1.0:
        return 1.0 / K
    q = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))
    return (1.0 + q) / ((1.0 - q) * K)


def _scaled(base, name):
    return st.floats(0.5 * base, 1.5 * base, allow_nan=False, allow_infinity=False).map(
        lambda v, n=name: (n, v))


plant_parameters = st.fixed_dictionaries(
    {n: st.floats(0.5 * v, 1.5 * v) for n, v in PAPER_PLANT.items()}
    | {"hysteresis": st.booleans()})


@settings(max_examples=25, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(params=plant_parameters,
       u=st.lists(st.floats(-150.0, 150.0), min_size=1, max_size=8),
       h=st.sampled_from([1e-5, 1e-4, 1e-3]))
def test_open_plant_is_bounded_for_bounded_input(fmu_package, params, u, h):
    """|u| <= U over a held staircase gives |x| <= ||g||_1 (|T| U + sup|F_h|) (convolution bound,
    x0 = v0 = 0); with hysteresis off F_h = 0.  The sampled sup of F_h stands for the true one,
    hence a 5 % allowance on the F_h term; the linear bound is exact up to round-off."""
    pkg = fmu_package("PiezoActuator")
    n_steps = 400
    per = max(1, n_steps // len(u))
    inst = pkg.instantiate("prop")
    xs, fhs = [], []
    try:
        inst.initialize(parameters=params)
        for n in range(n_steps):
            inst.set(u=u[min(n // per, len(u) - 1)])
            assert inst.do_step(n * h, h) == 0
            x, v, fh = inst.get("x", "v", "F_h")
            assert math.isfinite(x) and math.isfinite(v) and math.isfinite(fh)
            xs.append(x)
            fhs.append(fh)
    finally:
        inst.close()
    U = max(abs(v) for v in u)
    g1 = _l1_gain(params["M"], params["D"], params["K"])
    bound = g1 * (abs(params["T"]) * U * (1 + 1e-9) + 1.05 * max(abs(f) for f in fhs)) + 1e-18
    assert max(abs(x) for x in xs) <= bound


CONTROLLER_NOMINAL = {
    "PIDController": {"Kp": 2829.6, "Ki": 1.774e6, "Kd": 2.720, "Tf": 1e-4},
    "IMCController": {"k": 2.8186e-7, "tau_prod": 1.5334e-6, "tau_sum": 1.5951e-3, "alpha": 2.0},
    "MIMCController": {"k": 2.8186e-7, "tau_prod": 1.5334e-6, "tau_sum": 1.5951e-3,
                       "alpha": 2.0, "design_delay": 2.0, "Tf": 1e-4},
    "SmithPredictorMIMC": {"k": 2.8186e-7, "tau_prod": 1.5334e-6, "tau_sum": 1.5951e-3,
                           "alpha": 2.0, "model_delay": 2.0, "Tf": 1e-4},
}


@settings(max_examples=12, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(model=st.sampled_from(sorted(CONTROLLER_NOMINAL)),
       scale=st.lists(st.floats(0.5, 1.5), min_size=6, max_size=6),
       ry=st.lists(st.tuples(st.floats(-1e-5, 1e-5), st.floats(-1e-5, 1e-5)), min_size=1,
                   max_size=6),
       h=st.sampled_from([1e-3, 1e-2, 0.1]))
def test_controller_outputs_stay_finite(fmu_package, model, scale, ry, h):
    params = {n: v * f for (n, v), f in zip(CONTROLLER_NOMINAL[model].items(), scale)}
    pkg = fmu_package(model)
    outs = _readable(pkg.model_description)
    inst = pkg.instantiate("prop")
    try:
        inst.initialize(parameters=params)
        for n in range(150):
            r, y = ry[n * len(ry) // 150]
            inst.set(r=r, y=y)
            assert inst.do_step(n * h, h) == 0
            assert all(math.isfinite(v) for v in inst.get(*outs))
    finally:
        inst.close()


# ====================================================================== malformed systems
class CountingFactory(FMUFactory):
    """An FMUFactory that counts its instances (none may be made for a bad description)."""

    def __init__(self, fmu_dir):
        super().__init__(fmu_dir)
        self.instantiated = 0

    def instantiate(self, component, on_message=None):
        self.instantiated += 1
        return super().instantiate(component, on_message)


def _open_loop():
    return dg.open_loop(dg.step(1.0))


def _malformed():
    s = _open_loop()
    yield "missing_fmu_file", FileNotFoundError, "does not exist", \
        _replace(s, 1, fmu="/nonexistent/PiezoActuator.fmu")
    s = _open_loop()
    s.connections.append(Connection("plant.x", "output.u9"))
    yield "unknown_port", SystemDescriptionError, "no variable 'u9'", s
    s = _open_loop()
    s.connections[0] = Connection("reference.y", "nowhere.u")
    yield "unknown_instance", SystemDescriptionError, "unknown instance 'nowhere'", s
    s = _open_loop()
    s.components.append(Component("plant", "PiezoActuator"))
    yield "duplicate_instance", SystemDescriptionError, "duplicate instance name 'plant'", s
    s = _open_loop()
    s.components[0].parameters["waveform"] = "sine"
    yield "string_for_integer", SystemDescriptionError, "waveform", s
    s = _open_loop()
    s.components[1].parameters["hysteresis"] = 2.5
    yield "real_for_boolean", SystemDescriptionError, "hysteresis", s
    s = _open_loop()
    s.connections.append(Connection("plant.x", "reference.waveform"))
    yield "connection_to_a_parameter", SystemDescriptionError, "not an input", s
    s = _open_loop()
    s.connections.append(Connection("plant.u", "output.u2"))
    yield "connection_from_an_input", SystemDescriptionError, "not an output", s
    s = _open_loop()
    s.components[1].parameters["no_such_parameter"] = 1.0
    yield "unknown_parameter", SystemDescriptionError, "no_such_parameter", s


def _replace(system, index, **changes):
    import dataclasses

    system.components[index] = dataclasses.replace(system.components[index], **changes)
    return system


MALFORMED = list(_malformed())


@pytest.mark.parametrize("error,text,system", [pytest.param(e, t, s, id=i)
                                               for i, e, t, s in MALFORMED])
def test_malformed_system_is_a_clear_error_before_any_instance(fmu_dir, tmp_path, error, text,
                                                               system):
    factory = CountingFactory(fmu_dir)
    csv = tmp_path / "out.csv"
    with pytest.raises(error) as info:
        simulate(system, 0.01, 1e-3, factory=factory, csv_path=csv)
    assert text in str(info.value)
    assert factory.instantiated == 0 and not csv.exists()


# ====================================================================== malformed SSP archives
@pytest.fixture(scope="module")
def good_ssp(fmu_dir, tmp_path_factory):
    from orchestration.engine.ssp import export_ssp

    path = tmp_path_factory.mktemp("ssp") / "open.ssp"
    export_ssp(_open_loop(), path, step=1e-3, stop_time=0.01, fmu_dir=fmu_dir)
    return path


def _rewrite(src, dst, change):
    with zipfile.ZipFile(src) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist() if not i.is_dir()}
    entries = change(entries)
    with zipfile.ZipFile(dst, "w") as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
    return dst


def _broken_xml(entries):
    entries["SystemStructure.ssd"] = entries["SystemStructure.ssd"][:-40]
    return entries


def _dotdot(entries):
    entries["../evil.txt"] = b"outside"
    return entries


def _missing_fmu(entries):
    return {n: d for n, d in entries.items() if not n.endswith("PiezoActuator.fmu")}


def _not_a_zip(entries):
    return None


SSP_CASES = [pytest.param(_broken_xml, "SSPError", "not well-formed XML", id="broken_xml"),
             pytest.param(_dotdot, "UnsafeArchive", "'..'", id="dotdot_entry"),
             pytest.param(_missing_fmu, "SSPError", "does not exist", id="missing_fmu_resource")]


@pytest.mark.parametrize("change,kind,text", SSP_CASES)
def test_malformed_ssp_is_a_clear_error_before_any_instance(good_ssp, tmp_path, change, kind,
                                                            text):
    import orchestration.engine.ssp as ssp

    bad = _rewrite(good_ssp, tmp_path / "bad.ssp", change)
    workdir = tmp_path / "work"
    with pytest.raises(ssp.SSPError) as info:
        ssp.load_ssp(bad, workdir=workdir)
    assert isinstance(info.value, getattr(ssp, kind)), repr(info.value)
    assert str(bad) in str(info.value) or "SystemStructure.ssd" in str(info.value)
    if text:
        assert text in str(info.value)
    assert not (tmp_path / "evil.txt").exists()


def test_not_a_zip_ssp_is_a_clear_error(tmp_path):
    import orchestration.engine.ssp as ssp

    bad = tmp_path / "bad.ssp"
    bad.write_bytes(b"this is not a zip archive")
    with pytest.raises(ssp.SSPError, match="not a zip"):
        ssp.load_ssp(bad, workdir=tmp_path / "work")


def test_good_ssp_round_trip_still_runs(good_ssp, fmu_dir):
    """The control case of the malformed archives: the untouched archive loads and runs."""
    from orchestration.engine.ssp import load_ssp

    system, fmus, exp = load_ssp(good_ssp)
    try:
        result = simulate(system, 0.01, 1e-3, on_message=None)
    finally:
        shutil.rmtree(exp.workdir, ignore_errors=True)
    assert result.verdict == "ok" and np.all(np.isfinite(result["plant.x"]))


# ====================================================================== faults during a run
FAULTY_SCRIPT = HERE / "faulty_fmu" / "fmu_faulty_block.py"


@pytest.fixture(scope="module")
def faulty_fmu(tmp_path_factory):
    """tests/faulty_fmu/fmu_faulty_block.py built like a catalogue FMU (packed beside them)."""
    out = tmp_path_factory.mktemp("faulty")
    return build_script(FAULTY_SCRIPT, "FaultyBlock", out, extra=True)


def _faulty_system(path, fault, fail_at=5):
    comps = [Component("source", "SignalSource", {"waveform": 4, "frequency": 3.0}),
             Component("faulty", "FaultyBlock", {"fault": fault, "fail_at": fail_at},
                       fmu=str(path)),
             Component("output", "Sum", {"k1": 1.0, "k2": 0.0, "k3": 0.0})]
    cons = [Connection("source.y", "faulty.u"), Connection("faulty.y", "output.u1")]
    return System(f"faulty{fault}", comps, cons, record=["source.y", "faulty.y", "output.y"])


class TrackingFactory(FMUFactory):
    """Keeps every instance it made, to check that each one was freed."""

    def __init__(self, fmu_dir):
        super().__init__(fmu_dir)
        self.made = []

    def instantiate(self, component, on_message=None):
        inst = super().instantiate(component, on_message)
        self.made.append(inst)
        return inst


@pytest.mark.parametrize("fault,status_text,log_text", [
    (1, "fatal", "deliberate fault at step 5"),
    (2, "fmi2Discard", "deliberate discard at step 5")], ids=["raises", "discards"])
def test_fault_mid_run_stops_cleanly_with_a_partial_result(fmu_dir, faulty_fmu, tmp_path, fault,
                                                           status_text, log_text):
    factory = TrackingFactory(fmu_dir)
    csv = tmp_path / "run.csv"
    result = simulate(_faulty_system(faulty_fmu, fault), 0.02, 1e-3, factory=factory,
                      csv_path=csv, on_message=None)
    assert result.partial and result.verdict == "error"
    assert "'faulty'" in result.error and status_text in result.error
    assert log_text in result.error, result.error  # the FMU's own message reaches the result
    assert result.end_time == pytest.approx(5e-3)
    assert len(result.time) == 6 and read_csv(csv)["time"].tolist() == result.time.tolist()
    assert len(factory.made) == 3 and all(not inst._alive for inst in factory.made)
    assert result.provenance["partial"] is True and "faulty" in result.provenance["error"]


def _statm_rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _n_fds():
    return len(os.listdir("/proc/self/fd"))


def _live_slaves():
    """Python objects of FMU slave classes alive in this process (pythonfmu runs the slaves in
    the host's interpreter): a slave kept alive by a wrong reference count shows here."""
    gc.collect()
    # by the type's MRO, not isinstance: Fmi2Slave is an ABC, and isinstance of every object in
    # the process against it fills the negative caches of all its subclasses -- pythonfmu
    # leaves one copy of the FMU class per instantiation (docs/reliability.md), so that scan
    # itself grew the RSS by ~155 MB after the bad-value matrix (types x class copies) and was
    # the growth this test used to report
    return sum(1 for o in gc.get_objects() if _is_slave_class(type(o)))


def _live_instances():
    gc.collect()
    return sum(1 for o in gc.get_objects() if type(o) is FMUInstance and o._alive)


def test_instances_give_back_the_sys_path_entry_pythonfmu_inserts(fmu_dir):
    """pythonfmu 0.7.0 inserts the FMU's resources folder into sys.path at every
    instantiation and never removes it; FMUInstance takes its entry back when freed (else a
    process running many simulations collects thousands of entries, mostly deleted folders)."""
    before = list(sys.path)
    pkg = FMUPackage(Path(fmu_dir) / "Sum.fmu")
    try:
        resources = str(Path(pkg.unzip_dir) / "resources")
        a, b = pkg.instantiate("a"), pkg.instantiate("b")
        # while instances live, their entries are there (the FMU may import lazily from it)
        assert sum(Path(e) == Path(resources) for e in sys.path) == 2
        a.close()
        assert sum(Path(e) == Path(resources) for e in sys.path) == 1
        b.close()
        b.close()  # closing twice takes nothing more
        assert sys.path == before
        for k in range(5):  # fresh extraction each time, as per-run factories do
            other = FMUPackage(Path(fmu_dir) / "Sum.fmu")
            other.instantiate(f"s{k}").close()
            other.cleanup()
        assert sys.path == before
    finally:
        pkg.cleanup()


def _is_slave_class(cls):
    """Whether ``cls`` derives from pythonfmu's Fmi2Slave: by name, since every FMU derives from
    the copy of pythonfmu it packs."""
    return any(base.__name__ == "Fmi2Slave" for base in cls.__mro__)


def _live_classes(name, package):
    """FMU classes ``name`` defined in the FMU package ``package`` (one FMU's packed sources)."""
    gc.collect()
    return sum(1 for o in gc.get_objects()
               if isinstance(o, type) and o.__name__ == name and _is_slave_class(o)
               and o.__module__.startswith(package + "."))


def test_instantiations_keep_no_copy_of_the_fmu_class(fmu_dir):
    """pythonfmu 0.7.0 evaluates the FMU script at every instantiation and keeps every class the
    script defines alive (~8 kB each): the entry scripts the build writes define none (they
    import the model class), so 20 instances leave no class behind; and the script module's
    namespace, which pythonfmu releases once too often per instantiation, keeps its count
    (a falling count ends in a crash of the host)."""
    pkg = FMUPackage(Path(fmu_dir) / "Sum.fmu")
    try:
        pkg.instantiate("first").close()
        with zipfile.ZipFile(pkg.path) as zf:  # this FMU's entry module (other builds of Sum
            entry = sys.modules[zf.read("resources/slavemodule.txt").decode().strip()]  # may run)
        package = entry.bind.__module__.rsplit(".", 1)[0]
        classes, refs = _live_classes("Sum", package), sys.getrefcount(entry.__dict__)
        for k in range(20):
            pkg.instantiate(f"s{k}").close()
        after = sys.getrefcount(entry.__dict__)  # (not inside the assert:
        # pytest's rewritten assert holds the intermediate dict, one reference more)
        assert _live_classes("Sum", package) == classes == 1
        assert after == refs
    finally:
        pkg.cleanup()


LEAK_RUNS = 100
#: 10 MB for 100 runs (100 kB a run).  Measured: +2.35 MB after the bad-value matrix, +1.94 MB
#: with the test alone (pythonfmu's ~1 kB per instantiation, 3 per run, and the allocator).
#: The exact leak indicators below (slaves, instances, fds, extractions, sys.path) must not grow
#: at all.
RSS_BOUND = 10 * 2**20
FD_BOUND = 0


def test_100_failing_runs_leak_nothing(fmu_dir, faulty_fmu, tmp_path, record_property,
                                      monkeypatch):
    import logging

    # a private temp folder (the FMU extractions go there; /tmp is shared with other work) and
    # no log records kept by pytest's capture (they would be the only growth)
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    monkeypatch.setattr(logging.getLogger("orchestration.engine.master"), "disabled", True)

    def runs(n):
        for k in range(n):
            res = simulate(_faulty_system(faulty_fmu, 1 + k % 2, fail_at=3), 0.01, 1e-3,
                           fmu_dir=fmu_dir, csv_path=tmp_path / "leak.csv", on_message=None)
            assert res.partial

    runs(40)  # warm-up: first imports, allocator pools (the first ~50 runs of any kind,
    # failing or not, grow the RSS by ~20 MB)
    path0 = list(sys.path)
    fd0, slaves0, inst0 = _n_fds(), _live_slaves(), _live_instances()
    tmp0 = len(os.listdir(private))
    rss0 = _statm_rss()  # after the object scans (they allocate), before the runs
    runs(LEAK_RUNS)
    rss1 = _statm_rss()
    fd1, slaves1, inst1 = _n_fds(), _live_slaves(), _live_instances()
    tmp1 = len(os.listdir(private))
    growth = rss1 - rss0
    record_property("rss_growth_bytes", growth)
    print(f"\n100 failing runs: RSS {rss0 / 2**20:.1f} -> {rss1 / 2**20:.1f} MB "
          f"(+{growth / 2**20:.2f} MB), fds {fd0} -> {fd1}, live slaves {slaves0} -> {slaves1}, "
          f"open instances {inst0} -> {inst1}, temp entries {tmp0} -> {tmp1}")
    assert slaves1 == slaves0 and inst1 == inst0 == 0
    assert fd1 - fd0 <= FD_BOUND
    # every extracted FMU folder was removed, but the one of each FMU whose packed package is
    # imported (kept until exit, FMUPackage.cleanup): one per FMU, whatever the number of runs
    assert tmp1 == tmp0 <= 3, os.listdir(private)
    assert sys.path == path0  # pythonfmu's sys.path entries were taken back
    assert growth < RSS_BOUND, (f"RSS grew by {growth / 2**20:.1f} MB over {LEAK_RUNS} failing "
                                f"runs (bound {RSS_BOUND / 2**20:.0f} MB)")


# ====================================================================== determinism
def _fig12_mimc(seed):
    """fig12's MIMC run (orchestration.paper.scenarios): r = 0, band-limited white noise at the
    output, power 0.1 um^2 s, sample time 0.1 s."""
    return dg.closed_loop("MIMC", plant={"hysteresis": True}, reference=dg.constant(0.0),
                          disturbance=dg.noise(0.1e-12, 0.1, seed, 0.0))


def test_same_seed_gives_byte_identical_csv_and_another_seed_other_noise(fmu_dir, tmp_path):
    paths = []
    for k, seed in enumerate((23341, 23341, 7)):
        path = tmp_path / f"run{k}.csv"
        simulate(_fig12_mimc(seed), 2.0, 1e-3, csv_path=path, record_array=False,
                 fmu_dir=fmu_dir, on_message=None)
        paths.append(path)
    a, b, c = (p.read_bytes() for p in paths)
    assert a == b
    da, dc = read_csv(paths[0]), read_csv(paths[2])
    assert not np.array_equal(da["disturbance.y"], dc["disturbance.y"])
    # the noise is a held sequence of 20 samples; the other seed changes (nearly) all of them
    sa = np.unique(da["disturbance.y"])
    sc = np.unique(dc["disturbance.y"])
    assert len(sa) >= 19 and len(np.intersect1d(sa, sc)) <= 1


# ====================================================================== long run
class RSSProbe(Observer):
    """Samples the resident set size every ``every`` communication points."""

    def __init__(self, every):
        self.every = every
        self.samples = []

    def start(self, names, types, n_max):
        self.samples.append(_statm_rss())

    def sample(self, n, t, row):
        if n % self.every == 0:
            self.samples.append(_statm_rss())

    def finish(self):
        self.samples.append(_statm_rss())


@pytest.mark.slow
def test_a_million_steps_streamed_to_csv_keep_memory_flat(fmu_dir, tmp_path, record_property):
    """10^6 steps of a SignalSource (sine) streamed to CSV: the resident memory grows < 50 MB.
    (One FMU: SignalSource + Sum costs four times as much per step through pythonfmu.)"""
    system = System("long", [Component("source", "SignalSource",
                                       {"waveform": 4, "frequency": 7.0, "amplitude": 2.0})],
                    [], record=["source.y"])
    probe = RSSProbe(every=50_000)
    path = tmp_path / "long.csv"
    simulate(system, 0.01, 1e-5, fmu_dir=fmu_dir, csv_path=tmp_path / "warm.csv",
             record_array=False, on_message=None)  # warm-up
    rss0 = _statm_rss()
    result = simulate(system, 10.0, 1e-5, fmu_dir=fmu_dir, csv_path=path, record_array=False,
                      observers=[probe], on_message=None)
    peak = max(probe.samples) - rss0
    record_property("rss_growth_bytes", peak)
    print(f"\n10^6 steps: RSS {rss0 / 2**20:.1f} MB, peak growth {peak / 2**20:.2f} MB, "
          f"CSV {path.stat().st_size / 2**20:.1f} MB")
    assert result.verdict == "ok" and result.provenance["steps_done"] == 1_000_000
    with open(path, "rb") as f:
        assert sum(1 for _ in f) == 1_000_002  # header + 10^6 + 1 rows
    assert peak < 50 * 2**20


# ====================================================================== mid-run FMU state
LOOPS = {
    "PID": dict(controller={"Kp": 2000.0, "Ki": 1e6, "Kd": 1.0, "Tf": 1e-4}),
    "IMC": {},
    "MIMC": dict(controller={"design_delay": 0.01}),
    "SP-MIMC": dict(controller={"model_delay": 0.01}),
}


@pytest.mark.parametrize("kind", list(LOOPS))
def test_whole_loop_state_mid_run_continues_bit_for_bit(fmu_dir, kind):
    """Every instance of a running loop (sources with noise and a pulse, controller, plant with
    hysteresis, delay, sum): get, set, serialize, deserialize mid-run; the continuation is the
    same to the last bit whichever way the state came back."""
    system = dg.closed_loop(kind, plant={"hysteresis": True}, delay=0.01,
                            reference=dg.step(1e-6, 0.0), disturbance=dg.noise(1e-14, 0.005, 5),
                            **LOOPS[kind])
    names = system.record
    h, n0, n1 = 1e-3, 60, 60
    ex = Execution(system, FMUFactory(fmu_dir), stop_time=1.0, on_message=None)
    with ex:
        ex.instantiate()
        ex.initialize()
        algo = GaussSeidel()
        algo.prepare(ex)
        sample = lambda: [ex.slaves[i].get(v)[0] for i, v in (n.split(".") for n in names)]

        def advance(start):
            out = []
            for n in range(start, start + n1):
                algo.step(n * h, h)
                out.append(sample())
            return out

        advance(0)[:0]
        states = {name: s.get_state() for name, s in ex.slaves.items()}
        blobs = {name: ex.slaves[name].serialize_state(st_) for name, st_ in states.items()}
        first = advance(n0)
        for name, s in ex.slaves.items():
            s.set_state(states[name])
        again = advance(n0)
        for name, s in ex.slaves.items():
            restored = s.deserialize_state(blobs[name])
            s.set_state(restored)
            s.free_state(restored)
        serialized = advance(n0)
        for name, s in ex.slaves.items():
            s.free_state(states[name])
    assert first == again == serialized
    assert len({tuple(r) for r in first}) > 1  # the loop was moving


# ====================================================================== unstable loop
def test_unstable_loop_with_a_5s_delay_stops_with_a_verdict(fmu_dir):
    """An unstable loop (M-IMC designed without delay, alpha = 2 s, behind a 5 s measurement
    delay: crossover ~1/alpha, delay phase 2.5 rad) with fig14's pulse disturbance: the guard
    stops it with verdict 'unstable' and every recorded value is finite (no overflow).
    fig14's own IMC run is not used: with this IMC (filter order 2) it decays, see
    test_fig14_imc_decays_here and docs/reliability.md."""
    system = dg.closed_loop("MIMC", plant={"hysteresis": True}, delay=5.0,
                            reference=dg.constant(0.0), disturbance=dg.pulse(1e-6, 20.0, 20.0))
    result = simulate(system, 400.0, 1e-2, fmu_dir=fmu_dir, guard={"output.y": 50e-6},
                      on_message=None)
    assert result.verdict == "unstable", result
    assert not result.partial and result.error is None
    assert "output.y" in result.reason and result.end_time < 400.0
    for name in result.names:
        assert np.all(np.isfinite(result[name])), name


def test_fig14_imc_decays_here(fmu_dir):
    """Recorded finding (not a failure of the guard): fig14's classical IMC behind a 5 s delay
    decays in this implementation (the paper says it turns unstable): the peak |y| falls by
    ~0.6 per 50 s.  Kept as a test so that a change in the IMC shows here."""
    system = dg.closed_loop("IMC", plant={"hysteresis": True}, delay=5.0,
                            reference=dg.constant(0.0), disturbance=dg.pulse(1e-6, 20.0, 20.0))
    result = simulate(system, 200.0, 1e-2, fmu_dir=fmu_dir, guard={"output.y": 50e-6},
                      on_message=None)
    y, t = np.abs(result["output.y"]), result.time
    assert result.verdict == "ok"
    assert y[(t >= 150) & (t < 200)].max() < 0.5 * y[(t >= 50) & (t < 100)].max()
