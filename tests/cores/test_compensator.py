"""HysteresisCompensator: its core against independent computations, and the built FMU.

References: the Dahl law of eq. 25 in its x-domain form integrated by ``solve_ivp`` along the
model's path; python-control's zero-order-hold response of T/(M s^2 + D s + K) for the linear
model; the linear actuator (hysteresis off) for what a compensated actuator should do.
"""
import json
import math
import xml.etree.ElementTree as ET
import zipfile

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from orchestration.components.build import validate
from orchestration.engine.fmu import FMUError
from orchestration.paper.presets import load
from pza_fmu_src.core.compensator import DahlCompensator
from pza_fmu_src.core.plant import PiezoPlant

M, D, K, T = 0.1828, 190.154, 119206.85, 0.0336
REAL = load("realistic_actuator")
#: the preset's parameters under the literal law (eq. 25 as printed), whose x-domain force
#: dahl_x_domain integrates independently
LITERAL = {**REAL, "hysteresis_law": 0}


def dahl_x_domain(path, a1, a2, up):
    """(p1, p2) after the monotone pieces of ``path`` (x values), by solve_ivp in x."""
    p = np.zeros(2)
    for xa, xb in zip(path[:-1], path[1:]):
        if xb == xa:
            continue
        s = 1.0 if xb > xa else -1.0
        sol = solve_ivp(lambda x, q: [q[1], up - a2 * q[0] - a1 * s * q[1]], (xa, xb), p,
                        rtol=1e-12, atol=[1e-24, 1e-18], method="DOP853")
        p = sol.y[:, -1]
    return p


def _bouc_wen_h(h0: float, u0: float, u1: float) -> float:
    """The reference: Bouc-Wen's h [m] carried from voltage u0 to u1 [V] by solve_ivp in the
    voltage domain (dh/du on one monotone branch), independent of the cores."""
    if u1 == u0:
        return h0
    s = 1.0 if u1 > u0 else -1.0
    return solve_ivp(lambda _, y: [BW["bw_alpha"] * BW["bw_d"] - s * BW["bw_beta"] * y[0]
                                   - BW["bw_gamma"] * abs(y[0])], (u0, u1), [h0],
                     rtol=1e-12, atol=1e-22, method="DOP853").y[0, -1]


def test_model_force_is_the_dahl_law_along_the_model_path():
    """A slow command up and down: the model's path is monotone in pieces; F_h_model is
    b1 p1 of the x-domain law integrated independently along it."""
    comp = DahlCompensator(**LITERAL)
    h = 1e-3
    u = np.concatenate([np.linspace(0, 100, 400), np.linspace(100, 30, 300)])
    xs = [0.0]
    for uk in u:
        comp.step(float(uk), h)
        xs.append(comp.x_model)
    xs = np.array(xs)
    # turning points of the sampled path (the model is smooth: one reversal near the top)
    k = int(np.argmax(xs))
    path = [0.0, xs[k], xs[-1]]
    p1, _ = dahl_x_domain(path, REAL["a1"], REAL["a2"], REAL["u_p"])
    assert comp.F_h == pytest.approx(REAL["b1"] * p1, rel=2e-3)
    assert comp.output(30.0) == pytest.approx(30.0 + REAL["b1"] * p1 / REAL["T"], rel=2e-3)


def test_linear_model_is_the_zoh_response_of_eq_31():
    comp = DahlCompensator()
    rng = np.random.default_rng(2)
    u = rng.uniform(-50, 50, 200)
    h = 1e-3
    got = []
    for uk in u:
        comp.step(float(uk), h)
        got.append(comp.x_model)
    sysd = control.c2d(control.ss(control.tf([T], [M, D, K])), h, method="zoh")
    ref = control.forced_response(sysd, T=np.arange(201) * h, U=np.append(u, 0.0)).outputs[1:]
    assert np.max(np.abs(np.array(got) - ref)) <= 1e-9 * np.ptp(ref)


def _open_loop(u, h, comp_params=None, hysteresis=True, plant_params=REAL):
    plant = PiezoPlant(hysteresis=hysteresis, **plant_params)
    comp = DahlCompensator(**comp_params) if comp_params is not None else None
    xs = []
    for uk in u:
        uc = comp.output(uk) if comp else uk
        if comp:
            comp.step(uk, h)
        plant.step(uc, h)
        xs.append(plant.x)
    return np.array(xs)


@pytest.mark.parametrize("f", [1.0, 10.0], ids=["1Hz", "10Hz"])
def test_matched_compensator_makes_the_actuator_linear(f):
    h = 1e-3
    t = np.arange(int(2.0 / f / h)) * h
    u = 50.0 * (1 - np.cos(2 * np.pi * f * t))
    lin = _open_loop(u, h, hysteresis=False)
    raw = _open_loop(u, h)
    comp = _open_loop(u, h, comp_params=REAL)
    err_raw = np.sqrt(np.mean((raw - lin) ** 2))
    err_comp = np.sqrt(np.mean((comp - lin) ** 2))
    assert err_raw > 0.05 * np.ptp(lin)  # the hysteresis matters
    assert err_comp <= err_raw / 10.0


def test_mismatched_compensator_still_helps_and_less():
    h = 1e-3
    t = np.arange(2000) * h
    u = 50.0 * (1 - np.cos(2 * np.pi * t))
    lin = _open_loop(u, h, hysteresis=False)
    errs = []
    for m in (0.0, 0.1, 0.3):
        p = dict(REAL, b1=REAL["b1"] * (1 - m), a1=REAL["a1"] * (1 + m), a2=REAL["a2"] * (1 + m))
        errs.append(np.sqrt(np.mean((_open_loop(u, h, comp_params=p) - lin) ** 2)))
    raw = np.sqrt(np.mean((_open_loop(u, h) - lin) ** 2))
    assert errs[0] < errs[1] < errs[2] < raw


def test_state_round_trip_is_bit_exact_through_json():
    comp = DahlCompensator(**REAL)
    rng = np.random.default_rng(8)
    u = rng.uniform(0, 100, 60)
    for uk in u[:30]:
        comp.step(float(uk), 1e-3)
    saved = json.loads(json.dumps(comp.get_state()))
    first = []
    for uk in u[30:]:
        comp.step(float(uk), 1e-3)
        first.append((comp.output(float(uk)), comp.x_model, comp.F_h))
    other = DahlCompensator(**REAL)
    other.set_state(saved)
    second = []
    for uk in u[30:]:
        other.step(float(uk), 1e-3)
        second.append((other.output(float(uk)), other.x_model, other.F_h))
    assert first == second


@pytest.mark.parametrize("kwargs,name", [({"T": 0.0}, "T"), ({"M": -1.0}, "M"),
                                          ({"a1": -1.0}, "a1"), ({"b1": math.nan}, "b1")],
                         ids=["T=0", "M<0", "a1<0", "b1=nan"])
def test_bad_parameters_are_rejected_by_name(kwargs, name):
    with pytest.raises(ValueError, match=rf"'{name}'"):
        DahlCompensator(**kwargs)


# -------------------------------------------------------------------------- the built FMU
def test_model_description(fmu_dir, fmu_package):
    path = fmu_dir / "HysteresisCompensator.fmu"
    assert validate(path) == []
    md = fmu_package("HysteresisCompensator").model_description
    names = {v.name: v for v in md.modelVariables}
    assert {"u", "u_rate", "u_c", "x_model", "F_h_model", "M", "D", "K", "T", "a1", "a2", "b1",
            "b0", "u_p"} <= set(names)
    for v in md.modelVariables:
        assert v.description and (v.unit or v.type != "Real"), v.name
    assert names["hysteresis_law"].type == "Integer" and names["hysteresis_law"].start == "0"
    assert names["u_c"].unit == "V" and names["x_model"].unit == "m"
    root = ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
    deps = {u.get("index"): u.get("dependencies")
            for u in root.find("ModelStructure/Outputs").findall("Unknown")}
    index = {v.name: str(i + 1) for i, v in enumerate(md.modelVariables)}
    assert deps[index["u_c"]] == index["u"] and deps[index["x_model"]] == ""
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


def _run(inst, u, h, t0=0.0):
    out = []
    for k, uk in enumerate(u):
        inst.set(u=float(uk))
        out.append(tuple(inst.get("u_c", "x_model", "F_h_model")))
        assert inst.do_step(t0 + k * h, h) == 0
    return out


def test_fmu_is_its_core_and_rolls_back(fmu_instance):
    rng = np.random.default_rng(3)
    u = rng.uniform(0, 100, 50)
    inst = fmu_instance("HysteresisCompensator", "comp", **REAL)
    state = inst.get_state()
    got = _run(inst, u, 1e-3)
    core = DahlCompensator(**REAL)
    want = []
    for uk in u:
        want.append((core.output(float(uk)), core.x_model, core.F_h))
        core.step(float(uk), 1e-3)
    assert got == want
    data = inst.serialize_state(state)
    inst.set_state(inst.deserialize_state(data))
    assert _run(inst, u, 1e-3) == got


def test_fmu_bad_parameter_names_instance_variable_value(fmu_package):
    inst = fmu_package("HysteresisCompensator").instantiate("comp_bad")
    try:
        with pytest.raises(FMUError) as info:
            inst.initialize(parameters={"T": 0.0})
    finally:
        inst.close()
    text = str(info.value)
    assert "comp_bad" in text and "'T'" in text and "0.0" in text


# -------------------------------------------------------------------------- hysteresis_law 1, 2
STEADY_LOOP = dict(a1=1e6, a2=1e11, b1=1e9)
BW = dict(bw_d=T / K, bw_alpha=0.3, bw_beta=0.03, bw_gamma=0.01)


def steady_dahl_path(path, a1, a2, up):
    """(p1, p2) of the space-domain law dV/ds = A V + B u_p sgn(dx) after the monotone pieces
    of ``path``, by solve_ivp in the path length."""
    p = np.zeros(2)
    for xa, xb in zip(path[:-1], path[1:]):
        if xb == xa:
            continue
        s = 1.0 if xb > xa else -1.0
        sol = solve_ivp(lambda _, q: [q[1], up * s - a2 * q[0] - a1 * q[1]], (0.0, abs(xb - xa)),
                        p, rtol=1e-12, atol=[1e-26, 1e-20], method="DOP853")
        p = sol.y[:, -1]
    return p


def test_steady_model_force_is_the_space_domain_law_along_the_model_path():
    comp = DahlCompensator(hysteresis_law=1, b0=3.0, **STEADY_LOOP)
    h = 1e-3
    u = np.concatenate([np.linspace(0, 100, 400), np.linspace(100, 30, 300)])
    xs = [0.0]
    for uk in u:
        comp.step(float(uk), h)
        xs.append(comp.x_model)
    k = int(np.argmax(xs))
    p1, p2 = steady_dahl_path([0.0, xs[k], xs[-1]], STEADY_LOOP["a1"], STEADY_LOOP["a2"], 30.0)
    F = STEADY_LOOP["b1"] * p1 + 3.0 * p2
    assert comp.F_h == pytest.approx(F, rel=2e-3)
    assert comp.output(30.0) == pytest.approx(30.0 + F / T, abs=2e-3 * abs(F / T))


def _open_loop_law(u, h, law, params, comp):
    plant = PiezoPlant(hysteresis_law=law, **params)
    c = DahlCompensator(hysteresis_law=law, **params) if comp else None
    xs, ucs = [], []
    for uk in u:
        uc = c.output(uk) if c else uk
        if c:
            c.step(uk, h)
        plant.step(uc, h)
        xs.append(plant.x)
        ucs.append(uc)
    return np.array(xs), np.array(ucs)


@pytest.mark.parametrize("law,params", [(1, STEADY_LOOP), (2, BW)], ids=["steady", "bouc-wen"])
def test_matched_compensator_of_each_law_makes_the_actuator_linear(law, params):
    h = 1e-3
    t = np.arange(3000) * h
    u = 50.0 * (1 - np.cos(2 * np.pi * t))
    lin = _open_loop(u, h, hysteresis=False, plant_params={})
    raw, _ = _open_loop_law(u, h, law, params, comp=False)
    comp, uc = _open_loop_law(u, h, law, params, comp=True)
    err_raw = np.sqrt(np.mean((raw - lin) ** 2))
    err_comp = np.sqrt(np.mean((comp - lin) ** 2))
    assert err_raw > 0.02 * np.ptp(lin)
    if law == 1:
        assert err_comp <= err_raw / 100.0  # the residual is the hold of u_c (h = 1 ms)
    else:
        # Bouc-Wen: T u_c - K h(u_c path) = T u at every point, h integrated independently
        # along the applied voltages in the voltage domain
        hb, u_prev = 0.0, 0.0
        for uk, uck in zip(u, uc):
            hb = _bouc_wen_h(hb, u_prev, uck)
            u_prev = uck
            assert T * uck - K * hb == pytest.approx(T * uk, abs=1e-8 * T * 100)
        assert err_comp <= 1e-9 * np.ptp(lin)


@pytest.mark.parametrize("law,params", [(1, STEADY_LOOP), (2, BW)], ids=["steady", "bouc-wen"])
def test_law_state_round_trip_is_bit_exact_through_json(law, params):
    comp = DahlCompensator(hysteresis_law=law, **params)
    rng = np.random.default_rng(9)
    u = rng.uniform(0, 100, 60)
    for uk in u[:30]:
        comp.step(float(uk), 1e-3)
    saved = json.loads(json.dumps(comp.get_state()))
    first = []
    for uk in u[30:]:
        first.append((comp.output(float(uk)), comp.x_model, comp.F_h))
        comp.step(float(uk), 1e-3)
    other = DahlCompensator(hysteresis_law=law, **params)
    other.set_state(saved)
    second = []
    for uk in u[30:]:
        second.append((other.output(float(uk)), other.x_model, other.F_h))
        other.step(float(uk), 1e-3)
    assert first == second


def test_fmu_bouc_wen_is_its_core_and_rolls_back(fmu_instance):
    rng = np.random.default_rng(13)
    u = rng.uniform(0, 100, 40)
    params = dict(BW, bw_alpha=0.4, bw_gamma=0.0)
    inst = fmu_instance("HysteresisCompensator", "comp", hysteresis_law=2, **params)
    state = inst.get_state()
    got = _run(inst, u, 1e-3)
    core = DahlCompensator(hysteresis_law=2, **params)
    want = []
    for uk in u:
        want.append((core.output(float(uk)), core.x_model, core.F_h))
        core.step(float(uk), 1e-3)
    assert got == want
    inst.set_state(inst.deserialize_state(inst.serialize_state(state)))
    assert _run(inst, u, 1e-3) == got


@pytest.mark.parametrize("name,value", [("hysteresis_law", 5), ("bw_gamma", -0.5)],
                         ids=["law=5", "gamma<-beta"])
def test_fmu_bad_law_parameter_names_instance_variable_value(fmu_package, name, value):
    inst = fmu_package("HysteresisCompensator").instantiate("comp_law")
    try:
        with pytest.raises(FMUError) as info:
            inst.initialize(parameters={name: value})
    finally:
        inst.close()
    text = str(info.value)
    assert "comp_law" in text and f"'{name}'" in text and repr(value) in text


# -------------------------------------------------------------------------- u_c within u_min, u_max
def test_clipped_bouc_wen_output_keeps_its_h_on_the_voltage_applied():
    """Limited to 0-100 V, u_c never leaves the range, and the model's h is the Bouc-Wen law
    integrated independently (solve_ivp in the voltage domain) along the clipped u_c: where
    u_c is inside the range the force still cancels (T u_c - K h = T u)."""
    h = 1e-2
    t = np.arange(400) * h
    u = 50.0 - 49.0 * np.cos(2 * np.pi * t)  # 1-99 V: the inverse asks for more at the ends
    comp = DahlCompensator(hysteresis_law=2, u_min=0.0, u_max=100.0, **BW)
    free = DahlCompensator(hysteresis_law=2, **BW)
    hb, u_prev, at_lo, at_hi = 0.0, 0.0, 0, 0
    for uk in u:
        uc, uc_free = comp.output(uk), free.output(uk)
        assert 0.0 <= uc <= 100.0
        at_lo += uc_free < 0.0 and uc == 0.0
        at_hi += uc_free > 100.0 and uc == 100.0
        comp.step(uk, h)
        free.step(uk, h)
        hb = _bouc_wen_h(hb, u_prev, uc)
        u_prev = uc
        assert comp.F_h == pytest.approx(K * hb, abs=1e-9 * T * 100)
        if 0.0 < uc < 100.0:
            assert T * uc - K * hb == pytest.approx(T * uk, abs=1e-8 * T * 100)
    assert at_lo > 5 and at_hi > 5  # the limit was reached, at both ends


@pytest.mark.parametrize("law", [0, 1])
def test_clipped_dahl_output_is_the_free_output_clipped(law):
    """The Dahl models' state follows the linear model's path, which u_c does not change: a
    limited compensator's u_c is the unlimited one's clipped, sample by sample."""
    params = LITERAL if law == 0 else dict(REAL)
    params = {k: v for k, v in params.items() if k != "hysteresis_law"}
    lim = DahlCompensator(hysteresis_law=law, u_min=0.0, u_max=100.0, **params)
    free = DahlCompensator(hysteresis_law=law, **params)
    u = 50.0 - 50.0 * np.cos(2 * np.pi * np.arange(300) * 1e-2)
    seen = []
    for uk in u:
        a, b = lim.output(uk), free.output(uk)
        assert a == min(max(b, 0.0), 100.0)
        seen.append(b)
        lim.step(uk, 1e-2)
        free.step(uk, 1e-2)
    assert min(seen) < 0.0 or max(seen) > 100.0  # the free output left the range


@pytest.mark.parametrize("kwargs,name", [({"u_min": 10.0, "u_max": 5.0}, "u_min"),
                                         ({"u_max": math.nan}, "u_max"),
                                         ({"u_min": math.inf}, "u_min")])
def test_bad_limits_are_rejected_by_name(kwargs, name):
    with pytest.raises(ValueError, match=rf"'{name}'"):
        DahlCompensator(**kwargs)


def test_fmu_limits_u_c_and_names_a_bad_range(fmu_package, fmu_instance):
    names = {v.name: v for v in fmu_package("HysteresisCompensator").model_description
             .modelVariables}
    assert names["u_min"].unit == "V" and names["u_max"].unit == "V"
    assert float(names["u_min"].start) <= -1e30 and float(names["u_max"].start) >= 1e30
    params = {k: v for k, v in REAL.items()}
    inst = fmu_instance("HysteresisCompensator", "comp_lim", u_min=0.0, u_max=100.0, **params)
    core = DahlCompensator(u_min=0.0, u_max=100.0, **params)
    u = 50.0 - 50.0 * np.cos(2 * np.pi * np.arange(200) * 1e-2)
    got = [row[0] for row in _run(inst, u, 1e-2)]
    want = []
    for uk in u:
        want.append(core.output(float(uk)))
        core.step(float(uk), 1e-2)
    assert got == want and min(got) >= 0.0 and max(got) <= 100.0
    bad = fmu_package("HysteresisCompensator").instantiate("comp_range")
    try:
        with pytest.raises(FMUError) as info:
            bad.initialize(parameters={"u_min": 10.0, "u_max": 5.0})
    finally:
        bad.close()
    text = str(info.value)
    assert "comp_range" in text and "'u_min'" in text and "10.0" in text


# ------------------------------------------------------------------ long steps, in time
IDENTIFIED = {k: v for k, v in load("bouc_wen_identified").items() if k != "hysteresis_law"}


def _time_domain(law, p, inputs, rates, h):
    """F_h at each communication point and the number of velocity reversals strictly inside
    the steps, by solve_ivp of the linear model (eq. 31) and the Dahl law in time:
    law 0 p1' = p2 x', p2' = -a2 p1 x' - a1 p2 |x'| + u_p x' (F = b1 p1 + b0 p2 sgn x'),
    law 1 p1' = p2 |x'|, p2' = (-a2 p1 - a1 p2) |x'| + u_p x' (F = b1 p1 + b0 p2)."""
    M_, D_, K_, T_ = p["M"], p["D"], p["K"], p["T"]
    a1, a2, b1, b0, up = p["a1"], p["a2"], p["b1"], p["b0"], p["u_p"]

    def rhs(t, y, u, r):
        x, v, p1, p2 = y
        a = (T_ * (u + r * t) - D_ * v - K_ * x) / M_
        if law == 1:
            return [v, a, p2 * abs(v), (-a2 * p1 - a1 * p2) * abs(v) + up * v]
        return [v, a, p2 * v, -a2 * p1 * v - a1 * p2 * abs(v) + up * v]

    y = np.zeros(4)
    sc = abs(T_) * 100.0 / K_
    atol = [sc * 1e-13, sc * 1e-13 * math.sqrt(K_ / M_), sc * sc * 1e-13, sc * 1e-13]
    forces, reversals, s = [], 0, 0.0
    for u, r in zip(inputs, rates):
        sol = solve_ivp(rhs, (0.0, h), y, method="DOP853", rtol=1e-11, atol=atol,
                        args=(float(u), float(r)), max_step=h / 400)
        assert sol.success
        v = sol.y[1]
        reversals += int(np.sum(v[1:-1] * v[2:] < 0.0))
        moving = np.flatnonzero(np.diff(sol.y[0]))
        if moving.size:
            s = 1.0 if sol.y[0][moving[-1] + 1] > sol.y[0][moving[-1]] else -1.0
        y = sol.y[:, -1]
        forces.append(b1 * y[2] + b0 * y[3] * (1.0 if law == 1 else s))
    return np.array(forces), reversals


@pytest.mark.parametrize("h", [0.05, 0.02], ids=["50ms", "20ms"])
@pytest.mark.parametrize("law,params", [(1, IDENTIFIED), (0, REAL)], ids=["steady", "literal"])
def test_long_steps_follow_the_time_domain_law(law, params, h):
    """The compensation scenario's steps (50 ms, the PID's 20 ms: 40 to 80 sub-steps of the
    model's path) under ramps whose rates miss the next value, as an extrapolating coupling's
    do, so that the model reverses inside steps: F_h_model at each communication point is
    the time-domain law integrated independently (solve_ivp)."""
    n = int(round(3.0 / h))
    t = np.arange(n) * h
    u = 50.0 - 42.0 * np.cos(2 * np.pi * 0.5 * t)
    rates = np.append(np.diff(u), 0.0) / h * (1.0 + 0.5 * np.sin(7.0 * np.arange(n)))
    p = {k: params[k] for k in ("M", "D", "K", "T", "a1", "a2", "b1", "b0", "u_p")}
    comp = DahlCompensator(hysteresis_law=law, **p)
    got = []
    for uk, rk in zip(u, rates):
        comp.step(float(uk), h, float(rk))
        got.append(comp.F_h)
    ref, reversals = _time_domain(law, p, u, rates, h)
    assert reversals >= 10  # the path reverses inside steps, not only at the drive's turns
    # measured 1.8e-8 (steady, 50 ms); the reversals placed on the coarse samples alone were
    # 7e-6 off (compensator._reversals)
    assert np.max(np.abs(np.array(got) - ref)) <= 1e-7 * np.ptp(ref)


@pytest.mark.parametrize("law", [0, 1])
def test_at_rest_nothing_moves_bit_for_bit(law):
    """Held at 30 V until the model's motion has underflowed: further 50 ms steps leave x_model
    and F_h_model exactly as they were (no Dahl step on a zero path)."""
    p = {k: IDENTIFIED[k] for k in ("M", "D", "K", "T", "a1", "a2", "b1", "b0", "u_p")}
    comp = DahlCompensator(hysteresis_law=law, **p)
    for _ in range(200):
        comp.step(30.0, 0.05)
    x, F = comp.x_model, comp.F_h
    assert x == pytest.approx(p["T"] * 30.0 / p["K"], rel=1e-12) and F != 0.0
    for _ in range(20):
        comp.step(30.0, 0.05)
    assert (comp.x_model, comp.F_h) == (x, F)
