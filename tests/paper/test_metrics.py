"""Metrics on analytic signals (nothing simulated)."""
import math

import numpy as np
import pytest

from orchestration.paper.metrics import (EventWindow, growth_ratio, iae, is_stable, overshoot,
                                   settling_time, window_metrics)

ALPHA = 2.0
LN50 = math.log(50.0)


@pytest.fixture
def t():
    return np.round(np.arange(0.0, 60.0 + 1e-9, 1e-3), 12)


def test_first_order_step_settles_at_alpha_ln50(t):
    y = 1.0 - np.exp(-t / ALPHA)
    ts = settling_time(t, y, 0.0, 60.0, band=0.02 * 1.0, final=1.0)
    assert ts == pytest.approx(ALPHA * LN50, abs=1e-5)


def test_pulse_disturbance_onset_measured_with_band_of_the_amplitude(t):
    """Fig. 11 for an ideal M-IMC loop: y = A e^{-(t-20)/alpha} on [20, 40)."""
    A = 1e-6
    y = np.where((t >= 20) & (t < 40), A * np.exp(-(t - 20) / ALPHA), 0.0)
    m = window_metrics(t, y, EventWindow("onset", 20.0, 40.0, "disturbance", A, 0.0))
    # the final value is the output at the window's end, A e^{-10} here: 5 ms earlier than
    # with the exact final value 0
    assert m["settling_time"] == pytest.approx(20 + ALPHA * LN50, abs=1e-2)
    assert settling_time(t, y, 20.0, 40.0, 0.02 * A, final=0.0) == pytest.approx(
        20 + ALPHA * LN50, abs=1e-4)
    assert m["overshoot"] == 0.0
    assert m["band"] == pytest.approx(0.02 * A)


def test_second_order_overshoot_matches_formula(t):
    zeta, wn = 0.3, 2.0
    wd = wn * math.sqrt(1 - zeta ** 2)
    phi = math.acos(zeta)
    y = 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1 - zeta ** 2)
    expected = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2))
    assert overshoot(t, y, 0.0, 60.0, "step") == pytest.approx(expected, rel=1e-4)
    m = window_metrics(t, y, EventWindow("step", 0.0, 60.0, "step"))
    # the 2 % envelope bound e^{-zeta wn t}/sqrt(1-zeta^2) = 0.02 is an upper bound of the
    # true settling time
    bound = -math.log(0.02 * math.sqrt(1 - zeta ** 2)) / (zeta * wn)
    assert 0.8 * bound < m["settling_time"] <= bound


def test_disturbance_overshoot_is_the_excursion_through_the_final_value(t):
    A = 2.0
    y = np.where(t >= 10, A * np.exp(-(t - 10)) * np.cos(t - 10), 0.0)
    expected = -np.min(y) / A * 100
    assert overshoot(t, y, 10.0, 60.0, "disturbance", A) == pytest.approx(expected, rel=1e-9)
    assert overshoot(t, -y, 10.0, 60.0, "disturbance", -A) == pytest.approx(expected, rel=1e-9)


def test_iae_of_exponential_is_alpha(t):
    assert iae(t, np.exp(-t / ALPHA), 0.0, 60.0) == pytest.approx(ALPHA, rel=1e-6)


def test_not_settled_when_still_outside_the_band_at_the_end(t):
    y = np.sin(t)
    assert settling_time(t, y, 0.0, 60.0, band=0.02) is None


def test_already_settled_returns_window_start(t):
    assert settling_time(t, np.zeros_like(t), 5.0, 60.0, band=0.02) == pytest.approx(5.0)


@pytest.mark.parametrize("sigma, stable", [(0.05, False), (-0.05, True), (0.0, None)],
                         ids=["growing", "decaying", "sustained"])
def test_growth_test(t, sigma, stable):
    y = np.exp(sigma * t) * np.sin(1.3 * t)
    assert is_stable(t, y, t_from=0.0, scale=1.0)["stable"] is stable


# the delay-free M-IMC loop e^{-s theta}/(alpha s), alpha = 2, near its delay margin pi: the
# rightmost root W(-theta/alpha)/theta (Lambert W) at theta = 3.0 and 3.25
@pytest.mark.parametrize("theta, stable", [(3.0, True), (3.25, False)])
def test_the_rate_decides_one_grid_step_from_the_boundary(theta, stable):
    from scipy.special import lambertw

    s = complex(lambertw(-theta / 2.0, 0)) / theta
    tt = np.linspace(0.0, 100.0, 10001)
    y = np.exp(s.real * tt) * np.cos(s.imag * tt) + 0.3 * np.exp(-2.0 * tt)
    r = is_stable(tt, y, t_from=60.0, scale=1.0)
    assert r["stable"] is stable, r
    assert r["rate"] == pytest.approx(s.real, abs=2e-4)


def test_an_offset_at_rest_is_stable(t):
    assert is_stable(t, np.full_like(t, 0.3), t_from=20.0)["stable"] is True


def test_guard_verdict_and_non_finite_are_unstable(t):
    assert not is_stable(t, np.zeros_like(t), verdict="unstable")["stable"]
    y = np.zeros_like(t)
    y[-1] = np.nan
    assert not is_stable(t, y)["stable"]


def test_growth_ratio_quarters(t):
    y = np.exp(0.1 * t)
    g = growth_ratio(t, y, 0.0)
    assert g["ratio"] == pytest.approx(math.exp(0.1 * 15.0), rel=1e-3)
