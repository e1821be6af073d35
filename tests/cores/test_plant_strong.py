"""The PiezoActuator core where the Dahl force is strong, with b0 != 0, and over long steps.

References are written here from eq. 22-25, never taken from the core:

* b0 = 0: ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-11) on eq. 22-25 with
  ``sgn(v) v = |v|``: the right-hand side is continuous, so no event handling is needed.
* b0 != 0: the same solver with the direction ``s`` fixed between zeros of v, the zeros located
  as terminal events, and at each zero the stuck-actuator model stated in
  ``pza_fmu_src/core/plant_strong.py`` (Filippov: up if ``R - b0 p2 > 0``, down if
  ``R + b0 p2 < 0``, the direction of R if both, stuck if neither, with ``R = T u - K x - b1
  p1``), re-implemented here.
"""
import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from pza_fmu_src.core.plant import PiezoPlant

PAPER = dict(M=0.1828, D=190.154, K=119206.85, T=0.0336, a1=115.732, a2=1098859.58,
             b1=0.281 * 1098859.58, b0=0.0, u_p=30.0)


def _atol(p):
    sc = max(abs(p["T"]) * 100.0 / p["K"], 1e-9)
    w = math.sqrt(p["K"] / p["M"]) + p["D"] / p["M"]
    return [sc * 1e-14, sc * w * 1e-14, sc * sc * 1e-14, sc * 1e-14]


def rhs_abs(t, X, u, p):
    """Eq. 22-25 with b0 = 0 (continuous: sgn(v) v = |v|)."""
    x, v, p1, p2 = X
    acc = (p["T"] * u - p["b1"] * p1 - p["D"] * v - p["K"] * x) / p["M"]
    return [v, acc, p2 * v, -p["a2"] * p1 * v - p["a1"] * p2 * abs(v) + p["u_p"] * v]


def rhs_branch(t, X, u, p, s):
    """Eq. 22-25 on a branch of fixed direction s = sgn(v)."""
    x, v, p1, p2 = X
    acc = (p["T"] * u - p["b1"] * p1 - p["b0"] * s * p2 - p["D"] * v - p["K"] * x) / p["M"]
    return [v, acc, p2 * v, (p["u_p"] - p["a2"] * p1 - p["a1"] * s * p2) * v]


def direction(X, u, p):
    """The stated model at v = 0: +1, -1, or 0 (stuck / in balance)."""
    x, _, p1, p2 = X
    R = p["T"] * u - p["K"] * x - p["b1"] * p1
    f = p["b0"] * p2
    up, down = R - f > 0, R + f < 0
    if up and down:
        return 1.0 if R > 0 else -1.0
    return 1.0 if up else (-1.0 if down else 0.0)


def held_interval(X, u, h, p, s):
    """One held-input interval with event-located direction changes; returns (X, s)."""
    t = 0.0
    X = np.array(X, dtype=float)
    for _ in range(10000):
        if t >= h:
            break
        if X[1] == 0.0:
            s = direction(X, u, p)
            if s == 0.0:  # stuck (or in balance) for the rest of the held interval
                return X, s
        event = lambda tt, Y, u, p, s: Y[1]
        event.terminal = True
        event.direction = -s  # v leaves the sign s
        sol = solve_ivp(rhs_branch, (t, h), X, method="DOP853", rtol=1e-11, atol=_atol(p),
                        args=(u, p, s), events=event)
        assert sol.status >= 0
        X = sol.y[:, -1].copy()
        if sol.status == 1:
            t = float(sol.t_events[0][0])
            X = sol.y_events[0][0].copy()
            X[1] = 0.0
        else:
            t = h
    return X, s


def reference(inputs, h, p):
    """x at every communication point."""
    X = np.zeros(4)
    s = 0.0
    xs = [0.0]
    for u in inputs:
        if p["b0"] == 0.0:
            sol = solve_ivp(rhs_abs, (0.0, h), X, method="DOP853", rtol=1e-11, atol=_atol(p),
                            args=(float(u), p))
            assert sol.success
            X = sol.y[:, -1]
        else:
            X, s = held_interval(X, float(u), h, p, s)
        xs.append(X[0])
    return np.array(xs)


def core(inputs, h, p):
    plant = PiezoPlant(**p)
    xs = [plant.x]
    for u in inputs:
        plant.step(float(u), h)
        xs.append(plant.x)
    return np.array(xs)


def random_inputs(seed, n, hold=1, amp=100.0):
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-amp, amp, n // hold + 1), hold)[:n]


def _params(alpha1, alpha2, beta, gamma, d_factor, k_factor):
    """Admissible parameters from dimensionless groups over the 100 V travel x_s = 100 T/K:
    a1 x_s = alpha1, sqrt(a2) x_s = alpha2, F_h/(K x_s) ~ beta, b0 u_p / K = gamma."""
    K = PAPER["K"] * k_factor
    T, up = PAPER["T"], PAPER["u_p"]
    xs = 100.0 * T / K
    a1 = alpha1 / xs
    a2 = (alpha2 / xs) ** 2
    # p1 ~ u_p x_s^2/2 for small alpha2, u_p/a2 (its limit) for large: F_h = beta K x_s
    p1_scale = up * xs * xs / (2.0 + alpha2 ** 2)
    b1 = beta * K * xs / p1_scale
    b0 = gamma * K / up
    return dict(PAPER, K=K, D=PAPER["D"] * d_factor, a1=a1, a2=a2, b1=b1, b0=b0)


#: Dahl force of the order of K x over the motion: (alpha1, alpha2, beta), h, steps, hold
STRONG = [((5.0, 5.0, 0.8), 1e-5, 800, 80), ((3.0, 1.0, 0.5), 1e-4, 300, 25),
          ((1.0, 3.0, 0.5), 1e-3, 60, 1), ((5.0, 5.0, 0.8), 1e-3, 40, 4),
          ((2.0, 2.0, 0.5), 1e-2, 20, 1), ((2.0, 0.5, 0.4), 1e-1, 5, 1)]


@pytest.mark.parametrize("groups,h,n,hold", STRONG,
                         ids=[f"a{g[0]:g}-{g[1]:g}-beta{g[2]:g}-h={h:g}"
                              for g, h, n, hold in STRONG])
def test_strong_coupling_matches_solve_ivp(groups, h, n, hold):
    p = _params(*groups, 0.0, 1.0, 1.0)
    inputs = random_inputs(int(1e5 * h) + n, n, hold)
    ref = reference(inputs, h, p)
    got = core(inputs, h, p)
    span = np.ptp(ref)
    assert np.max(np.abs(got - ref)) <= 1e-6 * span
    # the coupling is really strong: the Dahl force moves x by a sizeable part of its range
    lin = reference(inputs, h, dict(p, b1=0.0))
    assert np.max(np.abs(lin - ref)) > 0.05 * span


B0 = [(1e3, 1e-4, 200, 10), (1e3, 1e-3, 40, 1), (3e4, 1e-3, 40, 2), (1e6, 1e-3, 30, 3),
      (1e5, 1e-2, 10, 1)]


@pytest.mark.parametrize("b0,h,n,hold", B0, ids=[f"b0={b:g}-h={h:g}" for b, h, n, hold in B0])
def test_b0_stick_slip_matches_event_located_reference(b0, h, n, hold):
    p = dict(PAPER, b0=b0)
    inputs = random_inputs(int(b0) % 97 + n, n, hold)
    ref = reference(inputs, h, p)
    got = core(inputs, h, p)
    assert np.max(np.abs(got - ref)) <= 1e-6 * np.ptp(ref)


@pytest.mark.parametrize("b0", [1e3, 1e6, 1e8], ids=lambda b: f"b0={b:g}")
@pytest.mark.parametrize("signal", ["sine10Hz", "staircase"])
def test_b0_answer_does_not_depend_on_the_host_step(b0, signal):
    """The same input, held over 1 ms, at h = 1e-3, 1e-4, 1e-5: x on the 1 ms grid."""
    n_ms = 100
    if signal == "sine10Hz":
        held = [5.0 * math.sin(2 * math.pi * 10.0 * k * 1e-3) for k in range(n_ms)]
    else:
        held = [60.0 * ((k * 7919) % 11) / 10.0 - 30.0 for k in range(n_ms)]
    answers = {}
    for h, per in ((1e-3, 1), (1e-4, 10), (1e-5, 100)):
        plant = PiezoPlant(b0=b0)
        xs = []
        for u in held:
            for _ in range(per):
                plant.step(u, h)
            xs.append(plant.x)
        answers[h] = np.array(xs)
    span = np.ptp(answers[1e-5])
    assert span > 0.0
    for h in (1e-3, 1e-4):
        assert np.max(np.abs(answers[h] - answers[1e-5])) <= 1e-6 * span


def test_stuck_actuator_holds_and_breaks_loose():
    """With friction level b0 p2 > |R| the actuator holds still; a larger input frees it."""
    plant = PiezoPlant(b0=3e4)
    for _ in range(100):
        plant.step(60.0, 1e-3)
    x, p2 = plant.x, plant.p2
    assert plant.v == 0.0 and p2 > 0.0
    R = PAPER["T"] * 60.0 - PAPER["K"] * x - PAPER["b1"] * plant.p1
    band = 3e4 * p2
    assert abs(R) <= band
    # an input change inside the friction band: stuck, the holding force is T u - K x
    du = 0.5 * (band - abs(R)) / PAPER["T"]
    plant.step(60.0 - du, 1e-3)
    assert plant.x == x and plant.F_h == pytest.approx(PAPER["T"] * (60.0 - du) - PAPER["K"] * x)
    # beyond the band it moves down
    plant.step(60.0 - 2 * (band + abs(R)) / PAPER["T"] - 1.0, 1e-3)
    assert plant.x < x


LONG = [("paper", {}), ("strong", {"b1": PAPER["b1"] * 100}), ("b0", {"b0": 1e3}),
        ("b0-stiff", {"b0": 1e6})]


@pytest.mark.parametrize("name,kw", LONG, ids=[n for n, _ in LONG])
@pytest.mark.parametrize("start", ["rest", "constant-input", "in-motion"])
def test_huge_step_ends_at_the_static_equilibrium_quickly(name, kw, start):
    p = dict(PAPER, **kw)
    u = 0.0 if start == "rest" else 60.0
    plant = PiezoPlant(**kw)
    plant.step(0.0, 1e-3)  # build the discretization of a small step (not the test)
    if start == "in-motion":
        for _ in range(3):
            plant.step(60.0, 1e-3)
    begin = plant.get_state()
    t0 = time.perf_counter()
    plant.step(u, 1e12)
    elapsed = time.perf_counter() - t0
    assert elapsed < 0.5  # milliseconds when the machine is quiet; generous under load
    assert plant.v == 0.0
    # the static equilibrium: forces balance (F_h is the holding force when stuck)
    assert p["K"] * plant.x + plant.F_h == pytest.approx(p["T"] * u, abs=1e-7 * abs(p["T"] * 60))
    # and it is where the motion ends: the reference integrated for 0.5 s (long after rest)
    X, s = np.array(begin[:4]), begin[4]
    if p["b0"] == 0.0:
        sol = solve_ivp(rhs_abs, (0.0, 0.5), X, method="DOP853", rtol=1e-11, atol=_atol(p),
                        args=(u, p))
        x_ref = sol.y[0, -1]
    else:
        if begin[5]:
            X[1] = 0.0
        x_ref = held_interval(X, u, 0.5, p, s)[0][0]
    assert plant.x == pytest.approx(x_ref, abs=1e-6 * max(abs(x_ref), 1e-9))


def _check_random(p, h, seed):
    n = {1e-4: 60, 1e-3: 15, 1e-2: 6}[h]
    inputs = random_inputs(seed, n, hold=max(1, int(2e-3 / h)))
    ref = reference(inputs, h, p)
    got = core(inputs, h, p)
    assert np.max(np.abs(got - ref)) <= 1e-6 * np.ptp(ref)


GROUPS = dict(alpha1=st.floats(0.0, 5.0), alpha2=st.floats(0.0, 5.0),
              d_factor=st.floats(0.5, 2.0), k_factor=st.floats(0.5, 2.0),
              h=st.sampled_from([1e-4, 1e-3, 1e-2]), seed=st.integers(0, 1000))


@settings(max_examples=10, suppress_health_check=[HealthCheck.too_slow])
@given(beta=st.floats(0.05, 0.8), **GROUPS)
def test_random_strong_coupling_matches_the_reference(alpha1, alpha2, beta, d_factor, k_factor,
                                                      h, seed):
    _check_random(_params(alpha1, alpha2, beta, 0.0, d_factor, k_factor), h, seed)


@settings(max_examples=10, suppress_health_check=[HealthCheck.too_slow])
@given(beta=st.floats(0.0, 0.8), gamma=st.floats(1e-3, 0.5), **GROUPS)
def test_random_b0_stick_slip_matches_the_reference(alpha1, alpha2, beta, gamma, d_factor,
                                                    k_factor, h, seed):
    _check_random(_params(alpha1, alpha2, beta, gamma, d_factor, k_factor), h, seed)
