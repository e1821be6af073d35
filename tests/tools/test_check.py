"""``pza-cosim check``: spec errors (file, line, key) before anything runs, verdicts, JUnit XML,
exit codes, the coupling-or-regression diagnosis, the example spec of examples/ci/."""
from __future__ import annotations

import re
import math
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from orchestration.tools import check
from orchestration.tools.check import KeyLines, SpecError, load_spec
from orchestration.cli import main

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "ci"


def write(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text).lstrip("\n"))
    return path


# ====================================================================== key lines
def test_key_lines_tables_arrays_dotted_and_multiline():
    text = textwrap.dedent('''\
        step = 0.01            # line 1
        [[system]]             # 2
        scenario = "fig11"     # 3
        set = { "plant.M" = 0.2 }
        [system.windows]       # 5
        name = "a [b] {c}"     # 6
        [[system]]             # 7
        order = [              # 8
          "x", "y = 3",
        ]
        run = "MIMC"           # 11
        doc = """
        max = 3
        """
        'quoted.key' = 1       # 15
        ''')
    lines = KeyLines(text)
    assert lines.line(("step",)) == 1
    assert lines.line(("system", 0)) == 2
    assert lines.line(("system", 0, "scenario")) == 3
    assert lines.line(("system", 0, "set", "plant.M")) == 4  # inside an inline table: its key
    assert lines.line(("system", 0, "windows", "name")) == 6
    assert lines.line(("system", 1, "order")) == 8
    assert lines.line(("system", 1, "run")) == 11            # not fooled by the array's lines
    assert lines.line(("system", 1, "max")) == 7             # inside a string: not a key
    assert lines.line(("system", 1, "quoted.key")) == 15


# ====================================================================== spec errors
GOOD_SYSTEM = '''
[[system]]
scenario = "fig11"
run = "MIMC"
step = 0.05
'''

SPEC_ERRORS = [
    # (id, text after GOOD_SYSTEM, expected line, expected key, words in the message)
    ("unknown-top-key", "\nstepp = 1\n", 6, "stepp", ["unknown key", "step"]),
    ("unknown-assert-key", '\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "overshoot"\n'
     'maxx = 1\n', 9, "maxx", ["unknown key 'maxx'", "max"]),
    ("unknown-metric", '\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "settle"\nmax = 1\n',
     8, "metric", ["unknown metric", "settling_time"]),
    ("unknown-system", '\n[[assert]]\nsystem = "fig11/PID"\nmetric = "overshoot"\nmax = 1\n',
     7, "system", ["no system 'fig11/PID'", "fig11/MIMC"]),
    ("min-above-max", '\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "overshoot"\n'
     'max = 1\nmin = 2\n', 10, "min", ["greater than max"]),
    ("bound-not-a-number", '\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "overshoot"\n'
     'max = "small"\n', 9, "max", ["not a finite number"]),
    ("no-bound", '\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "overshoot"\n', 6, None,
     ["no bound"]),
    ("equals-on-a-number", '\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "overshoot"\n'
     'equals = true\n', 9, "equals", ["min/max"]),
    ("unknown-window", '\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "overshoot"\n'
     'window = "onset"\nmax = 1\n', 9, "window", ["no window 'onset'", "disturbance onset"]),
    ("unknown-signal-variable", '\n[[assert]]\nsystem = "fig11/MIMC"\nsignal = "plant.xx"\n'
     'max = 1\n', 8, "signal", ["instance 'plant'", "no variable 'xx'"]),
    ("unknown-signal-instance", '\n[[assert]]\nsystem = "fig11/MIMC"\nsignal = "plnt.x"\n'
     'max = 1\n', 8, "signal", ["no instance 'plnt'"]),
    ("signal-not-recorded", '\n[[assert]]\nsystem = "fig11/MIMC"\nsignal = "plant.v"\n'
     'max = 1\n', 8, "signal", ["not recorded", "plant.x"]),
    ("requires-smaller-step", '\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "overshoot"\n'
     'max = 1\nrequires = { max_step = 0.001 }\n', 10, "max_step",
     ["step <= 0.001 s", "0.05 s"]),
    ("requires-algorithm", '\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "overshoot"\n'
     'max = 1\nrequires = { algorithm = ["jacobi"] }\n', 10, "algorithm",
     ["jacobi", "gauss-seidel"]),
    ("tracking-without-tolerance", '\n[[assert]]\nsystem = "fig11/MIMC"\n'
     'signal = "output.y"\nexpected = "EXPECTED"\n', 6, None, ["needs 'tolerance'"]),
    ("tracking-column-missing", '\n[[assert]]\nsystem = "fig11/MIMC"\nsignal = "plant.x"\n'
     'expected = "EXPECTED"\ntolerance = 1e-8\n', 9, "expected", ["no column 'plant.x'"]),
    ("order-of-one", '\n[[assert]]\norder = ["fig11/MIMC"]\nmetric = "settling_time"\n', 7,
     "order", ["at least two"]),
    ("no-assertion", "\n", None, None, ["asserts nothing"]),
]


@pytest.mark.parametrize("tail, line, key, words", [c[1:] for c in SPEC_ERRORS],
                         ids=[c[0] for c in SPEC_ERRORS])
def test_spec_errors_name_file_line_and_key(tmp_path, fmu_dir, tail, line, key, words):
    (tmp_path / "expected.csv").write_text("time,output.y\n0,0\n1,0\n")
    path = write(tmp_path, GOOD_SYSTEM + tail.replace("EXPECTED", "expected.csv"))
    with pytest.raises(SpecError) as info:
        load_spec(path, fmu_dir=fmu_dir)
    err = info.value
    assert err.line == line, str(err)
    assert err.key == key, str(err)
    assert str(err).startswith(f"{path}:{line}:" if line else f"{path}:"), str(err)
    for word in words:
        assert word in str(err), str(err)


SYSTEM_ERRORS = [
    ("unknown-scenario", 'scenario = "fig99"\nrun = "MIMC"\n', 2, "scenario",
     ["unknown scenario 'fig99'", "fig11"]),
    ("unknown-run", 'scenario = "fig11"\nrun = "SP"\n', 3, "run", ["has no run 'SP'", "MIMC"]),
    ("unknown-instance", 'scenario = "fig11"\nrun = "MIMC"\nset = { "plnt.M" = 0.2 }\n', 4,
     "plnt.M", ["no instance 'plnt'"]),
    ("unknown-parameter", 'scenario = "fig11"\nrun = "MIMC"\n[system.set]\n"plant.K" = 1e5\n'
     '"plant.MM" = 0.2\n', 6, "plant.MM", ["has no variable 'MM'"]),
    ("bad-algorithm", 'scenario = "fig11"\nrun = "MIMC"\nalgorithm = "rk4"\n', 4, "algorithm",
     ["unknown algorithm 'rk4'", "jacobi"]),
    ("bad-step", 'scenario = "fig11"\nrun = "MIMC"\nstep = -0.1\n', 4, "step", ["must be > 0"]),
    ("both-kinds", 'scenario = "fig11"\nrun = "MIMC"\nssp = "x.ssp"\n', 1, None,
     ["exactly one"]),
    ("missing-ssp", 'ssp = "nowhere.ssp"\n', 2, "ssp", ["does not exist"]),
]


@pytest.mark.parametrize("body, line, key, words", [c[1:] for c in SYSTEM_ERRORS],
                         ids=[c[0] for c in SYSTEM_ERRORS])
def test_system_errors_name_file_line_and_key(tmp_path, fmu_dir, body, line, key, words):
    path = write(tmp_path, "[[system]]\n" + body + '\n[[assert]]\nsystem = "fig11/MIMC"\n'
                 'metric = "stable"\nequals = true\n')
    with pytest.raises(SpecError) as info:
        load_spec(path, fmu_dir=fmu_dir)
    err = info.value
    assert (err.line, err.key) == (line, key), str(err)
    for word in words:
        assert word in str(err), str(err)


def test_toml_syntax_error_has_its_line(tmp_path):
    path = write(tmp_path, '[[system]]\nscenario = "fig11"\nrun = MIMC\n')
    with pytest.raises(SpecError) as info:
        load_spec(path, check_fmus=False)
    assert info.value.line == 3 and "not valid TOML" in str(info.value)


def test_a_bad_spec_runs_nothing_and_exits_2(tmp_path, fmu_dir, monkeypatch, capsys):
    path = write(tmp_path, GOOD_SYSTEM + '\n[[assert]]\nsystem = "fig11/MIMC"\n'
                 'metric = "overshoot"\nmax = 1\n\n[[assert]]\nsystem = "fig11/MIMC"\n'
                 'metric = "iae"\nmax = 1\nmin = 2\n')

    def no_run(*args, **kwargs):  # pragma: no cover - the point is that it is not called
        raise AssertionError("a system ran although the spec is bad")

    monkeypatch.setattr(check, "run_system", no_run)
    monkeypatch.setattr(check, "run_check", no_run)
    assert main(["check", str(path), "--fmu-dir", str(fmu_dir)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:15:" in err and "'min'" in err and "[[assert]] #2" in err


# ====================================================================== runs and verdicts
def test_verdicts_junit_and_the_reference_diagnosis(tmp_path, fmu_dir, capsys):
    """fig11/MIMC settles at 20 + alpha ln 50 = 27.82 s (analytic, eq. 6 with a matched
    model): a bound of 27 s fails on the co-simulation and on the reference (the loop itself);
    fig17/IMC at 0.1 s with Jacobi settles late while its reference settles at the paper's
    75 s (a coupling error)."""
    spec = write(tmp_path, '''
        [[system]]
        scenario = "fig11"
        run = "MIMC"
        step = 0.01

        [[system]]
        name = "coarse IMC"
        scenario = "fig17"
        run = "IMC"
        step = 0.1
        algorithm = "jacobi"

        [[assert]]
        name = "analytic settling"
        system = "fig11/MIMC"
        metric = "settling_time"
        min = 27.72
        max = 27.92

        [[assert]]
        name = "too tight"
        system = "fig11/MIMC"
        metric = "settling_time"
        max = 27.0

        [[assert]]
        name = "paper's 75 s"
        system = "coarse IMC"
        metric = "settling_time"
        min = 74.0
        max = 76.0

        [[assert]]
        name = "window bound"
        system = "fig11/MIMC"
        signal = "output.y"
        window = [20.0, 40.0]
        min = 0.0
        max = 1.0e-6
        ''')
    junit = tmp_path / "out" / "check.xml"
    rc = main(["check", str(spec), "--fmu-dir", str(fmu_dir), "--junit", str(junit),
               "--workers", "0", "--plots", str(tmp_path / "plots")])
    out = capsys.readouterr().out
    assert rc == 1
    lines = {ln.split(":")[0].split(None, 1)[1]: ln for ln in out.splitlines()
             if ln.startswith(("PASS", "FAIL", "ERROR"))}
    assert lines["analytic settling"].startswith("PASS")
    assert lines["window bound"].startswith("PASS")
    assert lines["too tight"].startswith("FAIL")
    assert "fails on the monolithic reference too" in lines["too tight"]
    assert lines["paper's 75 s"].startswith("FAIL")
    assert "holds on the monolithic reference" in lines["paper's 75 s"]
    assert "coupling" in lines["paper's 75 s"]
    measured = float(lines["analytic settling"].split("measured ")[1].split()[0])
    assert measured == pytest.approx(20 + 2 * math.log(50), abs=0.1)

    suite = ET.parse(junit).getroot().find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("4", "2", "0")
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    assert cases["too tight"].find("failure") is not None
    assert cases["analytic settling"].find("failure") is None
    assert "bound <= 27 s" in cases["too tight"].find("failure").get("message")
    assert cases["too tight"].get("line") == "20"
    assert len(list((tmp_path / "plots").glob("*.png"))) == 2
    # GitLab's form: the failed case's plot named in its system-out
    for name in ("too tight", "paper's 75 s"):
        out_text = cases[name].find("system-out").text
        att = out_text.split("[[ATTACHMENT|")[1].split("]]")[0]
        assert Path(att).is_file() and Path(att).suffix == ".png"
    assert "[[ATTACHMENT|" not in cases["analytic settling"].find("system-out").text


def test_a_failed_run_is_an_error_and_exits_1(tmp_path, fmu_dir, capsys):
    spec = write(tmp_path, '''
        [[system]]
        scenario = "fig11"
        run = "PID"
        step = 0.05
        set = { "controller.u_min" = 1.0, "controller.u_max" = -1.0 }

        [[assert]]
        system = "fig11/PID"
        metric = "stable"
        equals = true
        ''')
    junit = tmp_path / "check.xml"
    assert main(["check", str(spec), "--fmu-dir", str(fmu_dir), "--junit", str(junit),
                 "--workers", "0"]) == 1
    out = capsys.readouterr().out
    assert "ERROR fig11/PID: run failed" in out and "u_min" in out
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite.get("errors") == "2"  # the run, and the assertion that needed it


def test_tracking_and_order_on_dask(tmp_path, fmu_dir):
    """The same spec on a Dask scheduler (a LocalCluster standing in for a remote one)."""
    distributed = pytest.importorskip("distributed")
    t = np.arange(0.0, 60.0001, 0.5)
    y = (np.where(t >= 20, np.exp(-(t - 20) / 2.0), 0)
         - np.where(t >= 40, np.exp(-(t - 40) / 2.0), 0))  # y = S d, S = alpha s/(alpha s + 1)
    np.savetxt(tmp_path / "expected.csv", np.column_stack([t, y * 1e-6]), delimiter=",",
               header="time,output.y", comments="")
    spec = write(tmp_path, '''
        step = 0.05
        [[system]]
        scenario = "fig11"
        run = "MIMC"
        [[system]]
        scenario = "fig11"
        run = "IMC"
        [[assert]]
        system = "fig11/MIMC"
        signal = "output.y"
        expected = "expected.csv"
        tolerance = 2e-8
        [[assert]]
        order = ["fig11/MIMC", "fig11/IMC"]
        metric = "settling_time"
        [[assert]]
        name = "reversed"
        order = ["fig11/IMC", "fig11/MIMC"]
        metric = "settling_time"
        ''')
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  silence_logs=40) as cluster:
        report = check.run_check(load_spec(spec, fmu_dir=fmu_dir),
                                 scheduler=cluster.scheduler_address)
    status = {o.assertion.name: o.status for o in report.outcomes}
    assert list(status.values()) == ["pass", "pass", "fail"], [check.format_outcome(o)
                                                               for o in report.outcomes]
    assert "dask" in report.executor
    rev = report.outcomes[2]
    assert rev.measured["fig11/IMC"] > rev.measured["fig11/MIMC"]


# ====================================================================== the examples
def test_the_example_spec_passes(tmp_path, fmu_dir, capsys):
    """examples/ci/paper_claims.toml: the paper's claims this project reproduces."""
    junit = tmp_path / "check.xml"
    assert main(["check", str(EXAMPLES / "paper_claims.toml"), "--fmu-dir", str(fmu_dir),
                 "--junit", str(junit)]) == 0, capsys.readouterr().out
    suite = ET.parse(junit).getroot().find("testsuite")
    assert int(suite.get("tests")) >= 10 and suite.get("failures") == "0"


def test_the_example_expectation_is_the_analytic_response(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_expected", EXAMPLES / "make_expected.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    fresh = mod.main(tmp_path / "expected.csv")
    assert fresh.read_text() == (EXAMPLES / "fig11_mimc_expected.csv").read_text()


@pytest.mark.parametrize("name", ["github-actions.yml", "gitlab-ci.yml"])
def test_the_ci_configurations_run_both_checks(name):
    yaml = pytest.importorskip("yaml")
    text = (EXAMPLES / name).read_text()
    data = yaml.safe_load(text)
    assert isinstance(data, dict) and data
    assert "pza-cosim check examples/ci/paper_claims.toml" in text
    assert "pytest examples/ci" in text and "--junit" in text


def test_an_ssp_system(tmp_path, fmu_dir, capsys):
    """An SSP archive (here exported by us) with windows of its own; its monolithic reference
    is found from the archive's components."""
    from orchestration.paper import scenarios
    from orchestration.engine import ssp

    ssp.export_ssp(scenarios.get("fig11").system("MIMC"), tmp_path / "loop.ssp", step=0.01,
                   stop_time=60.0, fmu_dir=fmu_dir)
    spec = write(tmp_path, '''
        [[system]]
        name = "exported"
        ssp = "loop.ssp"
        windows = [{ name = "onset", start = 20.0, end = 40.0, kind = "disturbance", size = 1e-6 }]
        quiet_from = 40.0

        [[assert]]
        name = "analytic settling"
        system = "exported"
        metric = "settling_time"
        min = 27.72
        max = 27.92

        [[assert]]
        name = "x opposes d"
        system = "exported"
        signal = "plant.x"
        window = [20, 40]
        max = 0.0
        min = -1.0e-6

        [[assert]]
        name = "too fast"
        system = "exported"
        metric = "settling_time"
        max = 27.0
        ''')
    assert main(["check", str(spec), "--fmu-dir", str(fmu_dir), "--workers", "0"]) == 1
    out = capsys.readouterr().out
    assert "PASS  analytic settling" in out and "PASS  x opposes d" in out
    assert "FAIL  too fast" in out and "fails on the monolithic reference too (27.8" in out
    assert "bound >= -1e-06 m, <= 0 m" in out  # the signal's unit from the FMU


def test_the_package_is_installed_with_its_subpackages():
    """Every folder of the source that is a package is found by the build's package search."""
    import tomllib

    from setuptools import find_packages

    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"]["find"]["include"]
    found = set(find_packages(str(ROOT), include=include))
    every = {".".join(p.parent.relative_to(ROOT).parts) for top in ("orchestration", "pza_fmu_src")
             for p in (ROOT / top).rglob("__init__.py")}
    assert "orchestration.tools.check" in found and every <= found, sorted(every - found)


def test_the_json_schema_knows_every_key_and_accepts_the_example():
    from orchestration.tools.check import (_ASSERT_KEYS, _REQUIRES_KEYS, _SYSTEM_KEYS, _TOP_KEYS,
                                     _WINDOW_KEYS, spec_schema)
    import tomllib

    schema = spec_schema()
    system = schema["properties"]["system"]["items"]
    assertion = schema["properties"]["assert"]["items"]
    assert set(schema["properties"]) == set(_TOP_KEYS)
    assert set(system["properties"]) == set(_SYSTEM_KEYS)
    assert set(system["properties"]["windows"]["items"]["properties"]) == set(_WINDOW_KEYS)
    assert set(assertion["properties"]) == set(_ASSERT_KEYS)
    assert set(assertion["properties"]["requires"]["properties"]) == set(_REQUIRES_KEYS)
    jsonschema = pytest.importorskip("jsonschema")
    example = tomllib.loads((EXAMPLES / "paper_claims.toml").read_text())
    jsonschema.validate(example, schema)
    example["assert"][0]["maxx"] = 1
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(example, schema)


def test_an_identified_plant_from_params_json(tmp_path, fmu_dir):
    """``params`` reads PARAMS.json of ``pza-cosim identify``; ``set`` wins over it; a bad file
    or an unknown parameter in it is an error at the ``params`` line."""
    (tmp_path / "plant.json").write_text('{"K": 125000.0, "M": 0.19, "_meta": {"how": "x"}}')
    (tmp_path / "bad.json").write_text('{"KK": 1.0}')
    (tmp_path / "broken.json").write_text('{"K": ')
    body = ('[[system]]\nscenario = "fig11"\nrun = "MIMC"\nparams = "{}"\n'
            'set = {{ "plant.M" = 0.2 }}\n\n[[assert]]\nsystem = "fig11/MIMC"\n'
            'metric = "stable"\nequals = true\n')
    spec = load_spec(write(tmp_path, body.format("plant.json")), fmu_dir=fmu_dir)
    assert spec.systems["fig11/MIMC"].set == {"plant.K": 125000.0, "plant.M": 0.2}
    for name, words in (("bad.json", "has no variable 'KK'"), ("broken.json", "not a JSON file"),
                        ("missing.json", "no such file")):
        with pytest.raises(SpecError) as info:
            load_spec(write(tmp_path, body.format(name)), fmu_dir=fmu_dir)
        assert (info.value.line, info.value.key) == (4, "params"), str(info.value)
        assert words in str(info.value)


# ====================================================================== issue 24: no verdict from too little data
def test_stable_on_too_short_a_tail_is_undecided_and_fails_with_the_reason(tmp_path, fmu_dir,
                                                                           capsys):
    """fig14's IMC with a 7 s delay (beyond its 5.5 s margin) grows slowly: with stop = 50 s
    the 5 s after quiet_from = 45 s cannot show it (it passed 'stable' before); the validator
    warns, and the assertion fails as undecided.  A diverging loop's reference is unstable
    too, and no settling time of it is quoted."""
    spec = write(tmp_path, '''
        [[system]]
        name = "short"
        scenario = "fig14"
        run = "IMC"
        step = 0.01
        stop = 50.0
        set = { "delay.delay" = 7.0 }

        [[system]]
        name = "diverging"
        scenario = "fig14"
        run = "IMC"
        step = 0.01
        set = { "delay.delay" = 12.0 }

        [[assert]]
        name = "short stable"
        system = "short"
        metric = "stable"
        equals = true

        [[assert]]
        name = "diverging settles"
        system = "diverging"
        metric = "settling_time"
        window = "disturbance end"
        max = 90.0
        ''')
    loaded = load_spec(spec, fmu_dir=fmu_dir)
    assert any("'short'" in w and "tail of 5 s" in w and "stop = 100 s" in w
               for w in loaded.warnings), loaded.warnings
    assert not any("'diverging'" in w for w in loaded.warnings)
    rc = main(["check", str(spec), "--fmu-dir", str(fmu_dir), "--workers", "0"])
    cap = capsys.readouterr()
    assert rc == 1
    assert "warning" in cap.err and "'short'" in cap.err
    lines = {ln.split(":")[0].split(None, 1)[1]: ln for ln in cap.out.splitlines()
             if ln.startswith(("PASS", "FAIL", "ERROR"))}
    assert lines["short stable"].startswith("FAIL")
    assert "undecided" in lines["short stable"] and "too short" in lines["short stable"]
    d = lines["diverging settles"]
    assert d.startswith("FAIL") and "measured not settled" in d
    assert "reference of diverging is unstable" in d and "growing tail" in d
    assert "fails on the monolithic reference too" not in d


def test_the_validator_warns_when_stop_cuts_an_asserted_window(tmp_path, fmu_dir):
    spec = write(tmp_path, '''
        [[system]]
        scenario = "fig11"
        run = "MIMC"
        stop = 30.0

        [[assert]]
        system = "fig11/MIMC"
        metric = "settling_time"
        max = 29.0
        ''')
    warnings = load_spec(spec, fmu_dir=fmu_dir).warnings
    assert len(warnings) == 1 and "cuts the window 'disturbance onset' [20, 40)" in warnings[0]


def test_progress_on_stderr_quiet_and_junit_times_once_per_system(tmp_path, fmu_dir, capsys):
    """Progress lines on stderr as each run ends (none with --quiet, anywhere on the line);
    in JUnit a system's run time is counted once, on the first assertion on it, so that the
    test cases add up to the suite's time instead of repeating the run for each assertion."""
    spec = write(tmp_path, '''
        [[system]]
        scenario = "fig11"
        run = "MIMC"
        step = 0.02
        stop = 45.0

        [[system]]
        scenario = "fig11"
        run = "IMC"
        step = 0.02
        stop = 45.0

        [[assert]]
        name = "first on MIMC"
        system = "fig11/MIMC"
        metric = "settling_time"
        max = 29.0

        [[assert]]
        name = "second on MIMC"
        system = "fig11/MIMC"
        metric = "overshoot"
        max = 5.0

        [[assert]]
        name = "first on IMC"
        system = "fig11/IMC"
        metric = "settling_time"
        max = 33.0
        ''')
    junit = tmp_path / "check.xml"
    assert main(["check", str(spec), "--fmu-dir", str(fmu_dir), "--junit", str(junit),
                 "--workers", "0"]) == 0
    err = capsys.readouterr().err
    assert "[1/2] co-simulation fig11/MIMC: ok" in err and "[2/2] co-simulation fig11/IMC" in err
    suite = ET.parse(junit).getroot().find("testsuite")
    t = {c.get("name"): float(c.get("time")) for c in suite.findall("testcase")}
    # the run's time (as the progress line prints it, to 0.1 s) is on its first assertion only;
    # relative to the run itself, so that a fast machine does not fail it
    printed = {m.group(1): float(m.group(2))
               for m in re.finditer(r"co-simulation (\S+): ok, ([0-9.]+) s", err)}
    for first, system in (("first on MIMC", "fig11/MIMC"), ("first on IMC", "fig11/IMC")):
        assert t[first] > 0 and t[first] >= 0.5 * printed[system] - 0.05, (t, printed)
    assert t["second on MIMC"] < 0.25 * t["first on MIMC"], t
    assert sum(t.values()) <= float(suite.get("time")) + 0.01

    assert main(["check", "--quiet", str(spec), "--fmu-dir", str(fmu_dir), "--workers",
                 "0"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and "3/3 assertion(s) passed" in captured.out
