"""The monolithic references against analytic formulas and against python-control."""
import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.linalg import expm

from orchestration.paper import diagrams as dg
from orchestration.paper import references as R
from orchestration.paper.references import solve
from orchestration.paper.metrics import EventWindow, window_metrics

ALPHA = 2.0
LN50 = math.log(50.0)
K, TP, TS = 2.8186e-7, 1.5334e-6, 1.5951e-3
LINEAR = {"hysteresis": False}


def test_foh_discretization_matches_quadrature():
    A = np.array([[-3.0, 1.0], [0.0, -0.5]])
    B = np.array([[1.0], [2.0]])
    h = 0.3
    _, G0, G1 = solve._foh_matrices(A, B, h)
    g0 = [quad(lambda s: (expm(A * (h - s)) @ B)[i, 0], 0, h)[0] for i in range(2)]
    g1 = [quad(lambda s: (expm(A * (h - s)) @ B)[i, 0] * s / h, 0, h)[0] for i in range(2)]
    assert np.allclose(G0[:, 0], g0, atol=1e-14) and np.allclose(G1[:, 0], g1, atol=1e-14)


def test_mimc_gains_are_those_of_eq8():
    g = R.mimc_gains_paper(K, TP, TS, ALPHA)
    assert g["Kp"] == pytest.approx(2829.6, rel=1e-4)
    assert g["Ki"] == pytest.approx(1.774e6, rel=1e-3)
    assert g["Kd"] == pytest.approx(2.720, rel=1e-3)


def test_mimc_unit_step_is_first_order():
    """Eq. 6: L = 1/(alpha s), so the unit step response is 1 - exp(-t/alpha)."""
    s = dg.closed_loop("MIMC", reference=dg.step(1.0), plant=LINEAR)
    ref = R.reference(s, 20.0, 1e-3)
    err = np.abs(ref["output.y"] - R.mimc_unit_step(ref.time, ALPHA))
    assert err.max() < 1e-4  # the plant's ms dynamics and Tf = 0.1 ms


def test_fig11_mimc_pulse_settles_at_20_plus_alpha_ln50():
    s = dg.closed_loop("MIMC", disturbance=dg.pulse(1.0, 20.0, 20.0), plant=LINEAR)
    ref = R.reference(s, 40.0, 1e-3)
    m = window_metrics(ref.time, ref["output.y"], EventWindow("on", 20, 40, "disturbance", 1.0))
    assert m["settling_time"] == pytest.approx(20 + ALPHA * LN50, abs=0.02)


def test_imc_order2_disturbance_response_is_analytic():
    """Matched IMC: y = (1 - G_f) d, G_f = 1/(alpha s+1)^2: y = (1 + t/alpha) e^{-t/alpha}."""
    s = dg.closed_loop("IMC", disturbance=dg.step(1.0, 0.0), plant=LINEAR)
    ref = R.reference(s, 30.0, 1e-3)
    t = ref.time
    expected = (1 + t / ALPHA) * np.exp(-t / ALPHA)
    assert np.abs(ref["output.y"] - expected).max() < 1e-4
    # 2 % point: (1 + x) e^{-x} = 0.02, x = t/alpha
    x = 5.8335
    assert (1 + x) * math.exp(-x) == pytest.approx(0.02, abs=1e-4)


def test_smith_predictor_exact_delay_is_shifted_delay_free_loop():
    theta = 2.0
    sp = dg.closed_loop("SP-MIMC", controller={"model_delay": theta}, delay=theta,
                        reference=dg.step(1.0), plant=LINEAR)
    free = dg.closed_loop("MIMC", reference=dg.step(1.0), plant=LINEAR)
    a = R.reference(sp, 20.0, 1e-3)
    b = R.reference(free, 20.0, 1e-3)
    n = int(round(theta / 1e-3))
    # 1e-5: the controllers' model (k, tau_prod, tau_sum of eq. 9, rounded to 5 digits) and the
    # plant (M, D, K, T of eq. 31) differ by ~1e-5, which the predictor sees as a mismatch
    assert np.abs(a["output.y"][n:] - b["output.y"][:-n]).max() < 1e-5
    assert np.abs(a["output.y"][:n]).max() == 0.0


def test_delay_engine_converges_and_agrees_with_pade():
    """IMC with a 2 s delay: exact buffers vs python-control with Pade(n), n = 4 ... 10.

    Pade converges towards the buffered reference (slowly: the step excites the all-pass's
    high frequencies); beyond n ~ 10 the Pade polynomial's coefficients lose accuracy.
    """
    theta = 2.0
    s = dg.closed_loop("IMC", delay=theta, reference=dg.step(1.0), plant=LINEAR)
    ref = R.reference(s, 30.0, 1e-3)
    fine = R.reference(s, 30.0, 5e-4)
    assert np.abs(fine["output.y"][::2] - ref["output.y"]).max() < 1e-7
    G = ct.ss(R.plant_tf())
    Q = ct.tf([TP, TS, 1.0], [K * ALPHA ** 2, 2 * ALPHA * K, K])
    Gm = ct.tf([K], [TP, TS, 1.0])
    C = ct.feedback(ct.ss(Q), ct.ss(Gm), sign=+1)
    errs = []
    for n in (4, 6, 8, 10):
        T = ct.feedback(C * ct.ss(R.pade_delay_tf(theta, n)) * G, 1)
        y = ct.forced_response(T, ref.time, np.ones_like(ref.time)).outputs
        errs.append(np.abs(y - ref["output.y"]).max())
    assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:]))
    assert errs[-1] < 1e-3


def test_delay_margin_of_imc_order2_is_analytic():
    """L = e^{-theta s}/(alpha s (alpha s + 2)): 16 w^4 + 16 w^2 = 1 for alpha = 2."""
    s = dg.closed_loop("IMC", delay=5.0, plant=LINEAR)
    d = R.delay_margin(s)
    wc = math.sqrt((-16 + math.sqrt(256 + 64)) / 32)
    pm0 = math.pi / 2 - math.atan(ALPHA * wc / 2)
    assert d["crossover"] == pytest.approx(wc, rel=1e-3)
    assert d["critical_delay"] == pytest.approx(pm0 / wc, rel=1e-3)
    assert d["phase_margin_deg"] == pytest.approx(math.degrees(pm0 - 5.0 * wc), abs=0.1)


def test_delay_margin_of_uncompensated_mimc_is_pi_alpha_over_2():
    s = dg.closed_loop("MIMC", delay=2.0, plant=LINEAR)
    assert R.delay_margin(s)["critical_delay"] == pytest.approx(math.pi / 2 * ALPHA, rel=1e-3)


@pytest.mark.parametrize("t, side, expected", [(19.999, "right", 0.0), (20.0, "right", 1.0),
                                               (20.0, "left", 0.0), (40.0, "right", 0.0),
                                               (40.0, "left", 1.0)])
def test_pulse_edges(t, side, expected):
    p = dict(R.DEFAULTS["SignalSource"], **dg.pulse(1.0, 20.0, 20.0))
    assert R.signal_value(p, t, side) == expected


def test_noise_variance_is_power_over_sample_time():
    p = dict(R.DEFAULTS["SignalSource"], **dg.noise(0.1, 0.1, 7))
    v = np.array([R.signal_value(p, 0.1 * k + 0.05) for k in range(4000)])
    assert np.std(v) == pytest.approx(1.0, rel=0.05)
    assert R.signal_value(p, 0.1, "left") == R.signal_value(p, 0.05, "right")


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("waveform", [dg.constant(0.7), dg.step(2.0, 1.5), dg.pulse(1.0, 2.0, 3.0),
                                      dg.noise(0.1, 0.1, 11, 0.5),
                                      dg.signal(waveform=4, amplitude=0.3, frequency=1.7,
                                                start_time=0.25, phase=0.4, offset=0.1)],
                         ids=["constant", "step", "pulse", "noise", "sine"])
def test_vectorized_signal_values_follow_the_scalar_rules(waveform, side):
    """The reference evaluates its sources on the whole grid at once: the same value at every
    time as the scalar rules, edges and noise sample boundaries (both limits) included."""
    p = dict(R.DEFAULTS["SignalSource"], **waveform)
    edges = [p["start_time"], p["start_time"] + p["width"]] + [0.5 + 0.1 * k for k in range(40)]
    t = np.sort(np.concatenate([np.linspace(0.0, 6.0, 3001), edges,
                                np.random.default_rng(3).uniform(0.0, 6.0, 500)]))
    vec = R.signal_values(p, t, side)
    scalar = np.array([R.signal_value(p, tk, side) for tk in t])
    np.testing.assert_allclose(vec, scalar, rtol=1e-14, atol=1e-15)
    assert not np.all(scalar == scalar[0]) or p["waveform"] == 0  # the signal does change
