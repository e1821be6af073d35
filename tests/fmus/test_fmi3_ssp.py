"""SSP archives with FMI 3.0 components (``pza-cosim export-ssp --fmi 3``, issue 25 item 3).

Each archive is run by ``pza-cosim run FILE.ssp`` (the master drives the FMI 3.0 FMUs) and by
the engines of the clean environment of ``test_portable.py`` that host FMI 3.0; every result is
compared with the same engine's run of the archive with the FMI 2.0 components.  The engine
table in docs/ssp.md says what was found: ecos (ecospy 0.7.2) runs them (one archive per
process here), libcosim (libcosimpy 0.0.6) refuses them ("Unsupported FMI version"), asserted
here so that the table is corrected when a libcosim that hosts FMI 3.0 arrives.
"""
from __future__ import annotations

import json
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestration.engine.ssp import export_ssp, run_ssp
from orchestration.paper import scenarios as sc
from test_portable import CLEAN, _clean_env, _engine_available, _jobs, clean_python  # noqa: F401

RUNS = [("fig11", "MIMC"), ("fig14", "IMC"), ("fig17", "SP-MIMC")]
STEP = 0.01
STOP = 30.0


@pytest.fixture(scope="module")
def archives(fmu_dir, fmi3_dir, tmp_path_factory):
    """{(scenario, run): {"2": ssp, "3": ssp, "stop": s, "names": [...]}}"""
    tmp = tmp_path_factory.mktemp("ssp3")
    out = {}
    for scenario, run in RUNS:
        system = sc.get(scenario).system(run)
        stop = min(STOP, sc.get(scenario).stop_time)
        out[(scenario, run)] = {
            "stop": stop, "names": list(system.record),
            **{v: export_ssp(system, tmp / f"{scenario}_{run}_fmi{v}.ssp", STEP, stop,
                             fmu_dir=d) for v, d in (("2", fmu_dir), ("3", fmi3_dir))}}
    return out


def test_the_archive_holds_fmi3_components(archives):
    for entry in archives.values():
        with zipfile.ZipFile(entry["3"]) as zf:
            fmus = [n for n in zf.namelist() if n.endswith(".fmu")]
            assert fmus
            for name in fmus:
                with zf.open(name) as f:
                    xml = zipfile.ZipFile(f).read("modelDescription.xml").decode()
                assert 'fmiVersion="3.0"' in xml, name


@pytest.mark.parametrize("scenario,run", RUNS, ids=[f"{s}-{r}" for s, r in RUNS])
def test_pza_cosim_run_gives_the_fmi2_archives_numbers(archives, scenario, run):
    """The master on the FMI 3.0 archive: every recorded signal equal, bit for bit, to its run
    of the FMI 2.0 archive (the same Python cores with the same inputs)."""
    entry = archives[(scenario, run)]
    got = {v: run_ssp(entry[v], on_message=None) for v in ("2", "3")}
    for v in got:
        assert got[v].ok, got[v].error
    assert np.array_equal(got["2"].time, got["3"].time)
    assert len(got["3"].time) == round(entry["stop"] / STEP) + 1
    for name in entry["names"]:
        assert np.array_equal(got["2"].get(name), got["3"].get(name)), name
    assert np.ptp(got["3"].get("plant.x")) > 0  # a response, not a quiet run


def test_the_command_line_exports_and_runs_an_fmi3_archive(fmi3_dir, tmp_path):
    from orchestration.cli import main

    fmus = tmp_path / "fmus"
    fmus.mkdir()
    (fmus / "fmi3").symlink_to(fmi3_dir)  # pza-cosim build --fmi 3 puts them there
    ssp = tmp_path / "fig11.ssp"
    assert main(["export-ssp", "fig11", "--run", "MIMC", "-o", str(ssp), "--fmu-dir",
                 str(fmus), "--fmi", "3", "--step", "0.01", "--stop", "1"]) == 0
    with zipfile.ZipFile(ssp) as zf, zf.open("resources/PiezoActuator.fmu") as f:
        assert 'fmiVersion="3.0"' in zipfile.ZipFile(f).read("modelDescription.xml").decode()
    assert main(["run", str(ssp), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "fig11_MIMC.csv").is_file()
    # no FMI 2.0 set in --fmu-dir itself, and one version per archive
    assert main(["export-ssp", "fig11", "--run", "MIMC", "-o", str(ssp), "--fmu-dir",
                 str(fmus)]) == 2
    assert main(["export-ssp", "fig11", "--run", "MIMC", "-o", str(ssp), "--fmu-dir",
                 str(fmus), "--fmi", "2,3"]) == 2


def _engine(clean_python, engine, jobs_file, cwd):
    return subprocess.run([str(clean_python), str(CLEAN / engine), str(jobs_file)],
                          capture_output=True, text=True, cwd=cwd, env=_clean_env(),
                          timeout=600)


def test_ecos_runs_the_fmi3_archives_with_the_fmi2_archives_numbers(clean_python, archives,
                                                                    tmp_path):
    """One ecos process per archive: a process that creates several simulations of FMI 3.0
    archives one after the other dies now and then of a segmentation fault inside ecos
    (docs/ssp.md, "FMI 3.0 components"), which is not what this test is about."""
    if not _engine_available(clean_python, "run_ssp_ecos.py"):
        pytest.skip("ecospy does not load in the clean venv (its binaries need libtbb12: "
                    "apt-get install libtbb12)")
    for key, entry in archives.items():
        got = {}
        for v in ("2", "3"):
            jobs = _jobs(tmp_path / f"{key[0]}_{v}.json", [{"ssp": str(entry[v]),
                         "stop": entry["stop"], "step": STEP, "names": entry["names"]}])
            proc = _engine(clean_python, "run_ssp_ecos.py", jobs, tmp_path)
            assert proc.returncode == 0, (key, v, proc.stderr[-3000:])
            got[v] = json.loads(proc.stdout.splitlines()[-1])[0]
        assert got["3"]["time"] == got["2"]["time"], key
        for name in entry["names"]:
            assert got["3"][name] == got["2"][name], (key, name)
        assert np.ptp(got["3"]["plant.x"]) > 0, key


def test_a_minimal_fmpy_master_runs_the_fmi3_archives_with_the_fmi2_archives_numbers(
        clean_python, archives, tmp_path):
    """tests/clean_host/run_ssp_fmpy.py (fmpy's FMU3Slave for FMI 3.0 components), all six
    archives in one process."""
    jobs = [{"ssp": str(e[v]), "stop": e["stop"], "step": STEP, "names": e["names"]}
            for e in archives.values() for v in ("2", "3")]
    proc = _engine(clean_python, "run_ssp_fmpy.py", _jobs(tmp_path / "jobs.json", jobs),
                   tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.splitlines()[-1])
    for k, key in enumerate(archives):
        got2, got3 = got[2 * k], got[2 * k + 1]
        assert got3["time"] == got2["time"], key
        for name in archives[key]["names"]:
            assert got3[name] == got2[name], (key, name)
        assert np.ptp(got3["plant.x"]) > 0, key


def test_libcosim_does_not_host_fmi3_components(clean_python, archives, tmp_path):
    """libcosimpy 0.0.6 (the clean venv's) refuses an FMI 3.0 component; it runs the FMI 2.0
    archive of the same system (test_portable.py)."""
    entry = archives[("fig11", "MIMC")]
    jobs = _jobs(tmp_path / "jobs.json", [{"ssp": str(entry["3"]), "stop": 1.0, "step": STEP,
                                           "names": ["plant.x"]}])
    proc = _engine(clean_python, "run_ssp_libcosim.py", jobs, tmp_path)
    assert proc.returncode != 0
    probe = subprocess.run(
        [str(clean_python), "-c", "from libcosimpy._internal import get_last_error_message\n"
         "from libcosimpy.CosimExecution import CosimExecution\n"
         f"try:\n    CosimExecution.from_ssp_file({str(entry['3'])!r}, step_size=10**7)\n"
         "except AssertionError:\n    print(get_last_error_message())\n"],
        capture_output=True, text=True, cwd=tmp_path, env=_clean_env(), timeout=120)
    assert "Unsupported FMI version" in probe.stdout, probe.stdout + probe.stderr[-2000:]
