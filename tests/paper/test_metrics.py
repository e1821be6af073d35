"""Metrics on analytic signals (nothing simulated)."""
import math

import numpy as np
import pytest

from orchestration.paper.metrics import (EventWindow, growth_ratio, iae, is_stable, overshoot,
                                         settling, settling_time, window_metrics)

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
    # the band is centred on the set point 0 (not on the last sample, A e^{-10}): exact
    assert m["settling_time"] == pytest.approx(20 + ALPHA * LN50, abs=1e-4)
    assert m["centre"] == 0.0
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
    assert overshoot(t, y, 0.0, 60.0, "step", centre=1.0) == pytest.approx(expected, rel=1e-4)
    m = window_metrics(t, y, EventWindow("step", 0.0, 60.0, "step", None, 1.0))
    assert m["overshoot"] == pytest.approx(expected, rel=1e-4)
    # the 2 % envelope bound e^{-zeta wn t}/sqrt(1-zeta^2) = 0.02 is an upper bound of the
    # true settling time
    bound = -math.log(0.02 * math.sqrt(1 - zeta ** 2)) / (zeta * wn)
    assert 0.8 * bound < m["settling_time"] <= bound


def test_disturbance_overshoot_is_the_excursion_through_the_final_value(t):
    A = 2.0
    y = np.where(t >= 10, A * np.exp(-(t - 10)) * np.cos(t - 10), 0.0)
    expected = -np.min(y) / A * 100
    assert overshoot(t, y, 10.0, 60.0, "disturbance", A, centre=0.0) == pytest.approx(
        expected, rel=1e-9)
    assert overshoot(t, -y, 10.0, 60.0, "disturbance", -A, centre=0.0) == pytest.approx(
        expected, rel=1e-9)


def test_iae_of_exponential_is_alpha(t):
    assert iae(t, np.exp(-t / ALPHA), 0.0, 60.0) == pytest.approx(ALPHA, rel=1e-6)


def test_not_settled_when_still_outside_the_band_at_the_end(t):
    y = np.sin(t)
    assert settling_time(t, y, 0.0, 60.0, band=0.02, final=0.0) is None


def test_already_settled_returns_window_start(t):
    assert settling_time(t, np.zeros_like(t), 5.0, 60.0, band=0.02, final=0.0) == \
        pytest.approx(5.0)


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


# ====================================================================== issue 24
def _last_exit(t, y, t0, t1, centre, band):
    """Independent of metrics.py: the first sample after the last one outside the band."""
    m = (t >= t0) & (t < t1)
    tw, out = t[m], np.abs(y[m] - centre) > band
    return float(tw[np.where(out)[0][-1] + 1]) if out.any() else float(tw[0])


def test_the_band_is_centred_on_the_set_point_not_on_the_last_sample(t):
    """A disturbance rejected to an offset of 4 % of its size by the window's end (fig14's
    SP-M-IMC with the Pade predictor ends its window at +0.040 um): centred on the set point,
    the output has not settled; centred on the last sample it would 'settle' early."""
    A = 1e-6
    y = np.where(t >= 20, A * (0.04 + 0.96 * np.exp(-(t - 20) / ALPHA)), 0.0)
    w = EventWindow("onset", 20.0, 40.0, "disturbance", A, 0.0)
    m = window_metrics(t, y, w)
    assert m["settling_time"] is None
    assert m["settling_why"].startswith("not settled") and "39.999" in m["settling_why"]
    # the same window with the band on the value it really converges to settles
    m2 = window_metrics(t, y, EventWindow("onset", 20.0, 40.0, "disturbance", A, 0.0,
                                          converges_to=0.04 * A))
    assert m2["settling_time"] == pytest.approx(20 + ALPHA * math.log(0.96 / 0.02), abs=1e-3)


def test_fig11_pid_settles_at_35_80_around_the_set_point():
    """The fig11 PID loop (Rivera gains) recomputed with python-control, independent of the
    project's references: 35.80 s around r = 0 (34.45 s around y(40-), the old definition;
    the paper says 36 s)."""
    control = pytest.importorskip("control")
    from orchestration.paper.scenarios.common import PID_TUNING as g

    P = control.tf([0.0336], [0.1828, 190.154, 119206.85])
    C = control.tf([g["Kd"] + g["Kp"] * g["Tf"], g["Kp"] + g["Ki"] * g["Tf"], g["Ki"]],
                   [g["Tf"], 1.0, 0.0])
    S = control.feedback(control.tf([1.0], [1.0]), P * C)  # d -> y at the output
    tt = np.linspace(0.0, 60.0, 60001)
    d = np.where((tt >= 20.0) & (tt < 40.0), 1.0, 0.0)
    y = np.asarray(control.forced_response(S, T=tt, U=d).outputs).ravel()
    assert _last_exit(tt, y, 20, 40, 0.0, 0.02) == pytest.approx(35.80, abs=0.01)
    assert _last_exit(tt, y, 20, 40, y[tt < 40][-1], 0.02) == pytest.approx(34.45, abs=0.01)
    m = window_metrics(tt, y, EventWindow("onset", 20.0, 40.0, "disturbance", 1.0, 0.0))
    assert m["settling_time"] == pytest.approx(_last_exit(tt, y, 20, 40, 0.0, 0.02), abs=1e-3)


def test_a_window_cut_by_the_end_of_the_run_holds_only_as_far_as_the_data(t):
    """The run stops at 45 s inside the window [20, 60): an output that left the band at
    44.5 s has not settled (the old rule checked the hold against the nominal 60 s)."""
    keep = t <= 45.0
    tt = t[keep]
    y = np.where(tt < 44.5, 1.0, 0.0)
    ts, why = settling(tt, y, 20.0, 60.0, 0.02, 0.0)
    assert ts is None and "the run ends at 45 s" in why
    # settled long enough before the data end: a number
    y2 = np.where(tt < 40.0, 1.0, 0.0)
    assert settling(tt, y2, 20.0, 60.0, 0.02, 0.0)[0] == pytest.approx(40.0, abs=1e-3)


def test_an_open_loop_step_is_measured_around_its_steady_state(t):
    """No set point to converge to: the window states the value (the reference's steady
    state); the step's size and overshoot are measured from it."""
    zeta, wn, yss = 0.3, 2.0, 5.0
    wd = wn * math.sqrt(1 - zeta ** 2)
    y = yss * (1 - np.exp(-zeta * wn * t) * np.sin(wd * t + math.acos(zeta))
               / math.sqrt(1 - zeta ** 2))
    m = window_metrics(t, y, EventWindow("step", 0.0, 60.0, "step", None, 0.0,
                                         converges_to=yss))
    assert m["band"] == pytest.approx(0.02 * yss)
    assert m["overshoot"] == pytest.approx(
        100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)), rel=1e-4)
    assert m["settling_time"] == pytest.approx(_last_exit(t, y, 0, 60, yss, 0.02 * yss),
                                               abs=2e-3)


def test_no_stability_verdict_from_too_short_a_tail():
    """A slowly growing oscillation (period 21 s) seen for 5 s of its tail is undecided, not
    stable; the same record long enough is unstable."""
    tt = np.linspace(0.0, 100.0, 100001)
    y = np.exp(0.02 * tt) * np.sin(0.3 * tt)
    short = tt <= 50.0
    r = is_stable(tt[short], y[short], t_from=45.0, scale=1.0, min_tail=55.0)
    assert r["stable"] is None and "too short" in r["why"] and "100 s" in r["why"]
    r = is_stable(tt[tt <= 40.0], y[tt <= 40.0], t_from=45.0, scale=1.0)
    assert r["stable"] is None and "before its quiet tail" in r["why"]
    assert is_stable(tt, y, t_from=45.0, scale=1.0, min_tail=55.0)["stable"] is False
