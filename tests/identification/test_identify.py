"""Identification from experiments (paper section 4): round trips through the PiezoActuator FMU,
the paper's own readings, bad data, the command line.

References are independent of the code under test: the paper's printed numbers, closed-form
relations of the model (eq. 26 fits s^2 + a1 s + a2, so on eq. 22 it must return D/M and K/M;
eq. 9: k = T/K, tau_prod = M/K, tau_sum = D/K) and a plain solve_ivp integration of eq. 22-25.
Noise: white Gaussian, standard deviation 0.5 % of each record's range, fixed seeds.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from orchestration import cli
from orchestration.components.params import as_overrides, read_params
from orchestration.identification import experiments as ex
from orchestration.identification.fit import (IdentificationError, Record, dahl_from_readings,
                                    identify_linear, identify_step, read_record,
                                    simulate_linear, write_record)

NOISE = 0.005  # 0.5 % of the range
EQ31 = {"M": 0.1828, "D": 190.154, "K": 119206.85, "T": 0.0336}
# a plant whose step response has the Fig. 7 characteristics: D/M = a1, K/M = a2 of eq. 27-28
# and T/K = 21.1 um / 75 V
_M7 = 0.1828
FIG7 = {"M": _M7, "D": 115.732 * _M7, "K": 1098859.58 * _M7,
        "T": 21.1e-6 / 75 * 1098859.58 * _M7}
LINEAR = {"hysteresis": False}


def rel(a, b):
    return abs(a / b - 1.0)


def normalized(p):
    return {"k": p["T"] / p["K"], "tau_prod": p["M"] / p["K"], "tau_sum": p["D"] / p["K"]}


def second_order(p):
    """What eq. 26 must return for eq. 22 without hysteresis (its step response is
    (T/M) / (s^2 + D/M s + K/M))."""
    return {"a1": p["D"] / p["M"], "a2": p["K"] / p["M"], "G_dc": p["T"] / p["K"]}


def reference_plant(t, u, p, hysteresis=True, a1=115.732, a2=1098859.58, b1=0.281 * 1098859.58,
                    b0=0.0, u_p=30.0):
    """x(t_n) of eq. 22-25 by solve_ivp, u[n] held over [t_n, t_n+1), from rest."""
    M, D, K, T = p["M"], p["D"], p["K"], p["T"]
    X = np.zeros(4)
    out = [0.0]
    for n in range(len(t) - 1):
        un = u[n]

        def f(_, X):
            x, v, p1, p2 = X
            s = np.sign(v)
            Fh = b1 * p1 + b0 * p2 * s if hysteresis else 0.0
            return [v, (T * un - D * v - K * x - Fh) / M, p2 * v,
                    -p1 * a2 * v - p2 * a1 * s * v + u_p * v]

        X = solve_ivp(f, (t[n], t[n + 1]), X, method="LSODA", rtol=1e-10,
                      atol=[1e-15, 1e-12, 1e-15, 1e-12]).y[:, -1]
        out.append(X[0])
    return np.array(out)


@pytest.fixture(scope="module")
def plant(fmu_package):
    return fmu_package("PiezoActuator")


@pytest.fixture(scope="module")
def paper_sines(plant):
    return ex.paper_sine_experiments(LINEAR, fmu=plant)


# ------------------------------------------------------------------ the paper's own readings
class TestPaperReadings:
    def test_eq27_28(self):
        # Fig. 7: peaks at 0.015 s and 0.021 s (t2 - t1 = 0.006 s is the period), heights 28.6
        # and 26.4 um, steady state 21.1 um, step 75 V, S0 = 0
        d = dahl_from_readings(t1=0.015, t2=0.021, H1=28.6, H2=26.4, Hs=21.1, step=75.0, S0=0.0)
        assert d["a1"] == pytest.approx(115.732, abs=5e-4)  # eq. 27, as printed
        assert d["period"] == pytest.approx(0.006)
        # eq. 28 by hand with the exact pi; the paper's 1098859.58 is what pi = 3.14 gives
        assert d["a2"] == pytest.approx(4 * math.pi ** 2 / 0.006 ** 2 + 115.732 ** 2 / 4,
                                        rel=1e-6)
        assert 4 * 3.14 ** 2 / 0.006 ** 2 + 115.732 ** 2 / 4 == pytest.approx(1098859.58,
                                                                              abs=0.01)
        assert rel(d["a2"], 1098859.58) < 1.1e-3
        # b1 = G_dc a2 with G_dc = 21.1/75 in um/V, printed as 0.281
        assert d["G_dc"] == pytest.approx(0.281, abs=5e-4)
        assert d["b1"] / d["a2"] == pytest.approx(21.1 / 75)
        assert d["b0"] == 0.0

    @pytest.mark.parametrize("kw, what", [
        (dict(t1=0.021, t2=0.015), "after the first"),
        (dict(H2=29.0), "no decaying oscillation"),
        (dict(H1=20.0), "no decaying oscillation"),
        (dict(step=0.0), "no excitation"),
        (dict(Hs=float("nan")), "not finite"),
    ], ids=["swapped-peaks", "growing", "no-overshoot", "zero-step", "nan"])
    def test_bad_readings(self, kw, what):
        args = dict(t1=0.015, t2=0.021, H1=28.6, H2=26.4, Hs=21.1, step=75.0)
        args.update(kw)
        with pytest.raises(IdentificationError, match=what):
            dahl_from_readings(**args)


# ------------------------------------------------------------------ step method round trips
class TestStepRoundTrip:
    @pytest.fixture(scope="class")
    def eq31_step(self, plant):
        return ex.step_experiment(75.0, duration=0.06, step=2e-5, parameters={**LINEAR, **EQ31},
                                  fmu=plant)

    @pytest.fixture(scope="class")
    def fig7_step(self, plant):
        return ex.step_experiment(75.0, duration=0.15, step=2e-5, parameters={**LINEAR, **FIG7},
                                  fmu=plant)

    def test_fmu_matches_independent_model(self, plant, eq31_step):
        """The data source itself: the FMU's step response (hysteresis on) against solve_ivp."""
        rec = ex.step_experiment(75.0, duration=0.02, step=2e-5, fmu=plant)
        xr = reference_plant(rec.time, rec.u, EQ31, hysteresis=True)
        assert np.max(np.abs(rec.x - xr)) < 1e-5 * np.ptp(xr)
        # the final value of Fig. 7: 21.1 um for 75 V
        assert eq31_step.x[-1] == pytest.approx(21.1e-6, rel=2e-3)

    @pytest.mark.parametrize("case, method", [("eq31", "fit"), ("eq31", "peaks"),
                                              ("fig7", "fit"), ("fig7", "peaks")])
    def test_noise_free(self, case, method, eq31_step, fig7_step):
        p, rec = (EQ31, eq31_step) if case == "eq31" else (FIG7, fig7_step)
        ref = second_order(p)
        r = identify_step(rec, method=method)
        assert rel(r.a1, ref["a1"]) < 1e-3
        assert rel(r.a2, ref["a2"]) < 1e-3
        assert rel(r.G_dc, ref["G_dc"]) < 1e-3
        # b1 convention: G_dc in um/V times a2 (the paper's 0.281 * a2)
        assert rel(r.b1, ref["G_dc"] * 1e6 * ref["a2"]) < 2e-3
        # S0 = 0 for a second-order step response: small against the rise rate Hs / t1
        assert abs(r.b0) * r.readings.t1 / (r.readings.Hs * 1e6) < 2e-3
        # the period from the readings is the damped period of the model
        wd = math.sqrt(ref["a2"] - ref["a1"] ** 2 / 4)
        assert rel(r.readings.t2 - r.readings.t1, 2 * math.pi / wd) < 1e-3

    @pytest.mark.parametrize("hysteresis", [False, True])
    def test_step_at_the_first_sample_from_rest(self, plant, hysteresis):
        """The form of Fig. 7 (and of the fig7 scenario's CSV): 75 V from the first sample,
        x at rest there.  The same readings as a step later in the record; S0 = b0 from the
        fitted response is 0 for the second-order step (the paper's b0 = 0)."""
        rec = ex.step_experiment(75.0, duration=0.06, step=2e-5, t_step=0.0,
                                 parameters={"hysteresis": hysteresis, **EQ31}, fmu=plant)
        assert np.ptp(rec.u) == 0.0 and rec.x[0] == 0.0
        ref = second_order(EQ31)
        for method in ("fit", "peaks"):
            r = identify_step(rec, method=method)
            assert r.readings.t_step == rec.time[0]
            tol = 2e-3 if hysteresis else 1e-3  # the Dahl force bends the response slightly
            assert rel(r.a1, ref["a1"]) < tol and rel(r.a2, ref["a2"]) < tol
            # |S0| small against the rise rate Hs/t1 (um/s against um/s)
            assert abs(r.b0) * r.readings.t1 / (r.readings.Hs * 1e6) < 2e-3
            if method == "fit" and not hysteresis:
                assert abs(r.b0) < 1e-6  # um/s: zero to round-off for the linear plant

    def test_negative_step(self, plant):
        rec = ex.step_experiment(-75.0, duration=0.15, step=2e-5, parameters={**LINEAR, **FIG7},
                                 fmu=plant)
        ref = second_order(FIG7)
        for method in ("fit", "peaks"):
            r = identify_step(rec, method=method)
            assert r.readings.step == -75.0
            assert rel(r.a1, ref["a1"]) < 1e-3 and rel(r.a2, ref["a2"]) < 1e-3
            assert rel(r.G_dc, ref["G_dc"]) < 1e-3

    def test_si_convention(self, eq31_step):
        r = identify_step(eq31_step, b1_units="m/V")
        ref = second_order(EQ31)
        assert rel(r.b1, ref["G_dc"] * ref["a2"]) < 2e-3

    @pytest.mark.parametrize("case, method", [("eq31", "fit"), ("fig7", "fit"),
                                              ("fig7", "peaks")])
    def test_with_noise(self, case, method, eq31_step, fig7_step):
        p, rec = (EQ31, eq31_step) if case == "eq31" else (FIG7, fig7_step)
        ref = second_order(p)
        r = identify_step(ex.add_measurement_noise(rec, NOISE, seed=7), method=method)
        assert rel(r.a1, ref["a1"]) < 0.02
        assert rel(r.a2, ref["a2"]) < 0.02
        assert rel(r.G_dc, ref["G_dc"]) < 0.02
        # S0 = 0: a slope from noisy samples is uncertain; it must agree with 0 within three of
        # its reported standard deviations
        assert abs(r.b0) < 3 * r.std["b0"]

    def test_peaks_cannot_see_eq31_second_peak_in_noise(self, eq31_step):
        """With eq. 31's damping the second peak is 0.04 % of Hs above it: lost in 0.5 % noise;
        the peak readings say so, the whole-record fit (above) still works."""
        with pytest.raises(IdentificationError, match="no oscillation"):
            identify_step(ex.add_measurement_noise(eq31_step, NOISE, seed=7), method="peaks")

    def test_hysteresis_bias_is_small(self, plant):
        """With the Dahl force on (paper defaults) the step still gives the mechanical
        second order to within a few 0.1 % (the force is ~0.1 % of K x in SI units)."""
        rec = ex.step_experiment(75.0, duration=0.06, step=2e-5, fmu=plant)
        r = identify_step(rec)
        ref = second_order(EQ31)
        for name in ("a1", "a2", "G_dc"):
            assert rel(getattr(r, name), ref[name]) < 5e-3, name


# ------------------------------------------------------------------ what a step record cannot give
def step_crb_half_width(p, step, duration, h, noise=NOISE):
    """Independent of the code under test: the Cramer-Rao 95 % half-width of a1 = D/M (relative)
    from a step record of eq. 22 without hysteresis, sampled every ``h`` s for ``duration`` s
    after a step of ``step`` V from rest, with white noise of ``noise`` times the range.  The
    model is scipy's step response of (S0 s + G U a2)/(s^2 + a1 s + a2) plus an offset, the five
    unknowns of eq. 26's fit; its Jacobian by central differences."""
    tau = np.arange(0.0, duration + h / 2, h)
    theta = np.array([p["D"] / p["M"], p["K"] / p["M"], p["T"] / p["K"] * step, 0.0, 0.0])

    def x(th):
        a1, a2, hs, s0, c = th
        den = [1.0, a1, a2]
        return (c + signal.lti([hs * a2], den).step(T=tau)[1]
                + s0 * signal.lti([1.0], den).impulse(T=tau)[1])

    base = x(theta)
    dth = np.maximum(np.abs(theta) * 1e-6, [0, 0, 0, 1e-6 * base.max() * 807.0,
                                             1e-6 * base.max()])
    J = np.column_stack([(x(theta + dth[i] * e) - x(theta - dth[i] * e)) / (2 * dth[i])
                         for i, e in enumerate(np.eye(5))])
    cov = np.linalg.inv(J.T @ J) * (noise * np.ptp(base)) ** 2
    return 1.959964 * math.sqrt(cov[0, 0]) / theta[0]


class TestStepIdentifiability:
    """identify step says, as identify sine does, when a record cannot give a parameter.

    Not identifiable: eq. 31 with D = 0.02 N.s/m (zeta = 7e-5, 1/sigma = 18 s) recorded for
    0.025 s (3.2 periods of 7.8 ms: long enough for the step method's own check).  Over the
    record the oscillation decays by 1 - exp(-sigma 0.025 s) = 0.14 % of its amplitude, below
    the 0.5 % sensor noise: a1 = 2 sigma cannot be told from 0 (the independent Cramer-Rao
    bound below gives +-199 %).  Identifiable: eq. 31 itself (zeta = 0.64), 0.06 s (the
    bound: +-0.6 %); and the same light damping recorded for 0.5 s (+-2 %)."""

    LIGHT = {**LINEAR, **EQ31, "D": 0.02}

    def _identify(self, plant, tmp_path, capsys, par, duration):
        rec = ex.step_experiment(75.0, duration=duration, step=2e-5, parameters=par, fmu=plant)
        data = write_record(tmp_path / "step.csv", rec)
        out = tmp_path / "p.json"
        rc = cli.main(["identify", "step", str(data), "-o", str(out)])
        err = capsys.readouterr().err
        # noise-free, b0 = S0 comes out 0 to round-off, of either sign: a negative one is
        # refused (exit 2, the last line names b0; the warnings come before it)
        if rc == 2:
            assert "'b0'" in err.strip().splitlines()[-1] and not out.exists(), err
            return identify_step(rec).to_json()["_meta"]["identifiability"], err
        assert rc == 0, err
        return json.loads(out.read_text())["_meta"]["identifiability"], err

    def test_too_short_to_show_the_decay_warns_about_a1(self, plant, tmp_path, capsys):
        crb = step_crb_half_width(self.LIGHT, 75.0, 0.025, 2e-5)
        assert crb > 0.5  # the record really cannot give a1 (independent bound)
        ident, err = self._identify(plant, tmp_path, capsys, self.LIGHT, 0.025)
        assert ident["identified"]["a1"] is False
        # the fit's own interval agrees with the independent bound
        assert ident["relative_ci95_half_width"]["a1"] == pytest.approx(crb, rel=0.2)
        assert all(ident["identified"][p] for p in ("a2", "b1", "b0")), ident
        lines = [ln for ln in err.splitlines() if "warning" in ln]
        assert len(lines) == 1, err
        assert lines[0].startswith("pza-cosim identify: warning: a1 = "), lines
        assert "not identified" in lines[0] and "too short to show the decay" in lines[0]
        assert f"+-{100 * ident['relative_ci95_half_width']['a1']:.3g} %" in lines[0]
        assert ident["warnings"] == [lines[0][len("pza-cosim identify: warning: "):]]

    @pytest.mark.parametrize("case", ["eq31", "light-long"])
    def test_an_identifying_record_does_not_warn(self, case, plant, tmp_path, capsys):
        par, duration = ({**LINEAR, **EQ31}, 0.06) if case == "eq31" else (self.LIGHT, 0.5)
        crb = step_crb_half_width(par, 75.0, duration, 2e-5)
        assert crb < 0.05
        ident, err = self._identify(plant, tmp_path, capsys, par, duration)
        assert "warning" not in err and ident["warnings"] == []
        assert all(ident["identified"].values()), ident
        assert ident["relative_ci95_half_width"]["a1"] == pytest.approx(crb, rel=0.2)
        assert ident["condition_number"] < 1e8


# ------------------------------------------------------------------ sine method round trips
class TestLinearRoundTrip:
    def test_zoh_simulation_matches_independent_model(self, paper_sines):
        rec = paper_sines[3]  # 10 Hz, 50 V
        p = normalized(EQ31)
        xs = simulate_linear(rec.time, rec.u, p["k"], p["tau_prod"], p["tau_sum"])
        assert np.max(np.abs(xs - rec.x)) < 1e-6 * np.ptp(rec.x)

    def test_paper_sines_noise_free(self, paper_sines):
        r = identify_linear(paper_sines)  # default scale: T fixed to 0.0336 N/V
        for name, value in normalized(EQ31).items():
            assert rel(getattr(r, name), value) < 1e-3, name
        for name, value in EQ31.items():
            assert rel(getattr(r, name), value) < 1e-3, name
        assert r.fixed == ("T", 0.0336)
        # the paper's experiment is weak on tau_prod: 0.5 % noise would give it > 1 % std,
        # while k stays near 0.01 %
        assert r.rel_std_at_noise["tau_prod"] > 0.01
        assert r.rel_std_at_noise["k"] < 1e-3

    def test_paper_sines_with_noise(self, paper_sines):
        noisy = [ex.add_measurement_noise(rec, NOISE, seed=i) for i, rec in enumerate(paper_sines)]
        r = identify_linear(noisy)
        ref = normalized(EQ31)
        # identifiable under T fixed: k -> K, tau_sum -> D
        assert rel(r.k, ref["k"]) < 0.02
        assert rel(r.tau_sum, ref["tau_sum"]) < 0.02
        assert rel(r.K, EQ31["K"]) < 0.02
        assert rel(r.D, EQ31["D"]) < 0.02
        # tau_prod (-> M) is not, and the result says so honestly: its error is within
        # three of its reported standard deviations, which exceed 1 %
        assert r.rel_std["tau_prod"] > 0.01
        assert rel(r.tau_prod, ref["tau_prod"]) < 3 * r.rel_std["tau_prod"]
        assert r.residual_rel == pytest.approx([NOISE] * 4, rel=0.1)

    def test_paper_sines_with_a_quieter_sensor(self, paper_sines):
        """At 0.05 % noise (7 nm on the 50 V records, a good capacitive or strain-gauge sensor)
        the paper's four sines give back all of M, D, K, T within 2 %."""
        quiet = 0.0005
        noisy = [ex.add_measurement_noise(rec, quiet, seed=20 + i)
                 for i, rec in enumerate(paper_sines)]
        r = identify_linear(noisy)
        for name, value in EQ31.items():
            assert rel(getattr(r, name), value) < 0.02, name

    @pytest.fixture(scope="class")
    def chirp(self, plant):
        return ex.chirp_experiment(1.0, 500.0, duration=0.5, vpp=50.0, step=1e-4,
                                   parameters=LINEAR, fmu=plant)

    def test_chirp_identifies_everything(self, chirp):
        r = identify_linear([chirp])
        for name, value in EQ31.items():
            assert rel(getattr(r, name), value) < 1e-3, name
        noisy = identify_linear([ex.add_measurement_noise(chirp, NOISE, seed=11)])
        for name, value in EQ31.items():
            assert rel(getattr(noisy, name), value) < 0.02, name
        assert noisy.rel_std_at_noise["tau_prod"] < 2e-3

    def test_step_record_identifies_everything(self, plant):
        rec = ex.step_experiment(75.0, duration=0.05, step=2e-5, parameters=LINEAR, fmu=plant)
        r = identify_linear([ex.add_measurement_noise(rec, NOISE, seed=5)])
        for name, value in EQ31.items():
            assert rel(getattr(r, name), value) < 0.02, name

    @pytest.mark.parametrize("name", ["M", "D", "K", "T"])
    def test_other_scales(self, name, chirp):
        r = identify_linear([chirp], fix=(name, EQ31[name]))
        assert r.fixed == (name, EQ31[name])
        for other, value in EQ31.items():
            assert rel(getattr(r, other), value) < 1e-3, other

    def test_hysteresis_bias(self, plant):
        """Paper defaults (hysteresis on) on the paper's sines: k and tau_sum within 0.1 %;
        tau_prod is biased by the Dahl force (about 1 %), which the linear model cannot
        represent."""
        r = identify_linear(ex.paper_sine_experiments(fmu=plant))
        ref = normalized(EQ31)
        assert rel(r.k, ref["k"]) < 1e-3
        assert rel(r.tau_sum, ref["tau_sum"]) < 1e-3
        assert rel(r.tau_prod, ref["tau_prod"]) < 0.05


# ------------------------------------------------------------------ bad data
def _good(n=200):
    t = np.linspace(0.0, 0.02, n)
    u = np.where(t > 0.001, 75.0, 0.0)
    return t, u, np.sin(t)


class TestBadData:
    @pytest.mark.parametrize("mutate, what", [
        (lambda t, u, x: (t[:5], u[:5], x[:5]), "too short"),
        (lambda t, u, x: (t, np.zeros_like(u), x), "no excitation"),
        (lambda t, u, x: (t, u, np.where(np.arange(len(x)) == 17, np.nan, x)),
         "column 'x' has 1 NaN/inf value.*row 17"),
        (lambda t, u, x: (t, np.where(np.arange(len(u)) == 3, np.inf, u), x),
         "column 'u' has 1 NaN/inf"),
        (lambda t, u, x: (np.concatenate([t[:50], t[49:-1]]), u, x),
         "time is not strictly increasing at row 50"),
        (lambda t, u, x: (t[::-1], u, x), "time is not strictly increasing"),
    ], ids=["short", "constant-u", "nan-x", "inf-u", "repeated-time", "reversed-time"])
    @pytest.mark.parametrize("method", ["step", "sine"])
    def test_record(self, mutate, what, method):
        rec = Record(*mutate(*_good()), name="bad")
        fn = identify_step if method == "step" else (lambda r: identify_linear([r]))
        with pytest.raises(IdentificationError, match=what):
            fn(rec)

    def test_no_oscillation(self, plant):
        over = {**LINEAR, **EQ31, "D": 4 * math.sqrt(EQ31["K"] * EQ31["M"])}  # zeta = 2
        rec = ex.step_experiment(75.0, duration=0.06, step=2e-5, parameters=over, fmu=plant)
        for method in ("fit", "peaks"):
            with pytest.raises(IdentificationError, match="no oscillation"):
                identify_step(rec, method=method)

    def test_step_record_too_short(self, plant):
        rec = ex.step_experiment(75.0, duration=0.008, step=2e-5, parameters={**LINEAR, **FIG7},
                                 fmu=plant)
        for method in ("fit", "peaks"):
            with pytest.raises(IdentificationError, match="too short|no oscillation"):
                identify_step(rec, method=method)

    def test_not_a_step(self, paper_sines):
        with pytest.raises(IdentificationError, match="not a single step"):
            identify_step(paper_sines[0])

    def test_missing_columns(self, tmp_path):
        p = tmp_path / "bad.csv"
        p.write_text("time,voltage,x\n0,0,0\n1,1,1\n")
        with pytest.raises(IdentificationError, match="missing column.*'u'"):
            read_record(p)

    def test_binary_file(self, tmp_path):
        p = tmp_path / "bad.csv"
        p.write_bytes(b"\xff\xfe\x00\x81binary")
        with pytest.raises(IdentificationError, match="not a CSV text file"):
            read_record(p)

    def test_not_numeric(self, tmp_path):
        p = tmp_path / "bad.csv"
        p.write_text("time,u,x\n0,0,0\n1,one,1\n")
        with pytest.raises(IdentificationError, match="line 3"):
            read_record(p)


# ------------------------------------------------------------------ command line
class TestCommandLine:
    def test_step(self, plant, tmp_path, capsys):
        rec = ex.step_experiment(75.0, duration=0.06, step=2e-5, parameters={**LINEAR, **EQ31},
                                 fmu=plant)
        data = write_record(tmp_path / "step.csv", rec)
        out = tmp_path / "params.json"
        assert cli.main(["identify", "step", str(data), "-o", str(out)]) == 0
        params = json.loads(out.read_text())
        assert set(params) == {"a1", "a2", "b1", "b0", "_meta"}
        ref = second_order(EQ31)
        assert rel(params["a1"], ref["a1"]) < 1e-3
        assert rel(params["a2"], ref["a2"]) < 1e-3
        assert "um/V" in params["_meta"]["b1_convention"]

    def test_sine(self, paper_sines, tmp_path):
        files = [str(write_record(tmp_path / f"{r.name}.csv", r)) for r in paper_sines]
        out = tmp_path / "sub" / "params.json"
        assert cli.main(["identify", "sine", *files, "-o", str(out)]) == 0
        params = json.loads(out.read_text())
        assert set(params) == {"M", "D", "K", "T", "_meta"}
        for name, value in EQ31.items():
            assert rel(params[name], value) < 1e-3, name
        meta = params["_meta"]
        assert "T fixed" in meta["scale_convention"]
        assert rel(meta["normalized"]["tau_sum"], normalized(EQ31)["tau_sum"]) < 1e-3
        assert "relative_std" in meta["confidence"]

    def test_sine_fix_k(self, paper_sines, tmp_path):
        files = [str(write_record(tmp_path / f"{r.name}.csv", r)) for r in paper_sines]
        out = tmp_path / "params.json"
        assert cli.main(["identify", "sine", *files, "-o", str(out), "--fix", "K=119206.85"]) == 0
        assert rel(json.loads(out.read_text())["T"], EQ31["T"]) < 1e-3

    @pytest.mark.parametrize("content, what", [
        ("time,u\n0,0\n", "missing column(s) 'x'"),
        ("time,u,x\n" + "".join(f"{i},0,{i}\n" for i in range(30)), "no excitation"),
        ("time,u,x\n" + "".join(f"{i},{i},{'nan' if i == 4 else i}\n" for i in range(30)),
         "NaN/inf"),
    ], ids=["missing-x", "constant-u", "nan"])
    @pytest.mark.parametrize("method", ["step", "sine"])
    def test_bad_data_exit_2(self, content, what, method, tmp_path, capsys):
        data = tmp_path / "d.csv"
        data.write_text(content)
        out = tmp_path / "params.json"
        assert cli.main(["identify", method, str(data), "-o", str(out)]) == 2
        err = capsys.readouterr().err
        assert what in err and "Traceback" not in err
        assert not out.exists()

    def test_constant_nonzero_u_is_a_step_for_step_only(self, tmp_path, capsys):
        # u = 5 V throughout: a step at the first sample for `identify step` (here x is a
        # ramp, not a step response: no oscillation), still no excitation for `sine`
        data = tmp_path / "d.csv"
        data.write_text("time,u,x\n" + "".join(f"{i},5,{i}\n" for i in range(30)))
        assert cli.main(["identify", "sine", str(data), "-o", str(tmp_path / "p.json")]) == 2
        assert "no excitation" in capsys.readouterr().err
        assert cli.main(["identify", "step", str(data), "-o", str(tmp_path / "p.json")]) == 2
        err = capsys.readouterr().err
        assert "no excitation" not in err and "Traceback" not in err and "oscillation" in err

    def test_readings_reproduce_eq27_28(self, tmp_path, capsys):
        """The paper's own readings of Fig. 7 give its printed eq. 27-28 (a2 with pi = 3.14,
        as printed; with the exact pi 4 pi^2/0.006^2 + a1^2/4 by hand)."""
        args = ["identify", "readings", "--t1", "0.015", "--t2", "0.021", "--H1", "28.6",
                "--H2", "26.4", "--Hs", "21.1", "--step", "75"]
        out = tmp_path / "p314.json"
        assert cli.main(args + ["--pi", "3.14", "-o", str(out)]) == 0
        p = json.loads(out.read_text())
        assert set(p) == {"a1", "a2", "b1", "b0", "_meta"}
        assert p["a1"] == pytest.approx(115.732, abs=5e-4)         # eq. 27 as printed
        assert p["a2"] == pytest.approx(1098859.58, abs=0.02)      # eq. 28 as printed
        assert p["b1"] / p["a2"] == pytest.approx(0.281, abs=5e-4)  # b1 = 0.281 a2
        assert p["b0"] == 0.0
        exact = tmp_path / "pexact.json"
        assert cli.main(args + ["-o", str(exact)]) == 0
        a1 = 2 / 0.006 * math.log(7.5 / 5.3)
        assert json.loads(exact.read_text())["a2"] == pytest.approx(
            4 * math.pi ** 2 / 0.006 ** 2 + a1 ** 2 / 4, rel=1e-12)
        assert json.loads(exact.read_text())["a2"] == pytest.approx(1099971.19, abs=0.01)
        # the readings are PiezoActuator parameters: --params of `run` accepts the file
        assert as_overrides(read_params(out)) == {f"plant.{k}": p[k] for k in ("a1", "a2", "b1",
                                                                              "b0")}

    @pytest.mark.parametrize("extra, what", [
        ([], "needs --step"), (["--step", "75", "--H2", "29"], "no decaying oscillation"),
        (["--step", "75", "--t2", "0.01"], "after the first"), (["--step", "0"], "zero"),
        (["--step", "75", "--pi", "0"], "pi"), (["--step", "75", "REC"], "takes no record"),
    ], ids=["missing", "growing", "swapped", "zero-step", "zero-pi", "record"])
    def test_bad_readings_exit_2(self, extra, what, tmp_path, capsys):
        args = ["identify", "readings", "--t1", "0.015", "--H1", "28.6", "--Hs", "21.1",
                "-o", str(tmp_path / "p.json")]
        defaults = {"--t2": "0.021", "--H2": "26.4"}
        for k, v in defaults.items():
            if k not in extra:
                args += [k, v]
        if "REC" in extra:  # a record given to `readings`
            extra = [e for e in extra if e != "REC"]
            args.insert(2, "rec.csv")
        assert cli.main(args + extra) == 2
        err = capsys.readouterr().err
        assert what in err and "Traceback" not in err
        assert not (tmp_path / "p.json").exists()

    def test_bad_fix_exit_2(self, tmp_path, capsys):
        t, u, x = _good()
        data = write_record(tmp_path / "d.csv", Record(t, u, x))
        assert cli.main(["identify", "sine", str(data), "-o", str(tmp_path / "p.json"),
                         "--fix", "Q=1"]) == 2
        assert "--fix" in capsys.readouterr().err


# ------------------------------------------------------------------ experiments module
class TestExperiments:
    def test_sine_record(self, paper_sines):
        assert [r.name for r in paper_sines] == ["sine_1Hz_10Vpp", "sine_1Hz_50Vpp",
                                                 "sine_10Hz_10Vpp", "sine_10Hz_50Vpp"]
        r = paper_sines[3]
        assert np.allclose(r.time, 1e-4 * np.arange(len(r.time)), rtol=0, atol=1e-15)
        assert np.allclose(r.u, 25.0 * (1 - np.cos(2 * np.pi * 10.0 * r.time)))
        assert r.u.min() == pytest.approx(0.0, abs=1e-9) and r.u.max() == pytest.approx(50.0)

    def test_csv_round_trip(self, paper_sines, tmp_path):
        rec = paper_sines[2]
        back = read_record(write_record(tmp_path / "r.csv", rec))
        assert np.array_equal(back.time, rec.time) and np.array_equal(back.x, rec.x)
        assert np.array_equal(back.u, rec.u)

    def test_noise_level(self, paper_sines):
        rec = paper_sines[1]
        noisy = ex.add_measurement_noise(rec, NOISE, seed=3)
        assert np.std(noisy.x - rec.x) == pytest.approx(NOISE * np.ptp(rec.x), rel=0.1)
        again = ex.add_measurement_noise(rec, NOISE, seed=3)
        assert np.array_equal(noisy.x, again.x)

    def test_hysteresis_loop_png(self, plant, tmp_path):
        recs = ex.paper_sine_experiments(fmu=plant)
        png = ex.plot_hysteresis_loop(recs, tmp_path / "loop.png")
        data = png.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
