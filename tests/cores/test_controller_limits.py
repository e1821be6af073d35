"""Output limits with anti-windup of the M-IMC, IMC and Smith-predictor cores (issue 23 item 5).

The reference is a saturated closed loop integrated in continuous time with
``scipy.integrate.solve_ivp``, written here from the loop equations (not from the cores):

* M-IMC: ``u = sat(Kp e + Ki x_i + Kd/Tf (e - x_f))``, ``x_f' = (e - x_f)/Tf``, the integrator
  held (``x_i' = 0``) while the unlimited output is beyond a limit and ``Ki e`` drives it
  further (conditional integration), else ``x_i' = e``; gains eq. 8 typed again;
* IMC: ``u = sat(Q (r - y + y_m))``, ``Q = G^-1/(alpha s + 1)^2`` from ``scipy.signal.tf2ss``,
  the internal model ``y_m = G sat(u)``;
* Smith predictor with a matched delayed plant: ``y_pred = y + yhat - yhat(t - T) = yhat``, so
  its ``u`` is the M-IMC's on the undelayed plant and ``y(t) = yhat(t - T)`` (exact property).

The cores run in a sampled loop (plant discretized here with ``scipy.linalg.expm``, u held over
h = 1e-4 s); they converge to the continuous loop as O(h): the tolerance is 1 % of the range,
and every test also checks that the reference *without* anti-windup is far outside it, so the
comparison can fail.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal

from pza_fmu_src.core.controllers import NO_LIMIT, IMCCore, MIMCCore, SmithPredictorCore

K, TP, TS = 2.8186e-7, 1.5334e-6, 1.5951e-3
ALPHA, TF = 0.02, 1e-3
U_MIN, U_MAX = 0.0, 100.0
H = 1e-4
T_END = 0.4


def r_of(t):
    """40 um (needs 142 V: saturates at 100 V) until 0.15 s, then 10 um (35 V)."""
    return 40e-6 if t < 0.15 else 10e-6


def sat(v):
    return min(max(v, U_MIN), U_MAX)


def plant_rhs(x, u):
    return [x[1], (K * u - x[0] - TS * x[1]) / TP]


def mimc_reference(anti_windup=True):
    kp, ki, kd = TS / (K * ALPHA), 1.0 / (K * ALPHA), TP / (K * ALPHA)

    def rhs(t, z):
        xp, xi, xf = z[:2], z[2], z[3]
        e = r_of(t) - xp[0]
        v = kp * e + ki * xi + kd / TF * (e - xf)
        hold = anti_windup and ((v > U_MAX and ki * e > 0) or (v < U_MIN and ki * e < 0))
        return plant_rhs(xp, sat(v)) + [0.0 if hold else e, (e - xf) / TF]

    ts = np.arange(int(round(T_END / H)) + 1) * H
    out = []
    for a, b in ((0.0, 0.15), (0.15, T_END)):
        z0 = out[-1].y[:, -1] if out else np.zeros(4)
        sel = ts[(ts >= a - 1e-12) & (ts <= b + 1e-12)]
        out.append(scipy.integrate.solve_ivp(rhs, (a, b), z0, method="RK45", t_eval=sel,
                                             rtol=1e-6, atol=1e-13, max_step=H / 2))
    t = np.concatenate([out[0].t, out[1].t[1:]])
    y = np.concatenate([out[0].y[0], out[1].y[0][1:]])
    return t, y


def imc_reference(model_sees_limit=True):
    q_num = np.array([TP, TS, 1.0]) / K
    q_den = np.polymul([ALPHA, 1.0], [ALPHA, 1.0])
    Aq, Bq, Cq, Dq = scipy.signal.tf2ss(q_num, q_den)
    nq = Aq.shape[0]

    def rhs(t, z):
        xp, xm, xq = z[:2], z[2:4], z[4:]
        eq = r_of(t) - xp[0] + xm[0]
        v = float((Cq @ xq)[0] + Dq[0, 0] * eq)
        um = sat(v) if model_sees_limit else v
        return plant_rhs(xp, sat(v)) + plant_rhs(xm, um) + list(Aq @ xq + Bq[:, 0] * eq)

    ts = np.arange(int(round(T_END / H)) + 1) * H
    out = []
    for a, b in ((0.0, 0.15), (0.15, T_END)):
        z0 = out[-1].y[:, -1] if out else np.zeros(4 + nq)
        sel = ts[(ts >= a - 1e-12) & (ts <= b + 1e-12)]
        out.append(scipy.integrate.solve_ivp(rhs, (a, b), z0, method="RK45", t_eval=sel,
                                             rtol=1e-6, atol=1e-13, max_step=H / 2))
    t = np.concatenate([out[0].t, out[1].t[1:]])
    y = np.concatenate([out[0].y[0], out[1].y[0][1:]])
    return t, y


def sampled_loop(core, delay_steps=0):
    """The core in a loop with the plant (exact ZOH over h), optionally delayed by whole steps.
    Returns t, y (delayed measurement), u, yhat (undelayed plant output)."""
    A = np.array([[0.0, 1.0], [-1.0 / TP, -TS / TP]])
    B = np.array([0.0, K / TP])
    M = scipy.linalg.expm(np.block([[A, B[:, None]], [np.zeros((1, 3))]]) * H)
    Ad, Bd = M[:2, :2], M[:2, 2]
    n = int(round(T_END / H))
    x = np.zeros(2)
    hist = [0.0] * (delay_steps + 1)
    ys, us, xs = [], [], []
    for k in range(n + 1):
        t = k * H
        y = hist[-1 - delay_steps] if delay_steps else x[0]
        r = r_of(t)
        out = core.output(r, y)
        u = out[0] if isinstance(out, tuple) else out
        ys.append(y), us.append(u), xs.append(x[0])
        if k == n:
            break
        if isinstance(core, SmithPredictorCore):
            core.step(r, y, H, t)
        else:
            core.step(r, y, H)
        x = Ad @ x + Bd * u
        hist.append(x[0])
    return np.arange(n + 1) * H, np.array(ys), np.array(us), np.array(xs)


def _check(y, y_ref, y_bad):
    scale = np.ptp(y_ref)
    err = np.max(np.abs(y - y_ref)) / scale
    bad = np.max(np.abs(y_bad - y_ref)) / scale
    assert err < 0.01, err
    assert bad > 0.1, bad  # the reference discriminates: windup is far outside the tolerance


@pytest.fixture(scope="module")
def mimc_refs():
    return mimc_reference(True), mimc_reference(False)


def test_mimc_limits_match_saturated_loop(mimc_refs):
    (t, y_ref), (_, y_wind) = mimc_refs
    core = MIMCCore(K, TP, TS, ALPHA, 0.0, TF, U_MIN, U_MAX)
    _, y, u, _ = sampled_loop(core)
    assert u.min() >= U_MIN and u.max() <= U_MAX
    assert np.mean(u == U_MAX) > 0.05  # the limit is really reached
    _check(y, y_ref, y_wind)


def test_imc_limits_match_saturated_loop():
    t, y_ref = imc_reference()
    _, y_wind = imc_reference(model_sees_limit=False)
    core = IMCCore(K, TP, TS, ALPHA, 2, u_min=U_MIN, u_max=U_MAX)
    _, y, u, _ = sampled_loop(core)
    assert u.min() >= U_MIN and u.max() <= U_MAX
    assert np.mean(u == U_MAX) > 0.05
    # an IMC whose internal model sees the unlimited u is the far reference
    _check(y, y_ref, y_wind)


@pytest.mark.parametrize("delay_model", [0, 1])
def test_smith_limits_matched_delay(mimc_refs, delay_model):
    (t, y_ref), (_, y_wind) = mimc_refs
    steps = 50  # 5 ms
    core = SmithPredictorCore(K, TP, TS, ALPHA, steps * H, TF, delay_model=delay_model,
                              u_min=U_MIN, u_max=U_MAX)
    _, y, u, yhat = sampled_loop(core, steps)
    assert u.min() >= U_MIN and u.max() <= U_MAX
    if delay_model == 0:  # matched exact delay: y_pred = yhat, the M-IMC's loop
        _check(yhat, y_ref, y_wind)
        assert np.allclose(y[steps:], yhat[:-steps], rtol=0, atol=1e-15)
    else:  # a Pade model of the delay: limited and bounded, no windup
        err = np.max(np.abs(yhat - y_ref)) / np.ptp(y_ref)
        assert err < 0.1, err


@pytest.mark.parametrize("make", [
    lambda lo, hi: MIMCCore(K, TP, TS, ALPHA, 0.0, TF, lo, hi),
    lambda lo, hi: IMCCore(K, TP, TS, ALPHA, 2, u_min=lo, u_max=hi),
    lambda lo, hi: SmithPredictorCore(K, TP, TS, ALPHA, 5e-3, TF, u_min=lo, u_max=hi)])
def test_default_is_unlimited_and_bad_limits_refused(make):
    assert make(-NO_LIMIT, NO_LIMIT).limited is False
    assert make(0.0, 100.0).limited is True
    with pytest.raises(ValueError, match="u_min"):
        make(10.0, 0.0)
