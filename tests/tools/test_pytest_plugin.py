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


_BUILDER = """
import json, sys, time
from pathlib import Path
from orchestration.tools.pytest_plugin import build_missing
start = float(sys.argv[2])
while time.time() < start:
    time.sleep(0.005)
print(json.dumps(build_missing(Path(sys.argv[1]))))
"""


def test_two_processes_build_into_one_empty_folder_at_once(tmp_path):
    """What two pytest-xdist workers do with an empty --pza-fmu-dir: both start building at
    the same moment; one builds every FMU, the other waits for it and builds none."""
    import json
    import time
    import zipfile

    from orchestration.components.build import available_models

    out = tmp_path / "fmus"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in
                                        env.get("PYTHONPATH", "").split(os.pathsep) if p])
    start = str(time.time() + 3.0)
    procs = [subprocess.Popen([sys.executable, "-c", _BUILDER, str(out), start], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    done = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [e[-2000:] for _, e in done]
    built = [json.loads(o.strip().splitlines()[-1]) for o, _ in done]
    models = sorted(available_models())
    assert sorted(built, key=len) == [[], built[0] or built[1]]
    assert sorted(built[0] + built[1]) == models
    for m in models:
        with zipfile.ZipFile(out / f"{m}.fmu") as zf:
            assert zf.testzip() is None and "modelDescription.xml" in zf.namelist()
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"{m}.fmu" for m in models] + [plugin.BUILD_LOCK])


def test_concurrent_writers_of_one_fmu_never_share_a_temporary_file(tmp_path):
    """The FMU writer itself (what a build without the lock, e.g. two `pza-cosim build` into
    one folder, relies on): each writer has a temporary name of its own."""
    from concurrent.futures import ThreadPoolExecutor
    import zipfile

    from orchestration.components.build import write_fmu

    dest = tmp_path / "X.fmu"
    md = b'<fmiModelDescription guid="{0}"/>'

    def write(i):
        return write_fmu({"modelDescription.xml": md, "resources/x": bytes(200000) + bytes([i % 2])},
                         dest)

    with ThreadPoolExecutor(4) as pool:
        guids = list(pool.map(write, range(16)))
    assert len(set(guids)) == 2
    with zipfile.ZipFile(dest) as zf:
        assert zf.testzip() is None
    assert [p.name for p in tmp_path.iterdir()] == ["X.fmu"]
