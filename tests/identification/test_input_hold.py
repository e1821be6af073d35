"""identify sine: the input model of the record, and what the records cannot identify.

References are independent of the code under test: scipy's ``lsim`` (``interp=False`` holds
the input, ``interp=True`` interpolates it linearly), ``solve_ivp`` of the plant, the paper's
eq. 31 (the FMU's defaults) and the analytic bias of a hold assumed for a linear input.
"""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from orchestration import cli
from orchestration.engine.master.coupling import extrapolation_restarts
from orchestration.components.params import read_params
from orchestration.identification.fit import (IdentificationError, Record, identify_linear,
                                              normal_inverse, read_record, simulate_linear,
                                              write_record)

EQ31 = {"M": 0.1828, "D": 190.154, "K": 119206.85, "T": 0.0336}  # the paper's eq. 31
K_, TP, TS = EQ31["T"] / EQ31["K"], EQ31["M"] / EQ31["K"], EQ31["D"] / EQ31["K"]


def rel(a, b):
    return abs(a - b) / abs(b)


def plant_lti():
    return signal.lti([EQ31["T"]], [EQ31["M"], EQ31["D"], EQ31["K"]])


def lsim_record(t, u, interp=True, name="rec"):
    """x of eq. 31 for u linear between the samples (interp=True) or held (False)."""
    _, x, _ = signal.lsim(plant_lti(), u, t, interp=interp)
    return Record(t, u, x, name=name)


def sine(f=10.0, vpp=50.0, h=1e-3, stop=2.0):
    t = np.arange(0.0, stop + h / 2, h)
    return t, vpp / 2 * (1 - np.cos(2 * np.pi * f * t))


def chirp(h=1e-4, stop=0.5):
    t = np.arange(0.0, stop + h / 2, h)
    return t, 25.0 * (1 - np.cos(2 * np.pi * (t + 0.5 * 499.0 / stop * t ** 2)))


# ------------------------------------------------------------------ the simulation itself
class TestSimulation:
    A = np.array([[0.0, 1.0], [-1 / TP, -TS / TP]])
    B = np.array([[0.0], [K_ / TP]])

    @pytest.mark.parametrize("hold, interp", [("zoh", False), ("foh", True)])
    @pytest.mark.parametrize("x0", [(0.0, 0.0), (1e-7, 1e-4)])
    def test_matches_lsim(self, hold, interp, x0):
        t = np.arange(0.0, 0.05, 1e-3)
        u = 25 * (1 - np.cos(2 * np.pi * 10 * t)) + 10 * np.sin(2 * np.pi * 130 * t)
        sysc = signal.lti(self.A, self.B, [[1.0, 0.0]], [[0.0]])
        _, ref, _ = signal.lsim(sysc, u, t, X0=x0, interp=interp)
        got = simulate_linear(t, u, K_, TP, TS, *x0, hold=hold)
        assert np.max(np.abs(got - ref)) < 1e-12 * np.ptp(ref)

    def test_extrapolated_matches_an_ode_solution(self):
        """u continues the line through the last two samples (the first step: to the second)."""
        t = np.arange(0.0, 0.03, 1e-3)
        u = 25 * (1 - np.cos(2 * np.pi * 10 * t)) + 10 * np.sin(2 * np.pi * 130 * t)
        X, ref = np.array([1e-7, 1e-4]), [1e-7]
        for j in range(len(t) - 1):
            h = t[j + 1] - t[j]
            w = (u[1] - u[0]) / h if j == 0 else (u[j] - u[j - 1]) / h
            X = solve_ivp(lambda s, X: self.A @ X + self.B[:, 0] * (u[j] + w * (s - t[j])),
                          (t[j], t[j + 1]), X, method="DOP853", rtol=1e-12, atol=1e-18).y[:, -1]
            ref.append(X[0])
        got = simulate_linear(t, u, K_, TP, TS, 1e-7, 1e-4, hold="extrapolated")
        assert np.max(np.abs(got - np.array(ref))) < 1e-9 * np.ptp(ref)

    @pytest.mark.parametrize("hold", ["zoh", "foh"])
    def test_non_uniform_sampling_equals_the_uniform_path(self, hold):
        """Samples at irregular instants of a fine grid (the same input between them) give
        what the uniform path gives at those instants."""
        tc = np.arange(0.0, 0.05 + 1e-12, 1e-3)
        uc = 25 * (1 - np.cos(2 * np.pi * 10 * tc)) + 10 * np.sin(2 * np.pi * 130 * tc)
        tf = np.arange(0.0, 0.05 + 1e-12, 1e-4)
        uf = np.interp(tf, tc, uc) if hold == "foh" else np.r_[np.repeat(uc[:-1], 10), uc[-1]]
        sel = np.unique(np.r_[np.arange(0, len(tf), 10), np.arange(3, len(tf), 10)])
        fine = simulate_linear(tf, uf, K_, TP, TS, 1e-7, 1e-4, hold=hold)
        irregular = simulate_linear(tf[sel], uf[sel], K_, TP, TS, 1e-7, 1e-4, hold=hold)
        assert np.max(np.abs(fine[sel] - irregular)) < 1e-12 * np.ptp(fine)

    def test_strongly_overdamped_trial_points_stay_finite(self):
        """The closed form with cosh/sinh overflowed here and made the fit's Jacobian NaN."""
        t, u = sine()
        with np.errstate(all="raise"):
            for hold in ("zoh", "foh", "extrapolated"):
                x = simulate_linear(t, u, K_, 1e-14, 1e-2, hold=hold)
                assert np.all(np.isfinite(x))
                # tau_prod negligible: the first-order lag k / (tau_sum s + 1)
                _, ref, _ = signal.lsim(signal.lti([K_], [1e-2, 1.0]), u, t,
                                        interp=hold != "zoh")
                assert np.max(np.abs(x - ref)) < 1e-2 * np.ptp(ref)

    def test_unknown_hold(self):
        with pytest.raises(ValueError, match="zoh, foh, extrapolated"):
            simulate_linear(*sine(), K_, TP, TS, hold="triangle")


# ------------------------------------------------------------------ the input model matters
class TestInputModel:
    def test_foh_record_identified_with_foh(self):
        """The issue's case: a noise-free record of a linear input at 1 ms; D was 31 % low."""
        r = identify_linear([lsim_record(*sine())], input_hold="foh")
        for name, value in EQ31.items():
            assert rel(getattr(r, name), value) < 1e-2, name
        assert r.input_holds == ["foh"] and r.input_hold_sources[0].startswith("given")

    def test_foh_record_identified_with_zoh_is_biased_as_predicted(self):
        """Assuming a hold adds a half-sample delay, which the fit takes as damping: at 10 Hz
        (far below the resonance) D comes out low by K h / 2."""
        h = 1e-3
        r = identify_linear([lsim_record(*sine(h=h))], input_hold="zoh")
        expected = EQ31["D"] - EQ31["K"] * h / 2  # 130.55 N.s/m: 31 % low
        assert rel(r.D, expected) < 0.01
        assert rel(r.D, EQ31["D"]) > 0.25

    def test_zoh_record_identified_with_zoh(self):
        r = identify_linear([lsim_record(*sine(), interp=False)], input_hold="zoh")
        for name, value in EQ31.items():
            assert rel(getattr(r, name), value) < 1e-2, name

    def test_a_record_that_does_not_say_is_taken_as_foh(self, tmp_path):
        path = tmp_path / "r.csv"
        np.savetxt(path, np.c_[lsim_record(*sine()).time, sine()[1],
                               lsim_record(*sine()).x], delimiter=",", header="time,u,x",
                   comments="")
        r = identify_linear([read_record(path)])
        assert r.input_holds == ["foh"] and r.input_hold_sources[0].startswith("assumed")
        assert rel(r.D, EQ31["D"]) < 1e-2

    def test_write_record_keeps_the_hold(self, tmp_path):
        rec = lsim_record(*sine(), interp=False)
        rec.meta["input_hold"] = "zoh"
        back = read_record(write_record(tmp_path / "r.csv", rec))
        assert back.meta["input_hold"] == "zoh"
        assert json.loads((tmp_path / "r.json").read_text()) == {"input_hold": "zoh"}
        r = identify_linear([back])
        assert r.input_holds == ["zoh"] and rel(r.D, EQ31["D"]) < 1e-2


# ------------------------------------------------------------------ identifiability
class TestIdentifiability:
    def test_one_1hz_record_warns_about_m(self):
        r = identify_linear([lsim_record(*sine(f=1.0))], input_hold="foh")
        assert not r.identified["M"] and r.identified["D"] and r.identified["K"]
        assert len(r.warnings) == 1 and r.warnings[0].startswith("M = "), r.warnings
        lo, hi = r.ci95["M"]
        assert lo < EQ31["M"] < hi and hi / lo > 100  # it says how little it knows

    def test_a_chirp_does_not_warn(self):
        r = identify_linear([lsim_record(*chirp())], input_hold="foh")
        assert r.warnings == [] and all(r.identified.values())
        for name, value in EQ31.items():
            lo, hi = r.ci95[name]
            assert lo <= value * (1 + 1e-9) and value * (1 - 1e-9) <= hi, name
            assert rel(getattr(r, name), value) < 1e-3, name
        assert r.rel_ci95["M"] < 0.05

    def test_the_interval_covers_the_truth_in_noise(self):
        """With sensor noise of the reference level (0.5 % of the range) the truth lies within
        the 95 % interval of D and K (seeded: one draw each)."""
        rng = np.random.default_rng(7)
        rec = lsim_record(*sine())
        rec.x = rec.x + rng.normal(0.0, 0.005 * np.ptp(rec.x), len(rec.x))
        r = identify_linear([rec], input_hold="foh")
        for name in ("D", "K"):
            lo, hi = r.ci95[name]
            assert lo < EQ31[name] < hi, (name, lo, hi)

    def test_condition_number_separates_rich_from_poor(self):
        poor = identify_linear([lsim_record(*sine(f=1.0))], input_hold="foh")
        rich = identify_linear([lsim_record(*chirp())], input_hold="foh")
        assert poor.condition_number > 100 * rich.condition_number


# ------------------------------------------------------------------ command line
def _csv(path, rec):
    np.savetxt(path, np.c_[rec.time, rec.u, rec.x], delimiter=",", header="time,u,x",
               comments="", fmt="%.17g")
    return str(path)


class TestCommandLine:
    def test_warning_and_intervals_written(self, tmp_path, capsys):
        data = _csv(tmp_path / "one.csv", lsim_record(*sine(f=1.0)))
        out = tmp_path / "p.json"
        assert cli.main(["identify", "sine", data, "-o", str(out)]) == 0
        err = capsys.readouterr().err
        assert "pza-cosim identify: warning: M = " in err and "95 % interval" in err, err
        assert "input hold foh assumed" in err
        meta = json.loads(out.read_text())["_meta"]
        ident = meta["identifiability"]
        assert ident["identified"]["M"] is False and ident["identified"]["D"] is True
        assert set(ident["ci95"]) >= {"M", "D", "K", "T"} and ident["warnings"]
        assert meta["input_hold"][data]["hold"] == "foh"
        assert set(read_params(out)) == {"M", "D", "K", "T"}  # run --params reads it

    def test_rich_record_no_warning(self, tmp_path, capsys):
        data = _csv(tmp_path / "chirp.csv", lsim_record(*chirp()))
        out = tmp_path / "p.json"
        assert cli.main(["identify", "sine", data, "-o", str(out), "--input-hold", "foh"]) == 0
        err = capsys.readouterr().err
        assert "warning" not in err and "assumed" not in err, err
        p = json.loads(out.read_text())
        for name, value in EQ31.items():
            assert rel(p[name], value) < 1e-3, name

    def test_input_hold_option(self, tmp_path, capsys):
        data = _csv(tmp_path / "held.csv", lsim_record(*sine(), interp=False))
        for hold, ok in (("zoh", True), ("foh", False)):
            out = tmp_path / f"{hold}.json"
            assert cli.main(["identify", "sine", data, "-o", str(out), "--input-hold",
                             hold]) == 0
            assert (rel(json.loads(out.read_text())["D"], EQ31["D"]) < 1e-2) == ok, hold
        capsys.readouterr()
        with pytest.raises(SystemExit) as exc:
            cli.main(["identify", "sine", data, "-o", str(tmp_path / "x.json"),
                      "--input-hold", "triangle"])
        assert exc.value.code == 2
        assert "--input-hold" in capsys.readouterr().err


    @pytest.mark.parametrize("method", ["step", "readings"])
    def test_input_hold_of_another_method_is_refused(self, method, tmp_path, capsys):
        data = _csv(tmp_path / "held.csv", lsim_record(*sine(), interp=False))
        out = tmp_path / "p.json"
        assert cli.main(["identify", method, data, "-o", str(out), "--input-hold", "zoh"]) == 2
        err = capsys.readouterr().err
        assert "--input-hold zoh applies to identify sine only" in err, err
        assert not out.exists()


def test_normal_inverse_keeps_the_direction_a_record_cannot_see():
    """(J^T J)^-1 against numpy's inv where J is well conditioned; a column scaled by 1e-9 (a
    parameter that hardly changes the residual, as M at 1 Hz) keeps its variance 1e18 times
    the unscaled one, where pinv(J^T J) cut it to 0; a zero column is unbounded."""
    J = np.random.default_rng(1).normal(size=(200, 3))
    assert np.allclose(normal_inverse(J), np.linalg.inv(J.T @ J), rtol=1e-12, atol=0)
    weak = J * [1.0, 1.0, 1e-9]
    ref = np.linalg.inv(J.T @ J)[2, 2] * 1e18
    assert normal_inverse(weak)[2, 2] == pytest.approx(ref, rel=1e-6)
    assert np.linalg.pinv(weak.T @ weak)[2, 2] < 1e-6 * ref  # what was used before
    zero = J * [1.0, 1.0, 0.0]
    d = np.diag(normal_inverse(zero))
    assert np.isinf(d[2]) and np.allclose(d[:2], np.diag(np.linalg.inv(J[:, :2].T @ J[:, :2])))


# ------------------------------------------------------------------ the project's own records
def _run(capsys, fmu_dir, tmp_path, extra=()):
    out = tmp_path / "run"
    rc = cli.main(["run", "sine", "--run", "10Hz-50Vpp", "--set", "plant.hysteresis=false",
                   "--out", str(out), "--fmu-dir", str(fmu_dir), *extra])
    assert rc == 0, capsys.readouterr().err
    capsys.readouterr()
    return out / "sine_10Hz-50Vpp.csv"


def test_the_sine_scenario_record_is_read_with_its_own_input_model(fmu_dir, tmp_path, capsys):
    """The run's provenance beside its CSV says linear+rates on a backward connection: the
    plant saw u continue the line through the last two samples.  Read so, the noise-free
    linear record gives eq. 31 back (D was 31 % low and M 14 % low under a hold)."""
    data = _run(capsys, fmu_dir, tmp_path)
    out = tmp_path / "p.json"
    assert cli.main(["identify", "sine", str(data), "-o", str(out)]) == 0
    capsys.readouterr()
    p = json.loads(out.read_text())
    for name, value in EQ31.items():
        assert rel(p[name], value) < 1e-2, name
    src = p["_meta"]["input_hold"][str(data)]
    assert src["hold"] == "extrapolated" and "sine_10Hz-50Vpp.json" in src["source"]
    assert "linear+rates" in src["source"] and "reference.y -> plant.u" in src["source"]


def test_a_zoh_run_is_read_as_held(fmu_dir, tmp_path, capsys):
    data = _run(capsys, fmu_dir, tmp_path, ["--coupling", "zoh"])
    rec = read_record(data)
    assert rec.meta["input_hold"] == "zoh"
    r = identify_linear([rec])
    for name, value in EQ31.items():
        assert rel(getattr(r, name), value) < 1e-2, name


def _exact_piecewise_linear(t, v, w):
    """x of eq. 31 from rest for u = v[n] + w[n] (t - t_n) on each [t_n, t_n+1): the exact
    map of each interval by scipy's expm of the augmented system (Van Loan), independent of
    fit.py's closed form."""
    from scipy.linalg import expm
    A = np.array([[0.0, 1.0], [-EQ31["K"] / EQ31["M"], -EQ31["D"] / EQ31["M"]]])
    B = np.array([0.0, EQ31["T"] / EQ31["M"]])
    X, out, cache = np.zeros(2), [0.0], {}
    for n in range(len(t) - 1):
        h = round(t[n + 1] - t[n], 15)
        if h not in cache:
            Z = np.zeros((4, 4))
            Z[:2, :2], Z[:2, 2], Z[2, 3] = A, B, 1.0  # states x, v, u, du/dt
            cache[h] = expm(Z * h)
        E = cache[h]
        X = E[:2, :2] @ X + E[:2, 2] * v[n] + E[:2, 3] * w[n]
        out.append(X[0])
    return np.array(out)


def test_a_jacobi_run_restarts_its_extrapolation_where_an_output_turns(fmu_dir, tmp_path,
                                                                      capsys):
    """Why a Jacobi record did not read as "extrapolated" (M 1.9 % low): Jacobi's jump test
    reads every connection's history, plant.x -> output.u1 too, and plant.x at its extremum
    (its differences: small, then more than 4 times larger) looks like a jump; the master then
    makes a predictor-corrector step (u held over two half steps, then the line through the
    values at t + h/2 and t + h), twice, 80 times in 2 s.  Replayed from the record's columns
    (extrapolation_restarts) with the sine's exact value at the middle, the plant's x is
    reproduced to round-off; without the restarts it is off by 5e-4 of the range."""
    data = _run(capsys, fmu_dir, tmp_path, ["--algorithm", "jacobi"])
    cols = np.genfromtxt(data, delimiter=",", names=True)
    t, u, x = cols["time"], cols["referencey"], cols["plantx"]
    pc = extrapolation_restarts(np.c_[u, x].tolist())
    assert pc[:3] == [0, 2, 3] and len(pc) == 81  # the first step, and 2 after each "jump"
    h = np.diff(t)
    v, w = u[:-1].copy(), np.r_[(u[1] - u[0]) / h[0], np.diff(u)[:-1] / h[1:]]
    plain = _exact_piecewise_linear(t, v, w)
    source = lambda tt: 25.0 * (1 - np.cos(2 * np.pi * 10.0 * tt))  # the run's SignalSource
    for n in pc:
        mid, end = source(t[n] + h[n] / 2), u[n + 1]
        v[n], w[n] = 2 * mid - end, 2 * (end - mid) / h[n]
    assert np.max(np.abs(_exact_piecewise_linear(t, v, w) - x)) < 1e-12 * np.ptp(x)
    assert np.max(np.abs(plain - x)) > 1e-4 * np.ptp(x)


def test_a_jacobi_run_is_read_as_extrapolated_with_its_restarts(fmu_dir, tmp_path, capsys):
    """The record read with the master's restarts (auto, from its provenance): eq. 31 back to
    0.001 %, what the other models reach on their noise-free records (docs/identification.md;
    measured: M 5e-6, D 4e-8, against the Gauss-Seidel record's 8e-9; before: M 1.9 % and D
    0.02 % low)."""
    data = _run(capsys, fmu_dir, tmp_path, ["--algorithm", "jacobi"])
    rec = read_record(data)
    assert rec.meta["input_hold"] == "extrapolated", rec.meta
    assert len(rec.meta["restarts"]) == 81
    r = identify_linear([rec])
    assert "restarted the extrapolation" in r.input_hold_sources[0]
    assert rel(r.M, EQ31["M"]) < 1e-5
    assert rel(r.D, EQ31["D"]) < 1e-6 and rel(r.K, EQ31["K"]) < 1e-6
    # written as a plain record, the restarts go with it
    again = read_record(write_record(tmp_path / "copy.csv", rec))
    assert again.meta["restarts"] == rec.meta["restarts"]
    assert identify_linear([again]).M == r.M


def test_a_run_whose_input_is_neither_asks(fmu_dir, tmp_path, capsys):
    """coupling 'linear' holds an extrapolated value over each step: no model of the three;
    the command says so and asks for --input-hold (bad input, nothing written)."""
    data = _run(capsys, fmu_dir, tmp_path, ["--coupling", "linear"])
    out = tmp_path / "p.json"
    assert cli.main(["identify", "sine", str(data), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--input-hold" in err and "'linear'" in err and "Traceback" not in err, err
    assert not out.exists()
    with pytest.raises(IdentificationError, match="--input-hold"):
        identify_linear([read_record(data)])
    assert identify_linear([read_record(data)], input_hold="zoh").input_holds == ["zoh"]


def test_a_run_csv_without_u_and_no_provenance_is_refused(tmp_path, capsys):
    data = tmp_path / "r.csv"
    with data.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "reference.y", "plant.x"])
        for i in range(30):
            w.writerow([i * 1e-3, math.sin(i), 1e-6 * math.sin(i)])
    assert cli.main(["identify", "sine", str(data), "-o", str(tmp_path / "p.json")]) == 2
    assert "missing column(s) 'u', 'x'" in capsys.readouterr().err
