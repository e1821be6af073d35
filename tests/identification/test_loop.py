"""``pza-cosim identify loop``: the steady Dahl law (law 1) fitted to a quasi-static x(u) record.

The records are made by the PiezoActuator core (``PiezoPlant``: x, v and the Dahl or Bouc-Wen
state integrated in time under a first-order hold of u), an implementation independent of the
fit's quasi-static model (the rest position solved sample by sample); the fitted parameters are
judged against the ones the record was made with, and the fitted law against the record by
that core again."""
import csv
import json

import numpy as np
import pytest

from orchestration import cli
from orchestration.components.params import read_params
from orchestration.identification import loop
from orchestration.paper import presets
from pza_fmu_src.core.plant import PiezoPlant

#: a law-1 stack unlike the fit's start (the realistic preset with a narrower, sharper loop)
TRUTH = dict(presets.load("realistic_actuator"))
TRUTH.update(b1=TRUTH["b1"] * 0.7, a1=TRUTH["a1"] * 1.3, b0=TRUTH["b0"] * 0.8)


def record(params, f, periods=3, steps=1000, vpp=100.0):
    """``(t, u, x)``: the core driven from rest by u = vpp/2 (1 - cos 2 pi f t), exact ramps."""
    h = 1.0 / (steps * f)
    t = np.arange(periods * steps + 1) * h
    u = 0.5 * vpp * (1.0 - np.cos(2.0 * np.pi * f * t))
    plant = PiezoPlant(**params)
    x = [plant.x]
    for k in range(len(t) - 1):
        plant.step(float(u[k]), h, float((u[k + 1] - u[k]) / h))
        x.append(plant.x)
    return t, u, np.array(x)


def write_csv(path, t, u, x, names=("time", "reference.y", "plant.x")):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(t, u, x):
            w.writerow([repr(float(v)) for v in row])
    return path


def test_recovers_known_steady_dahl_parameters(tmp_path, capsys):
    """A law-1 record at 0.01 Hz: the fit ends where the record was made.

    Tolerance: the fit's model is the rest position, the record lags it by the linear part
    (D/K = 1.6 ms: an opening of 2 pi f D/K = 1e-4 of the stroke at 0.01 Hz), and a1, a2, b1
    trade against each other along the loop, so that lag moves them by about 1.4 % at 0.01 Hz
    (14 % at 0.1 Hz, measured: it scales with f); 3 % and T (the slope, not traded) 1e-3."""
    t, u, x = record(TRUTH, f=0.01)
    data = write_csv(tmp_path / "law1.csv", t, u, x)
    out = tmp_path / "p.json"
    assert cli.main(["identify", "loop", str(data), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "converged" in text and "NOT" not in text and "reference.y" in text
    got = read_params(out)  # the PARAMS.json reader accepts what was written
    assert got["hysteresis_law"] == 1
    for k in ("M", "D", "K", "u_p"):
        assert got[k] == TRUTH[k]
    assert got["T"] == pytest.approx(TRUTH["T"], rel=1e-3)
    for k in ("a1", "a2", "b1", "b0"):
        assert got[k] == pytest.approx(TRUTH[k], rel=0.03), k
    meta = json.loads(out.read_text())["_meta"]
    assert meta["converged"] is True and meta["nfev"] >= 1
    assert meta["rms_residual"] < 2e-5 and meta["max_residual"] < 5e-5
    # the start was not already there
    start = loop.steady_start(u, x, {"K": TRUTH["K"]})
    assert abs(start["b1"] / TRUTH["b1"] - 1) > 0.05 and abs(start["a2"] / TRUTH["a2"] - 1) > 0.3


def test_fits_the_bouc_wen_stack_with_a_measured_residual():
    """The Bouc-Wen stack (law 2) is not law 1: the residual is the two laws' difference,
    3.5e-4 of the stroke rms (1.1e-3 at most) measured on this 0.1 Hz record.  The fitted law
    run by the core on the same drive follows the record to 1e-3 of the stroke."""
    bw = presets.load("bouc_wen_stack")
    t, u, x = record(bw, f=0.1)
    r = loop.identify_loop_record(u, x, max_samples=300)
    assert r["converged"] and not r["at_bound"]
    assert 1e-4 < r["rms_residual"] < 5e-4 and r["max_residual"] < 2e-3
    assert r["fitted_width"] == pytest.approx(r["measured_width"], abs=0.005)
    _, _, x_fit = record(r["parameters"], f=0.1)
    e = (x_fit - x) - np.mean(x_fit - x)
    assert np.sqrt(np.mean(e ** 2)) < 1e-3 * np.ptp(x)
    # x = 0 at rest (--zero rest): no shift to take, a smaller error in absolute terms (what a
    # compensator sees), though a larger one once the shift is removed
    rest = loop.identify_loop_record(u, x, max_samples=300, free_offset=False)
    assert rest["converged"] and abs(rest["offset_m"]) < 0.2 * abs(r["offset_m"])
    assert rest["rms_residual"] < np.hypot(r["rms_residual"], r["offset_m"] / r["stroke_m"])


def test_shipped_identified_preset_is_the_fit_of_the_stack():
    """bouc_wen_identified.json: law 1 made by identify loop, converged, its model running in
    the core reproduces the stack's loop (as above) and it keeps the stack's range."""
    data = json.loads(presets.path("bouc_wen_identified").read_text())
    assert data["_meta"]["converged"] is True and "identify loop" in data["_meta"]["source"]
    p = presets.load("bouc_wen_identified")
    assert p["hysteresis_law"] == 1 and presets.voltage_range("bouc_wen_identified") == (0, 100)
    _, u, x = record(presets.load("bouc_wen_stack"), f=0.1, steps=200)
    _, _, x_fit = record(p, f=0.1, steps=200)
    e = (x_fit - x) - np.mean(x_fit - x)
    assert np.sqrt(np.mean(e ** 2)) < 1e-3 * np.ptp(x)


@pytest.mark.parametrize("u,x,match", [
    (np.linspace(0, 100, 50), np.linspace(0, 3e-5, 50), "only rises"),
    (np.linspace(100, 0, 50), np.linspace(3e-5, 0, 50), "only falls"),
    (np.full(50, 5.0), np.linspace(0, 1e-6, 50), "constant"),
    (np.linspace(0, 100, 10), np.linspace(0, 3e-5, 10), "at least 20"),
    (np.r_[np.linspace(0, 100, 50), np.linspace(100, 95, 5)], np.zeros(55) + 1e-6, "common range"),
    (np.r_[np.linspace(0, 100, 25), np.linspace(100, 0, 25)], np.zeros(50), "x is constant"),
], ids=["rises", "falls", "u-constant", "few", "no-overlap", "x-constant"])
def test_a_record_without_a_loop_is_refused(tmp_path, capsys, u, x, match):
    path = write_csv(tmp_path / "bad.csv", np.arange(len(u)) * 0.1, u, x)
    out = tmp_path / "p.json"
    assert cli.main(["identify", "loop", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert match in err and str(path) in err and not out.exists()


def test_bad_values_and_columns_are_named(tmp_path, capsys):
    t, u, x = record(TRUTH, f=0.1, periods=1, steps=40)
    path = write_csv(tmp_path / "nan.csv", t, u, x)
    lines = path.read_text().splitlines()
    lines[7] = lines[7].split(",")[0] + ",nan," + lines[7].split(",")[2]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(loop.LoopError, match=r"line 8: reference.y = nan"):
        loop.read_loop(path)
    with pytest.raises(loop.LoopError, match=r"no displacement column 'x_m'"):
        loop.read_loop(path, x_column="x_m")
    other = write_csv(tmp_path / "cols.csv", t, u, x, names=("t", "volts", "pos"))
    with pytest.raises(loop.LoopError, match=r"none of the voltage columns.*--u-column"):
        loop.read_loop(other)
    ug, xg, cu, cx = loop.read_loop(other, u_column="volts", x_column="pos")
    assert (cu, cx) == ("volts", "pos") and np.array_equal(ug, u) and np.array_equal(xg, x)
    assert cli.main(["identify", "loop", str(path), "-o", str(tmp_path / "p.json")]) == 2
    assert "nan" in capsys.readouterr().err
    # a pza-cosim run CSV names the compensated voltage before the command
    comp = write_csv(tmp_path / "comp.csv", t, u, x, names=("reference.y", "compensator.u_c",
                                                             "plant.x"))
    assert loop.read_loop(comp)[2] == "compensator.u_c"


def test_thinning_keeps_every_reversal():
    u = np.r_[np.linspace(0, 100, 501), np.linspace(100, 0, 501)[1:], np.linspace(0, 60, 301)[1:]]
    x = u * 3e-7
    ut, xt = loop.thin(u, x, 50)
    assert len(ut) < 60 and ut.max() == 100.0 and ut[0] == 0.0 and ut[-1] == 60.0
    assert 0.0 in ut[1:-1]  # the minimum between the two rises


def test_parameters_outside_the_fmu_range_are_not_written(tmp_path, capsys, monkeypatch):
    """The fit's result goes through the PARAMS.json writer, which checks PiezoActuator's own
    ranges: a fit that came out with a1 < 0 (forced here) writes nothing and exits 2."""
    t, u, x = record(TRUTH, f=0.1, periods=1, steps=40)
    path = write_csv(tmp_path / "ok.csv", t, u, x)
    real = loop.identify_loop_record

    def broken(*args, **kwargs):
        r = real(*args, **dict(kwargs, max_nfev=1))
        r["parameters"]["a1"] = -1.0
        return r

    monkeypatch.setattr(loop, "identify_loop_record", broken)
    out = tmp_path / "p.json"
    assert cli.main(["identify", "loop", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "'a1' = -1.0" in err and "nothing was written" in err and not out.exists()
