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


# ====================================================================== class 3: unbounded
def _fifo(tmp_path: Path, name: str) -> Path:
    p = tmp_path / name
    os.mkfifo(p)
    return p


@pytest.mark.parametrize("case", ["params-zero", "params-fifo", "identify-zero",
                                  "identify-fifo", "check-zero", "check-fifo", "ssp-fifo"])
def test_an_input_that_is_no_regular_file_is_refused_quickly(tmp_path, case):
    """A FIFO blocked the command forever and /dev/zero was read without an end (3.4 GB for
    --params before round 2); each is refused by its kind before it is opened."""
    zero = Path("/dev/zero")
    argv, culprit = {
        "params-zero": (["run", "fig11", "--run", "MIMC", "--params", zero], zero),
        "params-fifo": (["run", "fig11", "--run", "MIMC", "--params",
                         _fifo(tmp_path, "p.json")], "p.json"),
        "identify-zero": (["identify", "step", zero, "-o", tmp_path / "o.json"], zero),
        "identify-fifo": (["identify", "step", _fifo(tmp_path, "r.csv"), "-o",
                           tmp_path / "o.json"], "r.csv"),
        "check-zero": (["check", zero], zero),
        "check-fifo": (["check", _fifo(tmp_path, "s.toml")], "s.toml"),
        "ssp-fifo": (["run", _fifo(tmp_path, "a.ssp"), "--out", tmp_path / "out"], "a.ssp"),
    }[case]
    try:
        rc, line, wall = _cli(argv, timeout=20, cwd=tmp_path)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{case}: still reading after 20 s")
    assert rc == 2, line
    assert str(culprit) in line and ("FIFO" in line or "device" in line), line
    assert not (tmp_path / "o.json").exists() and not (tmp_path / "out").exists()


class _NoPool:
    """Stands in for the local worker pool: records the worker count asked for, starts
    nothing."""
    asked = []

    def __init__(self, n, *args):
        _NoPool.asked.append(n)
        raise RuntimeError("no pool in this test")


def test_check_workers_are_capped_by_cores_and_systems(fmu_dir, tmp_path, monkeypatch):
    from orchestration.tools import check
    from orchestration.util import executor

    spec = tmp_path / "spec.toml"
    spec.write_text("".join(f'[[system]]\nscenario = "fig11"\nrun = "MIMC"\nstep = 0.05\n'
                            f'stop = {s}\nname = "s{s}"\n' for s in (1, 2)) +
                    '[[assert]]\nsystem = "s1"\nmetric = "stable"\nequals = true\n')
    loaded = check.load_spec(spec, fmu_dir=str(fmu_dir))
    monkeypatch.setattr(executor, "_Pool", _NoPool)
    _NoPool.asked.clear()
    with pytest.raises(RuntimeError, match="no pool"):
        check.run_check(loaded, workers=1000)
    assert _NoPool.asked and _NoPool.asked[0] <= min(2, os.cpu_count() or 1), _NoPool.asked


def test_sweep_workers_are_capped_by_cores_and_points(fmu_dir, tmp_path, monkeypatch):
    from orchestration.tools import sweep as S
    from orchestration.util import executor

    monkeypatch.setattr(executor, "_Pool", _NoPool)
    _NoPool.asked.clear()
    spec = S.SweepSpec("fig11", "MIMC", {}, stop=1.0, step=0.05, fmu_dir=str(fmu_dir))
    with pytest.raises(RuntimeError, match="no pool"):
        S.sweep(spec, [{"plant.M": 0.1}, {"plant.M": 0.2}, {"plant.M": 0.3}],
                tmp_path / "out", workers=1000, plot=False, progress=False)
    assert _NoPool.asked and _NoPool.asked[0] <= min(3, os.cpu_count() or 1), _NoPool.asked


def _bomb_fmu(src: Path, dst: Path, size: int = 64 << 20) -> Path:
    """A copy of a catalogue FMU with one more entry: ``size`` zero bytes (~1000:1)."""
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info))
        zout.writestr("resources/zeros.bin", b"\0" * size)
    return dst


def test_an_fmu_bomb_in_fmu_dir_is_refused_and_validate_says_so(fmu_dir, tmp_path, capsys):
    from orchestration.engine.fmu import FMUFileError, FMUPackage

    bomb = _bomb_fmu(fmu_dir / "Sum.fmu", tmp_path / "Sum.fmu")
    t0 = time.monotonic()
    with pytest.raises(FMUFileError, match="zeros.bin.*ratio"):
        FMUPackage(bomb).unzip_dir
    assert time.monotonic() - t0 < 5
    rc = main(["validate", str(bomb)])
    out = capsys.readouterr().out
    assert rc == 1 and "zeros.bin" in out and "ratio" in out, out


def test_an_fmu_bomb_inside_an_ssp_is_refused(fmu_dir, fig11_ssp, tmp_path, capsys,
                                              monkeypatch):
    """The FMUs an SSP carries are extracted with the same limits (they were not: a 1.7 MB
    SSP wrote 1.1 GiB)."""
    import tempfile
    import zipfile

    private = tmp_path / "tmp"  # what this run leaves, not what other processes make meanwhile
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))

    ssp = tmp_path / "bomb.ssp"
    with zipfile.ZipFile(fig11_ssp) as zin, zipfile.ZipFile(ssp, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename.endswith("/Sum.fmu"):
                src = tmp_path / "in.fmu"
                src.write_bytes(data)
                data = _bomb_fmu(src, tmp_path / "b.fmu").read_bytes()
            zout.writestr(info, data)
    rc, line = _run_main(capsys, ["run", ssp, "--out", tmp_path / "out"])
    assert rc == 2 and "zeros.bin" in line and "ratio" in line, line
    assert not list(private.glob("pza_*")), list(private.iterdir())


# ====================================================================== class 4: corrupt
@pytest.mark.parametrize("name", ["pl,ant", "pl&#10;ant", "pl&quot;ant"])
def test_a_component_name_that_would_corrupt_the_csv_header_is_refused(fig11_ssp, tmp_path,
                                                                       capsys, name):
    import zipfile

    ssp = tmp_path / "bad.ssp"
    with zipfile.ZipFile(fig11_ssp) as zin, zipfile.ZipFile(ssp, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename.endswith(".ssd"):
                data = data.replace(b'"plant"', f'"{name}"'.encode())
                data = data.replace(b'"plant.', f'"{name}.'.encode())  # recorded variables
            zout.writestr(info, data)
    out = tmp_path / "out"
    rc, line = _run_main(capsys, ["run", ssp, "--out", out])
    assert rc == 2, line
    assert "instance name" in line and "CSV" in line, line
    assert not out.exists()


def test_the_csv_recorder_refuses_a_column_name_with_a_comma(tmp_path):
    from orchestration.engine.master.observers import CSVRecorder
    from orchestration.engine.system import SystemDescriptionError

    rec = CSVRecorder(tmp_path / "r.csv")
    with pytest.raises(SystemDescriptionError, match=r"'plant\.x\[1,2\]'.*a comma"):
        rec.start(["plant.x[1,2]"], ["Real"], 10)
    assert not (tmp_path / "r.csv").exists()


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "500"])
def test_sweep_json_never_holds_a_bare_nan(fmu_dir, tmp_path, capsys, value):
    """``--quiet-from nan`` was written to sweep.json as a bare NaN (not JSON); a tail that
    starts after the run judged nothing."""
    out = tmp_path / "sw"
    rc, line = _run_main(capsys, ["sweep", "fig11", "--run", "MIMC", "--quiet-from", value,
                                  "--grid", "plant.M=0.1,0.2", "--workers", "0", "--stop", "1",
                                  "--step", "0.05", "--limit", "0", "--out", out,
                                  "--fmu-dir", fmu_dir])
    assert rc == 2 and "--quiet-from" in line, line
    assert not out.exists()


def test_sweep_json_is_strict_json(fmu_dir, tmp_path, capsys):
    import json

    out = tmp_path / "sw"
    rc, _ = _run_main(capsys, ["sweep", "fig11", "--run", "MIMC", "--grid", "plant.M=0.1,0.2",
                               "--workers", "0", "--stop", "1", "--step", "0.05", "--limit",
                               "0", "--out", out, "--fmu-dir", fmu_dir])
    assert rc == 0
    json.loads((out / "sweep.json").read_text(), parse_constant=lambda c: pytest.fail(c))


def test_provenance_stop_time_is_where_the_run_ended(fig11_ssp, tmp_path, capsys):
    """A stop time off the step grid (0.05 at 0.03) ends the run at 0.03: the provenance said
    stop 0.05."""
    import json

    out = tmp_path / "out"
    rc, line = _run_main(capsys, ["run", fig11_ssp, "--out", out, "--stop", "0.05",
                                  "--step", "0.03"])
    assert rc == 0, line
    prov = json.loads((out / "fig11_MIMC.json").read_text())
    assert prov["stop_time"] == prov["end_time"] == 0.03
    assert prov["requested_stop_time"] == 0.05


# ====================================================================== class 5: internals
@pytest.mark.parametrize("text", ["a = " + "[" * 100_000 + "]" * 100_000 + "\n",
                                  "a = " + "{b=" * 5000 + "1" + "}" * 5000 + "\n"],
                         ids=["arrays", "tables"])
def test_deeply_nested_toml_is_bad_input(tmp_path, capsys, text):
    spec = tmp_path / "deep.toml"
    spec.write_text(text)
    rc, line = _run_main(capsys, ["check", spec])
    assert rc == 2, line
    assert "deep.toml" in line and "nested too deeply" in line, line


def test_deeply_nested_json_is_bad_input(tmp_path, capsys):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    rc, line = _run_main(capsys, ["run", "fig11", "--run", "MIMC", "--params", deep])
    assert rc == 2 and "deep.json" in line, line


def test_a_deeply_nested_sweep_json_is_bad_input(fmu_dir, tmp_path, capsys):
    out = tmp_path / "sw"
    out.mkdir()
    (out / "sweep.csv").write_text("x\n")
    (out / "sweep.json").write_text("[" * 100_000 + "]" * 100_000)
    rc, line = _run_main(capsys, ["sweep", "fig11", "--run", "MIMC", "--grid", "plant.M=0.1",
                                  "--workers", "0", "--stop", "1", "--step", "0.05", "--out",
                                  out, "--fmu-dir", fmu_dir])
    assert rc == 2 and "sweep.json" in line, line


@pytest.mark.parametrize("delay", [0.0, 0.15, 0.3, 0.6, 1.0])
def test_ctrl_c_while_the_command_starts_prints_no_traceback(tmp_path, delay):
    """SIGINT ``delay`` s after the package's hook is in (``-X importtime`` says when the first
    module after it is imported: a fixed delay from the process's start could land, under load,
    while Python itself still imports ``site`` or runpy finds the package, where no code of
    pza-cosim runs yet and the interpreter's own traceback is what a user sees)."""
    import signal

    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    p = subprocess.Popen([sys.executable, "-X", "importtime", "-m", "orchestration.cli", "list"],
                         cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    for line in p.stderr:  # the hook is installed right after interrupts is imported
        if line.startswith("import time:") and \
                line.split("|")[-1].strip() == "orchestration.components":
            break
    else:
        pytest.fail("orchestration.components was never imported")
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("import time:")]
    assert p.returncode in (0, 130, -signal.SIGINT), (p.returncode, lines)
    if p.returncode != 0:
        assert len(lines) == 1 and "interrupted" in lines[0], lines


def _command(tmp_path, argv, unbuffered=False, stdout=subprocess.PIPE):
    """``pza-cosim ARGV`` as a user starts it: stdout a pipe, block-buffered unless
    ``unbuffered`` (this host sets PYTHONUNBUFFERED; a user's shell does not)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    env.pop("PYTHONUNBUFFERED", None)
    if unbuffered:
        env["PYTHONUNBUFFERED"] = "1"
    return subprocess.Popen([sys.executable, "-m", "orchestration.cli", *map(str, argv)],
                            cwd=tmp_path, env=env, stdout=stdout, stderr=subprocess.PIPE,
                            bufsize=0)  # read(1) reads one byte, no more


def _lines(err: bytes):
    return [ln for ln in err.decode(errors="replace").splitlines() if ln.strip()]


@pytest.mark.parametrize("delay", [0.0, 0.003, 0.03, 0.1])
def test_ctrl_c_once_list_has_printed_ends_with_its_own_status(tmp_path, delay):
    """SIGINT ``delay`` s after the first byte of ``list``'s output reached the pipe: the output
    is written out, what is left is the interpreter's end (~0.15 s under load), where Python
    gives SIGINT back its default action.  Before: killed by SIGINT, no line (every delay).
    Honest now: exit 0 and no line (the output was complete, nothing was left to interrupt),
    or, when the Ctrl-C lands while the output is still being written, 130 and one line that
    says so."""
    import signal

    p = _command(tmp_path, ["list"])
    first = p.stdout.read(1)
    assert first, "list printed nothing"
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    out = first + out
    lines = _lines(err)
    assert p.returncode in (0, 130), (p.returncode, lines)
    if p.returncode == 0:
        assert lines == [], lines
        assert b"fig17" in out  # the whole list
    else:
        assert len(lines) == 1 and lines[0].startswith("pza-cosim list: interrupted"), lines


@pytest.mark.parametrize("delay", [0.0, 0.05])
def test_ctrl_c_after_the_error_line_keeps_the_line_and_its_status(tmp_path, delay):
    """The outcome is decided and its line printed before the end: a Ctrl-C then changes
    nothing (before: killed by SIGINT after the line, so the status 2 was lost)."""
    import signal

    p = _command(tmp_path, ["run", "fig11", "--stop", "-1"])
    first = p.stderr.readline()
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, rest = p.communicate(timeout=60)
    lines = _lines(first + rest)
    assert p.returncode == 2, (p.returncode, lines)
    assert len(lines) == 1 and lines[0].startswith("pza-cosim run: --stop = -1.0 s"), lines


def test_ctrl_c_after_help_keeps_its_status(tmp_path):
    import signal

    p = _command(tmp_path, ["--help"])
    assert p.stdout.read(1)
    time.sleep(0.01)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    lines = _lines(err)
    assert (p.returncode, lines) == (0, []) or (
        p.returncode == 130 and len(lines) == 1 and "interrupted" in lines[0]), \
        (p.returncode, lines)


@pytest.mark.parametrize("unbuffered", [False, True], ids=["buffered", "unbuffered"])
def test_a_reader_that_closed_the_pipe_is_one_line(tmp_path, unbuffered):
    """``pza-cosim list | head -0``: before, exit 2 (bad input) ``[Errno 32] Broken pipe``
    unbuffered, exit 120 and an ``Exception ignored ... BrokenPipeError`` traceback from the
    interpreter's flush buffered."""
    r, w = os.pipe()
    os.close(r)  # the reader has gone before the command writes
    try:
        p = _command(tmp_path, ["list"], unbuffered=unbuffered, stdout=w)
    finally:
        os.close(w)
    _, err = p.communicate(timeout=60)
    lines = _lines(err)
    assert p.returncode == 1, (p.returncode, lines)
    assert lines == ["pza-cosim list: writing the standard output failed: its reader closed "
                     "the pipe (EPIPE); the output is cut short"], lines


# ====================================================================== identification
def _record_of(capsys, fmu_dir, tmp_path, scenario, run, name):
    import csv

    out = tmp_path / f"run_{scenario}"
    argv = ["run", scenario, "--out", out, "--fmu-dir", fmu_dir] + (["--run", run] if run else [])
    rc, line = _run_main(capsys, argv)
    assert rc == 0, line
    src = out / f"{scenario}_{run or 'open-loop'}.csv"
    rec = tmp_path / name
    with open(src, newline="") as fin, open(rec, "w", newline="") as fout:
        w = csv.writer(fout)
        w.writerow(["time", "u", "x"])
        for d in csv.DictReader(fin):
            w.writerow([d["time"], d["reference.y"], d["plant.x"]])
    return rec


def test_identify_step_does_not_write_a_b0_the_fmu_refuses(fmu_dir, tmp_path, capsys):
    """On the project's own fig7 record ``identify step`` wrote b0 = -5.22, which the plant
    then refused mid-run (exit 1, a partial result)."""
    rec = _record_of(capsys, fmu_dir, tmp_path, "fig7", None, "fig7.csv")
    out = tmp_path / "p.json"
    rc, line = _run_main(capsys, ["identify", "step", rec, "-o", out])
    assert rc == 2, line
    assert "'b0'" in line and "PiezoActuator's range" in line and ">= 0" in line, line
    assert not out.exists()


def test_run_params_outside_the_fmu_range_is_bad_input_before_any_run(tmp_path, capsys):
    params = tmp_path / "p.json"
    params.write_text('{"b0": -5.22}\n')
    out = tmp_path / "out"
    rc, line = _run_main(capsys, ["run", "fig11", "--run", "MIMC", "--params", params,
                                  "--out", out])
    assert rc == 2 and "'b0'" in line and ">= 0" in line, line
    assert not out.exists()


@pytest.mark.parametrize("fix", ["M=1e308", "T=1e308", "K=1e-308"])
def test_identify_sine_refuses_a_scale_that_overflows(fmu_dir, tmp_path, capsys, fix):
    rec = _record_of(capsys, fmu_dir, tmp_path, "sine", "10Hz-50Vpp", "sine.csv")
    out = tmp_path / "p.json"
    rc, line = _run_main(capsys, ["identify", "sine", rec, "-o", out, "--fix", fix])
    assert rc == 2, line
    assert line.startswith("pza-cosim identify: --fix") and "finite" in line, line
    assert not out.exists()


@pytest.mark.parametrize("name", ["fig11_MIMC.csv", "metrics.json", "fig11.png",
                                  "fig11_MIMC_reference.csv"])
def test_run_refuses_a_fifo_at_a_result_path_before_it_runs(fmu_dir, tmp_path, capsys, name):
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / name)
    t0 = time.monotonic()
    rc, line = _run_main(capsys, ["run", "fig11", "--run", "MIMC", "--stop", "30", "--step",
                                  "0.05", "--out", out, "--fmu-dir", fmu_dir])
    assert rc == 2 and "--out" in line and name in line and "FIFO" in line, line
    assert sorted(p.name for p in out.iterdir()) == [name]  # nothing run, nothing written
    assert stat.S_ISFIFO(os.lstat(out / name).st_mode)
    assert time.monotonic() - t0 < 10


def test_a_fifo_as_an_fmu_is_refused_by_its_kind(tmp_path):
    from orchestration.engine.fmu import FMUFileError, FMUPackage

    fifo = _fifo(tmp_path, "Sum.fmu")
    with pytest.raises(FMUFileError, match="Sum.fmu: is a FIFO"):
        FMUPackage(fifo)
