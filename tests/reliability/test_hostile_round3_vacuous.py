"""Round 3 of the hostile user (issue 26), continued: no vacuous pass, the pytest plugin, corrupt
or lost results.

An assertion whose window, expected-CSV rows or tail the run does not cover fails with that
reason (``check``, the pytest plugin); the plugin's cached runs are read-only, its ``tracks`` finds
a relative CSV beside the test file, and a failed run fails the test that asked for it; a full
disk is a failed run naming the file (exit 1, never 2 "bad input"), with no partial.json left
saying "still running"; a plot that fails loses no metrics.json; Ctrl-C says what it left; a
sweep.csv without its sweep.json is not resumed.  The exit contract is docs/reliability.md's: 1 a
run failed (its partial kept), 2 bad input, 3 internal, 130 interrupted.
"""
from __future__ import annotations

import errno
import json
import os
import re
import subprocess
import sys
import textwrap
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from orchestration.cli import main
from orchestration.tools import check
from orchestration.tools import runner as _runner
from orchestration.tools.check import Assertion, RunData, SystemSpec, Window, evaluate
from orchestration.util.output import RunFiles, WriteFailed, atomic_write_text

ROOT = Path(__file__).resolve().parents[2]


def _last_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def _run_main(capsys, argv):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err, cap.err
    return rc, cap.out, _last_line(cap.err)


# ====================================================================== no vacuous pass
def _first_order(stop: float = 5.0, verdict: str = "ok") -> RunData:
    """y = 1 - exp(-t / 0.2) [m] sampled every 10 ms up to ``stop`` [s]."""
    t = np.arange(0.0, stop + 1e-9, 0.01)
    return RunData("s", "co-simulation", verdict, t, {"output.y": 1.0 - np.exp(-t / 0.2)})


_SYSTEM = SystemSpec("s", scenario="fig11", run="MIMC", stop=5.0, step=0.01,
                     windows={"w": Window("w", 0.0, 10.0, "step", None, 1.0),
                              "early": Window("early", 0.0, 5.0, "step", None, 1.0)},
                     primary="w")


def _outcome(a: Assertion, run: RunData = None):
    return evaluate(a, {"s": _SYSTEM}, {"s": run or _first_order()}, {})


@pytest.mark.parametrize("span,where", [((10.0, 20.0), "before"), ((2.0, 8.0), "inside")])
def test_a_signal_window_the_run_does_not_reach_fails(span, where):
    """A window wholly (or partly) after a run's end passed on the run's last sample (the
    window's end 'at the stop time' included it)."""
    o = _outcome(Assertion("sig", "signal", ("s",), signal="output.y", span=span, abs_max=2.0))
    assert o.status == "fail", check.format_outcome(o)
    line = check.format_outcome(o)
    assert f"the run ends at 5 s, {where} the window [{span[0]:g}, {span[1]:g}] s" in line
    assert "a longer run (stop) decides" in line


def test_a_signal_window_the_run_covers_still_passes():
    """The control: the same bound on a window the run has (max |y| = 1 - exp(-25) < 2)."""
    o = _outcome(Assertion("sig", "signal", ("s",), signal="output.y", span=(2.0, 5.0),
                           abs_max=2.0))
    assert o.status == "pass"
    assert o.measured["max |.|"] == pytest.approx(1.0 - np.exp(-25.0))


@pytest.mark.parametrize("metric", ["settling_time", "iae", "max_error", "final_value",
                                    "overshoot"])
def test_a_metric_window_cut_by_the_stop_fails(metric):
    """A window [0, 10) of a run stopped at 5 s was measured on the half it has: settling
    0.78 s, IAE 0.2 m s, each a pass of a bound the whole window could break."""
    o = _outcome(Assertion("m", "metric", ("s",), metric=metric, window="w", max=1e3))
    assert o.status == "fail"
    assert "the run ends at 5 s, inside the window 'w' [0, 10) s" in check.format_outcome(o)


def test_a_metric_window_the_run_covers_is_measured():
    """The control: settling of 1 - exp(-t/0.2) into 2 % of 1: t = 0.2 ln 50 (analytic)."""
    o = _outcome(Assertion("m", "metric", ("s",), metric="settling_time", window="early",
                           max=1.0))
    assert o.status == "pass"
    assert o.measured == pytest.approx(0.2 * np.log(50.0), abs=0.01)


def test_a_window_after_the_guard_stopped_the_run_says_unstable():
    o = _outcome(Assertion("m", "metric", ("s",), metric="max_error", window="w", max=1e3),
                 _first_order(stop=3.0, verdict="unstable"))
    line = check.format_outcome(o)
    assert o.status == "fail" and "the guard stopped the run (unstable) at 3 s" in line
    assert "the loop is unstable" in line and "a longer run" not in line


def test_an_order_over_a_cut_window_fails():
    spec2 = SystemSpec("s2", scenario="fig11", run="MIMC", stop=5.0, step=0.01,
                       windows=dict(_SYSTEM.windows), primary="w")
    a = Assertion("o", "order", ("s", "s2"), metric="iae", window="w")
    run2 = _first_order()
    run2 = RunData("s2", run2.source, "ok", run2.time, {"output.y": 2 * run2.signals["output.y"]})
    o = evaluate(a, {"s": _SYSTEM, "s2": spec2}, {"s": _first_order(), "s2": run2}, {})
    assert o.status == "fail" and "inside the window 'w'" in check.format_outcome(o)


def _expected(path: Path, stop: float, error_after: float) -> Path:
    """Rows every 0.5 s up to ``stop``: y = 0 (fig11's output before its disturbance at 20 s,
    r = 0: the loop at rest), plus a 5 m error after ``error_after``."""
    te = np.arange(0.0, stop + 1e-9, 0.5)
    ve = np.where(te > error_after, 5.0, 0.0)
    np.savetxt(path, np.c_[te, ve], delimiter=",", header="time,output.y", comments="")
    return path


def test_check_fails_every_assertion_the_run_does_not_cover(fmu_dir, tmp_path, capsys):
    """``pza-cosim check`` end to end on fig11/MIMC stopped at 10 s: expected rows up to 40 s
    with a 5 m error after 10 s, a signal window [20, 40] s and a settling time in the window
    [20, 40) s all passed before; the rows the run has still pass."""
    _expected(tmp_path / "exp.csv", 40.0, 10.0)
    _expected(tmp_path / "exp_in_run.csv", 10.0, 10.0)
    spec = tmp_path / "spec.toml"
    spec.write_text(textwrap.dedent(f'''
        fmu_dir = "{fmu_dir}"
        [[system]]
        scenario = "fig11"
        run = "MIMC"
        step = 0.02
        stop = 10.0

        [[assert]]
        name = "tracks beyond"
        system = "fig11/MIMC"
        expected = "exp.csv"
        signal = "output.y"
        tolerance = 1e-9

        [[assert]]
        name = "tracks within"
        system = "fig11/MIMC"
        expected = "exp_in_run.csv"
        signal = "output.y"
        tolerance = 1e-9

        [[assert]]
        name = "signal after"
        system = "fig11/MIMC"
        signal = "output.y"
        window = [20.0, 40.0]
        abs_max = 1.0

        [[assert]]
        name = "settles after"
        system = "fig11/MIMC"
        metric = "settling_time"
        max = 60.0
        '''))
    rc, out, _ = _run_main(capsys, ["check", spec, "--workers", "0"])
    lines = {ln.split(":", 1)[0].split(None, 1)[1]: ln for ln in out.splitlines()
             if ln.startswith(("PASS", "FAIL", "ERROR"))}
    assert rc == 1, out
    assert lines["tracks within"].startswith("PASS"), lines
    beyond = lines["tracks beyond"]
    assert beyond.startswith("FAIL") and "60 of the 81 rows of exp.csv" in beyond, beyond
    assert "(t = 10.5 ... 40 s) lie outside the run [0, 10] s" in beyond
    assert lines["signal after"].startswith("FAIL")
    assert "before the window [20, 40] s" in lines["signal after"]
    assert lines["settles after"].startswith("FAIL")
    assert "before the window 'disturbance onset' [20, 40) s" in lines["settles after"]


def test_the_validator_warns_of_a_signal_window_after_the_stop(fmu_dir, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(textwrap.dedent('''
        [[system]]
        scenario = "fig11"
        run = "MIMC"
        stop = 10.0

        [[assert]]
        system = "fig11/MIMC"
        signal = "output.y"
        window = [20.0, 40.0]
        abs_max = 1.0
        '''))
    warnings = check.load_spec(spec, fmu_dir=fmu_dir).warnings
    assert len(warnings) == 1 and "ends before the end of the window [20, 40] s" in warnings[0]


# ====================================================================== the pytest plugin
_USER_TESTS = '''
import numpy as np
import pytest
from pathlib import Path


def _fig11(pza_run):
    return pza_run("fig11", "MIMC", step=0.02, stop=45.0)


def test_a_changes_the_shared_array(pza_run):
    run = _fig11(pza_run)
    with pytest.raises(ValueError, match="read-only"):
        run.get("output.y")[:] = 0.0
    with pytest.raises(ValueError, match="read-only"):
        run.time[:] = 0.0


def test_b_measures_the_same_run(pza_run, pza_check):
    # 20 + alpha ln 50 = 27.8 s (eq. 6, matched model, alpha = 2 s)
    pza_check.metric(_fig11(pza_run), "settling_time", min=27.0, max=28.5)


def test_c_tracks_a_csv_beside_the_test_file(pza_run, pza_check):
    run = _fig11(pza_run)
    t = np.arange(0.0, 19.9, 0.5)  # before the disturbance at 20 s the loop is at rest: y = 0
    np.savetxt(Path(__file__).parent / "expected.csv", np.c_[t, 0 * t], delimiter=",",
               header="time,output.y", comments="")
    pza_check.tracks(run, "expected.csv", tolerance=1e-12)


def test_d_asks_for_a_failed_run_and_asserts_nothing(pza_run):
    pza_run("fig11", "MIMC", step=0.02, stop=5.0, set={"controller.alpha": -0.5})


def test_e_asserts_on_the_failed_run(pza_run):
    run = pza_run("fig11", "MIMC", step=0.02, stop=5.0, set={"controller.alpha": -0.5})
    assert run.verdict == "error" and "alpha" in run.error
'''


def test_the_plugin_shares_no_mutable_array_finds_the_csv_and_fails_a_failed_run(fmu_dir,
                                                                                 tmp_path):
    """Before: a test that zeroed the cached output failed the next one as 'a co-simulation
    (coupling) error'; ``tracks("expected.csv")`` looked in the working folder; a test that
    only asked for a run that failed passed."""
    (tmp_path / "suite").mkdir()
    (tmp_path / "suite" / "test_user.py").write_text(_USER_TESTS)
    (tmp_path / "elsewhere").mkdir()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    res = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-rA",
                          "../suite/test_user.py", "--pza-fmu-dir", str(fmu_dir),
                          "--pza-plots", str(tmp_path / "plots")],
                         cwd=tmp_path / "elsewhere", env=env, capture_output=True, text=True,
                         timeout=600)
    out = res.stdout
    assert res.returncode == 1, out[-3000:] + res.stderr[-2000:]
    for name in ("a_changes_the_shared_array", "b_measures_the_same_run",
                 "c_tracks_a_csv_beside_the_test_file", "e_asserts_on_the_failed_run"):
        assert f"PASSED ../suite/test_user.py::test_{name}" in out, out[-3000:]
    assert "FAILED ../suite/test_user.py::test_d_asks_for_a_failed_run_and_asserts_nothing" \
        in out
    assert "pza_run: run fig11/MIMC failed:" in out and "'alpha' = -0.5" in out
    assert "1 failed, 4 passed" in out


# ====================================================================== corrupt or lost results
#: a tqdm bar's text (``desc:  40%|####      | 2/5 [00:01<00:02, 1.9run/s]``), or its blank
_PROGRESS = re.compile(r"^\S.*\d+%\|.*\|\s*\d+/\d+ \[|^\s*$")


def _non_progress(err: str):
    """The lines of stderr that are no progress bar (a bar redraws itself after ``\r``)."""
    parts = (part.strip() for line in err.split("\n") for part in line.split("\r"))
    return [part for part in parts if part and not _PROGRESS.match(part)]


def _seen_last(err: str) -> str:
    """The line a terminal shows last: what follows the last ``\r`` of the last line."""
    return err.rstrip("\n").split("\n")[-1].split("\r")[-1].strip()


@contextmanager
def _small_disk(tmp_path, size: str, fill: int = 0):
    """A tmpfs of ``size`` (mounted as root), ``fill`` bytes of it taken by a file."""
    full = tmp_path / "full"
    full.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(full)],
                      capture_output=True).returncode != 0:
        pytest.skip("no tmpfs can be mounted here (needs root)")
    try:
        if fill:
            (full / "filler").write_bytes(b"\0" * fill)
        yield full
    finally:
        subprocess.run(["umount", str(full)], check=False)


def _command(argv):
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, "-m", "orchestration.cli", *map(str, argv)], env=env,
                       capture_output=True, text=True, timeout=300)
    assert "Traceback" not in p.stderr, p.stderr
    return p


@pytest.mark.parametrize("stop", [10, 6], ids=["mid-run", "at-the-last-write"])
def test_disk_full_is_a_failed_run_naming_the_file(fmu_dir, tmp_path, stop):
    """A 200 KiB tmpfs: before, exit 2 (bad input) with ``[Errno 28] No space left on
    device`` naming no file, and partial.json still said the run was running; then the
    engine's own ``observer <...CSVRecorder object at 0x...> failed to finish: [Errno 28]``
    line came before the command's.  ``stop 6``: 3000 rows, fewer than a chunk, so the first
    write of rows is the recorder's last (in finish): the run went on as finished and the
    line named partial.json, the next write that found no room (had that one fitted, the cut
    CSV would have been committed as the result)."""
    with _small_disk(tmp_path, "200k") as full:
        p = _command(["run", "fig12", "--run", "MIMC", "--step", "0.002", "--stop", stop,
                      "--fmu-dir", fmu_dir, "--out", full / "o", "--quiet"])
        partial = full / "o" / "fig12_MIMC.partial.csv"
        assert p.returncode == 1, p.stderr
        lines = _non_progress(p.stderr)
        assert len(lines) == 1, p.stderr  # the contract's one line, nothing before it
        assert f"writing {partial} failed: No space left on device (ENOSPC)" in lines[0], lines
        assert lines[0].startswith("pza-cosim run: fig12/MIMC: "), lines
        assert partial.is_file()  # what was written is kept
        meta = full / "o" / "fig12_MIMC.partial.json"
        if meta.exists():  # rewritten in place, or removed: never "still running"
            text = meta.read_text()
            assert "still running" not in text and "ENOSPC" in text, text
        assert not (full / "o" / "fig12_MIMC.csv").exists()


def test_disk_full_during_reproduce_is_its_one_line(fmu_dir, tmp_path):
    """``reproduce fig7`` (two worker processes, progress on) on a 200 KiB tmpfs: before, the
    worker's engine line ``observer ... failed to finish: [Errno 28]`` came first, and the
    progress bar, redrawn after the command's line, was what the terminal showed last."""
    with _small_disk(tmp_path, "200k") as full:
        p = _command(["reproduce", "fig7", "--workers", "2", "--fmu-dir", fmu_dir,
                      "--out", full / "r"])
        partial = full / "r" / "fig7_open-loop.partial.csv"
        assert p.returncode == 1, p.stderr
        lines = _non_progress(p.stderr)
        assert lines == [f"pza-cosim reproduce: fig7/open-loop: writing {partial} failed: "
                         "No space left on device (ENOSPC)"], p.stderr
        assert _seen_last(p.stderr) == lines[0], p.stderr
        assert partial.is_file()


def test_disk_full_during_a_sweep_names_its_csv(fmu_dir, tmp_path):
    """A tmpfs all but full: before, ``writing None failed`` (a row's write carries no file
    name), exit 1; now the line names sweep.csv, and it is the only line."""
    with _small_disk(tmp_path, "300k", fill=296_000) as full:
        p = _command(["sweep", "fig11", "--run", "MIMC", "--grid", "plant.M=0.1:0.2:2",
                      "--fmu-dir", fmu_dir, "--out", full / "sw"])
        assert p.returncode == 1, p.stderr
        csv_path = full / "sw" / "sweep.csv"
        lines = _non_progress(p.stderr)
        assert lines == [f"pza-cosim sweep: writing {csv_path} failed: No space left on device "
                         "(ENOSPC)"], p.stderr
        assert _seen_last(p.stderr) == lines[0], p.stderr


def test_a_record_cut_at_its_last_write_is_no_finished_run(fmu_dir, tmp_path, monkeypatch):
    """The recorder's last write (in its finish) fails and every later write fits (a disk
    freed meanwhile, a quota): before, the engine logged it and the run went on as finished,
    its cut CSV committed as the result; now the run fails naming the partial CSV."""
    from orchestration.engine.master import observers

    finish = observers.CSVRecorder.finish

    def full_at_finish(self):
        self.flush = _enospc  # the rows still buffered find no room
        finish(self)

    monkeypatch.setattr(observers.CSVRecorder, "finish", full_at_finish)
    with pytest.raises(WriteFailed, match=r"fig11/MIMC: writing .*fig11_MIMC\.partial\.csv "
                                          r"failed: No space left on device \(ENOSPC\)"):
        _runner.run("fig11", "MIMC", tmp_path / "o", stop=1.0, step=0.05, fmu_dir=fmu_dir,
                    progress=False, with_reference=False)
    assert not (tmp_path / "o" / "fig11_MIMC.csv").exists()
    assert (tmp_path / "o" / "fig11_MIMC.partial.csv").is_file()


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_the_folder_lock_on_a_full_disk_is_named(tmp_path, monkeypatch):
    """The lock's pid written into a full disk (seen with 2 KiB left for a sweep): before,
    ``writing None failed`` (a write carries no file name)."""
    from orchestration.util import output

    monkeypatch.setattr(output.os, "pwrite", _enospc)
    lock = tmp_path / "o" / output.LOCK_NAME
    (tmp_path / "o").mkdir()
    with pytest.raises(WriteFailed, match=rf"writing {lock} failed: No space left on device"):
        with output.FolderLock(tmp_path / "o"):
            pass


def test_a_write_the_system_names_no_file_for_says_so():
    """A ``print`` to an unbuffered stdout on a full disk raises an OSError with no file name:
    before, the line said ``writing None failed``."""
    from orchestration.util.output import write_failed

    line = str(write_failed(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))))
    assert "None" not in line, line
    assert line == ("a write (of a file or the standard output: the system named none) failed: "
                    "No space left on device (ENOSPC)"), line


def test_an_atomic_write_on_a_full_disk_names_the_file(tmp_path, monkeypatch):
    monkeypatch.setattr(Path, "write_text", _enospc)
    with pytest.raises(WriteFailed, match=rf"writing {tmp_path / 'm.json'} failed: No space"):
        atomic_write_text(tmp_path / "m.json", "{}")
    assert list(tmp_path.iterdir()) == []  # no temporary file left


def test_a_failed_run_on_a_full_disk_never_says_running(tmp_path, monkeypatch):
    """No room for the temporary partial.json: it is rewritten in place instead."""
    files = RunFiles(tmp_path, "r").begin()
    assert "still running" in files.partial_json.read_text()
    import orchestration.util.output as output

    monkeypatch.setattr(output, "atomic_write_text", _enospc)
    files.fail("writing r.partial.csv failed: No space left on device (ENOSPC)")
    meta = json.loads(files.partial_json.read_text())
    assert meta["partial"] is True and "ENOSPC" in meta["why"]


def test_metrics_json_on_a_full_disk_is_exit_1_naming_it(fmu_dir, tmp_path, capsys,
                                                         monkeypatch):
    real = _runner.write_metrics

    def full(path, *a, **k):
        monkeypatch.setattr(Path, "write_text", _enospc)
        return real(path, *a, **k)

    monkeypatch.setattr(_runner, "write_metrics", full)
    rc, _, line = _run_main(capsys, ["run", "fig11", "--run", "MIMC", "--stop", "1", "--step",
                                     "0.05", "--fmu-dir", fmu_dir, "--out", tmp_path / "o",
                                     "--quiet"])
    assert rc == 1 and f"writing {tmp_path / 'o' / 'metrics.json'} failed" in line, line
    assert (tmp_path / "o" / "fig11_MIMC.csv").is_file()


def test_a_run_the_guard_stops_at_once_keeps_its_plot_and_metrics(fmu_dir, tmp_path, capsys):
    """fig12/MIMC starting at x0 = 1 mm, 20 times the guard's 50 um: stopped at t = 0 with one
    sample; the spectrum panel of its plot failed (NaN sample rate): exit 2, no metrics.json,
    no plot."""
    out = tmp_path / "o"
    rc, stdout, _ = _run_main(capsys, ["run", "fig12", "--run", "MIMC", "--set",
                                       "plant.x0=1e-3", "--fmu-dir", fmu_dir, "--out", out,
                                       "--quiet"])
    assert rc == 4 and "UNSTABLE: stopped by the guard at t = 0 s" in stdout, stdout
    assert (out / "fig12.png").stat().st_size > 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["fig12"]["MIMC"]["guard"]["stopped_at"] == 0.0


def test_a_plot_that_fails_loses_no_metrics(fmu_dir, tmp_path, capsys, monkeypatch):
    from orchestration.tools import report

    def broken(*a, **k):
        raise ZeroDivisionError("a bug of the plot")

    monkeypatch.setattr(report, "plot_scenario", broken)
    out = tmp_path / "o"
    rc, _, line = _run_main(capsys, ["run", "fig11", "--run", "MIMC", "--stop", "1", "--step",
                                     "0.05", "--fmu-dir", fmu_dir, "--out", out, "--quiet"])
    assert rc == 3 and "the plot" in line and "fig11.png" in line, line
    assert "MIMC" in json.loads((out / "metrics.json").read_text())["fig11"]
    assert not list(out.glob(".plot-*"))


def test_ctrl_c_after_the_csv_is_committed_says_so_and_keeps_the_finished_metrics(
        fmu_dir, tmp_path, capsys, monkeypatch):
    """Before: 'a run in progress is left as <name>.partial.csv' (there was none: the CSV was
    complete) and no metrics.json for the run that had finished."""
    real, calls = _runner._compare, []

    def interrupted(*a, **k):  # Ctrl-C while the second run is compared with its reference
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(_runner, "_compare", interrupted)
    out = tmp_path / "o"
    rc, _, line = _run_main(capsys, ["run", "fig11", "--stop", "1", "--step", "0.05",
                                     "--fmu-dir", fmu_dir, "--out", out, "--quiet"])
    assert rc == 130
    assert f"fig11/IMC interrupted after its result {out / 'fig11_IMC.csv'} was complete" \
        in line, line
    assert "metrics.json holds the run(s) that finished: PID" in line
    assert "partial" not in line.replace("no partial output was left", "")
    assert list(json.loads((out / "metrics.json").read_text())["fig11"]) == ["PID"]
    assert not list(out.glob("*.partial.*"))


def test_ctrl_c_during_a_run_names_the_partial_it_kept(fmu_dir, tmp_path, capsys,
                                                       monkeypatch):
    real = _runner.simulate

    def interrupted(*a, **k):
        real(*a, **k)
        raise KeyboardInterrupt  # after the rows are streamed, before the commit

    monkeypatch.setattr(_runner, "simulate", interrupted)
    out = tmp_path / "o"
    rc, _, line = _run_main(capsys, ["run", "fig11", "--run", "MIMC", "--stop", "1", "--step",
                                     "0.05", "--fmu-dir", fmu_dir, "--out", out, "--quiet"])
    assert rc == 130
    assert f"its partial output is kept as {out / 'fig11_MIMC.partial.csv'}" in line, line
    assert (out / "fig11_MIMC.partial.csv").is_file()


def test_a_sweep_csv_without_its_sweep_json_is_not_resumed(fmu_dir, tmp_path, capsys):
    """Before: with sweep.json deleted, rows computed at --stop 1 were reused by a sweep at
    --stop 2 (both points 'skipped', exit 0)."""
    out = tmp_path / "sw"
    base = ["sweep", "fig11", "--run", "MIMC", "--grid", "plant.M=0.1,0.2", "--workers", "0",
            "--step", "0.05", "--out", out, "--fmu-dir", fmu_dir, "--quiet"]
    rc, _, _ = _run_main(capsys, base + ["--stop", "1"])
    assert rc == 0
    rows = (out / "sweep.csv").read_bytes()
    (out / "sweep.json").unlink()
    rc, _, line = _run_main(capsys, base + ["--stop", "2"])
    assert rc == 2 and "has no sweep.json beside it" in line and "sweep.csv" in line, line
    assert (out / "sweep.csv").read_bytes() == rows


def test_result_files_have_the_mode_open_gives(fmu_dir, tmp_path, capsys):
    """Files renamed from mkstemp's 0600 temporaries beside open()'s 0644 ones (held already
    on 9566460's successors: atomic_path sets the mode)."""
    out = tmp_path / "o"
    rc, _, _ = _run_main(capsys, ["run", "fig11", "--run", "MIMC", "--stop", "1", "--step",
                                  "0.05", "--fmu-dir", fmu_dir, "--out", out, "--quiet"])
    assert rc == 0
    rc, _, _ = _run_main(capsys, ["sweep", "fig11", "--run", "MIMC", "--grid", "plant.M=0.1",
                                  "--workers", "0", "--stop", "1", "--step", "0.05", "--out",
                                  out / "sw", "--fmu-dir", fmu_dir, "--quiet"])
    assert rc == 0
    mask = os.umask(0o022)
    os.umask(mask)
    modes = {p.name: p.stat().st_mode & 0o777 for p in out.rglob("*") if p.is_file()}
    assert {"fig11_MIMC.csv", "fig11_MIMC.json", "metrics.json", "fig11.png",
            "sweep.json", "sweep.csv"} <= set(modes)
    assert set(modes.values()) == {0o666 & ~mask}, modes


def test_a_sweep_row_says_when_the_run_ends_inside_its_window(fmu_dir, tmp_path, capsys):
    """fig11's window 'disturbance onset' is [20, 40) s; a sweep at --stop 25 measured the
    settling time, overshoot and IAE of [20, 25) s without a word."""
    from orchestration.tools import sweep as S

    out = tmp_path / "sw"
    rc, _, _ = _run_main(capsys, ["sweep", "fig11", "--run", "MIMC", "--grid", "plant.M=0.1",
                                  "--workers", "0", "--stop", "25", "--quiet-from", "5",
                                  "--step", "0.05", "--out", out, "--fmu-dir", fmu_dir,
                                  "--quiet"])
    assert rc == 0
    (row,) = S.read_rows(out / "sweep.csv")
    assert "the run ends at 25 s, inside the window 'disturbance onset' [20, 40) s" in row["why"]


def test_a_run_failed_by_ctrl_c_inside_an_fmu_call_is_an_interruption(fmu_dir, tmp_path,
                                                                      capsys, monkeypatch):
    """Ctrl-C that lands in code an FMU's native layer runs (its module imported at
    instantiation, ~1.8 s after the start under load) came back as the FMU's error: exit 1,
    'fmi2Instantiate failed (Failed to instantiate model): KeyboardInterrupt()'.  The handler
    counts what it raised; a run that failed while the count grew is an interruption."""
    from orchestration.util import interrupts

    real = _runner.simulate

    def hit(*a, **k):
        res = real(*a, **k)
        interrupts._RAISED[0] += 1  # what interrupts._handler does as it raises
        res.verdict, res.error = "error", "fmi2Instantiate failed: KeyboardInterrupt()"
        return res

    monkeypatch.setattr(_runner, "simulate", hit)
    rc, _, line = _run_main(capsys, ["run", "fig11", "--run", "MIMC", "--stop", "1", "--step",
                                     "0.05", "--fmu-dir", fmu_dir, "--out", tmp_path / "o",
                                     "--quiet"])
    assert rc == 130 and "fig11/MIMC interrupted" in line, line


def test_run_metrics_say_when_the_stop_cuts_the_window(fmu_dir, tmp_path, capsys):
    """fig7's window is [0, 0.05) s: at --stop 0.004 its overshoot (3.2 %) and IAE were
    written to metrics.json as the window's, without a word; at its own stop nothing is said."""
    for stop, out in (("0.004", tmp_path / "cut"), ("0.05", tmp_path / "whole")):
        rc, _, _ = _run_main(capsys, ["run", "fig7", "--stop", stop, "--fmu-dir", fmu_dir,
                                      "--out", out, "--quiet"])
        assert rc == 0
    cut = json.loads((tmp_path / "cut" / "metrics.json").read_text())["fig7"]["open-loop"]
    assert cut["window_cut"].startswith("the run ends at 0.004 s, inside the window 'step' "
                                        "[0, 0.05) s")
    whole = json.loads((tmp_path / "whole" / "metrics.json").read_text())["fig7"]["open-loop"]
    assert "window_cut" not in whole and whole["settling_time"] is not None


def test_max_reference_diff_against_a_reference_that_stops_early_fails():
    """np.interp held a shorter reference's last value over the rest of the window: the same
    response against a reference stopped at 2 s measured 4.5e-05 m (a pass of 1 m) over
    [2, 10) s, where the reference has no data; now undecided, naming the reference."""
    run = _first_order(stop=10.0)
    ref = _first_order(stop=2.0)
    ref = RunData("s", "reference", "ok", ref.time, ref.signals)
    a = Assertion("d", "metric", ("s",), metric="max_reference_diff", window="w", max=1.0)
    system = SystemSpec("s", scenario="fig11", run="MIMC", stop=10.0, step=0.01,
                        windows=dict(_SYSTEM.windows), primary="w")
    o = evaluate(a, {"s": system}, {"s": run}, {"s": ref})
    line = check.format_outcome(o)
    assert o.status == "fail" and "the monolithic reference: the run ends at 2 s" in line, line


def test_a_full_disk_anywhere_is_not_bad_input(fmu_dir, tmp_path, capsys, monkeypatch):
    """An ENOSPC from a write outside the atomic writer (here: the folder's lock file) was
    exit 2, 'bad input'."""
    from orchestration.util import output

    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "o" / ".lock"))

    monkeypatch.setattr(output, "_lock", full)
    rc, _, line = _run_main(capsys, ["run", "fig11", "--run", "MIMC", "--stop", "1", "--step",
                                     "0.05", "--fmu-dir", fmu_dir, "--out", tmp_path / "o",
                                     "--quiet"])
    assert rc == 1 and f"writing {tmp_path / 'o' / '.lock'} failed: No space left" in line, line
