"""The PiezoActuator numerical core against independent references.

References (never numbers produced by the code under test):

* ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-10, tight atol) on eq. 22-25 written out here,
  integrating each held-input interval separately.  The Dahl ``sgn`` enters eq. 25 only as
  ``sgn(v) v = |v|`` when b0 = 0 (the paper's value), which is the x-domain law written in time:
  continuous, so no regularization (tanh) is needed and the reference is the exact model.
* python-control: the exact zero-order-hold discretization of T/(M s^2 + D s + K) and
  ``forced_response`` (hysteresis off).
* closed-form second-order step-response formulas (DC gain, peak time, overshoot).
"""
import json
import math

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pza_fmu_src.core.plant import PiezoPlant, dynamics

# paper values, eq. 27-28 and 31, typed from the paper
M, D, K, T = 0.1828, 190.154, 119206.85, 0.0336
A1, A2 = 115.732, 1098859.58
B1, B0, UP = 0.281 * A2, 0.0, 30.0
ATOL = [1e-18, 1e-15, 1e-23, 1e-18]  # x [m], v [m/s], p1 [m2], p2 [m]


def paper_rhs(t, X, u, hysteresis=True):
    """Eq. 22-25 with b0 = 0: sgn(v) v = |v|."""
    x, v, p1, p2 = X
    F_h = B1 * p1 if hysteresis else 0.0
    acc = (T * u - F_h - D * v - K * x) / M
    if not hysteresis:
        return [v, acc, 0.0, 0.0]
    return [v, acc, p2 * v, -A2 * p1 * v - A1 * p2 * abs(v) + UP * v]


def reference(inputs, h, hysteresis=True):
    """States at every communication point, one solve_ivp per held interval."""
    X = np.zeros(4)
    out = [X.copy()]
    for u in inputs:
        sol = solve_ivp(paper_rhs, (0.0, h), X, method="DOP853", rtol=1e-10, atol=ATOL,
                        args=(float(u), hysteresis))
        assert sol.success
        X = sol.y[:, -1]
        out.append(X.copy())
    return np.array(out)


def simulate(inputs, h, **kwargs):
    plant = PiezoPlant(**kwargs)
    out = [[plant.x, plant.v, plant.F_h]]
    for u in inputs:
        plant.step(float(u), h)
        out.append([plant.x, plant.v, plant.F_h])
    return np.array(out)


def random_inputs(seed, n, hold=1):
    """Piecewise-constant voltages in [-100, 100] V, a new value every ``hold`` steps."""
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-100.0, 100.0, n // hold + 1), hold)[:n]


# communication step, number of steps, steps per input value
CASES = [(1e-4, 300, 1), (1e-4, 300, 25), (1e-3, 60, 1), (1e-3, 80, 7), (1e-2, 20, 1),
         (1e-1, 5, 1)]


@pytest.mark.parametrize("hysteresis", [True, False], ids=["hysteresis", "linear"])
@pytest.mark.parametrize("h,n,hold", CASES,
                         ids=[f"h={h:g}-hold={hold}" for h, n, hold in CASES])
def test_core_matches_solve_ivp_on_random_inputs(h, n, hold, hysteresis):
    inputs = random_inputs(int(h * 1e5) + hold, n, hold)
    ref = reference(inputs, h, hysteresis)
    got = simulate(inputs, h, hysteresis=hysteresis)
    span = np.ptp(ref[:, 0])
    # 2e-7: the fast scheme's error estimate (plant.RTOL = 1e-6) leaves at most 4.6e-8 here;
    # at RTOL = 1e-2 it is 8.6e-7 (h = 1 ms), so the bound tells a loose tolerance apart
    assert np.max(np.abs(got[:, 0] - ref[:, 0])) <= 2e-7 * span
    # velocity on its natural scale omega_n * span (at h >= 10 ms the samples are near rest)
    assert np.max(np.abs(got[:, 1] - ref[:, 1])) <= 1e-6 * math.sqrt(K / M) * span
    F_ref = B1 * ref[:, 2] if hysteresis else np.zeros(len(ref))
    if hysteresis:
        # the force itself (an output of the FMU), not only its effect on x (at most 1.3e-7
        # at RTOL = 1e-6, 7.9e-6 at RTOL = 1e-2)
        assert np.max(np.abs(got[:, 2] - F_ref)) <= 1e-6 * np.ptp(F_ref)
        # the hysteresis is really there: it moves x by more than the tolerance
        lin = reference(inputs, h, hysteresis=False)
        assert np.max(np.abs(lin[:, 0] - ref[:, 0])) > 100e-6 * span
    else:
        assert np.all(got[:, 2] == 0.0)


@pytest.mark.parametrize("h,n", [(1e-5, 400), (0.5, 2)], ids=["h=1e-5", "h=0.5"])
def test_extreme_step_sizes_match_solve_ivp(h, n):
    inputs = np.full(n, 75.0)
    inputs[n // 2:] = -40.0
    ref = reference(inputs, h)
    got = simulate(inputs, h)
    assert np.max(np.abs(got[:, 0] - ref[:, 0])) <= 1e-6 * np.ptp(ref[:, 0])


@pytest.mark.parametrize("h", [1e-4, 1e-3, 1e-2], ids=lambda h: f"h={h:g}")
def test_linear_plant_matches_python_control_zoh(h):
    plant_tf = control.tf([T], [M, D, K])
    discrete = control.c2d(control.ss(plant_tf), h, method="zoh")
    inputs = random_inputs(7, 200)
    t = np.arange(len(inputs) + 1) * h
    u = np.append(inputs, 0.0)
    ref = control.forced_response(discrete, T=t, U=u).outputs
    got = simulate(inputs, h, hysteresis=False)[:, 0]
    assert np.max(np.abs(got - ref)) <= 1e-9 * np.ptp(ref)


class TestFig7StepResponse:
    """Open-loop 75 V step (Fig. 7).

    The paper reads H_s = 21.1 um, and in eq. 27 peaks H1 = 28.6 um, H2 = 26.4 um, t2 - t1 =
    6 ms.  The model of eq. 31 reproduces the final value, but not the peaks: it has damping
    ratio 0.644, so its overshoot is 7 % (22.6 um at 5.1 ms) and its damped period 10.2 ms.
    The peaks of Fig. 7 are those of the measured actuator, not of the identified model.
    """

    zeta = D / (2.0 * math.sqrt(K * M))
    wn = math.sqrt(K / M)
    wd = wn * math.sqrt(1.0 - zeta ** 2)
    dc = T / K * 75.0

    @pytest.fixture(scope="class", params=[True, False], ids=["hysteresis", "linear"])
    def response(self, request):
        h = 1e-4
        plant = PiezoPlant(hysteresis=request.param)
        xs = [plant.x]
        for _ in range(3000):
            plant.step(75.0, h)
            xs.append(plant.x)
        return h * np.arange(len(xs)), np.array(xs)

    def test_final_value_is_21_1_um(self, response):
        t, x = response
        assert self.dc == pytest.approx(2.1138e-5, rel=1e-4)
        assert round(x[-1] * 1e6, 1) == 21.1
        # the Dahl force shifts the rest position by F_h / K, well below 0.1 %
        assert x[-1] == pytest.approx(self.dc, rel=1e-3)
        assert x[-1] <= self.dc * (1 + 1e-12)

    def test_peak_and_period_are_those_of_the_second_order_model(self, response):
        t, x = response
        k = int(np.argmax(x))
        assert t[k] == pytest.approx(math.pi / self.wd, abs=2e-4)
        overshoot = x[k] / x[-1] - 1.0
        # sampled at 0.1 ms; the Dahl force takes about 1 % off the linear overshoot
        assert overshoot == pytest.approx(math.exp(-math.pi * self.zeta / math.sqrt(1 - self.zeta ** 2)),
                                          rel=2e-2)
        # second peak one damped period later
        later = t > t[k] + math.pi / self.wd  # after the first trough
        k2 = int(np.argmax(np.where(later, x, -np.inf)))
        assert t[k2] - t[k] == pytest.approx(2 * math.pi / self.wd, abs=3e-4)
        # for the record: the paper's readings are not those of its own model (see docstring)
        assert 2 * math.pi / self.wd > 0.006 * 1.5 and x[k] * 1e6 < 28.6


class TestRest:
    """Held input after settling: nothing moves, nothing chatters, at any step size."""

    @pytest.mark.parametrize("h,settle", [(1e-5, 40000), (1e-3, 400), (0.5, 2)],
                             ids=["h=1e-5", "h=1e-3", "h=0.5"])
    @pytest.mark.parametrize("b0", [0.0, 2.0], ids=["b0=0", "b0=2"])
    def test_no_chatter_at_rest(self, h, settle, b0):
        plant = PiezoPlant(b0=b0)
        for _ in range(settle):
            plant.step(60.0, h)
        x, F_h = plant.x, plant.F_h
        for _ in range(3000):
            plant.step(60.0, h)
            assert plant.x == x and plant.F_h == F_h
        assert math.isfinite(F_h) and F_h != 0.0
        assert x == pytest.approx(T * 60.0 / K, rel=2e-3)

    def test_released_after_rest(self):
        plant = PiezoPlant(b0=2.0)
        for _ in range(400):
            plant.step(60.0, 1e-3)
        x = plant.x
        for _ in range(400):
            plant.step(-20.0, 1e-3)
        assert plant.x == pytest.approx(T * -20.0 / K, rel=5e-3) and plant.x < x


def test_state_round_trip_is_bit_exact_through_json():
    plant = PiezoPlant()
    inputs = random_inputs(3, 100)
    for u in inputs[:50]:
        plant.step(u, 1e-3)
    saved = json.loads(json.dumps(plant.get_state()))
    first = []
    for u in inputs[50:]:
        plant.step(u, 1e-3)
        first.append((plant.x, plant.v, plant.F_h))
    other = PiezoPlant()
    other.set_state(saved)
    second = []
    for u in inputs[50:]:
        other.step(u, 1e-3)
        second.append((other.x, other.v, other.F_h))
    assert first == second


def test_step_sizes_can_change_between_steps():
    h_seq = [1e-3, 2.5e-4, 0.02, 1e-5, 0.1, 3.3e-3]
    inputs = [50.0, -20.0, 80.0, 80.0, 10.0, 30.0]
    plant = PiezoPlant()
    X = np.zeros(4)
    for h, u in zip(h_seq, inputs):
        plant.step(u, h)
        X = solve_ivp(paper_rhs, (0, h), X, method="DOP853", rtol=1e-10, atol=ATOL,
                      args=(u,)).y[:, -1]
        assert plant.x == pytest.approx(X[0], abs=1e-6 * 3e-5)


def test_initial_conditions_free_response():
    plant = PiezoPlant(hysteresis=False, x0=1e-5, v0=-2e-3)
    assert (plant.x, plant.v) == (1e-5, -2e-3)
    # free response of x'' = -(D x' + K x)/M, from python-control's initial_response
    ss = control.ss([[0, 1], [-K / M, -D / M]], [[0], [T / M]], [[1, 0]], [[0]])
    t = np.arange(0, 51) * 1e-3
    ref = control.initial_response(ss, T=t, X0=[1e-5, -2e-3]).outputs
    xs = [plant.x]
    for _ in range(50):
        plant.step(0.0, 1e-3)
        xs.append(plant.x)
    assert np.max(np.abs(np.array(xs) - ref)) <= 1e-9 * 1e-5


@pytest.mark.parametrize("X,u,b0", [([1e-5, 3e-3, 1e-9, 2e-4], 40.0, 0.0),
                                    ([-2e-5, -1e-2, 5e-9, -1e-4], -70.0, 0.0),
                                    ([1e-5, -4e-3, 2e-9, 3e-4], 10.0, 3.0)],
                         ids=["up", "down", "b0"])
def test_dynamics_is_eq_29_30(X, u, b0):
    x, v, p1, p2 = X
    s = math.copysign(1.0, v)
    A = np.array([[0, 1, 0, 0],
                  [-K / M, -D / M, -B1 / M, -(b0 / M) * s],
                  [0, 0, 0, v],
                  [0, UP, -A2 * v, -A1 * v * s]])
    Bm = np.array([0, T / M, 0, 0])
    expected = A @ np.array(X) + Bm * u
    got = dynamics(0.0, X, u, {"b0": b0})
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-300)
    lin = dynamics(0.0, X, np.array([u]), {"hysteresis": False})
    assert lin == pytest.approx([v, (T * u - D * v - K * x) / M, 0, 0], rel=1e-12)


@pytest.mark.parametrize("kwargs,name", [({"M": 0.0}, "M"), ({"K": -1.0}, "K"), ({"D": -1.0}, "D"),
                                          ({"M": math.nan}, "M"), ({"T": math.inf}, "T"),
                                          ({"a2": -1.0}, "a2"), ({"x0": math.nan}, "x0")],
                         ids=["M=0", "K<0", "D<0", "M=nan", "T=inf", "a2<0", "x0=nan"])
def test_bad_parameters_are_rejected_by_name(kwargs, name):
    with pytest.raises(ValueError, match=rf"'{name}' = {kwargs[name]!r}"):
        PiezoPlant(**kwargs)


@pytest.mark.parametrize("u,h", [(math.nan, 1e-3), (math.inf, 1e-3), (1.0, 0.0), (1.0, math.nan)],
                         ids=["u=nan", "u=inf", "h=0", "h=nan"])
def test_bad_step_arguments_are_rejected(u, h):
    with pytest.raises(ValueError):
        PiezoPlant().step(u, h)


@pytest.mark.parametrize("start", [None, (3e-6, -2e-3)], ids=["own-state", "start"])
def test_linear_path_is_the_ramp_response_and_leaves_the_state(start):
    """PiezoPlant.linear_path: x, v of T/(M s^2 + D s + K) under u + u_rate t at t_k = k h / n
    from the state (or ``start``), by solve_ivp; the plant's state is not changed."""
    plant = PiezoPlant(hysteresis=False)
    plant.step(40.0, 3e-3, 500.0)  # in motion
    before = plant.get_state()
    h, n, u, r = 0.05, 81, 41.5, -300.0
    x, v = plant.linear_path(u, h, n, r, start=start)
    assert plant.get_state() == before
    y0 = [plant.x, plant.v] if start is None else list(start)
    sol = solve_ivp(lambda t, y: [y[1], (T * (u + r * t) - D * y[1] - K * y[0]) / M], (0.0, h),
                    y0, method="DOP853", rtol=1e-12, atol=[1e-20, 1e-17],
                    t_eval=np.arange(n + 1) * h / n)
    scale = np.ptp(sol.y[0])
    assert np.max(np.abs(x - sol.y[0])) <= 1e-9 * scale
    assert np.max(np.abs(v - sol.y[1])) <= 1e-9 * np.ptp(sol.y[1])
