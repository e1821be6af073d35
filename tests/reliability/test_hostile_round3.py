"""Round 3 of the hostile user (issue 26): the cases the third tester found, beside the matrix.

Each case passes when the command exits with the contract's status (docs/reliability.md: 1 a
run failed, 2 bad input, 3 internal, 130 interrupted), prints no traceback, ends its stderr with
one line ``pza-cosim <command>: ...`` naming the culprit, and replaced nothing the project did
not create.  Commands that could hang before the fix (a FIFO read) run as processes with a
timeout; the others in this process through :func:`orchestration.cli.main`.
"""
from __future__ import annotations

import os
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orchestration.cli import main
from orchestration.util.output import OutputError, RunFiles, atomic_write_text, check_out_file

ROOT = Path(__file__).resolve().parents[2]


def _record(path: Path) -> Path:
    """A step record (time, u, x) that ``identify step`` accepts."""
    t = np.arange(0, 2, 1e-3)
    x = 1e-6 * (1 - np.exp(-t / 0.1) * np.cos(30 * t))
    u = np.where(t > 0, 100.0, 0.0)
    np.savetxt(path, np.c_[t, u, x], delimiter=",", header="time,u,x", comments="")
    return path


def _last_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def _run_main(capsys, argv):
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return rc, _last_line(err)


def _cli(argv, timeout=60.0, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "orchestration.cli", *map(str, argv)], cwd=cwd,
                       env=env, capture_output=True, text=True, timeout=timeout)
    assert "Traceback" not in p.stderr, p.stderr
    return p.returncode, _last_line(p.stderr), time.monotonic() - t0


# ====================================================================== class 1: not ours
def _make(kind: str, path: Path) -> None:
    """A FIFO, a folder or a device node (a private copy of /dev/null: the test must not put
    the real one at risk on the code before the fix, which renamed over it as root)."""
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "folder":
        path.mkdir()
    else:
        try:
            os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        except (PermissionError, AttributeError):
            pytest.skip("no device node can be made here (needs CAP_MKNOD)")


@pytest.mark.parametrize("kind", ["fifo", "folder", "device"])
@pytest.mark.parametrize("command", ["identify", "export-ssp", "check-junit"])
def test_output_path_that_is_not_a_regular_file_is_refused(tmp_path, capsys, kind, command,
                                                           fmu_dir):
    target = tmp_path / "target"
    _make(kind, target)
    before = os.lstat(target)
    if command == "identify":
        argv = ["identify", "step", _record(tmp_path / "rec.csv"), "-o", target]
        opt = "-o"
    elif command == "export-ssp":
        argv = ["export-ssp", "fig11", "--run", "MIMC", "-o", target]
        opt = "-o"
    else:
        spec = tmp_path / "spec.toml"
        spec.write_text('[[system]]\nscenario = "fig11"\nrun = "MIMC"\nstep = 0.05\n'
                        '[[assert]]\nsystem = "fig11/MIMC"\nmetric = "overshoot"\nmax = 100\n')
        argv = ["check", spec, "--junit", target, "--workers", "0", "--fmu-dir", fmu_dir]
        opt = "--junit"
    rc, line = _run_main(capsys, argv)
    assert rc == 2, line
    assert line.startswith("pza-cosim ") and opt in line and str(target) in line, line
    after = os.lstat(target)
    assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode)
    assert after.st_ino == before.st_ino


def test_symlink_at_output_is_replaced_not_written_through(tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("not ours\n")
    link = tmp_path / "params.json"
    link.symlink_to(victim)
    rc, line = _run_main(capsys, ["identify", "step", _record(tmp_path / "rec.csv"),
                                  "-o", link])
    assert rc == 0, line
    assert victim.read_text() == "not ours\n"
    assert not link.is_symlink() and link.is_file()


def test_atomic_writer_refuses_a_fifo_made_while_writing(tmp_path):
    target = tmp_path / "out.json"
    os.mkfifo(target)
    with pytest.raises(OutputError, match="FIFO"):
        atomic_write_text(target, "{}")
    assert stat.S_ISFIFO(os.lstat(target).st_mode)
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]  # no temporary file left


def test_run_commit_refuses_a_fifo_at_the_result_and_keeps_the_partial(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "r.csv")
    files = RunFiles(out, "r").begin()
    files.partial_csv.write_text("time,x\n0,1\n")
    with pytest.raises(OutputError, match="r.csv"):
        files.commit({})
    assert stat.S_ISFIFO(os.lstat(out / "r.csv").st_mode)
    assert files.partial_csv.read_text() == "time,x\n0,1\n"


def test_check_out_file_names_a_socket(tmp_path):
    import socket

    path = tmp_path / "s"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(path))
        with pytest.raises(OutputError, match="socket"):
            check_out_file(path, "--junit")


# ====================================================================== class 2: ignored
@pytest.fixture(scope="module")
def fig11_ssp(fmu_dir, tmp_path_factory):
    path = tmp_path_factory.mktemp("ssp") / "fig11.ssp"
    assert main(["export-ssp", "fig11", "--run", "MIMC", "-o", str(path), "--stop", "0.5",
                 "--fmu-dir", str(fmu_dir)]) == 0
    return path


@pytest.mark.parametrize("opt,argv", [
    ("--set", ["--set", "plant.M=-1"]),
    ("--params", ["--params", "{params}"]),
    ("--preset", ["--preset", "realistic_actuator"]),
    ("--run", ["--run", "PID"]),
    ("--band", ["--band", "5"]),
    ("--tolerance", ["--tolerance", "1e-3"]),
])
def test_run_ssp_refuses_an_option_it_does_not_apply(fig11_ssp, tmp_path, capsys, opt, argv):
    params = tmp_path / "p.json"
    params.write_text('{"M": 0.1}\n')
    argv = [a.replace("{params}", str(params)) for a in argv]
    out = tmp_path / "out"
    rc, line = _run_main(capsys, ["run", fig11_ssp, "--out", out, *argv])
    assert rc == 2, line
    assert line.startswith("pza-cosim run:") and opt in line, line
    assert not out.exists()


def test_run_ssp_applies_the_coupling(fig11_ssp, tmp_path, capsys):
    import json

    out = tmp_path / "out"
    rc, line = _run_main(capsys, ["run", fig11_ssp, "--out", out, "--coupling", "linear"])
    assert rc == 0, line
    prov = json.loads((out / "fig11_MIMC.json").read_text())
    assert prov["algorithm_details"]["coupling"] == "linear"


def test_check_spec_guard_is_honoured_for_a_scenario_system(fmu_dir, tmp_path):
    """The documented ``guard`` of a system (docs/check.md) stops a scenario's run: the check
    and the pytest plugin's ``pza_run`` both go through ``run_system``."""
    from orchestration.tools import check

    spec = tmp_path / "spec.toml"
    spec.write_text('[[system]]\nscenario = "fig11"\nrun = "MIMC"\nstep = 0.05\nstop = 30\n'
                    'guard = 1e-9\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "stable"\n'
                    'equals = true\n')
    s = next(iter(check.load_spec(spec, fmu_dir=str(fmu_dir)).systems.values()))
    assert s.guard == 1e-9
    data = check.run_system(s, fmu_dir, [s.output])
    assert data.verdict == "unstable", (data.verdict, data.error)
    assert data.time[-1] < 30  # stopped where the step at 20 s crosses the guard
