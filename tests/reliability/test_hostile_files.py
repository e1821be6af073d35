"""Results atomic and never lost, archives read safely, sweeps resumed from any damage.

* hostile SSP archives through ``pza-cosim run FILE.ssp`` in a child process with a private
  temporary folder: each is refused with one line naming the entry or element, and no
  extraction folder is left behind (issue 17: 201 MB left per bomb);
* a good run in a folder, then a failing, a killed and an interrupted rerun: the finished
  result is never replaced nor contradicted, the partial output says partial and why;
* two runs into one folder: the second is refused, the first finishes intact;
* a sweep.csv cut or damaged in ten ways: the damaged tail is dropped and re-run, the good rows
  are kept as they were;
* NaN in a recorded output makes the run an error naming the variable and the time.
"""
from __future__ import annotations

import csv
import hashlib
import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestration.tools import sweep as S
from orchestration.util.output import RunFiles, check_finite, first_nonfinite, RunFailed

from .hostile import ROOT, run_cases

SSD = "SystemStructure.ssd"


# ====================================================================== hostile archives
def _entries(path):
    with zipfile.ZipFile(path) as zf:
        return {i.filename: zf.read(i) for i in zf.infolist() if not i.is_dir()}


def _write(dst, entries, special=()):
    with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
        for info, data in special:
            zf.writestr(info, data)
    return dst


def _link(name, target):
    info = zipfile.ZipInfo(name)
    info.create_system = 3
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    return info, target.encode()


def _ssd_with(entries, old, new):
    e = dict(entries)
    e[SSD] = e[SSD].replace(old.encode(), new.encode(), 1)
    return e


def _broken_so(entries):
    e = dict(entries)
    fmu = next(n for n in e if n.endswith("PiezoActuator.fmu"))
    inner = {}
    import io
    with zipfile.ZipFile(io.BytesIO(e[fmu])) as zf:
        for i in zf.infolist():
            inner[i.filename] = b"\x7fELF not really a library" if i.filename.endswith(".so") \
                else zf.read(i)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for n, d in inner.items():
            zf.writestr(n, d)
    e[fmu] = buf.getvalue()
    return e


XXE = ('<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>\n'
       '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/'
       'SystemStructureDescription" version="1.0" name="x"><ssd:System name="x">&xxe;'
       '</ssd:System></ssd:SystemStructureDescription>')
LAUGHS = ('<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY a "aaaaaaaaaa">'
          + "".join(f'<!ENTITY {chr(98 + k)} "' + f"&{chr(97 + k)};" * 10 + '">'
                    for k in range(8))
          + ']>\n<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/'
            'SystemStructureDescription" version="1.0" name="&i;"><ssd:System name="x"/>'
            '</ssd:SystemStructureDescription>')

#: id -> (make(entries) -> entries | (entries, special) | bytes, exit code, words)
ARCHIVES = {
    "absolute-path": (lambda e: dict(e, **{"/tmp/evil.txt": b"x"}), 2, ["/tmp/evil.txt",
                                                                         "absolute"]),
    "dotdot": (lambda e: dict(e, **{"resources/../../evil.txt": b"x"}), 2, ["'..'"]),
    "backslash-dotdot": (lambda e: dict(e, **{"..\\evil.txt": b"x"}), 2, ["'..'"]),
    "drive-letter": (lambda e: dict(e, **{"C:/evil.txt": b"x"}), 2, ["absolute"]),
    "symlink": (lambda e: (e, [_link("resources/link.fmu", "/etc/passwd")]), 2,
                ["link or special file"]),
    "name-300-chars": (lambda e: dict(e, **{"resources/" + "n" * 300: b"x"}), 2,
                       ["longer than 255"]),
    "file-folder-clash": (lambda e: dict(e, **{"resources/x": b"a", "resources/x/y": b"b"}), 2,
                          ["resources/x", "both a file and a folder"]),
    "duplicate-ssd": (lambda e: (e, [(zipfile.ZipInfo(SSD), e[SSD])]), 2,
                      [SSD, "duplicate"]),
    "no-ssd": (lambda e: {n: d for n, d in e.items() if n != SSD}, 2, ["no " + SSD]),
    "empty-zip": (lambda e: {}, 2, ["no " + SSD]),
    "broken-xml": (lambda e: dict(e, **{SSD: e[SSD][:-40]}), 2, ["not well-formed"]),
    "xxe-in-content": (lambda e: dict(e, **{SSD: XXE.encode()}), 2, [SSD]),
    "billion-laughs": (lambda e: dict(e, **{SSD: LAUGHS.encode()}), 2, [SSD]),
    "missing-fmu": (lambda e: {n: d for n, d in e.items() if not n.endswith("Sum.fmu")}, 2,
                    ["does not exist"]),
    "fmu-not-a-zip": (lambda e: {n: (b"garbage" if n.endswith("Sum.fmu") else d)
                                 for n, d in e.items()}, 2, ["Sum.fmu", "not a readable FMU"]),
    "source-outside": (lambda e: _ssd_with(e, 'source="resources/Sum.fmu"',
                                           'source="../../Sum.fmu"'), 2, ["outside the archive"]),
    "source-url": (lambda e: _ssd_with(e, 'source="resources/Sum.fmu"',
                                       'source="http://example.org/Sum.fmu"'), 2,
                   ["http://example.org/Sum.fmu"]),
    "stop-nan": (lambda e: _ssd_with(e, 'stopTime="0.1"', 'stopTime="NaN"'), 2,
                 ["stop time", "nan"]),
    "stop-inf": (lambda e: _ssd_with(e, 'stopTime="0.1"', 'stopTime="INF"'), 2,
                 ["stop time", "inf"]),
    "stop-before-start": (lambda e: _ssd_with(e, 'stopTime="0.1"', 'stopTime="-1.0"'), 2,
                          ["stop time"]),
    "step-negative": (lambda e: _ssd_with(_ssd_with(e, 'step="0.01"', 'step="-0.01"'),
                                          'baseStepSize="0.01"', 'baseStepSize="-0.01"'), 2,
                      ["step", "-0.01"]),
    "step-longer-than-run": (lambda e: _ssd_with(e, 'step="0.01"', 'step="5.0"'), 2,
                             ["longer than the run"]),
    "too-many-steps": (lambda e: _ssd_with(e, 'stopTime="0.1"', 'stopTime="1e6"'), 2,
                       ["limit"]),
    "parameter-nan": (lambda e: dict(e, **{SSD: re.sub(rb'<ssv:Real value="[^"]*"',
                                                       b'<ssv:Real value="NaN"', e[SSD],
                                                       count=1)}), 2, ["nan", "finite"]),
    "broken-shared-library": (_broken_so, 1, ["plant", "shared library"]),
}


@pytest.fixture(scope="module")
def hostile_archives(fmu_dir, tmp_path_factory):
    from orchestration.paper.scenarios import get
    from orchestration.engine.ssp import export_ssp

    t = tmp_path_factory.mktemp("hostile_ssp")
    good = export_ssp(get("fig11").system("MIMC"), t / "good.ssp", step=0.01, stop_time=0.1,
                      fmu_dir=fmu_dir)
    base = _entries(good)
    private_tmp = t / "tmp"
    private_tmp.mkdir()
    cases = []
    for name, (make, _, _) in ARCHIVES.items():
        made = make(base)
        entries, special = made if isinstance(made, tuple) else (made, ())
        _write(t / f"{name}.ssp", entries, special)
        cases.append({"kind": "cli", "id": name, "cwd": str(t),
                      "argv": ["run", str(t / f"{name}.ssp"), "--out", str(t / "out" / name)]})
    cases.append({"kind": "cli", "id": "control", "cwd": str(t),
                  "argv": ["run", str(good), "--out", str(t / "out" / "control")]})
    env = {"TMPDIR": str(private_tmp)}
    results = {r["id"]: r for r in run_cases(cases, env=env)}
    return results, t, private_tmp


@pytest.mark.parametrize("name", list(ARCHIVES))
def test_hostile_archive_is_refused_in_one_line(hostile_archives, name):
    results, t, _ = hostile_archives
    r = results[name]
    _, rc, words = ARCHIVES[name]
    assert not r.get("crashed"), r.get("stderr_tail")
    assert not r["traceback"], r["stderr"]
    assert r["rc"] == rc, (r["rc"], r["stderr"])
    last = r["stderr"][-1]
    assert last.startswith("pza-cosim run"), last
    for w in words:
        assert w.lower() in last.lower(), f"{w!r} not in {last}"
    assert not (t / "evil.txt").exists() and not Path("/tmp/evil.txt").exists()
    assert "root:" not in " ".join(r["stderr"])  # no file content leaks through an entity


def test_hostile_archives_leave_no_extraction_folder(hostile_archives):
    _, _, private_tmp = hostile_archives
    left = [p.name for p in private_tmp.iterdir() if p.name.startswith("pza_ssp_")]
    assert left == [], left


def test_control_archive_runs(hostile_archives):
    results, t, _ = hostile_archives
    assert results["control"]["rc"] == 0, results["control"]["stderr"]
    assert (t / "out" / "control" / "fig11_MIMC.csv").is_file()


def test_extraction_limits_refuse_a_bomb_and_too_many_entries(tmp_path):
    from orchestration.engine.ssp import UnsafeArchive, load_ssp

    bomb = _write(tmp_path / "bomb.ssp", {SSD: b"<x/>", "resources/zeros": bytes(50 << 20)})
    t0 = time.perf_counter()
    with pytest.raises(UnsafeArchive, match="more than the limit of 10485760"):
        load_ssp(bomb, max_bytes=10 << 20)
    assert time.perf_counter() - t0 < 1.0
    many = _write(tmp_path / "many.ssp", {f"resources/f{k}": b"x" for k in range(50)})
    with pytest.raises(UnsafeArchive, match="51 entries|50 entries"):
        load_ssp(many, max_entries=20)
    assert not any(p.name.startswith("pza_ssp_") for p in tmp_path.iterdir())


# ====================================================================== atomic results
def _cli(args, cwd, **kw):
    """``pza-cosim ARGS`` in a process of its own (this source tree's)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.Popen([sys.executable, "-m", "orchestration.cli", *args], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kw)


def _snapshot(out):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in out.iterdir()
            if p.is_file() and not p.name.startswith(".")}


def _wait_for(path, timeout=60.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if path.is_file() and path.stat().st_size > 2000:
            return True
        time.sleep(0.05)
    return False


@pytest.fixture(scope="module")
def finished(fmu_dir, tmp_path_factory):
    """A folder with one finished run of fig11/MIMC (10 s at 10 ms)."""
    out = tmp_path_factory.mktemp("atomic") / "out"
    p = _cli(["run", "fig11", "--run", "MIMC", "--stop", "10", "--step", "0.01", "--out",
              str(out), "--fmu-dir", str(fmu_dir)], cwd=out.parent)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    return out


def _fresh_copy(finished, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    return out, _snapshot(out)


def test_finished_run_is_consistent(finished):
    prov = json.loads((finished / "fig11_MIMC.json").read_text())
    data = (finished / "fig11_MIMC.csv").read_bytes()
    assert prov["partial"] is False and prov["csv_sha256"] == hashlib.sha256(data).hexdigest()
    assert not list(finished.glob("*partial*")) and not list(finished.glob("*.tmp*"))
    assert {"fig11_MIMC.csv", "fig11_MIMC.json", "fig11.png", "metrics.json"} <= \
        set(_snapshot(finished))


def test_failing_rerun_replaces_nothing(finished, fmu_dir, tmp_path):
    out, before = _fresh_copy(finished, tmp_path)
    p = _cli(["run", "fig11", "--run", "MIMC", "--stop", "10", "--step", "0.01", "--out",
              str(out), "--fmu-dir", str(fmu_dir), "--set", "plant.M=-1"], cwd=tmp_path)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 1, err
    after = _snapshot(out)
    assert {k: after[k] for k in before} == before  # CSV, JSON, metrics, PNG as they were
    prov = json.loads((out / "fig11_MIMC.partial.json").read_text())
    assert prov["partial"] is True and "'M' = -1.0" in prov["why"]


#: Ctrl-C: 130, wherever it lands (orchestration.util.interrupts: a KeyboardInterrupt raised inside
#: an FMU callback used to end in a segmentation fault, -11, now and then)
@pytest.mark.parametrize("sig,rc,why", [(signal.SIGKILL, (-9,), "has not finished"),
                                        (signal.SIGINT, (130,), "KeyboardInterrupt")],
                         ids=["killed", "interrupted"])
def test_killed_or_interrupted_rerun_replaces_nothing(finished, fmu_dir, tmp_path, sig, rc, why):
    out, before = _fresh_copy(finished, tmp_path)
    p = _cli(["run", "fig11", "--run", "MIMC", "--stop", "60", "--step", "0.001", "--out",
              str(out), "--fmu-dir", str(fmu_dir)], cwd=tmp_path)
    try:
        assert _wait_for(out / "fig11_MIMC.partial.csv"), "the rerun wrote no partial CSV"
        p.send_signal(sig)
        p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode in rc
    after = _snapshot(out)
    assert {k: after[k] for k in before} == before
    prov = json.loads((out / "fig11_MIMC.partial.json").read_text())
    assert prov["partial"] is True and why in prov["why"], prov["why"]


def test_second_run_into_one_folder_is_refused_and_the_first_finishes(finished, fmu_dir,
                                                                       tmp_path):
    out, _ = _fresh_copy(finished, tmp_path)
    first = _cli(["run", "fig11", "--run", "MIMC", "--stop", "12", "--step", "0.001", "--out",
                  str(out), "--fmu-dir", str(fmu_dir)], cwd=tmp_path)
    try:
        assert _wait_for(out / "fig11_MIMC.partial.csv")
        second = _cli(["run", "fig11", "--run", "IMC", "--stop", "1", "--step", "0.01",
                       "--out", str(out), "--fmu-dir", str(fmu_dir)], cwd=tmp_path)
        _, err2 = second.communicate(timeout=60)
        _, err1 = first.communicate(timeout=120)
    finally:
        for p in (first,):
            if p.poll() is None:
                p.kill()
    assert second.returncode == 2 and "being written by another process" in err2, err2
    assert f"pid {first.pid}" in err2
    assert first.returncode == 0, err1
    rows = (out / "fig11_MIMC.csv").read_text().splitlines()
    assert len(rows) == 12001 + 1 and all(r.count(",") == rows[0].count(",") for r in rows)
    assert not (out / "fig11_IMC.csv").exists()


def test_run_files_lock_refuses_a_second_writer_of_one_run(tmp_path):
    from orchestration.util.output import OutputBusy

    a = RunFiles(tmp_path, "x").begin()
    with pytest.raises(OutputBusy, match="being written"):
        RunFiles(tmp_path, "x").begin()
    a.partial_csv.write_text("time\n0.0\n")
    a.commit({"k": 1})
    assert json.loads((tmp_path / "x.json").read_text())["k"] == 1
    RunFiles(tmp_path, "x").begin().fail("test")  # free again


# ====================================================================== NaN recorded
def test_first_nonfinite_names_variable_and_time():
    t = np.array([0.0, 0.5, 1.0])
    assert first_nonfinite(t, {"a.x": [1.0, 2.0, np.inf], "b.y": [0.0, np.nan, 1.0]}) == \
        "b.y = nan at t = 0.5 s (sample 1)"
    assert first_nonfinite(t, {"a.x": [1.0, 2.0, 3.0]}) is None
    data = np.zeros(3, dtype=[("time", float), ("plant.x", float)])
    data["time"] = t
    data["plant.x"][2] = -np.inf
    with pytest.raises(RunFailed, match=r"plant.x = -inf at t = 1.0 s"):
        check_finite(data, "fig7/open-loop")


def test_nan_recorded_in_an_ssp_run_is_an_error_and_partial(fmu_dir, tmp_path, monkeypatch):
    """A recorded NaN (an FMU of another tool that does not check its outputs) makes the SSP
    run an error with partial output, not "ok" (issue 17)."""
    import orchestration.engine.ssp.simulation as ssp_run
    from orchestration.paper.scenarios import get
    from orchestration.engine.ssp import export_ssp, run_ssp

    ssp = export_ssp(get("fig7").system("open-loop"), tmp_path / "f7.ssp", step=1e-4,
                     stop_time=1e-3, fmu_dir=fmu_dir)
    real = ssp_run.simulate

    def nan_simulate(*args, **kwargs):
        res = real(*args, **kwargs)
        res.data["plant.x"][3] = np.nan
        return res

    monkeypatch.setattr(ssp_run, "simulate", nan_simulate)
    res = run_ssp(ssp, out=tmp_path / "out")
    assert res.verdict == "error" and "plant.x = nan at t = 0.0003" in res.error
    assert (tmp_path / "out" / f"{res.system.name}.partial.csv").is_file()
    assert not (tmp_path / "out" / f"{res.system.name}.csv").exists()


# ====================================================================== sweep resume


def _spec(fmu_dir):
    return S.SweepSpec("fig15", "MIMC", {}, stop=1.0, step=0.02, quiet_from=0.5,
                       fmu_dir=str(fmu_dir))


POINTS = [{"controller.alpha": a} for a in (1.5, 2.0, 2.5, 3.0)]


def _cut_mid_row(b):
    return b[:-15]


def _cut_last_newline(b):
    return b[:-1]


def _garbage_tail(b):
    return b + b"\xff\xfe\x00garbage\x01\x02\n"


def _nul_in_row(b):
    lines = b.split(b"\n")
    lines[2] = lines[2][:5] + b"\x00" + lines[2][6:]
    return b"\n".join(lines)


def _cut_header(b):
    return b[:20]


def _shifted_row(b):
    lines = b.split(b"\n")
    lines[3] = b"," + lines[3][:-1]
    return b"\n".join(lines)


def _extra_field(b):
    lines = b.split(b"\n")
    lines[4] = lines[4] + b",extra"
    return b"\n".join(lines)


def _empty(b):
    return b""


def _header_only(b):
    return b.split(b"\n")[0] + b"\n"


def _truncated_to_zero_rows_mid_header(b):
    return b.split(b"\n")[0][:-3]


DAMAGES = {f.__name__.strip("_"): f for f in (
    _cut_mid_row, _cut_last_newline, _garbage_tail, _nul_in_row, _cut_header, _shifted_row,
    _extra_field, _empty, _header_only, _truncated_to_zero_rows_mid_header)}


@pytest.fixture(scope="module")
def good_sweep(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep_good")
    S.sweep(_spec(fmu_dir), POINTS, out, workers=0, progress=False, plot=False)
    return out


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_sweep_resumes_from_a_damaged_csv(good_sweep, fmu_dir, tmp_path, damage):
    out = tmp_path / "s"
    shutil.copytree(good_sweep, out)
    path = out / "sweep.csv"
    good_lines = path.read_bytes().split(b"\n")
    path.write_bytes(DAMAGES[damage](path.read_bytes()))
    done = S.sweep(_spec(fmu_dir), POINTS, out, workers=0, progress=False, plot=False)
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header == next(csv.reader([good_lines[0].decode()]))
    assert sorted(float(r[0]) for r in rows[1:]) == [1.5, 2.0, 2.5, 3.0]
    assert all(r[header.index("verdict")] == "ok" for r in rows[1:])
    kept = done["skipped"]
    # the rows that survived are byte-identical to the good file's (not run again)
    text = path.read_bytes().split(b"\n")
    assert text[1:1 + kept] == good_lines[1:1 + kept]
    assert done["run"] + kept == len(POINTS)


def test_sweep_refuses_another_sweeps_csv(good_sweep, fmu_dir, tmp_path):
    out = tmp_path / "s"
    shutil.copytree(good_sweep, out)
    (out / "sweep.json").unlink()
    path = out / "sweep.csv"
    before = path.read_bytes()
    path.write_bytes(before.replace(b"controller.alpha", b"controller.Tf", 1))
    with pytest.raises(S.SweepError, match="use another --out folder"):
        S.sweep(_spec(fmu_dir), POINTS, out, workers=0, progress=False, plot=False)


def test_an_interrupt_is_deferred_out_of_fmu_code(fmu_dir):
    """orchestration.util.interrupts tells FMU code (the packed package of a loaded FMU) from the
    master's: code that runs inside an FMU callback sees itself as FMU code."""
    import gc

    from orchestration.util import interrupts
    from orchestration.engine.fmu import FMUPackage

    seen = []
    pkg = FMUPackage(Path(fmu_dir) / "Sum.fmu")
    try:
        pkg.instantiate("first").close()  # imports the FMU's package
        # every Sum class this process has loaded (another build's Sum may have been loaded
        # by an earlier test of this process, and would be the first found)
        classes = [o for o in gc.get_objects() if isinstance(o, type) and o.__name__ == "Sum"
                   and o.__module__.startswith("pza_Sum_")]
        originals = {cls: cls.output_y for cls in classes}

        def spy_of(original):
            def spy(self):
                seen.append(interrupts.in_fmu_code(sys._getframe()))
                return original(self)
            return spy

        for cls, original in originals.items():
            cls.output_y = spy_of(original)
        try:
            inst = pkg.instantiate("probe")
            inst.initialize(start_time=0.0, parameters={})
            inst.get("y")
            inst.close()
        finally:
            for cls, original in originals.items():
                cls.output_y = original
    finally:
        pkg.cleanup()
    assert seen and all(seen), seen
    assert not interrupts.in_fmu_code(sys._getframe())
