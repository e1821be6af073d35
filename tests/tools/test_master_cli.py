"""Every algorithm of the master's registry reachable from the command line (issue 15, 4)."""
from __future__ import annotations

import json
import shutil

import pytest

from orchestration import cli
from orchestration.engine.master import ALGORITHMS, COUPLINGS, make_algorithm


@pytest.mark.parametrize("command", ["run", "reproduce", "sweep", "bench", "export-ssp"])
def test_help_lists_every_algorithm_and_coupling_with_one_line(command, capsys):
    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    lines = [" ".join(line.split()) for line in capsys.readouterr().out.splitlines()]
    for name, cls in ALGORITHMS.items():
        assert f"{name} {cls.summary}" in lines
    for name, (_, summary) in COUPLINGS.items():
        assert f"{name} {summary}" in lines
    assert any(line.startswith("--tolerance") for line in lines)


def _args(*argv):
    return cli.make_parser().parse_args(["run", "fig11", *argv])


@pytest.mark.parametrize("argv,spec", [
    ((), "gauss-seidel"),
    (("--algorithm", "variable-step", "--tolerance", "1e-3"), "variable-step:tolerance=0.001"),
    (("--algorithm", "jacobi", "--coupling", "linear+rates"), "jacobi:coupling=linear+rates"),
    (("--extrapolation", "linear", "--input-rates"), "gauss-seidel:coupling=linear+rates"),
    # an explicit zoh stays in the spec: it overrides a scenario's own coupling
    (("--coupling", "zoh"), "gauss-seidel:coupling=zoh"),
])
def test_the_options_make_a_spec_of_the_registry(argv, spec):
    assert cli._algorithm_spec(_args(*argv), "run") == spec
    make_algorithm(spec)


def test_the_old_coupling_options_say_which_option_replaces_them(capsys):
    """--extrapolation/--input-rates are a deprecated spelling of --coupling: the same spec,
    and a line on stderr naming the option to give instead."""
    old = cli._algorithm_spec(_args("--extrapolation", "quadratic", "--input-rates"), "run")
    assert old == cli._algorithm_spec(_args("--coupling", "quadratic+rates"), "run")
    err = capsys.readouterr().err
    assert "--extrapolation quadratic --input-rates is deprecated: give --coupling " \
        "quadratic+rates" in err
    cli._algorithm_spec(_args("--coupling", "linear"), "run")
    assert "deprecated" not in capsys.readouterr().err


@pytest.mark.parametrize("argv,message", [
    (("--tolerance", "1e-3"), "--tolerance is for --algorithm variable-step"),
    (("--algorithm", "variable-step", "--tolerance", "0"), "must be > 0"),
    (("--algorithm", "variable-step", "--tolerance", "nan"), "must be > 0"),
    (("--algorithm", "variable-step", "--coupling", "linear"), "not an option of variable-step"),
    (("--input-rates",), "--input-rates needs --extrapolation"),
    (("--coupling", "quadratic", "--extrapolation", "linear"), "disagree"),
])
def test_bad_combinations_are_refused_with_the_options_named(argv, message):
    with pytest.raises(ValueError, match=message):
        cli._algorithm_spec(_args(*argv), "run")


def test_run_with_the_variable_step(fmu_dir, tmp_path, capsys):
    rc = cli.main(["run", "fig11", "--run", "MIMC", "--stop", "2", "--step", "0.1",
                   "--algorithm", "variable-step", "--tolerance", "1e-3",
                   "--fmu-dir", str(fmu_dir), "--out", str(tmp_path)])
    assert rc == 0, capsys.readouterr().err
    prov = json.loads((tmp_path / "fig11_MIMC.json").read_text())
    assert prov["algorithm"] == "variable-step"
    assert prov["algorithm_details"]["tolerance"] == 1e-3
    assert prov["algorithm_details"]["stats"]["accepted"] > 0


def test_run_refuses_a_bad_tolerance_before_loading(tmp_path, capsys):
    rc = cli.main(["run", "fig11", "--algorithm", "variable-step", "--tolerance", "-1",
                   "--fmu-dir", str(tmp_path / "none"), "--out", str(tmp_path / "out")])
    assert rc == 2
    assert "--tolerance -1.0 must be > 0" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_export_ssp_annotates_the_algorithm(fmu_dir, tmp_path):
    from orchestration.engine.ssp import load_ssp

    path = tmp_path / "fig17.ssp"
    rc = cli.main(["export-ssp", "fig17", "--run", "IMC", "-o", str(path),
                   "--fmu-dir", str(fmu_dir), "--algorithm", "variable-step",
                   "--tolerance", "1e-4"])
    assert rc == 0
    _, _, exp = load_ssp(path, tmp_path / "x")
    try:
        assert exp.algorithm == "variable-step:tolerance=0.0001"
        assert make_algorithm(exp.algorithm).tolerance == 1e-4
    finally:
        shutil.rmtree(tmp_path / "x", ignore_errors=True)
