"""The runner: one run's result object, the scenarios' own hooks (extra metrics, analyses,
explanations) and reproduce in one process."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from orchestration.cli import EXIT_UNSTABLE, main
from orchestration.tools import reproduce, runner
from orchestration.paper.scenarios import SCENARIOS, UNIT, get

LINEAR = {"plant.hysteresis": False}


def test_run_gives_a_result_object_with_data_and_a_light_copy(fmu_dir, tmp_path):
    r = runner.run("fig7", "open-loop", tmp_path, overrides=LINEAR, fmu_dir=fmu_dir)
    assert isinstance(r, runner.RunResult) and (r.scenario, r.run) == ("fig7", "open-loop")
    assert r.csv == tmp_path / "fig7_open-loop.csv" and r.csv.is_file()
    assert r.reference_csv.is_file() and r.csv.with_suffix(".json").is_file()
    # the co-simulation and the reference are both kept, on the same grid here (no delay)
    np.testing.assert_array_equal(r.time, r.result.time)
    assert np.max(np.abs(r.y - r.reference.at("output.y", r.time))) == pytest.approx(
        r.reference_metrics["max_abs_diff"], rel=1e-12)
    # eq. 31's static gain: T u / K, typed from the paper
    assert r.metrics["final_value"] == pytest.approx(0.0336 * 75 / 119206.85, rel=1e-4)
    assert r.provenance["components"]["plant"]["guid"]
    json.dumps(r.metrics), json.dumps(r.reference_metrics)  # JSON-safe as they are
    light = r.light()
    assert light.result is None and light.reference is None and light.metrics == r.metrics
    with pytest.raises(ValueError, match="fig7/open-loop: this copy keeps no data"):
        light.y


def test_an_fmu_error_is_an_error_naming_the_run(fmu_dir):
    with pytest.raises(RuntimeError, match=r"(?s)fig7/open-loop: .*parameter 'M' = -1.0"):
        runner.run("fig7", "open-loop", overrides={"plant.M": -1.0}, fmu_dir=fmu_dir,
                   with_reference=False)


def test_the_scenarios_extra_metrics_are_measured():
    """fig7's peaks on an analytic damped sine; the sine scenario's travel on a sine."""
    t = np.linspace(0.0, 0.05, 5001)
    wd, sigma = 2 * math.pi / 0.01, 100.0
    y = UNIT * (1 - np.exp(-sigma * t) * np.cos(wd * t))
    m = runner.measure(get("fig7"), t, y)
    assert m["peak_period"] == pytest.approx(0.01, abs=2e-5)
    assert len(m["peaks"]) == 3
    t = np.linspace(0.0, 2.0, 20001)
    m = runner.measure(get("sine"), t, 3e-6 * np.sin(2 * math.pi * t))
    assert m["x_peak_to_peak"] == pytest.approx(6e-6, rel=1e-6)
    assert "peaks" not in runner.measure(get("fig11"), t, 0 * t)


def test_analysis_is_per_scenario_and_the_explanation_quotes_it():
    facts = runner.analysis(["fig15"])
    assert set(facts["delay_margins"]) == {"M-IMC, design_delay = 2 s"}
    alt = facts["alternatives"]
    assert set(alt) == {"fig15 MIMC design_delay = 0"} | {
        f"fig15 MIMC Tf = {tf:g} s" for tf in (1e-4, 1e-3, 1e-2)}
    # the settling of the eq. 19 M-IMC does not depend on the derivative filter here
    ts = [alt[f"fig15 MIMC Tf = {tf:g} s"]["settling_time"] for tf in (1e-4, 1e-3, 1e-2)]
    assert max(ts) - min(ts) < 1e-3
    scn = get("fig15")
    m = {run: runner.measure(scn, *_first_order(scn.stop_time)) for run in scn.run_names}
    lines = scn.explain(m, facts)
    assert any(f"{ts[0]:.3f}" in line for line in lines)


def _first_order(stop):
    t = np.linspace(0.0, stop, 4001)
    return t, UNIT * (1 - np.exp(-t / 2.0))


@pytest.mark.parametrize("sid", [s for s in SCENARIOS if SCENARIOS[s].explain])
def test_every_explanation_reads_its_runs_without_the_analysis(sid):
    """An explanation gets the metrics of every run and may lack a fact (a partial report)."""
    scn = get(sid)
    m = {run: runner.measure(scn, *_first_order(scn.stop_time)) for run in scn.run_names}
    lines = scn.explain(m, {})
    # bullets, and the rows of a markdown table (with the blank lines around it)
    assert any(line.startswith("- ") for line in lines)
    assert all(line.startswith(("- ", "| ", "|---")) or line == "" for line in lines), lines


def test_reproduce_in_one_process_writes_metrics_report_and_plot(fmu_dir, tmp_path):
    done = reproduce.reproduce(tmp_path, scenarios=["fig7"], workers=1, fmu_dir=fmu_dir,
                            progress=False)
    r = done["results"]["fig7"]["open-loop"]
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["fig7"]["open-loop"]["final_value"] == r.metrics["final_value"]
    assert "windows" not in metrics["fig7"]["open-loop"]["reference"]
    report = (tmp_path / "report.md").read_text()
    assert "## fig7" in report and "21.1 um" in report
    assert (tmp_path / "fig7.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_scenario_coupling_applies_only_when_none_is_chosen():
    from orchestration.tools.runner import scenario_algorithm
    from orchestration.paper.scenarios import get

    sine, fig11 = get("sine"), get("fig11")
    assert sine.coupling == "linear+rates" and fig11.coupling is None
    assert scenario_algorithm(sine, "refined-step") == "refined-step:coupling=linear+rates"
    assert scenario_algorithm(sine, "gauss-seidel:order=feedthrough") == \
        "gauss-seidel:order=feedthrough,coupling=linear+rates"
    for chosen in ("gauss-seidel:coupling=zoh", "jacobi:coupling=linear"):
        assert scenario_algorithm(sine, chosen) == chosen
    assert scenario_algorithm(sine, "refined-step", coupling="linear") == "refined-step"
    with pytest.warns(DeprecationWarning, match="give coupling='linear'"):
        assert scenario_algorithm(sine, "refined-step", extrapolation="linear") == "refined-step"
    assert scenario_algorithm(sine, "variable-step") == "variable-step"  # takes no coupling
    assert scenario_algorithm(fig11, "refined-step") == "refined-step"


def test_runs_of_their_own_length_and_step():
    from orchestration.paper.scenarios import get

    scn = get("hysteresis")
    assert scn.stop_of("paper-10Hz") == pytest.approx(0.2)
    assert scn.step_of("paper-10Hz") == pytest.approx(1e-4)
    assert scn.stop_of("realistic-0.1Hz") == pytest.approx(20.0)
    assert get("fig11").stop_of("MIMC") == get("fig11").stop_time


def test_run_of_a_loop_the_guard_stops_exits_4_and_says_so(tmp_path, fmu_dir, capsys):
    """Issue 24 item 5: fig14's IMC with alpha = 0.5 s is far beyond its delay margin at 5 s;
    the guard stops it, the last line says UNSTABLE, metrics.json says where, exit 4."""
    rc = main(["run", "fig14", "--run", "IMC", "--set", "controller.alpha=0.5", "--step", "0.01",
               "--out", str(tmp_path), "--fmu-dir", str(fmu_dir)])
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == EXIT_UNSTABLE == 4
    assert "fig14/IMC UNSTABLE: stopped by the guard at t = " in out[-1] and "exit 4" in out[-1]
    m = json.loads((tmp_path / "metrics.json").read_text())["fig14"]["IMC"]
    assert m["verdict"] == "unstable" and m["stable"] is False and m["settling_time"] is None
    assert 20.0 < m["guard"]["stopped_at"] < 100.0 and "exceeds" in m["guard"]["reason"]
