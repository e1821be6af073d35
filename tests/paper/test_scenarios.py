"""The paper's diagrams co-simulated with the built FMUs, against analytic results and the
monolithic references (hysteresis off, so that the references are exact)."""
import math

import numpy as np
import pytest

from orchestration.paper import diagrams as dg
from orchestration.paper import references as R
from orchestration.tools import report, reproduce, runner
from orchestration.components.catalogue import CATALOGUE
from orchestration.engine.master import simulate
from orchestration.paper.scenarios import PID_TUNING, SCENARIOS, UNIT, get

ALPHA = 2.0
LN50 = math.log(50.0)
LINEAR = {"plant.hysteresis": False}


def _descriptions(fmu_package):
    return {m: fmu_package(m).model_description for m in CATALOGUE}


@pytest.mark.parametrize("sid", list(SCENARIOS))
def test_every_run_is_a_valid_diagram_of_catalogue_fmus(sid, fmu_package):
    scn = get(sid)
    mds = _descriptions(fmu_package)
    for run in scn.run_names:
        system = scn.system(run)
        system.check(mds)
        names = {c.name for c in system.components}
        assert {"plant", "output"} <= names
        assert all(c.model in CATALOGUE for c in system.components)
        assert all(con.is_identity for con in system.connections)  # no arithmetic in the master
        if "controller" in names or sid.startswith("fig") and run != "open-loop":
            assert {"reference", "disturbance", "controller"} <= names
            pairs = {(c.src, c.dst) for c in system.connections}
            if "compensator" in names:  # a HysteresisCompensator between controller and plant
                assert {("controller.u", "compensator.u"),
                        ("compensator.u_c", "plant.u")} <= pairs
                pairs |= {("controller.u", "plant.u")}
            if "drive" in names:  # a stack copy around its bias: plant.u = bias + controller.u
                assert {("controller.u", "drive.u1"), ("bias.y", "drive.u2"),
                        ("drive.y", "plant.u")} <= pairs
                pairs |= {("controller.u", "plant.u")}
            assert {("reference.y", "controller.r"), ("output.y", "controller.y"),
                    ("controller.u", "plant.u"), ("disturbance.y", "output.u2")} <= pairs


def test_paper_runs_of_design_md():
    from orchestration.paper.scenarios.readings import is_reading

    def main(sid):  # the reading runs (orchestration/paper/scenarios/readings.py) come after the main runs
        return [r for r in get(sid).run_names if not is_reading(sid, r)]

    assert main("fig11") == get("fig11").run_names[:3] == ["PID", "IMC", "MIMC"]
    assert main("fig14") == get("fig14").run_names[:2] == ["SP-MIMC", "IMC"]
    assert main("fig17") == get("fig17").run_names[:4] == ["PID", "IMC", "MIMC", "SP-MIMC"]
    assert PID_TUNING["Kp"] > 0 and PID_TUNING["Ki"] > 0


def test_the_reading_runs_are_made_with_the_registry_not_appended_to_a_scenario():
    """readings.with_readings returns new scenarios: the figure modules' own scenarios keep
    their main runs only, and the registry's carry the readings after them (DESIGN.md:
    fig14, fig15, fig17 SP-MIMC-pade, fig17 MIMC-eq8); the realistic copies have none."""
    from orchestration.paper.scenarios import (fig11, fig13, fig14, fig15, fig16, fig17,
                                               readings)

    assert fig14.SCENARIO.run_names == ["SP-MIMC", "IMC"]
    assert get("fig14").run_names[2:] == ["SP-MIMC-pade", "IMC-n1"]
    assert {"SP-MIMC-pade", "MIMC-eq8"} <= set(get("fig17").run_names[4:])
    assert "SP-MIMC-pade" in get("fig15").run_names
    assert get("fig17-realistic").run_names == ["PID", "IMC", "MIMC", "SP-MIMC"]
    own = [m.SCENARIO for m in (fig11, fig13, fig14, fig15, fig16, fig17)]
    before = [s.run_names for s in own]
    again = {s.id: s for s in readings.with_readings(own)}
    assert [s.run_names for s in own] == before  # nothing given is changed
    assert all(again[s.id].run_names == get(s.id).run_names for s in own)
    with pytest.raises(ValueError, match="has a run of that name already"):
        readings.with_readings([get(i) for i in ("fig11", "fig13", "fig14", "fig15", "fig16",
                                                 "fig17")])
    with pytest.raises(ValueError, match="fig16"):
        readings.with_readings([fig14.SCENARIO])


def test_mimc_delay_free_unit_step_within_1e3_of_first_order(fmu_dir):
    s = dg.closed_loop("MIMC", reference=dg.step(UNIT), plant={"hysteresis": False})
    res = simulate(s, 6.0, 1e-3, fmu_dir=fmu_dir)
    y = res.get("output.y") / UNIT
    err = np.abs(y - R.mimc_unit_step(res.time, ALPHA))
    # after the plant's own transient (~5 ms, five steps) the loop is within 1e-3 ...
    assert err[res.time >= 5e-3].max() < 1e-3
    # ... while in the first steps the derivative kick Kd/Tf e(0) of the set-point step, which
    # lasts Tf = 0.1 ms in the continuous loop, is held by the plant for a whole step h = 1 ms
    # (zero-order hold of the co-simulation): a transient error of a few 1e-3
    assert err.max() < 5e-3


def test_fig11_mimc_settles_at_27_8(fmu_dir):
    info = runner.run("fig11", "MIMC", step=1e-2, stop=40.0, overrides=LINEAR,
                      fmu_dir=fmu_dir)
    assert info.metrics["settling_time"] == pytest.approx(20 + ALPHA * LN50, abs=0.2)
    # stop = 40 s is where fig11's quiet tail starts: no tail, no stability verdict (issue 24)
    assert info.metrics["stable"] is None
    assert "before its quiet tail starts at 40 s" in info.metrics["stability"]["why"]
    assert info.reference_metrics["max_abs_diff_units"] < 5e-3


def test_fig11_imc_order2_settles_near_31_7(fmu_dir):
    info = runner.run("fig11", "IMC", step=1e-2, stop=40.0, overrides=LINEAR,
                      fmu_dir=fmu_dir)
    # (1 + x) e^{-x} = 0.02 at x = 5.8335: 20 + 2 x = 31.67 s
    assert info.metrics["settling_time"] == pytest.approx(20 + 2 * 5.8335, abs=0.2)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_smith_predictor_exact_delay_is_the_delay_free_response_shifted(fmu_dir, algorithm):
    theta, h = 2.0, 1e-3
    sp = dg.closed_loop("SP-MIMC", controller={"model_delay": theta}, delay=theta,
                        reference=dg.step(UNIT), plant={"hysteresis": False})
    free = dg.closed_loop("MIMC", reference=dg.step(UNIT), plant={"hysteresis": False})
    a = simulate(sp, 8.0, h, fmu_dir=fmu_dir, algorithm=algorithm).get("output.y") / UNIT
    b = simulate(free, 6.0, h, fmu_dir=fmu_dir, algorithm=algorithm).get("output.y") / UNIT
    n = int(round(theta / h))
    assert np.abs(a[:n]).max() < 1e-3
    diff = np.abs(a[n:] - b)
    if algorithm == "jacobi":
        assert diff.max() < 1e-3
    else:
        # Gauss-Seidel hands the delay its input at t + h before the delay steps from t, and
        # the TransportDelay stores it as the sample at t: the delay is one step short, an
        # O(h) error largest right after the delay has elapsed (steep start of the response)
        assert diff[5:].max() < 1e-3


def test_fig14_imc_stability_agrees_with_the_delay_margin(fmu_dir):
    """The paper calls the IMC at 5 s unstable.  With the proper n = 2 filter its largest stable
    delay is 5.48 s (references), so at 5 s it is stable, and beyond it the run must be
    reported unstable."""
    scn = get("fig14")
    crit = R.delay_margin(scn.system("IMC", LINEAR))["critical_delay"]
    assert 5.0 < crit < 6.0
    ok = runner.run("fig14", "IMC", step=1e-2, overrides=LINEAR, fmu_dir=fmu_dir)
    assert ok.metrics["stable"] is True and ok.reference_metrics["stable"] is True
    bad = runner.run("fig14", "IMC", step=1e-2,
                     overrides={**LINEAR, "delay.delay": round(1.2 * crit, 1)},
                     fmu_dir=fmu_dir, with_reference=False)
    assert bad.metrics["stable"] is False


def test_uncompensated_mimc_at_5s_is_stopped_by_the_guard(fmu_dir):
    """The M-IMC without delay compensation (critical delay pi s) at 5 s: the guard stops it."""
    s = dg.closed_loop("MIMC", delay=5.0, disturbance=dg.pulse(UNIT, 20.0, 20.0),
                       plant={"hysteresis": False})
    res = simulate(s, 200.0, 1e-2, fmu_dir=fmu_dir, guard={"output.y": 50 * UNIT})
    assert res.verdict == "unstable" and res.error is None
    assert res.end_time < 200.0
    assert np.all(np.isfinite(res.get("output.y")))


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_master_converges_at_least_first_order(fmu_dir, algorithm):
    """M-IMC loop, unit step: error against the reference for h, h/2, h/4."""
    s = dg.closed_loop("MIMC", reference=dg.step(UNIT), plant={"hysteresis": False})
    ref = R.reference(s, 8.0, 1e-3)
    errs = []
    for h in (0.04, 0.02, 0.01):
        res = simulate(s, 8.0, h, fmu_dir=fmu_dir, algorithm=algorithm)
        errs.append(np.abs(res.get("output.y") - ref.at("output.y", res.time)).max() / UNIT)
    orders = [math.log2(e1 / e2) for e1, e2 in zip(errs, errs[1:])]
    assert min(orders) >= 0.9, (errs, orders)


def test_run_scenario_metrics_schema(fmu_dir):
    info = runner.run("fig15", "SP-MIMC", step=1e-2, overrides=LINEAR, fmu_dir=fmu_dir)
    m = info.metrics
    for key in ("settling_time", "overshoot", "stable", "iae", "windows"):
        assert key in m
    prov = info.provenance
    assert prov["step"] == 1e-2 and prov["algorithm"] == "gauss-seidel"
    assert prov["components"]["controller"]["guid"]
    assert prov["versions"]["fmpy"]
    # the exact-delay Smith predictor: 2 + alpha ln 50
    assert m["settling_time"] == pytest.approx(2 + ALPHA * LN50, abs=0.2)


def test_cli_list(capsys):
    from orchestration.cli import main

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for sid in SCENARIOS:
        assert sid in out


def test_cli_run_writes_csv_metrics_png_and_provenance(tmp_path, fmu_dir):
    import json

    from orchestration.cli import main

    out = tmp_path / "out"
    assert main(["run", "fig7", "--out", str(out), "--fmu-dir", str(fmu_dir),
                 "--set", "plant.hysteresis=false"]) == 0
    header = (out / "fig7_open-loop.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "plant.x" in header and "output.y" in header
    metrics = json.loads((out / "metrics.json").read_text())
    m = metrics["fig7"]["open-loop"]
    assert m["stable"] is True
    # T u / K of eq. 31, the linear final value (hysteresis off)
    assert m["final_value"] == pytest.approx(0.0336 * 75 / 119206.85, rel=1e-4)
    prov = json.loads((out / "fig7_open-loop.json").read_text())
    assert prov["parameters"]["plant.hysteresis"] is False
    assert (out / "fig7.png").is_file()


def test_sine_scenario_draws_the_loop_and_travels_the_dc_gain(tmp_path, fmu_dir):
    """Section 4's sinusoidal tests: at 1 Hz the plant (resonance ~130 Hz) is quasi-static, so
    the peak-to-peak travel is the DC gain T/K of eq. 31 times the peak-to-peak voltage."""
    scn = get("sine")
    info = runner.run(scn, "1Hz-50Vpp", tmp_path, fmu_dir=fmu_dir, with_reference=False)
    dc_gain = 0.0336 / 119206.85  # eq. 31, m/V
    assert info.metrics["x_peak_to_peak"] == pytest.approx(50.0 * dc_gain, rel=5e-3)
    png = report.plot_scenario(scn, {"1Hz-50Vpp": info}, tmp_path)
    assert png.name == "sine.png" and png.stat().st_size > 10_000


def test_reproduce_on_two_workers_writes_everything_and_equals_a_single_run(tmp_path, fmu_dir):
    """The main job's path: runs and their plots on a process pool, then metrics and report;
    a run's metrics equal the same run made alone in this process."""
    import json

    out = tmp_path / "out"
    reproduce.reproduce(out, scenarios=["fig13"], workers=2, fmu_dir=fmu_dir, progress=False)
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"fig13"} and set(metrics["fig13"]) == set(get("fig13").run_names)
    png = out / "fig13.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "fig13" in (out / "report.md").read_text()
    alone = runner.run("fig13", "MIMC", step=reproduce.reproduce_step(get("fig13")),
                       algorithm=reproduce.REPRODUCE_ALGORITHM, fmu_dir=fmu_dir)
    for key in ("settling_time", "overshoot", "iae", "final_value"):
        assert metrics["fig13"]["MIMC"][key] == alone.metrics[key], key
    assert metrics["fig13"]["MIMC"]["reference"]["max_abs_diff"] == \
        alone.reference_metrics["max_abs_diff"]
