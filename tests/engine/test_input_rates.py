"""The rate inputs ``X_rate`` (first-order hold, standing in for fmi2SetRealInputDerivatives).

References are independent of the code under test:

* the controllers: ``scipy.signal.lsim``, whose default interpolation between samples is the
  first-order hold, on transfer functions written here from the paper's formulas, with
  piecewise-linear inputs whose breakpoints are the communication points (so the reference is
  exact); the Smith predictor with a model delay by the method of steps on a fine grid;
* the plant: ``scipy.integrate.solve_ivp`` (DOP853) on eq. 22-25 written out here, with the
  piecewise-linear voltage.
"""
from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.signal
from scipy.integrate import solve_ivp

from orchestration.engine.fmu import FMUError
from orchestration.engine.system import Component, Connection, System
from pza_fmu_src.core.controllers import SmithPredictorCore

K, TP, TS, ALPHA = 2.8186e-7, 1.5334e-6, 1.5951e-3, 2.0
S = control.tf("s")


def pid_tf(Kp, Ki, Kd, Tf, Kdd=0.0):
    return Kp + Ki / S + Kd * S / (Tf * S + 1) + Kdd * S ** 2 / (Tf * S + 1) ** 2


def mimc_tf(dT, Tf):
    kk = K * (ALPHA + 0.5 * dT)  # eq. 19 (eq. 8 for dT = 0)
    return pid_tf((TS + 0.5 * dT) / kk, 1 / kk, (TP + 0.5 * dT * TS) / kk, Tf,
                  0.5 * dT * TP / kk)


def imc_tfs(n, alpha):
    filt = (alpha * S + 1) ** n  # Fig. 1 reduced: u/e = G_INV/(1 - G_f), y_model/e = G_f/(1-G_f)
    return (control.minreal((TP * S ** 2 + TS * S + 1) / (K * (filt - 1)), verbose=False),
            control.minreal(1 / (filt - 1), verbose=False))


# model, parameters, {output: transfer function from e = r - y}
CONTROLLERS = {
    "PIDController": (dict(Kp=2.0e5, Ki=3.0e6, Kd=40.0, Tf=2e-3),
                      {"u": pid_tf(2.0e5, 3.0e6, 40.0, 2e-3)}),
    "MIMCController-eq8": (dict(), {"u": mimc_tf(0.0, 1e-4)}),
    "MIMCController-eq19": (dict(design_delay=2.0, Tf=1e-3), {"u": mimc_tf(2.0, 1e-3)}),
    "IMCController": (dict(filter_order=3, alpha=1.5),
                      dict(zip(("u", "y_model"), imc_tfs(3, 1.5)))),
    "SmithPredictorMIMC": (dict(model_delay=0.0), {"u": mimc_tf(0.0, 1e-4)}),
}


def lsim(sys, t, e):
    num, den = control.tfdata(control.tf(sys))
    _, y, _ = scipy.signal.lsim((num[0][0], den[0][0]), e, t)  # linear between samples
    return y


def walk(n, seed, scale=1e-6):
    return np.cumsum(np.random.default_rng(seed).normal(size=n)) * scale


def run_with_rates(inst, r, y, h, outputs, rates=True):
    """Outputs at each point t_k; over [t_k, t_k+1] the inputs ramp to their next samples.
    The last row is read after the last step without setting the inputs again."""
    out = []
    for k in range(len(r) - 1):
        values = dict(r=r[k], y=y[k])
        if rates:
            values.update(r_rate=(r[k + 1] - r[k]) / h, y_rate=(y[k + 1] - y[k]) / h)
        inst.set(**values)
        out.append(inst.get(*outputs))
        assert inst.do_step(k * h, h) == 0
    out.append(inst.get(*outputs))
    return np.array(out)


def rel_err(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


@pytest.mark.parametrize("h", [1e-3, 0.05], ids=lambda h: f"h={h:g}")
@pytest.mark.parametrize("case", list(CONTROLLERS))
def test_controller_fmu_with_rates_is_exact_for_piecewise_linear_inputs(fmu_instance, case, h):
    model = case.split("-")[0]
    params, tfs = CONTROLLERS[case]
    inst = fmu_instance(model, "controller", **params)
    n = 120
    r, y = walk(n, 1), walk(n, 2)
    got = run_with_rates(inst, r, y, h, list(tfs))
    t = h * np.arange(n)
    for col, (name, sys) in enumerate(tfs.items()):
        ref = lsim(sys, t, r - y)
        assert rel_err(got[:, col], ref) <= 1e-6, name
        # the rates are used: the zero-order hold is far off this reference
        held = fmu_instance(model, "held", **params)
        zoh = run_with_rates(held, r, y, h, [name], rates=False)
        assert rel_err(zoh[:, 0], ref) > 1e-3


def smith_reference(r, y, h, delay, sub=20):
    """Fig. 6c with model delay by the method of steps: on a grid of h/sub, lsim (linear
    between samples) of the delay-free loop u = C (s - G u), s = r - y + yhat(t - delay),
    one delay interval at a time, the delayed model output taken from the previous one."""
    dt = h / sub
    n = (len(r) - 1) * sub + 1
    t = dt * np.arange(n)
    th = h * np.arange(len(r))
    rr, yy = np.interp(t, th, r), np.interp(t, th, y)
    C = control.ss(mimc_tf(0.0, 1e-4), inputs="e", outputs="u")
    G = control.ss(control.tf([K], [TP, TS, 1.0]), inputs="u", outputs="yh")
    junction = control.summing_junction(inputs=["s", "-yh"], output="e")
    loop = control.interconnect([C, G, junction], inplist=["s"], outlist=["u", "yh"])
    ss = (loop.A, loop.B, loop.C, loop.D)
    m = int(round(delay / dt))
    yh = np.zeros(n)
    u = np.zeros(n)
    x = np.zeros(loop.A.shape[0])
    start = 0
    while start < n - 1:
        stop = min(start + m, n - 1)
        idx = np.arange(start, stop + 1)
        yd = np.where(idx - m >= 0, yh[np.maximum(idx - m, 0)], 0.0)
        _, out, xs = scipy.signal.lsim(ss, rr[idx] - yy[idx] + yd, t[idx] - t[start], X0=x)
        u[idx], yh[idx] = out[:, 0], out[:, 1]
        x = xs[-1]
        start = stop
    return u[::sub]


def test_smith_predictor_with_model_delay_is_second_order_with_rates():
    delay, stop = 0.3, 3.0
    errors, held = [], []
    for h in (0.04, 0.02):
        n = int(round(stop / h)) + 1
        t = h * np.arange(n)
        tc = 0.04 * np.arange(int(round(stop / 0.04)) + 1)  # the same piecewise-linear inputs
        r = np.interp(t, tc, walk(len(tc), 3))
        y = np.interp(t, tc, walk(len(tc), 4))
        ref = smith_reference(r, y, h, delay)
        for rates, out in ((True, errors), (False, held)):
            core = SmithPredictorCore(K, TP, TS, ALPHA, delay, 1e-4)
            u = []
            for k in range(n - 1):
                u.append(core.output(r[k], y[k])[0])
                if rates:
                    core.step(r[k], y[k], h, k * h, (r[k + 1] - r[k]) / h,
                              (y[k + 1] - y[k]) / h)
                else:
                    core.step(r[k], y[k], h, k * h)
            out.append(rel_err(u, ref[:-1]))
    order = math.log2(errors[0] / errors[1])
    assert order >= 1.8, errors
    assert errors[1] < 0.01 * held[1], (errors, held)


# ------------------------------------------------------------------------------- the plant
M, D, KS, T = 0.1828, 190.154, 119206.85, 0.0336
A1, A2 = 115.732, 1098859.58
B1 = 0.281 * A2
UP = 30.0
ATOL = [1e-18, 1e-15, 1e-23, 1e-18]


def plant_rhs(t, X, u0, du, hysteresis):
    x, v, p1, p2 = X
    u = u0 + du * t
    F_h = B1 * p1 if hysteresis else 0.0
    acc = (T * u - F_h - D * v - KS * x) / M
    if not hysteresis:
        return [v, acc, 0.0, 0.0]
    return [v, acc, p2 * v, -A2 * p1 * v - A1 * p2 * abs(v) + UP * v]


def plant_reference(u, h, hysteresis):
    X = np.zeros(4)
    out = [X[0]]
    for k in range(len(u) - 1):
        sol = solve_ivp(plant_rhs, (0.0, h), X, method="DOP853", rtol=1e-10, atol=ATOL,
                        args=(u[k], (u[k + 1] - u[k]) / h, hysteresis))
        X = sol.y[:, -1]
        out.append(X[0])
    return np.array(out)


def run_plant(inst, u, h, rates=True):
    out = [inst.get("x")[0]]
    for k in range(len(u) - 1):
        values = dict(u=u[k])
        if rates:
            values["u_rate"] = (u[k + 1] - u[k]) / h
        inst.set(**values)
        assert inst.do_step(k * h, h) == 0
        out.append(inst.get("x")[0])
    return np.array(out)


@pytest.mark.parametrize("hysteresis", [False, True], ids=["linear", "hysteresis"])
@pytest.mark.parametrize("h,n", [(1e-4, 200), (1e-3, 60), (1e-2, 20)],
                         ids=lambda v: f"{v:g}")
def test_plant_fmu_with_rate_matches_solve_ivp(fmu_instance, h, n, hysteresis):
    u = np.random.default_rng(5).uniform(-100.0, 100.0, n + 1)
    ref = plant_reference(u, h, hysteresis)
    inst = fmu_instance("PiezoActuator", "plant", hysteresis=hysteresis)
    got = run_plant(inst, u, h)
    tol = 1e-8 if not hysteresis else 1e-5
    assert rel_err(got, ref) <= tol
    held = fmu_instance("PiezoActuator", "held", hysteresis=hysteresis)
    assert rel_err(run_plant(held, u, h, rates=False), ref) > 1e-3


def test_plant_with_hysteresis_converges_with_rates_on_a_smooth_input(fmu_instance):
    """u = 60 sin(2 pi 20 t), its samples joined by lines: second order in h."""
    w = 2 * np.pi * 20

    def rhs(t, X):
        return plant_rhs(0.0, X, 60.0 * math.sin(w * t), 0.0, True)

    t_common = 2e-3 * np.arange(51)
    sol = solve_ivp(rhs, (0.0, 0.1), np.zeros(4), method="DOP853", rtol=1e-10, atol=ATOL,
                    t_eval=t_common)
    errors = []
    for h in (2e-3, 1e-3):
        t = h * np.arange(int(round(0.1 / h)) + 1)
        inst = fmu_instance("PiezoActuator", f"plant{h:g}")
        got = run_plant(inst, 60.0 * np.sin(w * t), h)
        errors.append(rel_err(got[::int(round(2e-3 / h))], sol.y[0]))
    assert math.log2(errors[0] / errors[1]) >= 1.8, errors


# ------------------------------------------------------------------------------- FMI details
def test_every_rate_at_zero_is_bit_identical_to_not_touching_them(fmu_instance):
    for model, params in (("PiezoActuator", {}), ("SmithPredictorMIMC", {"model_delay": 0.05}),
                          ("IMCController", {})):
        a = fmu_instance(model, "a", **params)
        b = fmu_instance(model, "b", **params)
        rates = [n for n in ("u_rate", "r_rate", "y_rate") if n in
                 {v.name for v in a.package.model_description.modelVariables}]
        outs = [o.variable.name for o in a.package.model_description.outputs]
        for k, value in enumerate(walk(50, 9, 1.0)):
            inputs = {"u": value} if model == "PiezoActuator" else {"r": value * 1e-6,
                                                                     "y": 0.5e-6 * k}
            a.set(**inputs)
            b.set(**inputs, **{n: 0.0 for n in rates})
            assert a.do_step(k * 1e-3, 1e-3) == 0 and b.do_step(k * 1e-3, 1e-3) == 0
            assert a.get(*outs) == b.get(*outs)


def test_ramp_continues_until_the_input_is_set_and_survives_a_state_roll_back(fmu_instance):
    inst = fmu_instance("MIMCController", "controller")
    ref = fmu_instance("MIMCController", "reference")
    inst.set(r=1e-6, r_rate=2e-6)
    ref.set(r=1e-6, r_rate=2e-6)
    inst.do_step(0.0, 0.1)
    ref.do_step(0.0, 0.1)
    state = inst.get_state()
    inst.do_step(0.1, 0.1)   # continues the ramp: r = 1.4e-6 at t = 0.2 s
    first = inst.get("u")
    ref.set(r=1.2e-6)        # the same signal, set explicitly
    ref.do_step(0.1, 0.1)
    assert first == pytest.approx(ref.get("u"), rel=1e-12)
    inst.set_state(state)
    inst.do_step(0.1, 0.1)
    assert inst.get("u") == first
    inst.free_state(state)


@pytest.mark.parametrize("model,port", [("PiezoActuator", "u_rate"),
                                        ("MIMCController", "y_rate"),
                                        ("SmithPredictorMIMC", "r_rate")])
def test_non_finite_rate_is_rejected_by_name(fmu_instance, model, port):
    inst = fmu_instance(model, "blk")
    with pytest.raises(FMUError) as info:
        inst.set(**{port: math.nan})
    assert f"blk: input '{port}' = nan" in str(info.value)


def test_rate_inputs_are_declared_with_units_and_no_warning_when_unconnected(fmu_package):
    units = {}
    for model, ports in (("PiezoActuator", ("u",)), ("PIDController", ("r", "y")),
                         ("IMCController", ("r", "y")), ("MIMCController", ("r", "y")),
                         ("SmithPredictorMIMC", ("r", "y"))):
        md = fmu_package(model).model_description
        var = {v.name: v for v in md.modelVariables}
        for p in ports:
            rate = var[f"{p}_rate"]
            assert rate.causality == "input" and float(rate.start) == 0.0
            assert "fmi2SetRealInputDerivatives" in rate.description
            units[(model, p)] = (var[p].unit, rate.unit)
        deps = {o.variable.name: {d.name for d in o.dependencies} for o in md.outputs}
        assert not any(n.endswith("_rate") for d in deps.values() for n in d)
    assert units[("PiezoActuator", "u")] == ("V", "V/s")
    assert units[("MIMCController", "y")] == ("m", "m/s")
    system = System("lonely", [Component("plant", "PiezoActuator")], [], record=["plant.x"])
    warnings = system.check({"plant": fmu_package("PiezoActuator").model_description})
    assert len(warnings) == 1 and "plant.u " in warnings[0]
