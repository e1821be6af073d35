"""The built PiezoActuator FMU through fmpy: same numbers as its core, modelDescription, state,
rejection of bad values."""
import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from orchestration.components.build import validate
from orchestration.engine.fmu import FMUError
from pza_fmu_src.core.plant import PiezoPlant

OUTPUTS = ("x", "v", "F_h")


def run_fmu(inst, inputs, steps, t0=0.0):
    out = []
    t = t0
    for u, h in zip(inputs, steps):
        inst.set(u=float(u))
        assert inst.do_step(t, h) == 0
        t += h
        out.append(tuple(inst.get(*OUTPUTS)))
    return out


def run_core(core, inputs, steps):
    out = []
    for u, h in zip(inputs, steps):
        core.step(float(u), h)
        out.append((core.x, core.v, core.F_h))
    return out


@pytest.mark.parametrize("hysteresis", [True, False], ids=["hysteresis", "linear"])
def test_fmu_is_its_core_bit_for_bit(fmu_instance, hysteresis):
    rng = np.random.default_rng(11)
    inputs = rng.uniform(-100, 100, 120)
    steps = [1e-3] * 60 + list(rng.choice([1e-5, 1e-4, 2e-3, 0.01, 0.1], 60))
    inst = fmu_instance("PiezoActuator", "plant", hysteresis=hysteresis, b0=0.0)
    assert inst.get(*OUTPUTS) == [0.0, 0.0, 0.0]
    got = run_fmu(inst, inputs, steps)
    want = run_core(PiezoPlant(hysteresis=hysteresis), inputs, steps)
    assert got == want
    if not hysteresis:
        assert all(F == 0.0 for _, _, F in got)


def test_fmu_parameters_and_initial_conditions_reach_the_core(fmu_instance):
    params = dict(M=0.2, D=150.0, K=1.0e5, T=0.03, a1=100.0, a2=9e5, b1=2.5e5, b0=1.0, u_p=25.0)
    inst = fmu_instance("PiezoActuator", "plant", x0=5e-6, v0=-1e-3, **params)
    assert inst.get("x", "v") == [5e-6, -1e-3]
    inputs = np.linspace(0, 90, 40)
    got = run_fmu(inst, inputs, [2e-3] * 40)
    want = run_core(PiezoPlant(x0=5e-6, v0=-1e-3, **params), inputs, [2e-3] * 40)
    assert got == want


def test_model_description(fmu_dir, fmu_package):
    path = fmu_dir / "PiezoActuator.fmu"
    assert validate(path) == []
    md = fmu_package("PiezoActuator").model_description
    names = {v.name: v for v in md.modelVariables}
    assert {"u", "x", "v", "F_h", "M", "D", "K", "T", "a1", "a2", "b1", "b0", "u_p",
            "hysteresis", "x0", "v0"} <= set(names)
    assert [o.variable.name for o in md.outputs] == list(OUTPUTS)
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit, v.name
    units = {n: names[n].unit for n in names if names[n].type == "Real"}
    assert units["u"] == "V" and units["x"] == "m" and units["v"] == "m/s" and units["F_h"] == "N"
    assert (units["M"], units["D"], units["K"], units["T"]) == ("kg", "N.s/m", "N/m", "N/V")
    assert (units["a1"], units["a2"], units["b1"], units["b0"], units["u_p"]) == \
        ("1/m", "1/m2", "N/m2", "N/m", "1")
    assert names["hysteresis"].type == "Boolean" and names["hysteresis"].start in ("true", True)
    # no output depends directly on u: empty dependency lists in <Outputs>
    root = ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
    unknowns = root.find("ModelStructure/Outputs").findall("Unknown")
    assert len(unknowns) == 3 and all(u.get("dependencies") == "" for u in unknowns)
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


def test_state_round_trip_get_set_and_serialized(fmu_instance):
    inst = fmu_instance("PiezoActuator", "plant")
    rng = np.random.default_rng(4)
    run_fmu(inst, rng.uniform(-100, 100, 30), [1e-3] * 30)
    inputs = rng.uniform(-100, 100, 40)
    steps = [1e-3] * 20 + [0.05] * 20
    t0 = 0.03
    state = inst.get_state()
    data = inst.serialize_state(state)
    first = run_fmu(inst, inputs, steps, t0)
    inst.set_state(state)
    second = run_fmu(inst, inputs, steps, t0)
    restored = inst.deserialize_state(data)
    inst.set_state(restored)
    third = run_fmu(inst, inputs, steps, t0)
    assert first == second == third
    inst.free_state(state)
    inst.free_state(restored)
    # the state is more than the outputs: a fresh instance given it continues identically
    other = fmu_instance("PiezoActuator", "plant2")
    other.set_state(other.deserialize_state(data))
    assert run_fmu(other, inputs, steps, t0) == first


BAD = [("M", 0.0), ("K", -1.0), ("D", -1.0), ("M", math.nan), ("K", math.inf), ("T", -math.inf),
       ("a2", -5.0), ("b0", -1.0), ("x0", math.nan)]


@pytest.mark.parametrize("name,value", BAD, ids=[f"{n}={v!r}" for n, v in BAD])
def test_bad_parameter_is_an_fmu_error_naming_it(fmu_package, fmu_instance, name, value):
    inst = fmu_package("PiezoActuator").instantiate("plant_bad")
    try:
        with pytest.raises(FMUError) as info:
            inst.initialize(parameters={name: value})
    finally:
        inst.close()
    text = str(info.value)
    assert "plant_bad" in text and f"'{name}'" in text and repr(value) in text
    # the host survives and further instances work
    ok = fmu_instance("PiezoActuator", "plant_ok")
    run_fmu(ok, [75.0] * 5, [1e-3] * 5)
    assert ok.get("x")[0] > 0


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf], ids=repr)
def test_non_finite_input_is_an_fmu_error_naming_it(fmu_instance, value):
    inst = fmu_instance("PiezoActuator", "plant_u")
    run_fmu(inst, [10.0], [1e-3])
    with pytest.raises(FMUError) as info:
        inst.set(u=value)
    text = str(info.value)
    assert "plant_u" in text and "'u'" in text and repr(value) in text
    ok = fmu_instance("PiezoActuator", "plant_after")
    run_fmu(ok, [75.0] * 3, [1e-3] * 3)
    assert math.isfinite(ok.get("x")[0])


STRONG_PARAMS = dict(a1=1.7e5, a2=2.9e10, b1=2.2e9, b0=0.0)  # F_h ~ 0.5 K x over 30 um
B0_PARAMS = dict(b0=3e4)  # stick-slip


@pytest.mark.parametrize("params", [STRONG_PARAMS, B0_PARAMS], ids=["strong", "b0"])
def test_fmu_is_its_core_where_coupling_is_strong_and_with_b0(fmu_instance, params):
    rng = np.random.default_rng(5)
    inputs = rng.uniform(-100, 100, 60)
    steps = list(rng.choice([1e-5, 1e-4, 1e-3, 0.01, 0.1], 60))
    inst = fmu_instance("PiezoActuator", "plant", **params)
    state = inst.get_state()
    got = run_fmu(inst, inputs, steps)
    assert got == run_core(PiezoPlant(**params), inputs, steps)
    # the general integrator's state (direction, stuck flag, step size) rolls back too
    inst.set_state(state)
    assert run_fmu(inst, inputs, steps) == got


@pytest.mark.parametrize("params", [{}, STRONG_PARAMS, B0_PARAMS], ids=["paper", "strong", "b0"])
@pytest.mark.parametrize("u", [0.0, 60.0], ids=["rest", "constant-input"])
def test_a_step_of_1e12_s_returns_at_the_static_equilibrium(fmu_instance, params, u):
    import time

    inst = fmu_instance("PiezoActuator", "plant", **params)
    run_fmu(inst, [u], [1e-3])
    t0 = time.perf_counter()
    x, v, F_h = run_fmu(inst, [u], [1e12], t0=1e-3)[0]
    assert time.perf_counter() - t0 < 1.0  # milliseconds on a quiet machine
    K, T = 119206.85, 0.0336
    assert v == 0.0
    assert K * x + F_h == pytest.approx(T * u, abs=1e-7 * T * 60.0)  # the rest tolerance
    if u:  # the Dahl force holds it back from the linear T u / K
        assert 0.0 < x <= T * u / K * (1 + 1e-9)


# ------------------------------------------------------------------ hysteresis_law 1 and 2
LAW_PARAMS = {1: dict(hysteresis_law=1, a1=1e6, a2=1e11, b1=1e9, b0=2e3),
              2: dict(hysteresis_law=2, bw_d=0.35e-6, bw_alpha=0.4, bw_beta=0.04,
                      bw_gamma=-0.02)}


def run_fmu_rates(inst, inputs, rates, steps, t0=0.0):
    out = []
    t = t0
    for u, r, h in zip(inputs, rates, steps):
        inst.set(u=float(u), u_rate=float(r))
        assert inst.do_step(t, h) == 0
        t += h
        out.append(tuple(inst.get(*OUTPUTS)))
    return out


@pytest.mark.parametrize("law", [1, 2], ids=["steady-dahl", "bouc-wen"])
def test_fmu_laws_are_their_core_and_roll_back(fmu_instance, law):
    rng = np.random.default_rng(20 + law)
    inputs = rng.uniform(0, 100, 60)
    rates = rng.uniform(-2e3, 2e3, 60) * (rng.uniform(size=60) < 0.5)
    steps = list(rng.choice([1e-5, 1e-4, 1e-3, 0.01, 0.1], 60))
    inst = fmu_instance("PiezoActuator", "plant", **LAW_PARAMS[law])
    assert inst.get("hysteresis_law") == [law]
    run_fmu_rates(inst, inputs[:10], rates[:10], steps[:10])
    state = inst.get_state()
    data = inst.serialize_state(state)
    got = run_fmu_rates(inst, inputs[10:], rates[10:], steps[10:], t0=sum(steps[:10]))
    core = PiezoPlant(**{k: v for k, v in LAW_PARAMS[law].items()})
    want = []
    for u, r, h in zip(inputs, rates, steps):
        core.step(float(u), h, float(r))
        want.append((core.x, core.v, core.F_h))
    assert got == want[10:]
    # the law's state (Dahl path-length state, Bouc-Wen h and the voltage it followed) rolls
    # back, also through the serialized form and into a fresh instance
    inst.set_state(state)
    assert run_fmu_rates(inst, inputs[10:], rates[10:], steps[10:], t0=sum(steps[:10])) == got
    other = fmu_instance("PiezoActuator", "plant2", **LAW_PARAMS[law])
    other.set_state(other.deserialize_state(data))
    assert run_fmu_rates(other, inputs[10:], rates[10:], steps[10:], t0=sum(steps[:10])) == got
    # the law matters: the literal form is elsewhere
    lit = fmu_instance("PiezoActuator", "plant3", **dict(LAW_PARAMS[law], hysteresis_law=0))
    assert run_fmu_rates(lit, inputs, rates, steps)[10:] != got


def test_model_description_declares_the_laws(fmu_package):
    md = fmu_package("PiezoActuator").model_description
    names = {v.name: v for v in md.modelVariables}
    law = names["hysteresis_law"]
    assert law.type == "Integer" and law.start == "0" and (law.min, law.max) == ("0", "2")
    for value in ("0 eq. 22-25 as printed", "1 steady", "2 Bouc-Wen"):
        assert value in law.description
    assert (names["bw_d"].unit, names["bw_alpha"].unit, names["bw_beta"].unit,
            names["bw_gamma"].unit) == ("m/V", "1", "1/V", "1/V")
    # the new parameters come after u_rate: the value references of the others do not move
    order = [v.name for v in md.modelVariables]
    assert order.index("u_rate") < order.index("hysteresis_law")


BAD_LAW = [("hysteresis_law", 3), ("hysteresis_law", -1), ("bw_d", 0.0), ("bw_beta", -0.1),
           ("bw_gamma", 0.05), ("bw_alpha", math.nan)]


@pytest.mark.parametrize("name,value", BAD_LAW, ids=[f"{n}={v!r}" for n, v in BAD_LAW])
def test_bad_law_parameter_is_an_fmu_error_naming_it(fmu_package, name, value):
    inst = fmu_package("PiezoActuator").instantiate("plant_law")
    try:
        with pytest.raises(FMUError) as info:
            inst.initialize(parameters={name: value})
    finally:
        inst.close()
    text = str(info.value)
    assert "plant_law" in text and f"'{name}'" in text and repr(value) in text
