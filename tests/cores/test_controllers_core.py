"""Controller cores (no FMI) against independent references built from the paper's formulas.

References are never taken from the code under test: the transfer functions are written here
with ``control.tf`` from eq. 1-21, and the zero-order-hold (ZOH) responses are computed two
independent ways:

* superposition of exact step responses (``control.forced_response`` with a constant input is
  exact, so a piecewise-constant input ``sum_j du_j 1(t - t_j)`` gives
  ``y_k = sum_j du_j s_{k-j}``, exact at the samples, not O(h));
* ``scipy.signal.lsim(..., interp=False)`` (ZOH integration).
"""
from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from pza_fmu_src.core.controllers import (IMCCore, MIMCCore, PIDCore, SmithPredictorCore,
                                          mimc_gains)
from pza_fmu_src.core.lti import LTI

# plant model of eq. 9
K, TP, TS, ALPHA = 2.8186e-7, 1.5334e-6, 1.5951e-3, 2.0
STEPS = [1e-4, 1e-3, 1e-2, 0.1]
S = control.tf("s")


def plant_tf():
    return control.tf([K], [TP, TS, 1.0])


def inputs(n, seed):
    """Piecewise-constant r and y (random walks) sampled at the communication points."""
    rng = np.random.default_rng(seed)
    r = np.cumsum(rng.normal(size=n)) * 1e-6
    y = np.cumsum(rng.normal(size=n)) * 1e-6
    return r, y


def zoh_superposition(sys, h, u):
    """Exact response at t_k = k h of ``sys`` to the input held at u_k over [t_k, t_k+1)."""
    n = len(u)
    t = h * np.arange(n)
    s = control.forced_response(sys, T=t, U=np.ones(n)).outputs  # exact: constant input
    du = np.diff(np.concatenate([[0.0], u]))
    return np.convolve(du, s)[:n]


def zoh_lsim(sys, h, u):
    num, den = control.tfdata(control.tf(sys))
    _, y, _ = scipy.signal.lsim((num[0][0], den[0][0]), u, h * np.arange(len(u)), interp=False)
    return y


def rel_err(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def run_core(core, r, y, h):
    out = []
    for rk, yk in zip(r, y):
        out.append(core.output(rk, yk))
        core.step(rk, yk, h)
    return np.array(out)


def eq19_gains(k, tp, ts, alpha, dT):
    """Kp, Ki, Kd, Kdd by expanding eq. 19 here: (0.5 dT s+1)(tp s^2+ts s+1)/(k (alpha+dT/2) s)."""
    num = np.convolve([0.5 * dT, 1.0], [tp, ts, 1.0])  # c3 s^3 + c2 s^2 + c1 s + c0
    kk = k * (alpha + 0.5 * dT)
    c3, c2, c1, c0 = num
    return {"Kdd": c3 / kk, "Kd": c2 / kk, "Kp": c1 / kk, "Ki": c0 / kk}


def pid_tf(Kp, Ki, Kd, Tf, Kdd=0.0):
    return Kp + Ki / S + Kd * S / (Tf * S + 1) + Kdd * S ** 2 / (Tf * S + 1) ** 2


# ------------------------------------------------------------------------ M-IMC gains (eq. 8, 19)
def test_mimc_gains_match_eq8_numbers():
    g = mimc_gains(K, TP, TS, ALPHA)
    assert g["Kp"] == pytest.approx(2829.6, abs=0.05)
    assert g["Ki"] == pytest.approx(1.774e6, abs=0.0005e6)
    assert g["Kd"] == pytest.approx(2.720, abs=0.0005)
    assert g["Kdd"] == 0.0


def test_mimc_matches_papers_printed_controller():
    # "(4.3389e-3 s^2 + 4.5134 s + 2829.59) / (1.5951e-3 s)", the text after eq. 10
    g = mimc_gains(K, TP, TS, ALPHA)
    den = 1.5951e-3
    assert g["Kd"] * den == pytest.approx(4.3389e-3, rel=2e-5)
    assert g["Kp"] * den == pytest.approx(4.5134, rel=2e-5)
    assert g["Ki"] * den == pytest.approx(2829.59, rel=2e-5)


@pytest.mark.parametrize("dT", [0.0, 0.5, 1.5, 2.0, 5.0])
def test_mimc_gains_match_eq19_formula(dT):
    g = mimc_gains(K, TP, TS, ALPHA, dT)
    ref = eq19_gains(K, TP, TS, ALPHA, dT)
    for name in ("Kp", "Ki", "Kd", "Kdd"):
        assert g[name] == pytest.approx(ref[name], rel=1e-13, abs=0.0), name


def test_mimc_filtered_realization_tends_to_eq19_at_low_frequency():
    # The proper realization differs from eq. 19 only through the fast Tf filters.
    dT, Tf = 2.0, 1e-4
    ideal = ((0.5 * dT * S + 1) * (TP * S ** 2 + TS * S + 1)) / (K * (ALPHA + 0.5 * dT) * S)
    core = MIMCCore(K, TP, TS, ALPHA, dT, Tf)
    sysd = core.lti.sys
    both = np.ones((2, 1))  # inputs (w_i, e) both fed with e: the unlimited controller
    real = control.ss(sysd.A, sysd.B @ both, sysd.C, sysd.D @ both)
    for w in (1e-2, 1e-1, 1.0, 10.0):
        a = complex(np.squeeze(real(1j * w)))
        b = complex(np.squeeze(ideal(1j * w)))
        assert abs(a - b) / abs(b) < 10 * Tf * w


# ------------------------------------------------------------------------ linear cores vs TF
CASES = {
    "pid": (lambda: PIDCore(2.0e5, 3.0e6, 40.0, 2e-3), lambda: pid_tf(2.0e5, 3.0e6, 40.0, 2e-3)),
    "pid_pi_only": (lambda: PIDCore(1.5e4, 2.0e5, 0.0, 0.0), lambda: pid_tf(1.5e4, 2.0e5, 0.0, 1.0)),
    "mimc_eq8": (lambda: MIMCCore(K, TP, TS, ALPHA, 0.0, 1e-4),
                 lambda: pid_tf(**{k: v for k, v in eq19_gains(K, TP, TS, ALPHA, 0.0).items()
                                   if k != "Kdd"}, Tf=1e-4)),
    "mimc_eq19_dT2": (lambda: MIMCCore(K, TP, TS, ALPHA, 2.0, 1e-4),
                      lambda: pid_tf(**eq19_gains(K, TP, TS, ALPHA, 2.0), Tf=1e-4)),
    "mimc_eq19_dT0.5_Tf1e-2": (lambda: MIMCCore(K, TP, TS, ALPHA, 0.5, 1e-2),
                               lambda: pid_tf(**eq19_gains(K, TP, TS, ALPHA, 0.5), Tf=1e-2)),
}


@pytest.mark.parametrize("h", STEPS, ids=lambda h: f"h={h:g}")
@pytest.mark.parametrize("case", list(CASES))
def test_pid_form_cores_equal_their_transfer_function_under_zoh(case, h):
    make_core, make_tf = CASES[case]
    r, y = inputs(300, seed=list(CASES).index(case))
    u = run_core(make_core(), r, y, h)
    sys = make_tf()
    e = r - y
    assert rel_err(u, zoh_superposition(sys, h, e)) <= 1e-6
    assert rel_err(u, zoh_lsim(sys, h, e)) <= 1e-6


def imc_tfs(n, alpha=ALPHA):
    """Fig. 1 reduced by hand: u/e = G_INV/(1 - G_f), y_model/e = G_f/(1 - G_f), e = r - y."""
    filt = (alpha * S + 1) ** n
    c = (TP * S ** 2 + TS * S + 1) / (K * (filt - 1))
    return control.minreal(c, verbose=False), control.minreal(1 / (filt - 1), verbose=False)


@pytest.mark.parametrize("h", STEPS, ids=lambda h: f"h={h:g}")
@pytest.mark.parametrize("n", [2, 3])
def test_imc_core_equals_fig1_transfer_functions_under_zoh(n, h):
    r, y = inputs(300, seed=7 + n)
    out = run_core(IMCCore(K, TP, TS, ALPHA, n), r, y, h)
    c_u, c_ym = imc_tfs(n)
    e = r - y
    for col, sys in ((0, c_u), (1, c_ym)):
        assert rel_err(out[:, col], zoh_superposition(sys, h, e)) <= 1e-6
        assert rel_err(out[:, col], zoh_lsim(sys, h, e)) <= 1e-6


@pytest.mark.parametrize("n", [2, 3])
def test_imc_realization_with_matched_plant_gives_gf(n):
    # Fig. 1 with G_PZA = model: y/r = G_f.  Close the loop of the core's own continuous
    # realization (inputs r, y) around the plant written here.
    sysd = IMCCore(K, TP, TS, ALPHA, n).lti.sys
    ctrl = control.ss(sysd.A, sysd.B, sysd.C[:1], sysd.D[:1], inputs=["r", "y"], outputs=["u"])
    plant = control.ss(plant_tf(), inputs=["u"], outputs=["y"])
    loop = control.interconnect([ctrl, plant], inplist=["r"], outlist=["y"])
    gf = 1 / (ALPHA * S + 1) ** n
    for w in (1e-3, 0.1, 0.5, 1.0, 3.0, 30.0):
        a = complex(np.squeeze(loop(1j * w)))
        b = complex(np.squeeze(gf(1j * w)))
        assert abs(a - b) <= 1e-6 * abs(b)


class HeldInputTrajectory:
    """Exact trajectory of an LTI system driven by a piecewise-constant input (test-side).

    Keeps the state at every breakpoint, so the output can be evaluated at any past time --
    which is how an exactly delayed signal is obtained here, independently of the core's buffer.
    """

    def __init__(self, sys):
        ss = control.ss(sys)
        self.A, self.B, self.C = ss.A, ss.B, ss.C
        self.t = [0.0]
        self.x = [np.zeros(self.A.shape[0])]
        self.u = []
        self._expm = {}

    def _propagate(self, x, u, dt):
        n, m = self.B.shape
        E = self._expm.get(dt)
        if E is None:
            M = np.zeros((n + m, n + m))
            M[:n, :n], M[:n, n:] = self.A * dt, self.B * dt
            E = self._expm[dt] = scipy.linalg.expm(M)
        return E[:n, :n] @ x + E[:n, n:] @ np.atleast_1d(u)

    def apply(self, u, h):
        """Hold ``u`` from the last breakpoint for ``h``."""
        self.u.append(u)
        self.x.append(self._propagate(self.x[-1], u, h))
        self.t.append(self.t[-1] + h)

    def at(self, tau):
        if tau <= 0.0:
            return 0.0  # at rest before the start
        j = int(np.searchsorted(self.t, tau, side="right")) - 1
        dt = tau - self.t[j]
        if dt <= 1e-12 * max(1.0, abs(tau)):  # at a breakpoint (up to rounding)
            x = self.x[j]
        else:
            x = self._propagate(self.x[j], self.u[j], dt)
        return float((self.C @ x)[0])


def test_imc_cosimulation_loop_with_matched_plant_converges_to_gf():
    # Co-simulated loop (controller output held over each step): y -> G_f step response as h -> 0.
    def loop(h, stop=12.0):
        core = IMCCore(K, TP, TS, ALPHA, 2)
        plant = HeldInputTrajectory(plant_tf())
        n = int(round(stop / h))
        ys = []
        for k in range(n + 1):
            yk = plant.at(k * h)
            ys.append(yk)
            u, _ = core.output(1.0, yk)
            core.step(1.0, yk, h)
            plant.apply(u, h)
        t = h * np.arange(n + 1)
        ref = control.step_response(1 / (ALPHA * S + 1) ** 2, T=t).outputs
        return float(np.max(np.abs(np.array(ys) - ref)))

    e_coarse, e_fine = loop(0.02), loop(0.005)
    assert e_fine < 5e-3            # close to G_f (unit step)
    assert e_fine < 0.5 * e_coarse  # and converging with the step


# ------------------------------------------------------------------------ Smith predictor
def test_smith_predictor_without_model_delay_is_mimc_exactly():
    r, y = inputs(400, seed=3)
    sp = SmithPredictorCore(K, TP, TS, ALPHA, 0.0, 1e-4)
    mimc = MIMCCore(K, TP, TS, ALPHA, 0.0, 1e-4)
    for k, (rk, yk) in enumerate(zip(r, y)):
        u_sp, y_pred = sp.output(rk, yk)
        assert y_pred == yk
        assert u_sp == mimc.output(rk, yk)
        sp.step(rk, yk, 1e-3, k * 1e-3)
        mimc.step(rk, yk, 1e-3)


def smith_reference(r, y, steps, delay, Tf=1e-4):
    """eq. 20-21 built here: controller sampled from its TF, delayed model by exact time shift."""
    g = eq19_gains(K, TP, TS, ALPHA, 0.0)
    c = control.ss(pid_tf(g["Kp"], g["Ki"], g["Kd"], Tf))
    xc = np.zeros(c.nstates)
    model = HeldInputTrajectory(plant_tf())
    out, t = [], 0.0
    for rk, yk, h in zip(r, y, steps):
        y_pred = yk + model.at(t) - model.at(t - delay)
        e = rk - y_pred
        u = float((c.C @ xc)[0] + c.D[0, 0] * e)
        out.append((u, y_pred))
        cd = control.c2d(c, h, "zoh")
        xc = cd.A @ xc + cd.B[:, 0] * e
        model.apply(u, h)
        t += h
    return np.array(out)


@pytest.mark.parametrize("delay,steps", [
    (0.37, "fixed0.1"), (0.5, "fixed0.01"), (0.0123, "fixed0.001"), (0.05, "variable"),
    (2.0, "variable")], ids=str)
def test_smith_predictor_matches_independent_construction(delay, steps):
    rng = np.random.default_rng(11)
    if steps == "variable":
        hs = rng.uniform(0.002, 0.03, size=200)
    else:
        hs = np.full(200, float(steps[5:]))
    r, y = inputs(200, seed=5)
    ref = smith_reference(r, y, hs, delay)
    sp = SmithPredictorCore(K, TP, TS, ALPHA, delay, 1e-4)
    got, t = [], 0.0
    for rk, yk, h in zip(r, y, hs):
        got.append(sp.output(rk, yk))
        sp.step(rk, yk, h, t)
        t += h
    got = np.array(got)
    assert rel_err(got[:, 0], ref[:, 0]) <= 1e-6
    assert rel_err(got[:, 1] - y, ref[:, 1] - y) <= 1e-6  # the predictor correction itself
    assert len(sp.buffer) <= delay / hs.min() + 3


@pytest.mark.parametrize("delay,h", [(0.5, 0.01), (0.537, 0.01), (2.0, 0.05)])
def test_smith_predictor_takes_matched_delay_out_of_the_loop(delay, h):
    # eq. 21: with plant = model and plant delay = model delay, the controller sees the
    # delay-free loop: its output equals the plain M-IMC's in the delay-free loop.
    n = int(round(20.0 / h))
    sp = SmithPredictorCore(K, TP, TS, ALPHA, delay, 1e-4)
    mimc = MIMCCore(K, TP, TS, ALPHA, 0.0, 1e-4)
    p_sp, p_free = HeldInputTrajectory(plant_tf()), HeldInputTrajectory(plant_tf())
    u_sp, u_free = [], []
    for k in range(n):
        t = k * h
        r = 1e-6 if t >= 0.1 else 0.0
        y1 = p_sp.at(t - delay)       # plant output through the transport delay
        u1, _ = sp.output(r, y1)
        sp.step(r, y1, h, t)
        p_sp.apply(u1, h)
        y2 = p_free.at(t)
        u2 = mimc.output(r, y2)
        mimc.step(r, y2, h)
        p_free.apply(u2, h)
        u_sp.append(u1)
        u_free.append(u2)
    assert rel_err(u_sp, u_free) <= 1e-6


# ------------------------------------------------------------------------ PID limits
def test_pid_without_active_limits_is_the_linear_controller():
    r, y = inputs(200, seed=9)
    free = run_core(PIDCore(2.0e5, 3.0e6, 40.0, 2e-3), r, y, 1e-3)
    wide = run_core(PIDCore(2.0e5, 3.0e6, 40.0, 2e-3, u_min=-1e6, u_max=1e6), r, y, 1e-3)
    assert np.max(np.abs(free)) < 1e6
    assert np.array_equal(free, wide)


def saturated_loop(anti_windup, h=0.01, stop=15.0):
    """PI on the plant 1/(s+1), |u| <= 1.5, unit set-point step: the integrator would wind up."""
    core = PIDCore(2.0, 4.0, 0.0, 0.0, u_min=-1.5, u_max=1.5, anti_windup=anti_windup)
    plant = HeldInputTrajectory(control.tf([1.0], [1.0, 1.0]))
    ys, us = [], []
    for k in range(int(round(stop / h))):
        yk = plant.at(k * h)
        u = core.output(1.0, yk)
        core.step(1.0, yk, h)
        plant.apply(u, h)
        ys.append(yk)
        us.append(u)
    t = h * np.arange(len(ys))
    outside = np.nonzero(np.abs(np.array(ys) - 1.0) > 0.02)[0]
    return t, np.array(ys), np.array(us), t[outside[-1] + 1]


def test_pid_output_respects_limits():
    for aw in (True, False):
        _, _, us, _ = saturated_loop(aw)
        assert us.max() <= 1.5 and us.min() >= -1.5
        assert us.max() == 1.5  # the limit was actually reached


def test_pid_anti_windup_recovers_faster_than_no_anti_windup():
    _, y_aw, _, ts_aw = saturated_loop(True)
    _, y_wu, _, ts_wu = saturated_loop(False)
    assert y_aw.max() < y_wu.max()          # less overshoot
    assert ts_aw < ts_wu                     # settles (2 %) earlier
    assert abs(y_aw[-1] - 1.0) < 1e-3        # and still reaches the set point


# ------------------------------------------------------------------------ state and errors
@pytest.mark.parametrize("make", [
    lambda: PIDCore(2.0e5, 3.0e6, 40.0, 2e-3, u_min=-3.0, u_max=3.0),
    lambda: MIMCCore(design_delay=2.0), lambda: IMCCore(filter_order=3),
    lambda: SmithPredictorCore(model_delay=0.0371)], ids=["pid", "mimc", "imc", "smith"])
def test_core_state_round_trip_through_json_is_exact(make):
    core = make()
    r, y = inputs(120, seed=2)
    run_core(core, r[:60], y[:60], 0.01)
    saved = json.dumps(core.get_state())
    first = run_core(core, r[60:], y[60:], 0.01)
    core.set_state(json.loads(saved))
    again = run_core(core, r[60:], y[60:], 0.01)
    assert np.array_equal(first, again)



@pytest.mark.parametrize("model_delay", [0.0371, 0.004], ids=["delay>h", "delay<h"])
def test_smith_predictor_state_with_rates_round_trips_exactly(model_delay):
    """With rate inputs the predictor's buffer holds each piece's ramp and model state; its
    flat saved form restores the continuation bit for bit (and the older nested form too)."""
    def run(core, r, y, dr, dy):
        out = []
        for k, (rk, yk, a, b) in enumerate(zip(r, y, dr, dy)):
            out.append(core.output(rk, yk))
            core.step(rk, yk, 0.01, 0.01 * k, a, b)
        return np.array(out)

    core = SmithPredictorCore(model_delay=model_delay)
    r, y = inputs(120, seed=5)
    dr, dy = np.gradient(r, 0.01), np.gradient(y, 0.01)
    run(core, r[:60], y[:60], dr[:60], dy[:60])
    state = core.get_state()
    assert any(state["buffer_ext"]) == (model_delay > 0.01)  # the rich entries are there
    saved = json.dumps(state)
    first = run(core, r[60:], y[60:], dr[60:], dy[60:])
    core.set_state(json.loads(saved))
    assert run(core, r[60:], y[60:], dr[60:], dy[60:]).tolist() == first.tolist()
    # the nested form of the earlier saved states
    n = len(core.controller.lti.x) + len(core.model.x)
    nested, j = [], 0
    for t, u, du, e in zip(state["buffer_t"], state["buffer_u"], state["buffer_du"],
                           state["buffer_ext"]):
        if e:
            nested.append([t, u, du, state["buffer_x0"][j * n:(j + 1) * n],
                           state["buffer_s"][2 * j], state["buffer_s"][2 * j + 1]])
            j += 1
        else:
            nested.append([t, u, du])
    older = {k: v for k, v in state.items() if not k.startswith("buffer_")}
    older["buffer"] = nested
    core.set_state(json.loads(json.dumps(older)))
    assert core.get_state() == state


@pytest.mark.parametrize("make,name,value", [
    (lambda: PIDCore(1.0, 0.0, 1.0, 0.0), "Tf", "0.0"),
    (lambda: PIDCore(1.0, 0.0, 1.0, -1.0), "Tf", "-1.0"),
    (lambda: PIDCore(u_min=2.0, u_max=1.0), "u_min", "2.0"),
    (lambda: MIMCCore(alpha=0.0), "alpha", "0.0"),
    (lambda: MIMCCore(k=0.0), "k", "0.0"),
    (lambda: MIMCCore(tau_prod=-1e-6), "tau_prod", "-1e-06"),
    (lambda: MIMCCore(design_delay=-1.0), "design_delay", "-1.0"),
    (lambda: MIMCCore(Tf=0.0), "Tf", "0.0"),
    (lambda: MIMCCore(alpha=math.nan), "alpha", "nan"),
    (lambda: IMCCore(filter_order=1), "filter_order", "1"),
    (lambda: IMCCore(filter_order=0), "filter_order", "0"),
    (lambda: SmithPredictorCore(model_delay=-0.1), "model_delay", "-0.1"),
    (lambda: SmithPredictorCore(tau_sum=0.0), "tau_sum", "0.0"),
], ids=lambda v: v if isinstance(v, str) else "")
def test_cores_reject_bad_parameters_naming_them(make, name, value):
    with pytest.raises(ValueError) as info:
        make()
    assert f"'{name}' = {value}" in str(info.value)


def test_pid_without_derivative_needs_no_filter():
    PIDCore(1.0, 2.0, 0.0, 0.0)  # Tf = 0 is fine when Kd = 0


def test_lti_first_order_step_is_exact():
    lti = LTI.from_tf([1.0], [1.0, 1.0])
    lti.advance([1.0], 1.0)
    assert lti.x[0] == pytest.approx(1.0 - math.exp(-1.0), rel=1e-14)


def test_tf2ss_is_scipys_bit_for_bit():
    """core.lti.tf2ss (written out to spare every FMU host scipy.signal's import) returns
    exactly what scipy.signal.tf2ss does, near-zero leading numerator terms included."""
    from scipy.signal import tf2ss as scipy_tf2ss

    from pza_fmu_src.core.lti import tf2ss

    rng = np.random.default_rng(7)
    cases = [([1.0], [1.0, 2.0]), ([3.0, 0.0], [1.0, 5.0]), ([2.0, 1.0, 0.5], [4.0, 3.0, 2.0]),
             ([1e-15, 2.0, 1.0], [1.0, 3.0, 2.0]), ([5e-15, 3e-15, 1.0], [2.0, 1.0, 7.0])]
    for n in range(1, 8):
        for m in range(0, n + 1):
            cases.append((rng.normal(size=m + 1) * 10.0 ** rng.uniform(-8, 8, m + 1),
                          rng.normal(size=n + 1) * 10.0 ** rng.uniform(-8, 8, n + 1)))
    import warnings
    for num, den in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # scipy's BadCoefficients on the tiny leads
            want = scipy_tf2ss(num, den)
        got = tf2ss(np.asarray(num, float), np.asarray(den, float))
        for w, g in zip(want, got):
            assert w.shape == g.shape and np.array_equal(w, g), (num, den)
