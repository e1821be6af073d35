"""Issue 14 outside the FMUs: the realistic preset, the hysteresis and compensation scenarios.

The loop widths are measured here from the recorded x(u) by an independent computation (each
branch binned on a voltage grid), not by the project's ``hysteresis_width``."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from orchestration.paper import presets
from orchestration.paper.scenarios import UNIT, get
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
    assert scn.run_names == [f"{p}-{f:g}Hz" for p in ("paper", "realistic", "bouc-wen")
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


# ====================================================================== issue 23 items 3, 7
def _csv(path):
    import csv

    rows = list(csv.DictReader(open(path)))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.mark.parametrize("run, quasi_static", [
    ("realistic-0.1Hz", lambda u: presets.quasi_static_steady(u, presets.load("realistic_actuator"))),
    ("bouc-wen-0.1Hz", lambda u: presets.bouc_wen_loop(u, **presets.BOUC_WEN_STACK))])
def test_the_stack_loops_close_and_open_10_to_15_percent(run, quasi_static, tmp_path, fmu_dir):
    """Both stack presets in the hysteresis scenario: the last period's loop closes (x back to
    where it started, < 1e-3 of the travel: not a ratchet), opens 10-15 % counter-clockwise
    (measured here by bins), and follows the quasi-static loop of the presets' own voltage-domain
    integrations (a 0.1 Hz sine is quasi-static: the linear lag is 0.1 %)."""
    from orchestration.tools import runner

    r = runner.run("hysteresis", run, tmp_path, fmu_dir=fmu_dir, with_reference=False)
    d = _csv(r.csv)
    last = d["time"] >= d["time"][-1] - 10.0 + 1e-9
    u, x = d["reference.y"][last], d["plant.x"][last]
    ptp = np.ptp(x)
    assert abs(x[-1] - x[0]) < 1e-3 * ptp
    assert 0.10 <= width_by_bins(u, x) <= 0.15
    assert r.metrics["closure"] < 1e-3 and 0.10 <= r.metrics["hysteresis_width"] <= 0.15
    # counter-clockwise: x falling above x rising at mid stroke
    half = len(u) // 2
    assert np.interp(50.0, u[half:][::-1], x[half:][::-1]) > np.interp(50.0, u[:half], x[:half])
    # the quasi-static loop: three periods from rest at 100 samples a period, its last period
    uq = presets.drive(2, 1000)
    xq = quasi_static(uq)[1000:]
    assert np.max(np.abs(np.interp(d["time"][last], 10.0 + 10.0 * np.arange(1001) / 1000,
                                   xq) - x)) < 0.01 * ptp


STACK_COPIES = [f"{b}-{s}" for s in ("realistic", "bouc-wen") for b in ("fig11", "fig13", "fig17")]


def test_the_stack_copies_are_made_from_their_base():
    from orchestration.paper.scenarios import SCENARIOS
    from orchestration.paper.scenarios.readings import is_reading

    assert {c for c in SCENARIOS if c.endswith(("-realistic", "-bouc-wen"))} == set(STACK_COPIES)
    for sid in STACK_COPIES:
        scn, base = get(sid), get(sid.split("-")[0])
        assert scn.in_reproduce == sid.endswith("-bouc-wen")
        assert scn.paper_numbers == base.paper_numbers
        assert scn.run_names == [r for r in base.run_names if not is_reading(base.id, r)]
        preset = presets.load("realistic_actuator" if "realistic" in sid else "bouc_wen_stack")
        for run in scn.run_names:
            s = scn.system(run)
            p = next(c for c in s.components if c.name == "plant").parameters
            c = next(c for c in s.components if c.name == "controller").parameters
            assert p["hysteresis_law"] == preset["hysteresis_law"]
            assert (c["u_min"], c["u_max"]) == (-50.0, 50.0)  # 0-100 V around the 50 V bias
            bias = next(c for c in s.components if c.name == "bias").parameters
            assert bias["amplitude"] + c["u_min"] == 0.0 and bias["amplitude"] + c["u_max"] == 100.0


def test_the_bouc_wen_operating_point_is_the_virgin_branch():
    """The Bouc-Wen stack starts at rest on its virgin branch at 50 V: x = d u - h(u) of the
    presets' RK2 voltage-domain integration from 0 V (independent of the exact solution the
    copies use)."""
    from orchestration.paper.scenarios.hysteresis import operating_point

    bw = presets.load("bouc_wen_stack")
    ref = presets.bouc_wen_loop(np.linspace(0.0, 50.0, 2001), **presets.BOUC_WEN_STACK)[-1]
    assert operating_point(bw, 50.0) == pytest.approx(ref, rel=1e-6)
    st = presets.load("realistic_actuator")
    assert operating_point(st, 50.0) == pytest.approx(st["T"] * 50.0 / st["K"], rel=1e-15)


def _linear_plant_run(sid, run, fmu_dir):
    """The base loop (no bias, no limits) with the preset's plant and hysteresis off."""
    from orchestration.engine.master import simulate
    from orchestration.paper.scenarios.common import PLANT_VARIATION

    base = get(sid.split("-")[0])
    p = presets.load("realistic_actuator" if "realistic" in sid else "bouc_wen_stack")
    if base.id == "fig13":
        for k, f in PLANT_VARIATION.items():
            p[k] *= f
    system = base.system(run).with_parameters(
        {**{f"plant.{k}": v for k, v in p.items()}, "plant.hysteresis": False})
    return simulate(system, base.stop_time, 0.02, algorithm="refined-step", fmu_dir=fmu_dir)


@pytest.mark.parametrize("sid", STACK_COPIES)
def test_a_stack_copy_works_inside_the_stack_range(sid, tmp_path, fmu_dir):
    """Each copy's M-IMC at reproduce's step: the plant receives 0-100 V only, the controller
    is at a limit less than 1 % of the run (fig11 on 0 V: 59.98 of 60 s), the loop starts at
    rest at its operating point, and with hysteresis off it is the paper's loop with the
    preset's plant exactly (superposition: the bias only shifts the operating point)."""
    from orchestration.paper.scenarios.hysteresis import _linear_overrides
    from orchestration.engine.master import simulate
    from orchestration.tools import runner

    scn = get(sid)
    r = runner.run(scn, "MIMC", tmp_path, step=0.02, algorithm="refined-step", fmu_dir=fmu_dir,
                   with_reference=False)
    d = _csv(r.csv)
    assert d["drive.y"].min() >= 0.0 and d["drive.y"].max() <= 100.0
    u = d["controller.u"][:-1]
    at = (u <= -50.0 + 1e-9) | (u >= 50.0 - 1e-9)
    frac = np.sum(np.diff(d["time"])[at]) / d["time"][-1]
    assert frac < 0.01
    assert r.metrics["time_at_limit_fraction"] == pytest.approx(frac, abs=1e-12)
    assert r.metrics["plant_u_min_V"] == pytest.approx(d["drive.y"].min())
    first = d["time"] < (20.0 if sid.startswith("fig11") else 0.0)
    assert np.all(np.abs(d["output.y"][first]) < 1e-12)  # at rest at the operating point
    # hysteresis on moves y by a fraction of the 1 um events, not by nothing
    assert 1e-3 * UNIT < r.metrics["hysteresis_error_rms"] < 0.3 * UNIT
    system = scn.system("MIMC")
    lin = simulate(system.with_parameters(_linear_overrides(system)), scn.stop_time, 0.02,
                   algorithm="refined-step", fmu_dir=fmu_dir)
    plain = _linear_plant_run(sid, "MIMC", fmu_dir)
    assert np.max(np.abs(np.asarray(lin.get("output.y")) - np.asarray(plain.get("output.y")))) \
        < 1e-6 * UNIT


def test_limit_metrics_reads_the_controller_limits_around_a_bias():
    """Synthetic record: 1 s at the lower limit -50 V and 0.5 s at +50 V out of 4 s."""
    from orchestration.paper.scenarios.hysteresis import limit_metrics

    system = get("fig11-bouc-wen").system("MIMC")
    t = np.linspace(0.0, 4.0, 401)
    u = np.where(t < 1.0, -50.0, np.where(t >= 3.5, 50.0, 0.0))

    class Rec:
        time = t

        def get(self, name):
            return {"controller.u": u, "drive.y": u + 50.0}[name]

    m = limit_metrics(system, Rec())
    assert m["controller_u_range_V"] == [-50.0, 50.0] and m["u_range_V"] == [0.0, 100.0]
    assert m["time_at_u_min_s"] == pytest.approx(1.0)
    assert m["time_at_u_max_s"] == pytest.approx(0.5, abs=0.011)
    assert (m["plant_u_min_V"], m["plant_u_max_V"]) == (0.0, 100.0)


def test_presets_plot_both_loops(tmp_path):
    png = presets.plot_realistic_loop(tmp_path / "loops.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 30_000


def test_reproduce_report_carries_the_loops_and_the_stack_tables(tmp_path, fmu_dir):
    """report.md and the self-contained report.html of ``reproduce``: the hysteresis plot and
    its loop table (the closure of every run as metrics.json has it), a stack copy's plot and
    its table beside the paper's numbers."""
    from orchestration.tools import reproduce

    reproduce.reproduce(tmp_path, scenarios=["hysteresis", "fig11-bouc-wen"], workers=1,
                        fmu_dir=fmu_dir, progress=False)
    md = (tmp_path / "report.md").read_text()
    html = (tmp_path / "report.html").read_text()
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    for sid in ("hysteresis", "fig11-bouc-wen"):
        assert f"![{sid}]({sid}.png)" in md
    assert html.count("data:image/png;base64,") >= 2
    assert "<th>closure (x end - start, last period)</th>" in html
    for run in get("hysteresis").run_names:
        closure = metrics["hysteresis"][run]["closure"]
        assert f"| {run} | " in md and f"{closure:.1e}" in md
    assert "<th>hysteresis error RMS [um]</th>" in html and "Suffers most" in html
    for run, paper in (("PID", 36.0), ("IMC", 31.0), ("MIMC", 28.0)):
        rms = metrics["fig11-bouc-wen"][run]["hysteresis_error_rms"] / UNIT
        assert f"| {run} | {paper} | " in md and f"{rms:.4f}" in md
