"""The four controller FMUs through fmpy: validation, structure, equality with their cores,
calculatedParameters, FMU state, and rejection of bad values."""
from __future__ import annotations

import math

import numpy as np
import pytest

from orchestration.components.build import validate
from orchestration.engine.fmu import FMUError
from pza_fmu_src.core.controllers import IMCCore, MIMCCore, PIDCore, SmithPredictorCore

K, TP, TS, ALPHA = 2.8186e-7, 1.5334e-6, 1.5951e-3, 2.0

MODELS = ["PIDController", "IMCController", "MIMCController", "SmithPredictorMIMC"]
OUTPUTS = {"PIDController": ("u",), "IMCController": ("u", "y_model"),
           "MIMCController": ("u",), "SmithPredictorMIMC": ("u", "y_pred")}
# parameters of a non-trivial instance of each, and the core the FMU must reproduce
PARAMS = {
    "PIDController": dict(Kp=2.0e5, Ki=3.0e6, Kd=40.0, Tf=2e-3, u_min=-4.0, u_max=5.0),
    "IMCController": dict(filter_order=3, alpha=1.5),
    "MIMCController": dict(design_delay=2.0, Tf=1e-3),
    "SmithPredictorMIMC": dict(model_delay=0.0537, Tf=1e-4),
}
CORES = {
    "PIDController": lambda: PIDCore(2.0e5, 3.0e6, 40.0, 2e-3, -4.0, 5.0),
    "IMCController": lambda: IMCCore(K, TP, TS, 1.5, 3),
    "MIMCController": lambda: MIMCCore(K, TP, TS, ALPHA, 2.0, 1e-3),
    "SmithPredictorMIMC": lambda: SmithPredictorCore(K, TP, TS, ALPHA, 0.0537, 1e-4),
}


def core_outputs(core, r, y):
    out = core.output(r, y)
    return tuple(out) if isinstance(out, tuple) else (out,)


def sequence(n, seed=0):
    rng = np.random.default_rng(seed)
    return (np.cumsum(rng.normal(size=n)) * 1e-6, np.cumsum(rng.normal(size=n)) * 1e-6,
            rng.uniform(2e-4, 3e-3, size=n))


def run_fmu(inst, model, r, y, hs, t0=0.0):
    out, t = [], t0
    for rk, yk, h in zip(r, y, hs):
        inst.set(r=rk, y=yk)
        out.append(tuple(inst.get(*OUTPUTS[model])))
        assert inst.do_step(t, h) == 0
        t += h
    return out, t


@pytest.mark.parametrize("model", MODELS)
def test_controller_fmu_validates_clean(fmu_dir, model):
    assert validate(fmu_dir / f"{model}.fmu") == []


@pytest.mark.parametrize("model", MODELS)
def test_controller_fmu_declares_direct_feedthrough(fmu_package, model):
    md = fmu_package(model).model_description
    deps = {o.variable.name: sorted(d.name for d in o.dependencies) for o in md.outputs}
    expected = {"u": ["r", "y"], "y_model": [], "y_pred": ["y"]}
    assert deps == {name: expected[name] for name in OUTPUTS[model]}
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["r"] == units["y"] == "m" and units["u"] == "V"


@pytest.mark.parametrize("model", MODELS)
def test_controller_fmu_reproduces_its_core_bit_for_bit(fmu_instance, model):
    inst = fmu_instance(model, "controller", **PARAMS[model])
    core = CORES[model]()
    r, y, hs = sequence(150, seed=MODELS.index(model))
    got, _ = run_fmu(inst, model, r, y, hs)
    t = 0.0
    for (rk, yk, h), out in zip(zip(r, y, hs), got):
        assert out == core_outputs(core, rk, yk)
        if isinstance(core, SmithPredictorCore):
            core.step(rk, yk, h, t)
        else:
            core.step(rk, yk, h)
        t += h


@pytest.mark.parametrize("dT", [0.0, 2.0])
def test_mimc_fmu_exposes_its_gains_as_calculated_parameters(fmu_instance, dT):
    inst = fmu_instance("MIMCController", "controller", design_delay=dT)
    kk = K * (ALPHA + 0.5 * dT)  # eq. 19 (eq. 8 for dT = 0), written out here
    ref = {"Kp": (TS + 0.5 * dT) / kk, "Ki": 1 / kk, "Kd": (TP + 0.5 * dT * TS) / kk,
           "Kdd": 0.5 * dT * TP / kk}
    got = dict(zip(ref, inst.get(*ref)))
    for name in ref:
        assert got[name] == pytest.approx(ref[name], rel=1e-13, abs=0.0)
    if dT == 0.0:
        assert got["Kp"] == pytest.approx(2829.6, abs=0.05)
        assert got["Ki"] == pytest.approx(1.774e6, abs=500)
        assert got["Kd"] == pytest.approx(2.720, abs=5e-4)
    md = inst.package.model_description
    causality = {v.name: v.causality for v in md.modelVariables}
    assert all(causality[n] == "calculatedParameter" for n in ref)


def test_smith_predictor_fmu_exposes_primary_controller_gains(fmu_instance):
    inst = fmu_instance("SmithPredictorMIMC", "controller", model_delay=1.0)
    kp, ki, kd = inst.get("Kp", "Ki", "Kd")
    assert (kp, ki, kd) == pytest.approx((TS / (K * ALPHA), 1 / (K * ALPHA), TP / (K * ALPHA)),
                                         rel=1e-13)


@pytest.mark.parametrize("model", MODELS)
def test_controller_fmu_state_round_trip_is_bit_identical(fmu_instance, model):
    inst = fmu_instance(model, "controller", **PARAMS[model])
    r, y, hs = sequence(80, seed=20 + MODELS.index(model))
    _, t = run_fmu(inst, model, r[:40], y[:40], hs[:40])
    state = inst.get_state()
    first, _ = run_fmu(inst, model, r[40:], y[40:], hs[40:], t)
    inst.set_state(state)
    again, _ = run_fmu(inst, model, r[40:], y[40:], hs[40:], t)
    assert again == first
    restored = inst.deserialize_state(inst.serialize_state(state))
    inst.set_state(restored)
    third, _ = run_fmu(inst, model, r[40:], y[40:], hs[40:], t)
    assert third == first
    inst.free_state(state)
    inst.free_state(restored)


BAD = [
    ("PIDController", {"Tf": -1.0}, "Tf", "-1.0"),
    ("PIDController", {"Kd": 1.0, "Tf": 0.0}, "Tf", "0.0"),
    ("PIDController", {"u_min": 2.0, "u_max": 1.0}, "u_min", "2.0"),
    ("PIDController", {"Kp": math.inf}, "Kp", "inf"),
    ("PIDController", {"u_max": math.nan}, "u_max", "nan"),
    ("MIMCController", {"alpha": 0.0}, "alpha", "0.0"),
    ("MIMCController", {"alpha": -2.0}, "alpha", "-2.0"),
    ("MIMCController", {"k": 0.0}, "k", "0.0"),
    ("MIMCController", {"tau_prod": -1e-6}, "tau_prod", "-1e-06"),
    ("MIMCController", {"Tf": -1e-4}, "Tf", "-0.0001"),
    ("MIMCController", {"Tf": 0.0}, "Tf", "0.0"),
    ("MIMCController", {"design_delay": -0.5}, "design_delay", "-0.5"),
    ("MIMCController", {"tau_sum": math.nan}, "tau_sum", "nan"),
    ("IMCController", {"alpha": 0.0}, "alpha", "0.0"),
    ("IMCController", {"k": 0.0}, "k", "0.0"),
    ("IMCController", {"tau_prod": -1.0}, "tau_prod", "-1.0"),
    ("IMCController", {"filter_order": 0}, "filter_order", "0"),
    ("IMCController", {"filter_order": 1}, "filter_order", "1"),
    ("IMCController", {"k": -math.inf}, "k", "-inf"),
    ("SmithPredictorMIMC", {"model_delay": -1.0}, "model_delay", "-1.0"),
    ("SmithPredictorMIMC", {"alpha": 0.0}, "alpha", "0.0"),
    ("SmithPredictorMIMC", {"k": 0.0}, "k", "0.0"),
    ("SmithPredictorMIMC", {"Tf": 0.0}, "Tf", "0.0"),
    ("SmithPredictorMIMC", {"tau_prod": -1e-9}, "tau_prod", "-1e-09"),
    ("SmithPredictorMIMC", {"model_delay": math.inf}, "model_delay", "inf"),
]


@pytest.mark.parametrize("model,params,name,value", BAD,
                         ids=[f"{m}-{n}={v}" for m, _, n, v in BAD])
def test_controller_fmu_rejects_bad_parameter_naming_it(fmu_package, model, params, name, value):
    inst = fmu_package(model).instantiate("ctrl_bad")
    try:
        with pytest.raises(FMUError) as info:
            inst.initialize(parameters=params)
        assert f"ctrl_bad: parameter '{name}' = {value}" in str(info.value)
    finally:
        inst.close()
    # the host survives: a fresh instance works
    ok = fmu_package(model).instantiate("ctrl_ok")
    try:
        ok.initialize()
        ok.set(r=1e-6, y=0.0)
        assert ok.do_step(0.0, 1e-3) == 0
        assert math.isfinite(ok.get("u")[0])
    finally:
        ok.close()


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("port,bad", [("r", math.nan), ("y", math.inf), ("y", -math.inf)])
def test_controller_fmu_rejects_non_finite_input(fmu_instance, model, port, bad):
    inst = fmu_instance(model, "controller")
    with pytest.raises(FMUError) as info:
        inst.set(**{port: bad})
    assert f"controller: input '{port}' = {bad!r}" in str(info.value)


@pytest.mark.parametrize("model", MODELS)
def test_controller_fmu_outputs_readable_in_initialization_mode(fmu_package, model):
    inst = fmu_package(model).instantiate("controller")
    try:
        inst.enter_initialization_mode()
        inst.set(**PARAMS[model])
        inst.set(r=2e-6, y=0.5e-6)
        before = tuple(inst.get(*OUTPUTS[model]))
        inst.exit_initialization_mode()
        after = tuple(inst.get(*OUTPUTS[model]))
        assert before == after == core_outputs(CORES[model](), 2e-6, 0.5e-6)
        if model == "MIMCController":
            assert inst.get("Kdd")[0] == pytest.approx(TP / (K * 3.0), rel=1e-13)
    finally:
        inst.close()


# ------------------------------------------------------------------ model delays (exact, Pade)
VARIANTS = {
    "SP-pade1": ("SmithPredictorMIMC", dict(model_delay=0.0537, delay_model=1),
                 lambda: SmithPredictorCore(K, TP, TS, ALPHA, 0.0537, 1e-4, delay_model=1)),
    "SP-pade4": ("SmithPredictorMIMC", dict(model_delay=2.0, delay_model=4),
                 lambda: SmithPredictorCore(K, TP, TS, ALPHA, 2.0, 1e-4, delay_model=4)),
    "IMC-own-model": ("IMCController", dict(own_model=True, k_model=3.4e-7,
                                            tau_prod_model=1.9e-6, tau_sum_model=1.6e-3),
                      lambda: IMCCore(K, TP, TS, ALPHA, 2, model=(3.4e-7, 1.9e-6, 1.6e-3))),
    "IMC-exact-delay": ("IMCController", dict(model_delay=0.0537),
                        lambda: IMCCore(K, TP, TS, ALPHA, 2, model_delay=0.0537)),
    "IMC-pade2-own": ("IMCController", dict(model_delay=1.5, delay_model=2, own_model=True,
                                            k_model=3.0e-7),
                      lambda: IMCCore(K, TP, TS, ALPHA, 2, model=(3.0e-7, TP, TS),
                                      model_delay=1.5, delay_model=2)),
    # output limits with anti-windup (issue 23 item 5): the random inputs drive them to the
    # limits; the FMU passes u_min, u_max to its core
    "MIMC-limited": ("MIMCController", dict(Tf=1e-3, u_min=-0.005, u_max=0.004),
                     lambda: MIMCCore(K, TP, TS, ALPHA, 0.0, 1e-3, -0.005, 0.004)),
    "IMC-limited": ("IMCController", dict(u_min=-0.005, u_max=0.004),
                    lambda: IMCCore(K, TP, TS, ALPHA, 2, u_min=-0.005, u_max=0.004)),
    "IMC-exact-delay-limited": ("IMCController", dict(model_delay=0.0537, u_min=-0.005, u_max=0.004),
                                lambda: IMCCore(K, TP, TS, ALPHA, 2, model_delay=0.0537,
                                                u_min=-0.005, u_max=0.004)),
    "SP-limited": ("SmithPredictorMIMC", dict(model_delay=0.0537, u_min=-0.005, u_max=0.004),
                   lambda: SmithPredictorCore(K, TP, TS, ALPHA, 0.0537, 1e-4, u_min=-0.005,
                                              u_max=0.004)),
    "SP-pade1-limited": ("SmithPredictorMIMC", dict(model_delay=0.0537, delay_model=1,
                                                    u_min=-0.005, u_max=0.004),
                         lambda: SmithPredictorCore(K, TP, TS, ALPHA, 0.0537, 1e-4,
                                                    delay_model=1, u_min=-0.005, u_max=0.004)),
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_delay_model_variants_reproduce_their_core_and_roll_back(fmu_instance, variant):
    model, params, make = VARIANTS[variant]
    inst = fmu_instance(model, "controller", **params)
    core = make()
    r, y, hs = sequence(120, seed=7)
    got, t_end = run_fmu(inst, model, r[:80], y[:80], hs[:80])
    if "limited" in variant:  # the limits are reached, and kept
        u = [o[0] for o in got]
        assert -0.005 <= min(u) and max(u) <= 0.004
        assert sum(v in (-0.005, 0.004) for v in u) >= 5
    t = 0.0
    for (rk, yk, h), out in zip(zip(r, y, hs), got):
        assert out == core_outputs(core, rk, yk)
        if isinstance(core, SmithPredictorCore):
            core.step(rk, yk, h, t)
        elif isinstance(core, MIMCCore):
            core.step(rk, yk, h)
        else:
            core.step(rk, yk, h, t=t)
        t += h
    # the new internal states (Pade states, the IMC's delay buffer) are in the FMU state
    state = inst.get_state()
    first, _ = run_fmu(inst, model, r[80:], y[80:], hs[80:], t_end)
    inst.set_state(inst.deserialize_state(inst.serialize_state(state)))
    again, _ = run_fmu(inst, model, r[80:], y[80:], hs[80:], t_end)
    assert again == first
    inst.free_state(state)


@pytest.mark.parametrize("model,params,name,value", [
    ("SmithPredictorMIMC", {"delay_model": 11}, "delay_model", "11"),
    ("SmithPredictorMIMC", {"delay_model": -1}, "delay_model", "-1"),
    ("IMCController", {"delay_model": 12}, "delay_model", "12"),
    ("IMCController", {"model_delay": -0.5}, "model_delay", "-0.5"),
    ("IMCController", {"k_model": 0.0}, "k_model", "0.0"),
    ("IMCController", {"tau_sum_model": 0.0}, "tau_sum_model", "0.0"),
    ("IMCController", {"u_min": 2.0, "u_max": 1.0}, "u_min", "2.0"),
    ("MIMCController", {"u_min": 2.0, "u_max": 1.0}, "u_min", "2.0"),
    ("SmithPredictorMIMC", {"u_min": 2.0, "u_max": 1.0}, "u_min", "2.0"),
], ids=lambda v: v if isinstance(v, str) else "")
def test_delay_model_parameters_are_rejected_naming_them(fmu_package, model, params, name,
                                                          value):
    inst = fmu_package(model).instantiate("controller")
    try:
        with pytest.raises(FMUError) as info:
            inst.initialize(parameters=params)
        assert f"'{name}' = {value}" in str(info.value)
    finally:
        inst.close()


def test_delay_model_parameters_carry_units_ranges_descriptions(fmu_package):
    for model, names in (("SmithPredictorMIMC", ("delay_model",)),
                         ("IMCController", ("own_model", "k_model", "tau_prod_model",
                                            "tau_sum_model", "model_delay", "delay_model"))):
        md = fmu_package(model).model_description
        var = {v.name: v for v in md.modelVariables}
        for name in names:
            assert var[name].description and var[name].causality == "parameter"
        assert var["delay_model"].type == "Integer"
        assert (var["delay_model"].min, var["delay_model"].max) == ("0", "10")
        if model == "IMCController":
            assert var["model_delay"].unit == "s" and var["k_model"].unit == "m/V"
            assert var["tau_prod_model"].unit == "s2"
