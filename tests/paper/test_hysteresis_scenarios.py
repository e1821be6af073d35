"""Issue 14 outside the FMUs: the realistic preset, the hysteresis and compensation scenarios.

The loop widths are measured here from the recorded x(u) by an independent computation (each
branch binned on a voltage grid), not by the project's ``hysteresis_width``."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestration.paper import presets
from orchestration.paper.scenarios import get
from pza_fmu_src.core.plant import PiezoPlant


def width_by_bins(u, x, bins=50):
    """Largest |x_down - x_up| at equal u over the bins both branches fill, / ptp(x)."""
    u, x = np.asarray(u), np.asarray(x)
    du = np.gradient(u)
    edges = np.linspace(u.min(), u.max(), bins + 1)
    widest = 0.0
    for lo, hi in zip(edges[:-1], edges[1:]):
        up = (u >= lo) & (u < hi) & (du > 0)
        down = (u >= lo) & (u < hi) & (du < 0)
        if up.any() and down.any():
            widest = max(widest, abs(x[down].mean() - x[up].mean()))
    return widest / np.ptp(x)


def test_preset_ships_in_the_package_with_its_source():
    path = presets.path("realistic_actuator")
    data = json.loads(path.read_text())
    assert "Bouc-Wen" in data["_meta"]["source"] and "synthetic" in data["_meta"]["source"]
    params = presets.load("realistic_actuator")
    assert set(params) == {"M", "D", "K", "T", "a1", "a2", "b1", "b0", "u_p", "hysteresis_law"}
    assert params["hysteresis_law"] == 1  # the steady Dahl form (issue 23 item 3)
    PiezoPlant(**params)  # admissible
    bw = presets.load("bouc_wen_stack")
    assert bw["hysteresis_law"] == 2 and bw["T"] == pytest.approx(bw["K"] * bw["bw_d"])
    PiezoPlant(**bw)
    with pytest.raises(KeyError, match="realistic_actuator"):
        presets.path("no_such_preset")
    # package data of a non-editable install
    text = (Path(__file__).resolve().parents[2] / "pyproject.toml").read_text()
    assert '"orchestration.paper.presets" = ["*.json"]' in text


def test_realistic_actuator_is_a_30um_stack_with_10_to_15_percent_hysteresis():
    params = presets.load("realistic_actuator")
    plant = PiezoPlant(**params)
    h, f = 1e-3, 0.5
    n = int(round(2 / f / h))
    u = 50.0 * (1 - np.cos(2 * np.pi * f * h * np.arange(n)))
    x = []
    for uk in u:
        plant.step(float(uk), h)
        x.append(plant.x)
    u, x = u[n // 2:], np.array(x[n // 2:])
    assert 28e-6 <= np.ptp(x) <= 34e-6
    assert 0.10 <= width_by_bins(u, x) <= 0.15
    # the linear part alone at 0.5 Hz: phase lag well below 1 %
    lin = PiezoPlant(hysteresis=False, **params)
    xl = []
    for uk in 50.0 * (1 - np.cos(2 * np.pi * f * h * np.arange(n))):
        lin.step(float(uk), h)
        xl.append(lin.x)
    assert width_by_bins(u, np.array(xl[n // 2:])) < 0.01


def test_identify_loop_recovers_the_parameters_of_a_dahl_loop():
    """The fit of the preset, on a loop that eq. 22-25 itself made: it returns its parameters."""
    # the law-0 preset of issue 14 (eq. 22-25 as printed), typed here: identify_loop fits law 0
    base = {"M": 0.1828, "D": 190.154, "K": 119206.85, "T": 0.03590923672562471,
            "a1": 3193040.6249999977, "a2": 10489206.336453902, "b1": -814715071.2416737,
            "b0": 0.0, "u_p": 30.0}
    u = presets.drive(2, 60)
    x = presets.quasi_static_x(u, base)
    start = dict(base, T=base["T"] * 1.1, a1=base["a1"] * 0.8, a2=base["a2"] * 1.3,
                 b1=base["b1"] * 0.85)
    fit = presets.identify_loop(u, x, {k: base[k] for k in ("M", "D", "K", "u_p")}, [start])
    for name in ("T", "a1", "b1"):
        assert fit["parameters"][name] == pytest.approx(base[name], rel=2e-2), name
    assert fit["rms_residual"] < 1e-3


def test_cli_run_with_the_preset(tmp_path, fmu_dir):
    from orchestration.cli import main

    out = tmp_path / "out"
    assert main(["run", "fig7", "--preset", "realistic_actuator", "--stop", "0.005",
                 "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    prov = json.loads((out / "fig7_open-loop.json").read_text())
    assert prov["parameters"]["plant.b1"] == presets.load("realistic_actuator")["b1"]
    assert main(["run", "fig7", "--preset", "nope", "--out", str(out)]) == 2


def test_hysteresis_scenario_metrics_and_plot(tmp_path, fmu_dir):
    from orchestration.tools import report, runner

    scn = get("hysteresis")
    assert scn.run_names == [f"{p}-{f:g}Hz" for p in ("paper", "realistic")
                             for f in (0.1, 1.0, 10.0)]
    runs = {}
    for name in ("paper-10Hz", "realistic-10Hz"):
        runs[name] = runner.run(scn, name, tmp_path, stop=0.3, fmu_dir=fmu_dir,
                                         with_reference=False)
    m = {k: v.metrics for k, v in runs.items()}
    # the paper's Dahl force is invisible: the loop is the linear part's phase lag
    assert m["paper-10Hz"]["hysteresis_width"] == pytest.approx(
        m["paper-10Hz"]["phase_lag_width"], abs=1e-3)
    assert m["realistic-10Hz"]["hysteresis_width"] > m["realistic-10Hz"]["phase_lag_width"] + 0.05
    import csv
    rows = list(csv.DictReader(open(runs["realistic-10Hz"].csv)))
    t = np.array([float(r["time"]) for r in rows])
    keep = t >= t[-1] - 0.1 + 1e-9
    u = np.array([float(r["reference.y"]) for r in rows])[keep]
    x = np.array([float(r["plant.x"]) for r in rows])[keep]
    assert m["realistic-10Hz"]["hysteresis_width"] == pytest.approx(width_by_bins(u, x),
                                                                   abs=0.02)
    png = report.plot_scenario(scn, runs, tmp_path)
    assert png.name == "hysteresis.png" and png.stat().st_size > 10_000


@pytest.mark.parametrize("run, f", [("paper-1Hz", 1.0), ("paper-10Hz", 10.0)])
def test_phase_lag_width_is_the_sine_of_the_linear_phase(run, f, fmu_dir):
    """With hysteresis off the x(u) loop of a sine is an ellipse whose width at equal u is
    sin(phi) of the travel, phi the phase lag of eq. 31 at f (python-control, the paper's
    M, D, K, T); the scenario's own step and coupling (first-order hold, 1000 steps a period,
    two periods) give it to 1e-3 (a hold at 1 ms added 2 pi f h / 2 = 0.031 at 10 Hz)."""
    import control

    from orchestration.tools import runner

    g = control.tf([0.0336], [0.1828, 190.154, 119206.85])  # eq. 31
    phi = -float(np.angle(control.evalfr(g, 2j * math.pi * f)))
    m = runner.run("hysteresis", run, None, fmu_dir=fmu_dir, with_reference=False).metrics
    assert m["phase_lag_width"] == pytest.approx(math.sin(phi), abs=1e-3)
    assert m["hysteresis_width"] == pytest.approx(math.sin(phi), abs=1e-3)
