"""The reading runs of issue 24 item 3 against an independent computation.

Independent of the co-simulation and of orchestration/paper/references: python-control's
transfer functions of the plant (eq. 9/10: k/(tau_prod s^2 + tau_sum s + 1)) and of each
controller written here from its formula (the Ziegler-Nichols PI from python-control's
frequency response, eq. 19 expanded with numpy, the Rivera PID with its filter on the whole
controller as the paper of Rivera et al. writes it), discretized by python-control (plant:
zero-order hold, exact for a held input; controller: Tustin) and closed by hand around an exact
delay of whole samples.  The settling time is computed here too, on the issue's definition: the
band of 2 % of the event's size around the value the loop converges to (the set point: every
loop here has integral action), the last exit from it, and "not settled" (None) when the output
is still outside in the last 5 % of the window.  The co-simulations run as ``reproduce`` runs
them (its step and algorithm), on the linear plant.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

control = pytest.importorskip("control")

from orchestration.engine.master import read_csv  # noqa: E402
from orchestration.paper.scenarios import get  # noqa: E402
from orchestration.paper.scenarios import readings as RD  # noqa: E402
from orchestration.paper.scenarios.common import (PID_RIVERA_WHOLE, PID_TUNING,  # noqa: E402
                                                  PID_ZN_TUNING)
from orchestration.tools import runner  # noqa: E402
from orchestration.tools.reproduce import REPRODUCE_ALGORITHM, reproduce_step  # noqa: E402

K, TP, TS, ALPHA = 2.8186e-7, 1.5334e-6, 1.5951e-3, 2.0   # eq. 9/10, typed from the paper
S = control.tf("s")
G = K / (TP * S ** 2 + TS * S + 1)
LINEAR = {"plant.hysteresis": False}


def _loop(C, theta, r, d, stop, dt=1e-3):
    """y = x(t - theta) + d, e = r - y, u = C e, x = G u (the diagrams' loop), in paper units."""
    Gd = control.ss(control.c2d(control.ss(G), dt, "zoh"))
    Cd = control.ss(control.c2d(control.ss(C), dt, "tustin"))
    A, B, Cm = (np.asarray(m, float) for m in (Gd.A, Gd.B, Gd.C))
    a, b, c, dd = (np.asarray(m, float) for m in (Cd.A, Cd.B, Cd.C, Cd.D))
    n = int(round(stop / dt)) + 1
    t = np.arange(n) * dt
    nd = int(round(theta / dt))
    x = np.zeros(n)
    y = np.zeros(n)
    xg = np.zeros((A.shape[0], 1))
    xc = np.zeros((a.shape[0], 1))
    for i in range(n):
        x[i] = (Cm @ xg)[0, 0]
        y[i] = (x[i - nd] if i >= nd else 0.0) + d(t[i])
        e = r(t[i]) - y[i]
        u = (c @ xc)[0, 0] + dd[0, 0] * e
        xc = a @ xc + b * e
        xg = A @ xg + B * u
    return t, y


def _settling(t, y, t0, t1, centre, size, band=0.02, hold=0.05):
    sel = (t >= t0) & (t < t1)
    tw, yw = t[sel], y[sel]
    out = np.abs(yw - centre) > band * abs(size)
    if not out.any():
        return t0
    i = np.nonzero(out)[0][-1]
    if tw[i] >= tw[-1] - hold * (t1 - t0):
        return None
    return float(tw[i + 1])


def _cosim(fmu_dir, out, sid, run):
    step = reproduce_step(get(sid), None, run)
    info = runner.run(sid, run, out, step=step, algorithm=REPRODUCE_ALGORITHM,
                      overrides=LINEAR, fmu_dir=fmu_dir)
    d = read_csv(info.csv)
    return info, d["time"], d["output.y"] / 1e-6


def _eq19(theta, tf):
    """Eq. 19: C = (tau_prod s^2 + tau_sum s + 1)(1 + theta/2 s)/(k (alpha + theta/2) s), the
    derivatives filtered as the MIMCController does (Kd s/(Tf s+1), Kdd s^2/(Tf s+1)^2)."""
    h = theta / 2
    kdd, kd, kp, ki = np.polymul([TP, TS, 1.0], [h, 1.0]) / (K * (ALPHA + h))
    return kp + ki / S + kd * S / (tf * S + 1) + kdd * S ** 2 / (tf * S + 1) ** 2


def _zn_gains(theta):
    w = np.logspace(-2, 1, 200001)
    ph = np.unwrap(np.angle(np.asarray(G(1j * w)))) - w * theta
    w180 = float(np.interp(-math.pi, ph[::-1], w[::-1]))
    kc = 0.45 / K
    return {"Kp": kc, "Ki": kc / (2 * math.pi / w180 / 1.2)}


def test_the_new_readings_are_runs():
    want = {("fig14", "IMC-n1"), ("fig16", "MIMC-Tf1ms"), ("fig16", "MIMC-matched"),
            ("fig11", "PID-ZN"), ("fig17", "PID-ZN"), ("fig17", "PID-rivera-whole")}
    assert want <= {(r.scenario, r.run) for r in RD.READINGS}
    assert not any(RD.reading_of(*k).confirms for k in want)   # all rest on open choices


def test_ziegler_nichols_gains_from_python_control():
    zn = _zn_gains(1.5)
    assert PID_ZN_TUNING["Kp"] == pytest.approx(zn["Kp"], rel=1e-12)
    assert PID_ZN_TUNING["Ki"] == pytest.approx(zn["Ki"], rel=1e-5)
    assert PID_ZN_TUNING["Kd"] == 0.0
    p = {k: v for c in get("fig17").system("PID-ZN").components if c.name == "controller"
         for k, v in c.parameters.items()}
    assert p["Kp"] == PID_ZN_TUNING["Kp"] and p["Ki"] == PID_ZN_TUNING["Ki"]


def test_rivera_filter_on_the_whole_pid_is_the_same_transfer_function():
    kc, ti, td, tf = 761872.7635807036, 0.7515951, 0.0015917147410886524, 3.0 / 7.0
    # Rivera, Morari & Skogestad: Kc = (2tau+theta)/(2k(lam+theta)), tau_I = tau + theta/2,
    # tau_D = tau theta/(2 tau + theta), tau_F = lam theta/(2(lam + theta)); tau = tau_sum
    assert PID_TUNING["Kp"] == pytest.approx(kc, rel=1e-9)
    whole = kc * (1 + 1 / (ti * S) + td * S) / (tf * S + 1)
    g = PID_RIVERA_WHOLE
    ours = g["Kp"] + g["Ki"] / S + g["Kd"] * S / (g["Tf"] * S + 1)
    w = np.logspace(-3, 4, 50)
    a = np.asarray(whole(1j * w))
    b = np.asarray(ours(1j * w))
    assert np.allclose(a, b, rtol=1e-9)


@pytest.mark.parametrize("sid,run,C,theta,expected", [
    ("fig17", "PID-ZN", "zn", 1.5, 85.28),
    ("fig17", "PID-rivera-whole", "rivera-whole", 1.5, 69.50),
    ("fig16", "MIMC-matched", ("eq19", 2.0, 1e-2), 2.0, 8.73),
])
def test_reading_settles_as_python_control(fmu_dir, tmp_path, sid, run, C, theta, expected):
    if C == "zn":
        g = _zn_gains(1.5)
        ctrl = g["Kp"] + g["Ki"] / S
    elif C == "rivera-whole":
        ctrl = 761872.7635807036 * (1 + 1 / (0.7515951 * S) + 0.0015917147410886524 * S) / (
            3.0 / 7.0 * S + 1)
    else:
        ctrl = _eq19(*C[1:])
    if sid == "fig17":
        t, y = _loop(ctrl, theta, lambda t: 1.0, lambda t: 1.0 if t >= 60 else 0.0, 100.0)
        window, centre = (60.0, 100.0), 1.0
    else:
        t, y = _loop(ctrl, theta, lambda t: 0.0, lambda t: 1.0, 50.0, dt=5e-4)
        window, centre = (0.0, 50.0), 0.0
    ts_pc = _settling(t, y, *window, centre, 1.0)
    assert ts_pc == pytest.approx(expected, abs=0.01)
    info, tc, yc = _cosim(fmu_dir, tmp_path, sid, run)
    assert info.metrics["stable"] is True
    assert info.metrics["settling_time"] == pytest.approx(ts_pc, abs=0.05)
    # the whole response, not only its settling time: within half the band
    assert np.max(np.abs(yc - np.interp(tc, t, y))) < 0.01


def test_fig11_zn_pi_has_not_settled_when_the_pulse_ends(fmu_dir, tmp_path):
    """The same gains without the delay: L = k Kc (1 + 1/(Ti s)) returns so slowly that at
    t = 40 s the output is still 2.9 times the band away (the old definition, the band centred
    on y(40-), said 37.6 s)."""
    g = _zn_gains(1.5)
    t, y = _loop(g["Kp"] + g["Ki"] / S, 0.0, lambda t: 0.0,
                 lambda t: 1.0 if 20 <= t < 40 else 0.0, 60.0)
    assert _settling(t, y, 20.0, 40.0, 0.0, 1.0) is None
    end = y[(t >= 20) & (t < 40)][-1]
    assert end == pytest.approx(0.0577, abs=5e-4)
    assert _settling(t, y, 20.0, 40.0, end, 1.0) == pytest.approx(37.6, abs=0.05)
    info, tc, yc = _cosim(fmu_dir, tmp_path, "fig11", "PID-ZN")
    assert info.metrics["settling_time"] is None
    sel = (tc >= 20) & (tc < 40)
    assert yc[sel][-1] == pytest.approx(end, abs=2e-3)


def test_fig14_imc_n1_is_unstable_at_5_s(fmu_dir, tmp_path):
    """The n = 1 IMC's loop G C = G G^-1/(alpha s) (the derivative filter aside): crossover
    1/alpha, phase margin 90 deg, delay margin (pi/2) alpha = pi s < 5 s."""
    kd, kp, ki = TP / (K * ALPHA), TS / (K * ALPHA), 1 / (K * ALPHA)   # G^-1/(alpha s)
    C = kp + ki / S + kd * S / (1e-4 * S + 1)
    gm, pm, wg, wc = control.margin(G * C)
    assert wc == pytest.approx(1 / ALPHA, rel=1e-3)
    delay_margin = math.radians(pm) / wc
    assert delay_margin == pytest.approx(math.pi, rel=1e-3) and delay_margin < 5.0
    info, tc, yc = _cosim(fmu_dir, tmp_path, "fig14", "IMC-n1")
    assert info.metrics["stable"] is False
    assert info.metrics["settling_time"] is None
    assert info.reference_metrics["stable"] is False
    # two diverging responses agree relative to their excursion, not to the 2 % band
    assert runner.agrees_with_reference(get("fig14"), info) is True
    assert info.reference_metrics["max_abs_diff_units"] > 0.02


def test_fig16_tf_1ms_settling_is_decided_by_a_6_ms_spike(fmu_dir, tmp_path):
    """The eq. 19 M-IMC (design 1.5 s, plant 2 s) with Tf = 1 ms: its second-derivative kick
    at the step comes back through the delay every 2 s; at t = 8 s its echo is a spike a few
    ms wide whose height, 0.024, is 1.2 times the band.  python-control puts the last exit from
    the band at 8.01 s (within the paper's 8.5 s +- 0.85 s); the co-simulation, whose recorded
    samples at reproduce's refined step catch the spike lower, leaves the band for good after
    the 6 s echo.  The same response (within a third of the band everywhere), two numbers."""
    t, y = _loop(_eq19(1.5, 1e-3), 2.0, lambda t: 0.0, lambda t: 1.0, 50.0, dt=5e-4)
    assert _settling(t, y, 0.0, 50.0, 0.0, 1.0) == pytest.approx(8.01, abs=0.02)
    spike = np.max(np.abs(y[(t >= 7.9) & (t < 8.1)]))
    assert 0.02 < spike < 0.026
    info, tc, yc = _cosim(fmu_dir, tmp_path, "fig16", "MIMC-Tf1ms")
    assert np.max(np.abs(yc - np.interp(tc, t, y))[tc > 0.1]) < 0.007
    assert info.metrics["settling_time"] < 6.5
    assert info.reference_metrics["settling_time"] == pytest.approx(8.01, abs=0.02)


def test_the_table_says_which_reading_reaches_a_number_and_what_it_confirms():
    """Fake metrics (the table's logic only): the co-simulation values measured above."""
    from orchestration.paper import readings_table as RT

    def res(**runs):
        return {rn: {"metrics": m, "reference": ref} for rn, (m, ref) in runs.items()}

    results = {
        "fig17": res(**{"PID": ({"settling_time": 71.46}, {"settling_time": 71.46}),
                        "PID-ZN": ({"settling_time": 85.28}, {"settling_time": 85.28}),
                        "PID-rivera-whole": ({"settling_time": 69.47}, {"settling_time": 69.50})}),
        "fig16": res(**{"MIMC": ({"settling_time": 6.0}, {"settling_time": 6.0}),
                        "MIMC-Tf1ms": ({"settling_time": 5.66}, {"settling_time": 8.007}),
                        "MIMC-matched": ({"settling_time": 8.76}, {"settling_time": 8.73})}),
        "fig14": res(**{"SP-MIMC": ({"settling_time": 32.8, "stable": True}, {}),
                        "SP-MIMC-pade": ({"settling_time": 37.9, "stable": True}, {}),
                        "IMC": ({"stable": True}, {"stable": True}),
                        "IMC-n1": ({"stable": False}, {"stable": False})}),
    }
    rows = {(r["scenario"], r["paper_run"], r["quantity"]): r for r in RT.readings_rows(results)}
    r = rows[("fig17", "PID", "settling_time")]
    assert r["reached_by"] == ["PID-ZN"] and r["confirms"].startswith("match only")
    r = rows[("fig16", "MIMC", "settling_time")]
    assert r["reached_by"] == ["MIMC-matched"] and r["reference_only"] == ["MIMC-Tf1ms"]
    assert r["confirms"].startswith("match only")
    r = rows[("fig14", "IMC", "stable")]
    assert r["reached_by"] == ["IMC-n1"] and r["confirms"].startswith("match only")
    r = rows[("fig14", "SP-MIMC", "settling_time")]
    assert r["reached_by"] == ["SP-MIMC-pade"] and r["confirms"].startswith("confirms")
    text = "\n".join(RT.readings_table(list(rows.values())))
    assert "reference only: MIMC-Tf1ms" in text and "what it confirms" in text
