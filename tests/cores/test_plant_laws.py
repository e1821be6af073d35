"""The PiezoActuator core under its other hysteresis laws: steady Dahl and Bouc-Wen.

References are written here from the laws' equations (pza_fmu_src/core/hysteresis_laws.py's
docstring, docs/hysteresis.md sections 1-4), never taken from the core:

* steady Dahl (Bliman-Sorine space domain): ``solve_ivp`` (DOP853, rtol 1e-10) on
  ``p1' = |v| p2``, ``p2' = |v| (-a2 p1 - a1 p2) + u_p v``, ``F_h = b1 p1 + b0 p2``; the
  right-hand side is continuous in v (also with b0 != 0), so no events are needed;
* Bouc-Wen: ``solve_ivp`` on ``(x, v, h)`` with ``h' = alpha d u' - beta |u'| h - gamma u' |h|``
  under the ramp of each interval, and the jump of a held input between intervals integrated
  by ``solve_ivp`` in the voltage domain (``dh/du = alpha d - beta sgn(du) h - gamma |h|``).
"""
import json
import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from pza_fmu_src.core.hysteresis_laws import bouc_wen_advance
from pza_fmu_src.core.plant import PiezoPlant

PAPER = dict(M=0.1828, D=190.154, K=119206.85, T=0.0336, a1=115.732, a2=1098859.58,
             b1=0.281 * 1098859.58, b0=0.0, u_p=30.0)
BW = dict(bw_d=0.0336 / 119206.85, bw_alpha=0.3, bw_beta=0.03, bw_gamma=0.01)
#: a steady Dahl set with an 8 % loop over 0-100 V (memory length a1/a2 = 10 um)
LOOP = dict(a1=1e6, a2=1e11, b1=1e9)
STEADY, BOUC_WEN = 1, 2


def _atol(p):
    sc = max(abs(p["T"]) * 100.0 / p["K"], 1e-9)
    w = math.sqrt(p["K"] / p["M"]) + p["D"] / p["M"]
    return [sc * 1e-14, sc * w * 1e-14, sc * sc * 1e-14, sc * 1e-14]


def rhs_steady(t, X, u, r, p):
    x, v, p1, p2 = X
    av = abs(v)
    acc = (p["T"] * (u + r * t) - p["b1"] * p1 - p["b0"] * p2 - p["D"] * v - p["K"] * x) / p["M"]
    return [v, acc, p2 * av, -(p["a2"] * p1 + p["a1"] * p2) * av + p["u_p"] * v]


def rhs_bw(t, X, u, r, p):
    x, v, hb = X
    acc = (p["T"] * (u + r * t) - p["K"] * hb - p["D"] * v - p["K"] * x) / p["M"]
    return [v, acc, r * p["bw_alpha"] * p["bw_d"] - abs(r) * p["bw_beta"] * hb
            - r * p["bw_gamma"] * abs(hb)]


def bw_jump(hb, u0, u1, p):
    """h after the voltage goes from u0 to u1 (monotone), in the voltage domain."""
    if u1 == u0:
        return hb
    sig = 1.0 if u1 > u0 else -1.0
    ad, beta, gamma = p["bw_alpha"] * p["bw_d"], p["bw_beta"], p["bw_gamma"]
    sol = solve_ivp(lambda u, y: [ad - sig * beta * y[0] - gamma * abs(y[0])], (u0, u1), [hb],
                    method="DOP853", rtol=1e-12, atol=1e-22)
    assert sol.success
    return float(sol.y[0, -1])


def reference(law, inputs, rates, h, p):
    """x at every communication point; inputs held (rate 0) or ramping over each interval."""
    p = {**PAPER, **BW, **p}
    xs = [0.0]
    if law == STEADY:
        X = np.zeros(4)
        for u, r in zip(inputs, rates):
            sol = solve_ivp(rhs_steady, (0.0, h), X, method="DOP853", rtol=1e-10,
                            atol=_atol(p), args=(float(u), float(r), p))
            assert sol.success
            X = sol.y[:, -1]
            xs.append(X[0])
        return np.array(xs)
    X = np.zeros(3)
    u_end = 0.0
    sc = abs(p["T"]) * 100.0 / p["K"]
    atol = [sc * 1e-14, sc * 1e-14 * math.sqrt(p["K"] / p["M"]), sc * 1e-14]
    for u, r in zip(inputs, rates):
        X[2] = bw_jump(X[2], u_end, float(u), p)
        sol = solve_ivp(rhs_bw, (0.0, h), X, method="DOP853", rtol=1e-10, atol=atol,
                        args=(float(u), float(r), p))
        assert sol.success
        X = sol.y[:, -1]
        u_end = float(u) + float(r) * h
        xs.append(X[0])
    return np.array(xs)


def core(law, inputs, rates, h, p):
    plant = PiezoPlant(hysteresis_law=law, **p)
    xs = [plant.x]
    for u, r in zip(inputs, rates):
        plant.step(float(u), h, float(r))
        xs.append(plant.x)
    return np.array(xs), plant


def random_inputs(seed, n, hold=1, amp=100.0):
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-amp, amp, n // hold + 1), hold)[:n]


def ramps(inputs, h):
    """The first-order hold through the same values: u_k ramping to u_{k+1}."""
    u = np.asarray(inputs, dtype=float)
    return np.append(np.diff(u), 0.0) / h


CASES = [(1e-5, 400, 40), (1e-4, 300, 25), (1e-3, 60, 1), (1e-3, 80, 7), (1e-2, 20, 1),
         (1e-1, 5, 1)]
SETS = {"steady-paper": (STEADY, {}), "steady-loop": (STEADY, LOOP),
        "steady-strong": (STEADY, dict(a1=3e5, a2=4e10, b1=8e9)),
        "steady-b0": (STEADY, dict(LOOP, b0=2e3)),
        "bouc-wen": (BOUC_WEN, {}), "bouc-wen-wide": (BOUC_WEN, dict(bw_d=0.35e-6, bw_alpha=0.6,
                                                                   bw_beta=0.05, bw_gamma=-0.05))}


@pytest.mark.parametrize("hold_kind", ["zoh", "foh"])
@pytest.mark.parametrize("h,n,hold", CASES, ids=[f"h={h:g}-hold={hold}" for h, n, hold in CASES])
@pytest.mark.parametrize("name", list(SETS))
def test_core_matches_solve_ivp(name, h, n, hold, hold_kind):
    law, p = SETS[name]
    inputs = random_inputs(int(h * 1e5) + hold + len(name), n, hold)
    rates = ramps(inputs, h) if hold_kind == "foh" else np.zeros(n)
    ref = reference(law, inputs, rates, h, p)
    got, _ = core(law, inputs, rates, h, p)
    span = np.ptp(ref)
    assert np.max(np.abs(got - ref)) <= 1e-6 * span
    if name != "steady-paper":
        # the hysteresis is really there: the linear plant is far off (beyond the tolerance)
        lin = core(law, inputs, rates, h, dict(p, b1=0.0, b0=0.0) if law == STEADY
                   else dict(p, bw_alpha=0.0))[0]
        assert np.max(np.abs(lin - ref)) > 1e-3 * span


@pytest.mark.parametrize("law", [STEADY, BOUC_WEN], ids=["steady", "bouc-wen"])
def test_step_sizes_can_change_between_steps(law):
    h_seq = [1e-3, 2.5e-4, 0.02, 1e-5, 0.1, 3.3e-3]
    inputs = [50.0, -20.0, 80.0, 80.0, 10.0, 30.0]
    plant = PiezoPlant(hysteresis_law=law, **(LOOP if law == STEADY else {}))
    for h, u in zip(h_seq, inputs):
        plant.step(u, h)
    # the reference over the same sequence of step sizes, interval by interval
    p = {**PAPER, **BW, **(LOOP if law == STEADY else {})}
    X = np.zeros(4 if law == STEADY else 3)
    u_end = 0.0
    for h, u in zip(h_seq, inputs):
        if law == STEADY:
            X = solve_ivp(rhs_steady, (0, h), X, method="DOP853", rtol=1e-10, atol=_atol(p),
                          args=(u, 0.0, p)).y[:, -1]
        else:
            X[2] = bw_jump(X[2], u_end, u, p)
            X = solve_ivp(rhs_bw, (0, h), X, method="DOP853", rtol=1e-10, atol=1e-22,
                          args=(u, 0.0, p)).y[:, -1]
            u_end = u
    assert plant.x == pytest.approx(X[0], abs=1e-6 * 3e-5)


# ------------------------------------------------------------------ Bouc-Wen in the voltage domain
@settings(max_examples=60)
@given(h0=st.floats(-3e-6, 3e-6), du=st.floats(-150.0, 150.0), alpha=st.floats(0.0, 1.0),
       beta=st.floats(0.0, 0.2), g=st.floats(-1.0, 1.0), d=st.floats(1e-8, 1e-6))
def test_bouc_wen_advance_is_the_voltage_domain_law(h0, du, alpha, beta, g, d):
    p = dict(bw_d=d, bw_alpha=alpha, bw_beta=beta, bw_gamma=g * beta)
    want = bw_jump(h0, 0.0, du, p)
    got = bouc_wen_advance(h0, du, d, alpha, beta, g * beta)
    scale = max(abs(h0), alpha * d * abs(du), 1e-18)
    assert got == pytest.approx(want, abs=1e-9 * scale)


def test_bouc_wen_loop_is_rate_independent_and_the_quasi_static_model():
    """At 0.01 Hz (quasi-static) x = (T/K) u - h(u path): the standard model x = d u - h."""
    h = 0.1
    n = 1000
    t = np.arange(2 * n) * h
    u = 50.0 * (1.0 - np.cos(2 * np.pi * 0.01 * t))
    got, plant = core(BOUC_WEN, u, ramps(u, h), h, {})
    hb = 0.0
    x_static = [0.0]
    for k in range(1, len(u)):
        hb = bw_jump(hb, u[k - 1], u[k], dict(BW))
        x_static.append(BW["bw_d"] * u[k] - hb)
    # x at the end of step k-1 is x at u[k]; the linear part lags by 2 pi f D/K of the stroke
    lag = 2 * np.pi * 0.01 * PAPER["D"] / PAPER["K"]
    assert np.max(np.abs(got[1:-1] - np.array(x_static)[1:])) <= 2 * lag * np.ptp(got)


# ------------------------------------------------------------------ the loops the laws give
def loop(law, p, f, periods, n=400):
    """0-100 V sine from rest at ``n`` steps a period, first-order hold: (opening at mid
    stroke, closure over the last period, peak to peak), relative to the last period's."""
    plant = PiezoPlant(hysteresis_law=law, **p)
    h = 1.0 / f / n
    us, xs = [0.0], [0.0]
    for k in range(periods * n):
        u0 = 50.0 * (1 - math.cos(2 * math.pi * k / n))
        u1 = 50.0 * (1 - math.cos(2 * math.pi * (k + 1) / n))
        plant.step(u0, h, (u1 - u0) / h)
        us.append(u1)
        xs.append(plant.x)
    x = np.array(xs[-n - 1:])
    ptp = np.ptp(x)
    up_, down = x[n // 4], x[3 * n // 4]  # u = 50 V rising, falling
    return (down - up_) / ptp, (x[-1] - x[0]) / ptp, ptp


def test_steady_dahl_loop_closes_where_the_literal_law_has_none():
    opening, closure, _ = loop(STEADY, LOOP, 0.1, 12)
    assert opening > 0.05  # counter-clockwise (x falling above x rising), b1 > 0
    assert abs(closure) < 1e-5
    lit = loop(0, dict(LOOP), 0.1, 12)
    # the literal form with the same parameters: the fixed point is the same both ways, so
    # the loop collapses (no opening at equal u), whatever it did from rest
    assert abs(lit[0]) < 0.1 * opening


def test_steady_dahl_loop_is_rate_independent():
    slow = loop(STEADY, LOOP, 0.01, 6)
    fast = loop(STEADY, LOOP, 0.1, 6)
    # the linear part's lag at 0.1 Hz adds sin(phase) ~ 2 pi f D/K = 1e-3 of the stroke
    assert fast[0] == pytest.approx(slow[0], abs=3e-3)
    assert fast[2] == pytest.approx(slow[2], rel=1e-3)


def test_bouc_wen_loop_is_counter_clockwise_and_closes():
    opening, closure, ptp = loop(BOUC_WEN, {}, 0.1, 3)
    assert 0.08 < opening < 0.2 and abs(closure) < 1e-6


# ------------------------------------------------------------------ rest, long steps, state
@pytest.mark.parametrize("law,p", [(STEADY, {}), (STEADY, LOOP), (STEADY, dict(LOOP, b0=2e3)),
                                   (BOUC_WEN, {})],
                         ids=["steady-paper", "steady-loop", "steady-b0", "bouc-wen"])
def test_huge_step_ends_at_the_static_equilibrium_quickly(law, p):
    plant = PiezoPlant(hysteresis_law=law, **p)
    for _ in range(3):
        plant.step(60.0, 1e-3)
    t0 = time.perf_counter()
    plant.step(60.0, 1e12)
    assert time.perf_counter() - t0 < 0.5
    q = {**PAPER, **BW, **p}
    assert plant.v == 0.0
    assert q["K"] * plant.x + plant.F_h == pytest.approx(q["T"] * 60.0, abs=1e-7 * q["T"] * 60)
    x = plant.x
    for _ in range(100):  # at rest: nothing moves, nothing chatters
        plant.step(60.0, 1e-3)
        assert plant.x == x


@pytest.mark.parametrize("law", [STEADY, BOUC_WEN], ids=["steady", "bouc-wen"])
def test_state_round_trip_is_bit_exact_through_json(law):
    plant = PiezoPlant(hysteresis_law=law, **(LOOP if law == STEADY else {}))
    inputs = random_inputs(3, 100)
    rates = ramps(inputs, 1e-3) * (np.arange(100) % 3 == 0)
    for u, r in zip(inputs[:50], rates[:50]):
        plant.step(u, 1e-3, r)
    saved = json.loads(json.dumps(plant.get_state()))
    first = []
    for u, r in zip(inputs[50:], rates[50:]):
        plant.step(u, 1e-3, r)
        first.append((plant.x, plant.v, plant.F_h))
    other = PiezoPlant(hysteresis_law=law, **(LOOP if law == STEADY else {}))
    other.set_state(saved)
    second = []
    for u, r in zip(inputs[50:], rates[50:]):
        other.step(u, 1e-3, r)
        second.append((other.x, other.v, other.F_h))
    assert first == second


def test_force_is_the_law_s():
    plant = PiezoPlant(hysteresis_law=STEADY, b0=5.0, **LOOP)
    for u in (80.0, 20.0):
        for _ in range(10):
            plant.step(u, 1e-3)
    assert plant.F_h == LOOP["b1"] * plant.p1 + 5.0 * plant.p2
    bw = PiezoPlant(hysteresis_law=BOUC_WEN)
    bw.step(80.0, 1e-3)
    assert bw.F_h == PAPER["K"] * bw.p1 and bw.p1 == bouc_wen_advance(0.0, 80.0, *BW.values())
    off = PiezoPlant(hysteresis_law=BOUC_WEN, hysteresis=False)
    off.step(80.0, 1e-3)
    assert off.F_h == 0.0


@pytest.mark.parametrize("kwargs,name", [({"hysteresis_law": 3}, "hysteresis_law"),
                                          ({"hysteresis_law": -1}, "hysteresis_law"),
                                          ({"bw_d": 0.0}, "bw_d"), ({"bw_beta": -1.0}, "bw_beta"),
                                          ({"bw_gamma": 0.05}, "bw_gamma"),
                                          ({"bw_alpha": math.nan}, "bw_alpha")],
                         ids=["law=3", "law=-1", "d=0", "beta<0", "gamma>beta", "alpha=nan"])
def test_bad_law_parameters_are_rejected_by_name(kwargs, name):
    with pytest.raises(ValueError, match=rf"'{name}' = {kwargs[name]!r}"):
        PiezoPlant(**kwargs)


# ------------------------------------------------------------------ property tests
def _steady_params(alpha1, alpha2, beta, gamma, d_factor, k_factor):
    """Admissible steady-Dahl parameters from dimensionless groups over the 100 V travel x_s:
    a1 x_s = alpha1, a2 x_s^2 = alpha2^2 (the loop's memory), F_h ~ beta K x_s, b0 u_p/K ~
    gamma."""
    K = PAPER["K"] * k_factor
    xs = 100.0 * PAPER["T"] / K
    a1 = alpha1 / xs
    a2 = (alpha2 / xs) ** 2
    # p1 grows like u_p s^2/2 over a path s, saturates at u_p/a2 (and at u_p s/a1)
    p1_scale = PAPER["u_p"] * xs * xs / (2.0 + alpha2 ** 2 + alpha1)
    return dict(K=K, D=PAPER["D"] * d_factor, a1=a1, a2=a2, b1=beta * K * xs / p1_scale,
                b0=gamma * K / PAPER["u_p"] / (1.0 + alpha1))


@settings(max_examples=12, suppress_health_check=[HealthCheck.too_slow])
@given(alpha1=st.floats(0.0, 50.0), alpha2=st.floats(0.0, 10.0), beta=st.floats(0.0, 0.6),
       gamma=st.floats(0.0, 0.3), d_factor=st.floats(0.5, 2.0), k_factor=st.floats(0.5, 2.0),
       h=st.sampled_from([1e-4, 1e-3, 1e-2]), foh=st.booleans(), seed=st.integers(0, 1000))
def test_random_steady_dahl_matches_the_reference(alpha1, alpha2, beta, gamma, d_factor,
                                                  k_factor, h, foh, seed):
    p = _steady_params(alpha1, alpha2, beta, gamma, d_factor, k_factor)
    n = {1e-4: 60, 1e-3: 15, 1e-2: 6}[h]
    inputs = random_inputs(seed, n, hold=max(1, int(2e-3 / h)))
    rates = ramps(inputs, h) if foh else np.zeros(n)
    ref = reference(STEADY, inputs, rates, h, p)
    got, _ = core(STEADY, inputs, rates, h, p)
    assert np.max(np.abs(got - ref)) <= 1e-6 * np.ptp(ref)


@settings(max_examples=12, suppress_health_check=[HealthCheck.too_slow])
@given(d=st.floats(0.5e-7, 1e-6), alpha=st.floats(0.0, 1.0), beta=st.floats(0.0, 0.2),
       g=st.floats(-1.0, 1.0), d_factor=st.floats(0.5, 2.0), k_factor=st.floats(0.5, 2.0),
       h=st.sampled_from([1e-4, 1e-3, 1e-2]), foh=st.booleans(), seed=st.integers(0, 1000))
def test_random_bouc_wen_matches_the_reference(d, alpha, beta, g, d_factor, k_factor, h, foh,
                                               seed):
    p = dict(K=PAPER["K"] * k_factor, D=PAPER["D"] * d_factor, bw_d=d, bw_alpha=alpha,
             bw_beta=beta, bw_gamma=g * beta)
    n = {1e-4: 60, 1e-3: 15, 1e-2: 6}[h]
    inputs = random_inputs(seed, n, hold=max(1, int(2e-3 / h)))
    rates = ramps(inputs, h) if foh else np.zeros(n)
    ref = reference(BOUC_WEN, inputs, rates, h, p)
    got, _ = core(BOUC_WEN, inputs, rates, h, p)
    assert np.max(np.abs(got - ref)) <= 1e-6 * np.ptp(ref)


@pytest.mark.parametrize("law", [STEADY, BOUC_WEN], ids=["steady", "bouc-wen"])
def test_initial_conditions_in_motion_match_solve_ivp(law):
    """x0, v0 != 0: the first motion's direction comes from v0, not from a previous step."""
    p = LOOP if law == STEADY else {}
    q = {**PAPER, **BW, **p}
    for v0 in (-2e-3, 2e-3):
        plant = PiezoPlant(hysteresis_law=law, x0=1e-5, v0=v0, **p)
        X = np.array([1e-5, v0, 0.0, 0.0] if law == STEADY else [1e-5, v0, 0.0])
        xs, refs = [], []
        prev = 0.0  # the voltage h has followed (the plant starts at 0 V)
        for u in (0.0, 0.0, 40.0, 40.0, 10.0):
            plant.step(u, 1e-3)
            if law == STEADY:
                X = solve_ivp(rhs_steady, (0, 1e-3), X, method="DOP853", rtol=1e-10,
                              atol=_atol(q), args=(u, 0.0, q)).y[:, -1]
            else:
                X[2] = bw_jump(X[2], prev, u, q)
                X = solve_ivp(rhs_bw, (0, 1e-3), X, method="DOP853", rtol=1e-10, atol=1e-22,
                              args=(u, 0.0, q)).y[:, -1]
            prev = u
            xs.append(plant.x)
            refs.append(X[0])
        assert np.max(np.abs(np.array(xs) - refs)) <= 1e-6 * np.ptp(refs)


@pytest.mark.parametrize("X,u", [([1e-5, 3e-3, 1e-12, 2e-6], 40.0),
                                 ([-2e-5, -1e-2, 5e-12, -1e-6], -70.0)], ids=["up", "down"])
def test_dynamics_of_the_steady_law(X, u):
    from pza_fmu_src.core.plant import dynamics

    q = {**PAPER, **LOOP, "b0": 3.0}
    got = dynamics(0.0, X, u, {**LOOP, "b0": 3.0, "hysteresis_law": STEADY})
    assert got == pytest.approx(rhs_steady(0.0, X, u, 0.0, q), rel=1e-12, abs=1e-300)
    with pytest.raises(ValueError, match="'hysteresis_law' = 2"):
        dynamics(0.0, X, u, {"hysteresis_law": BOUC_WEN})


@pytest.mark.parametrize("h", [2.5e-3, 0.02, 0.05])
def test_bouc_wen_ramps_on_one_branch_are_the_closed_form(h, monkeypatch):
    """Ramps that keep h_bw's sign (the compensation scenario's steps): the closed-form step
    (PiezoPlant._bouc_wen_ramp), never the time integration, to 1e-11 of solve_ivp on
    (x, v, h)."""
    import pza_fmu_src.core.hysteresis_laws as laws

    def no_integration(*args):
        raise AssertionError("integrated in time: the closed form was not used")

    monkeypatch.setattr(laws, "advance_bouc_wen", no_integration)
    p = dict(PAPER, **BW)
    n = int(round(1.0 / h))
    t = np.arange(n) * h
    u = 10.0 + 80.0 * t  # rising from 10 V, then rates that miss the next value
    rates = np.full(n, 80.0) * (1.0 + 0.5 * np.sin(3.0 * np.arange(n)))
    plant = PiezoPlant(hysteresis_law=BOUC_WEN, **p)
    plant.step(10.0, h)  # the jump to 10 V from rest moves h_bw above zero
    X, u_end = np.array([plant.x, plant.v, plant.p1]), 10.0
    sc = abs(p["T"]) * 100.0 / p["K"]
    atol = [sc * 1e-14, sc * 1e-14 * math.sqrt(p["K"] / p["M"]), sc * 1e-14]
    err = 0.0
    for uk, rk in zip(u, rates):
        plant.step(float(uk), h, float(rk))
        X[2] = bw_jump(X[2], u_end, float(uk), p)
        sol = solve_ivp(rhs_bw, (0.0, h), X, method="DOP853", rtol=1e-12, atol=atol,
                        args=(float(uk), float(rk), p))
        X, u_end = sol.y[:, -1], float(uk + rk * h)
        err = max(err, abs(plant.x - X[0]), abs(plant.p1 - X[2]))
    assert err <= 1e-11 * sc  # measured 8e-14 (the time integration's tolerance: 1e-9)
