"""The pytest plugin: its entry point, its fixtures and helpers, the example test file."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
import tomllib
import xml.etree.ElementTree as ET
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from orchestration.tools import check
from orchestration.tools import pytest_plugin as plugin

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "ci"


def _plugin_args():
    """``-p orchestration.tools.pytest_plugin`` unless the installed distribution registers it
    already (an editable install made before the entry point existed does not)."""
    registered = any(ep.value == "orchestration.tools.pytest_plugin"
                     for ep in entry_points(group="pytest11"))
    return [] if registered else ["-p", "orchestration.tools.pytest_plugin"]


def _pytest(args, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in
                                        env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider",
                           *_plugin_args(), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_the_plugin_is_a_pytest11_entry_point():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert data["project"]["entry-points"]["pytest11"] == {
        "pza_cosim": "orchestration.tools.pytest_plugin"}


def _run(fmu_dir, **item) -> plugin.SystemRun:
    spec = check.system_spec(item, fmu_dir)
    return plugin.SystemRun(spec, check.run_system(spec, fmu_dir, list(spec.recorded)), fmu_dir)


def test_helpers_pass_return_the_value_and_fail_readably(fmu_dir, tmp_path):
    run = _run(fmu_dir, scenario="fig11", run="MIMC", step=0.01)
    # 20 + alpha ln 50 (eq. 6 with a matched model, alpha = 2 s)
    value = plugin.assert_metric(run, "settling_time", min=27.7, max=27.95)
    assert value == pytest.approx(20 + 2 * math.log(50), abs=0.1)
    assert run.get("plant.x").shape == run.time.shape
    plot = tmp_path / "fail.png"
    with pytest.raises(AssertionError) as info:
        plugin.assert_metric(run, "settling_time", max=27.0, plot=plot)
    text = str(info.value)
    assert "settling_time" in text and "bound <= 27 s" in text and "measured 27.8" in text
    assert "fails on the monolithic reference too" in text
    assert "step 0.01 s" in text and str(plot) in text and plot.is_file()
    with pytest.raises(AssertionError, match=r"max \|\.\| .*\|\.\| <= 5e-07"):
        plugin.assert_signal(run, "plant.x", abs_max=5e-7, window=(20.0, 40.0))
    with pytest.raises(check.SpecError, match="not recorded"):
        plugin.assert_signal(run, "plant.v", max=1.0)
    with pytest.raises(ValueError, match="share a name"):
        plugin.assert_order([run, run], "settling_time")
    with pytest.raises(check.SpecError, match="step <= 0.001 s"):
        plugin.assert_metric(run, "overshoot", max=1.0, requires={"max_step": 0.001})


def test_the_example_test_file_passes(fmu_dir, tmp_path):
    """examples/ci/test_paper_claims.py through pytest, the plugin giving the fixtures."""
    res = _pytest([str(EXAMPLES / "test_paper_claims.py"), "-q", "--pza-fmu-dir", str(fmu_dir),
                   "--junitxml", str(tmp_path / "pytest.xml")], cwd=tmp_path)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    suite = ET.parse(tmp_path / "pytest.xml").getroot().find("testsuite")
    assert int(suite.get("tests")) >= 5 and suite.get("failures") == "0"


def test_a_failing_user_test_says_why_and_leaves_a_plot_beside_the_report(fmu_dir, tmp_path):
    (tmp_path / "test_user.py").write_text(textwrap.dedent('''
        def test_tight(pza_run, pza_check):
            run = pza_run("fig17", "IMC", step=0.1, algorithm="jacobi")
            pza_check.metric(run, "settling_time", min=74.0, max=76.0)
        '''))
    reports = tmp_path / "reports"
    res = _pytest(["test_user.py", "-q", "--pza-fmu-dir", str(fmu_dir),
                   "--junitxml", str(reports / "junit.xml")], cwd=tmp_path)
    assert res.returncode == 1, res.stdout[-3000:]
    assert "holds on the monolithic reference" in res.stdout  # fig17/IMC ref: 75.0 s
    assert "bound >= 74 s, <= 76 s" in res.stdout
    plots = list((reports / "pza-plots").glob("*.png"))
    assert len(plots) == 1 and "test_user.py_test_tight" in plots[0].name
