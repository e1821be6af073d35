"""Model delays of the Smith predictor and the IMC: exact or Pade (eq. 12), against python-control.

References never come from the code under test: the Pade polynomials are python-control's
``control.pade``; the controllers' transfer functions are assembled here with ``control.tf``,
``control.feedback`` from eq. 1, 12 and 20-21; zero-order-hold responses are exact step-response
superpositions (``control.forced_response`` with a constant input is exact) or discrete loops
closed with ``control.feedback`` after ``control.c2d(..., "zoh")``.
"""
from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from pza_fmu_src.core.controllers import (MAX_PADE_ORDER, IMCCore, MIMCCore, SmithPredictorCore,
                                          mimc_gains, pade_coefficients)

K, TP, TS, ALPHA = 2.8186e-7, 1.5334e-6, 1.5951e-3, 2.0
S = control.tf("s")


def plant_tf(k=K, tp=TP, ts=TS):
    return control.tf([k], [tp, ts, 1.0])


def pade_tf(theta, order):
    return control.tf(*control.pade(theta, order))


def mimc_tf(Tf=1e-4):
    """eq. 8 gains in the filtered PID form of the FMU, written from the paper's formulas."""
    kp, ki, kd = TS / (K * ALPHA), 1.0 / (K * ALPHA), TP / (K * ALPHA)
    return kp + ki / S + kd * S / (Tf * S + 1)


def q_tf(n=2):
    """G_INV = model^-1 / (alpha s + 1)^n (eq. 1)."""
    return control.tf([TP / K, TS / K, 1.0 / K], [1.0]) / (ALPHA * S + 1) ** n


def zoh_superposition(sys, h, u):
    """Exact response at t_k = k h of SISO ``sys`` to ``u_k`` held over [t_k, t_k+1)."""
    n = len(u)
    t = h * np.arange(n)
    s = control.forced_response(sys, T=t, U=np.ones(n)).outputs
    du = np.diff(np.concatenate([[0.0], u]))
    return np.convolve(du, s)[:n]


def rel_err(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def error_signal(n, seed):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(size=n)) * 1e-7, np.cumsum(rng.normal(size=n)) * 1e-7


# ------------------------------------------------------------------------------ coefficients
@pytest.mark.parametrize("order", range(1, MAX_PADE_ORDER + 1))
@pytest.mark.parametrize("theta", [0.01, 1.5, 5.0])
def test_pade_coefficients_are_control_pade(theta, order):
    num, den = pade_coefficients(theta, order)
    rnum, rden = control.pade(theta, order)
    assert np.allclose(num, rnum, rtol=1e-12, atol=0)
    assert np.allclose(den, rden, rtol=1e-12, atol=0)


def test_first_order_pade_is_eq12():
    # eq. 12: (1 - 0.5 dT s)/(1 + 0.5 dT s), scaled to a monic denominator
    num, den = pade_coefficients(2.0, 1)
    assert num == pytest.approx([-1.0, 1.0]) and den == pytest.approx([1.0, 1.0])


@pytest.mark.parametrize("order", [0, 11, 1.5, -1])
def test_pade_order_out_of_range_is_named(order):
    with pytest.raises(ValueError, match="'delay_model'"):
        pade_coefficients(1.0, order)


# ------------------------------------------------------------------------------ Smith predictor
def smith_pade_tf(theta, order, Tf=1e-4):
    """u/(r - y) of Fig. 6c with the delayed model G P_N: u = C (e - G u + G P u)."""
    C = mimc_tf(Tf)
    G = plant_tf()
    return control.feedback(C, G * (1 - pade_tf(theta, order)))


def smith_pade_discrete(theta, order, h, Tf=1e-4):
    """u/(r - y) of Fig. 6c with held signals: e = r - y_pred held over each step (the M-IMC
    discretized by c2d zoh), the model and its Pade-delayed copy driven by the held u."""
    Cd = control.c2d(control.ss(mimc_tf(Tf)), h, "zoh")
    Md = control.c2d(control.ss(plant_tf() * (1 - pade_tf(theta, order))), h, "zoh")
    return Cd, Md, control.feedback(Cd, Md)


@pytest.mark.parametrize("theta,order,h", [(2.0, 1, 0.01), (5.0, 1, 0.05), (1.5, 3, 0.01),
                                           (0.37, 2, 0.1)])
def test_smith_pade_controller_is_its_sampled_transfer_function(theta, order, h):
    r, y = error_signal(300, seed=4)
    core = SmithPredictorCore(K, TP, TS, ALPHA, theta, 1e-4, delay_model=order)
    u, yp = [], []
    for k, (rk, yk) in enumerate(zip(r, y)):
        a, b = core.output(rk, yk)
        u.append(a)
        yp.append(b)
        core.step(rk, yk, h, k * h)
    _, Md, ctrl = smith_pade_discrete(theta, order, h)
    t = h * np.arange(len(r))
    assert rel_err(u, control.forced_response(ctrl, T=t, U=r - y).outputs) <= 1e-6
    # y_pred - y = G (1 - P) u: the predictor's correction, driven by the held u
    corr = control.forced_response(Md, T=t, U=np.array(u)).outputs
    assert rel_err(np.array(yp) - y, corr) <= 1e-6


@pytest.mark.parametrize("theta,order", [(2.0, 1), (1.5, 3)])
def test_smith_pade_with_rates_is_the_continuous_controller(theta, order):
    """With input rates (first-order hold) the controller is the continuous one, u =
    C/(1 + C G (1 - P)) (r - y), for inputs linear between the communication points."""
    h = 0.01
    n = 400
    t = h * np.arange(n + 1)
    e = 1e-6 * np.sin(0.9 * t) + 3e-7 * t
    core = SmithPredictorCore(K, TP, TS, ALPHA, theta, 1e-4, delay_model=order)
    u = []
    for k in range(n + 1):
        u.append(core.output(e[k], 0.0)[0])
        core.step(e[k], 0.0, h, k * h, (e[min(k + 1, n)] - e[k]) / h, 0.0)
    ref = control.forced_response(control.feedback(mimc_tf(), plant_tf() * (1 - pade_tf(
        theta, order))), T=t, U=e).outputs  # linear interpolation between the samples: exact
    assert rel_err(u, ref) <= 1e-6


def test_smith_pade_order_changes_the_controller_and_delay_model_0_is_exact():
    r, y = error_signal(200, seed=1)
    outs = {}
    for order in (0, 1, 4):
        core = SmithPredictorCore(model_delay=2.0, delay_model=order)
        outs[order] = []
        for k, (rk, yk) in enumerate(zip(r, y)):
            outs[order].append(core.output(rk, yk)[0])
            core.step(rk, yk, 0.05, 0.05 * k)
    exact, p1, p4 = (np.array(outs[o]) for o in (0, 1, 4))
    # a higher order is closer to the exact delay than the first order
    assert rel_err(p4, exact) < rel_err(p1, exact)
    assert rel_err(p1, exact) > 1e-3


@pytest.mark.parametrize("h", [0.01, 0.1])
def test_smith_pade_in_a_delayed_loop_is_the_discrete_python_control_loop(h):
    """fig14's loop: plant G with an exact 5 s measurement delay (a multiple of h: z^-m in
    discrete time), SP-M-IMC with a first-order Pade model, unit step of r.  The discrete loop
    is closed with control.feedback after c2d(zoh); the core in a held-input loop must give the
    same samples."""
    theta = 5.0
    m = int(round(theta / h))
    n = int(round(60.0 / h))
    _, _, Cd = smith_pade_discrete(theta, 1, h)
    Pd = control.c2d(control.ss(plant_tf()), h, "zoh")
    zm = control.tf([1.0], [1.0] + [0.0] * m, dt=h)           # z^-m
    loop = control.feedback(Cd * Pd * zm, 1)                    # y/r, y the delayed output
    t = h * np.arange(n)
    ref = control.forced_response(loop, T=t, U=np.full(n, 1e-6)).outputs

    core = SmithPredictorCore(K, TP, TS, ALPHA, theta, 1e-4, delay_model=1)
    xs = []  # the plant's ZOH state by exact discretization, independent of the core
    A, B, Cm = Pd.A, Pd.B, Pd.C
    x = np.zeros(A.shape[0])
    ys_plant = []
    out = []
    for k in range(n):
        ys_plant.append(float((Cm @ x)[0]))
        yk = ys_plant[k - m] if k >= m else 0.0
        out.append(yk)
        u, _ = core.output(1e-6, yk)
        core.step(1e-6, yk, h, k * h)
        x = A @ x + B[:, 0] * u
    assert rel_err(out, ref) <= 1e-6


def test_smith_pade_state_round_trip_and_wrong_state():
    core = SmithPredictorCore(model_delay=1.5, delay_model=2)
    r, y = error_signal(100, seed=3)
    for k in range(50):
        core.step(r[k], y[k], 0.01, 0.01 * k, 1e-6, -2e-6)
    saved = json.dumps(core.get_state())
    first = []
    for k in range(50, 100):
        first.append(core.output(r[k], y[k]))
        core.step(r[k], y[k], 0.01, 0.01 * k)
    core.set_state(json.loads(saved))
    again = []
    for k in range(50, 100):
        again.append(core.output(r[k], y[k]))
        core.step(r[k], y[k], 0.01, 0.01 * k)
    assert first == again
    with pytest.raises(ValueError, match="another delay model"):
        SmithPredictorCore(model_delay=1.5).set_state(json.loads(saved))


# ------------------------------------------------------------------------------ IMC
def imc_tf(model, n=2):
    """u/(r - y) of Fig. 1: u = Q (e + G_m u)."""
    return control.feedback(q_tf(n), model, sign=1)


@pytest.mark.parametrize("theta,order,h", [(2.0, 1, 0.01), (1.5, 2, 0.05)])
def test_imc_with_pade_model_delay_is_its_transfer_function(theta, order, h):
    r, y = error_signal(300, seed=6)
    core = IMCCore(model_delay=theta, delay_model=order)
    u = []
    for rk, yk in zip(r, y):
        u.append(core.output(rk, yk)[0])
        core.step(rk, yk, h)
    ref = zoh_superposition(imc_tf(plant_tf() * pade_tf(theta, order)), h, r - y)
    assert rel_err(u, ref) <= 1e-6


def test_imc_with_its_own_model_is_its_transfer_function():
    km, tpm, tsm = K * 1.1 / 0.9, TP * 1.1 / 0.9, TS
    r, y = error_signal(300, seed=7)
    core = IMCCore(model=(km, tpm, tsm))
    u = []
    for rk, yk in zip(r, y):
        u.append(core.output(rk, yk)[0])
        core.step(rk, yk, 0.01)
    assert rel_err(u, zoh_superposition(imc_tf(plant_tf(km, tpm, tsm)), 0.01, r - y)) <= 1e-6


def imc_exact_reference(theta, h, r, y):
    """u_k of Fig. 1 with the exact model delay, built with python-control: G_INV (input
    r - y_k + y_model(t)) and the model (input w(t) = u(t - theta), u held over each step)
    interconnected by control.interconnect, each piece between the breakpoints of w integrated
    by control.c2d(zoh) of that piece's length."""
    Q = control.ss(q_tf(), inputs="eq", outputs="u", name="Q")
    G = control.ss(plant_tf(), inputs="w", outputs="ym", name="G")
    junction = control.summing_junction(inputs=["e", "ym"], output="eq")
    J = control.interconnect([Q, G, junction], inputs=["e", "w"], outputs=["u", "ym"])
    cache = {}

    def advance(x, e, w, dt):
        key = round(dt, 12)
        if key not in cache:
            cache[key] = control.c2d(J, key, "zoh")
        d = cache[key]
        return d.A @ x + d.B @ np.array([e, w])

    x = np.zeros(J.nstates)
    us = []
    for k in range(len(r)):
        e = r[k] - y[k]
        u = float((J.C[0] @ x) + J.D[0, 0] * e)
        us.append(u)
        t0, t1 = k * h, (k + 1) * h
        # breakpoints of w = u(t - theta) inside [t0, t1]: j h + theta
        cuts = sorted({t0, t1} | {j * h + theta for j in range(k + 2)
                                  if t0 < j * h + theta < t1 - 1e-12})
        for a_, b_ in zip(cuts, cuts[1:]):
            j = int(math.floor((a_ - theta) / h + 1e-9))
            w = us[j] if a_ - theta >= -1e-12 and j >= 0 else 0.0
            x = advance(x, e, w, b_ - a_)
    return np.array(us)


@pytest.mark.parametrize("theta,h", [(2.0, 0.01), (0.537, 0.01), (0.004, 0.01), (1.0, 0.05)],
                         ids=["multiple", "not-multiple", "shorter-than-h", "coarse"])
def test_imc_exact_model_delay_in_a_matched_delayed_loop(theta, h):
    """Fig. 1 with a delayed plant equal to the delayed model: the core against the
    python-control construction above, both fed the same measured y (the plant's exact
    held-input response, read theta late)."""
    n = int(round(12.0 / h))
    t = h * np.arange(n)
    r = np.where(t >= 0.1, 1e-6, 0.0)
    core = IMCCore(model_delay=theta, delay_model=0)
    G = control.ss(plant_tf())
    Pd = control.c2d(G, h, "zoh")
    states, inputs_, u_out, ys = [np.zeros(G.nstates)], [], [], []

    def delayed_output(tk):
        tau = tk - theta
        if tau <= 1e-12:
            return 0.0
        j = int(math.floor(tau / h + 1e-9))
        dt = tau - j * h
        x = states[j]
        if dt > 1e-12:
            part = control.c2d(G, dt, "zoh")
            x = part.A @ x + part.B[:, 0] * inputs_[j]
        return float((G.C @ x)[0])

    for k in range(n):
        yk = delayed_output(t[k])
        ys.append(yk)
        u, _ = core.output(r[k], yk)
        core.step(r[k], yk, h, t=t[k])
        u_out.append(u)
        inputs_.append(u)
        states.append(Pd.A @ states[-1] + Pd.B[:, 0] * u)
    ref = imc_exact_reference(theta, h, r, np.array(ys))
    assert rel_err(u_out, ref) <= 1e-6
    # and the loop does what Fig. 1 promises with a matched model: y = G_f r, delayed
    x = (t[-1] - 0.1 - theta) / ALPHA
    assert ys[-1] == pytest.approx(1e-6 * (1 - (1 + x) * math.exp(-x)), rel=0.2 * h)  # O(h)
    assert len(core.buffer) <= theta / h + 3


def test_imc_exact_delay_state_round_trip():
    core = IMCCore(model_delay=0.537, delay_model=0)
    r, y = error_signal(120, seed=8)
    for k in range(60):
        core.step(r[k], y[k], 0.01, 1e-6, 0.0, t=0.01 * k)
    saved = json.dumps(core.get_state())

    def rest():
        out = []
        for k in range(60, 120):
            out.append(core.output(r[k], y[k]))
            core.step(r[k], y[k], 0.01, t=0.01 * k)
        return out

    first = rest()
    core.set_state(json.loads(saved))
    assert rest() == first
    with pytest.raises(ValueError, match="another delay model"):
        IMCCore().set_state(json.loads(saved))


def test_imc_exact_delay_with_rates_converges_to_the_pade_free_reference():
    """First-order hold: the exact-delay IMC driven by ramping inputs is second order in h;
    against the continuous controller (control.pade of order 10 stands in for the delay, whose
    error at these frequencies is far below the tolerance)."""
    theta = 1.0
    ref_sys = imc_tf(plant_tf() * pade_tf(theta, 10))
    T = 8.0

    def run(h):
        n = int(round(T / h))
        t = h * np.arange(n + 1)
        e = 1e-6 * np.sin(1.3 * t)
        core = IMCCore(model_delay=theta, delay_model=0)
        u = []
        for k in range(n + 1):
            u.append(core.output(e[k], 0.0)[0])
            core.step(e[k], 0.0, h, (e[min(k + 1, n)] - e[k]) / h, 0.0, t=t[k])
        fine = np.linspace(0, T, 20001)
        cont = control.forced_response(ref_sys, T=fine, U=1e-6 * np.sin(1.3 * fine)).outputs
        return float(np.max(np.abs(np.array(u) - np.interp(t, fine, cont))))

    e1, e2 = run(0.04), run(0.02)
    assert e2 < 0.35 * e1  # second order: a factor ~4 per halving


@pytest.mark.parametrize("make,name,value", [
    (lambda: SmithPredictorCore(model_delay=1.0, delay_model=11), "delay_model", "11"),
    (lambda: SmithPredictorCore(model_delay=1.0, delay_model=-1), "delay_model", "-1"),
    (lambda: IMCCore(model_delay=-1.0), "model_delay", "-1.0"),
    (lambda: IMCCore(model_delay=1.0, delay_model=1.5), "delay_model", "1.5"),
    (lambda: IMCCore(model=(0.0, TP, TS)), "k_model", "0.0"),
    (lambda: IMCCore(model=(K, TP, 0.0)), "tau_sum_model", "0.0"),
], ids=lambda v: v if isinstance(v, str) else "")
def test_new_parameters_are_checked_and_named(make, name, value):
    with pytest.raises(ValueError) as info:
        make()
    assert f"'{name}' = {value}" in str(info.value)


@pytest.mark.parametrize("order", range(1, MAX_PADE_ORDER + 1))
@pytest.mark.parametrize("theta", [0.01, 1.5, 5.0])
def test_the_references_closed_form_pade_is_control_pade(theta, order):
    """The references' own Pade (the closed form, written apart from the FMUs' table) is
    python-control's as a transfer function (both normalized by the denominator's leading
    coefficient)."""
    from orchestration.paper.references import pade_coefficients as closed_form

    num, den = closed_form(theta, order)
    rnum, rden = control.pade(theta, order)
    assert np.allclose(num / den[0], np.asarray(rnum) / rden[0], rtol=1e-12, atol=0)
    assert np.allclose(den / den[0], np.asarray(rden) / rden[0], rtol=1e-12, atol=0)
