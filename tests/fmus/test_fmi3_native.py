"""The FMI 3.0 set outside Python hosts and the host-side defects for FMI 3.0 (issue 25, items 2
and 4): the native loader ``orchestration/components/native/fmu3_loader.c``.

As in ``test_portable.py`` and ``test_host_defects.py`` (whose hosts and helpers are reused), the
FMUs run in a small C host on the fmi3 API with no Python in it (``tests/native/c_host3.c``)
or in the clean virtual environment (fmpy, numpy, scipy; no pza-cosim, pythonfmu or pythonfmu3).

Without the loader (pythonfmu3 0.3.4's binary as the FMU's binary, as the FMI 3.0 set was built
before), a C host fails at dlopen ("undefined symbol: _Py_NoneStruct"), fmpy hangs after the
failed instantiation in a folder whose name holds ``%20`` or ``file://``, and ``sys.path``
grows by one entry per instantiation: each is asserted here (the first against such an FMU).
"""
from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fmpy import read_model_description

from orchestration.components import build
from test_host_defects import FOLDERS, LOCALES, _fake_python, _folders, _locale_env, \
    _venv_without
from test_portable import CLEAN, HERE, _clean_env, clean_python  # noqa: F401

#: the environment of the C host runs: PATH only (the loader finds the build's interpreter)
ONLY_PATH = {"PATH": "/usr/bin:/bin"}


@pytest.fixture(scope="module")
def c_host3(tmp_path_factory) -> Path:
    """tests/native/c_host3.c compiled with the system's C compiler."""
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.fail("no C compiler (cc/gcc) on this machine: the build needs one too")
    out = tmp_path_factory.mktemp("c_host3") / "c_host3"
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    subprocess.run([cc, "-O1", f"-I{headers}", str(HERE / "native" / "c_host3.c"), "-o",
                    str(out), "-ldl"], check=True)
    return out


def _extract3(fmu: Path, dest: Path):
    """(folder, modelIdentifier, instantiationToken) of the FMI 3.0 ``fmu`` extracted."""
    md = read_model_description(str(fmu))
    assert md.fmiVersion == "3.0"
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(dest)
    for so in (dest / "binaries" / "x86_64-linux").glob("*.so"):
        so.chmod(0o755)
    return os.fsdecode(dest), md.coSimulation.modelIdentifier, md.instantiationToken


def _run(c_host3: Path, fmus, env, steps=100, timeout=120):
    args = [str(c_host3), str(steps)]
    for fmu in fmus:
        args += list(fmu)
    return subprocess.run(args, capture_output=True, text=True, env=env, timeout=timeout)


def _errors(proc):
    return [line for line in proc.stderr.splitlines() if line.startswith("[logStatusError]")]


@pytest.fixture(scope="module")
def pair(fmi3_dir, tmp_path_factory):
    """PiezoActuator and MIMCController of the FMI 3.0 set, extracted."""
    tmp = tmp_path_factory.mktemp("pair3")
    return [_extract3(Path(fmi3_dir) / f"{m}.fmu", tmp / m)
            for m in ("PiezoActuator", "MIMCController")]


# ====================================================================== the C host
def test_without_the_loader_a_c_host_cannot_load_pythonfmu3s_binary(c_host3, pair, tmp_path):
    """What the loader is for: pythonfmu3's own binary as the FMU's binary fails at dlopen in a
    host without Python (so the runs below would fail without the loader)."""
    folder, model, token = pair[0]
    raw = tmp_path / model
    shutil.copytree(folder, raw)
    binaries = raw / "binaries" / "x86_64-linux"
    shutil.copy2(binaries / build.IMPLEMENTATION, binaries / f"{model}.so")
    proc = _run(c_host3, [(str(raw), model, token)], env=ONLY_PATH)
    assert proc.returncode == 1 and "undefined symbol: _Py_NoneStruct" in proc.stderr, \
        proc.stderr


def test_c_host3_with_only_path_set_exits_0_in_100_runs_two_at_a_time(c_host3, pair):
    """Two FMI 3.0 FMUs, instantiated, 100 steps, freed, exit: 100 runs, two at a time, with
    nothing but PATH in the environment; every exit status is 0 (no abort at exit)."""
    def one(_):
        start = time.perf_counter()
        proc = _run(c_host3, pair, env=ONLY_PATH)
        return proc.returncode, "c_host3: 2 FMUs, 100 steps, ok" in proc.stdout, \
            time.perf_counter() - start, proc.stderr[-300:]

    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(one, range(100)))
    codes = [rc for rc, _, _, _ in runs]
    assert codes == [0] * 100, [r for r in runs if r[0] != 0][:3]
    assert all(ok for _, ok, _, _ in runs)
    print(f"c_host3: 100 runs, exit statuses {sorted(set(codes))}, median "
          f"{statistics.median(t for _, _, t, _ in runs):.2f} s, max "
          f"{max(t for _, _, t, _ in runs):.2f} s per run")


# ====================================================================== any unpack folder
FOLDERS3 = dict(FOLDERS, **{"file-uri": "file:" + "//x"})  # pythonfmu3 strips "file://"


@pytest.mark.parametrize("locale", LOCALES)
def test_c_host3_runs_an_fmu_unpacked_into_any_folder(c_host3, fmi3_dir, tmp_path, locale):
    folders = _folders(tmp_path)
    folders["file-uri"] = tmp_path / "file-uri" / FOLDERS3["file-uri"]
    for key, folder in folders.items():
        fmu = _extract3(Path(fmi3_dir) / "Sum.fmu", folder)
        proc = _run(c_host3, [fmu], env=_locale_env(locale, **ONLY_PATH), steps=10)
        assert proc.returncode == 0, (key, proc.stdout + proc.stderr)


_FMPY3 = r"""
import json, sys
from fmpy import simulate_fmu
res = simulate_fmu(sys.argv[1], stop_time=0.003, step_size=1e-3, output=["y"],
                   start_values={"u1": 2.0, "u2": 3.0})
print(json.dumps(res["y"].tolist()))
"""


@pytest.mark.parametrize("locale", LOCALES)
def test_fmpy_runs_an_fmi3_fmu_unpacked_into_any_folder(clean_python, fmi3_dir, tmp_path,
                                                        locale):
    """fmpy's FMI 3 API in the clean venv, one process per folder (a module imported from one
    folder would hide the next one's).  Without the loader the %20 and file:// folders hang
    after pythonfmu3 failed to read its slavemodule.txt (the timeout here)."""
    folders = _folders(tmp_path)
    folders["file-uri"] = tmp_path / "file-uri" / FOLDERS3["file-uri"]
    del folders["not-utf-8"]  # fmpy itself cannot open it (lxml refuses the path)
    for key, folder in folders.items():
        _extract3(Path(fmi3_dir) / "Sum.fmu", folder)
        proc = subprocess.run([str(clean_python), "-c", _FMPY3, str(folder)],
                              capture_output=True, text=True, cwd=tmp_path, timeout=60,
                              env=_clean_env(**_locale_env(locale)))
        assert proc.returncode == 0, (key, proc.stderr[-2000:])
        assert json.loads(proc.stdout.splitlines()[-1]) == [5.0] * 4, key


# ====================================================================== sys.path, memory
def test_a_thousand_fmi3_instantiations_leave_sys_path_and_memory_flat(clean_python, fmi3_dir,
                                                                      tmp_path):
    folder, _, _ = _extract3(Path(fmi3_dir) / "Sum.fmu", tmp_path / "Sum")
    proc = subprocess.run([str(clean_python), str(CLEAN / "cycle_fmu.py"), folder, "1000"],
                          capture_output=True, text=True, cwd=tmp_path, env=_clean_env(),
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    marks = {int(k): v for k, v in json.loads(proc.stdout.splitlines()[-1])["cycles"].items()}
    assert {n for n, _ in marks.values()} == {marks[0][0]}, marks  # sys.path never grows
    rss = [marks[k][1] for k in sorted(marks) if k >= 300]
    growth = [b - a for a, b in zip(rss, rss[1:])]
    assert statistics.median(growth) < 25, marks  # kB per 100 cycles
    assert rss[-1] - rss[0] < 2048, marks


# ====================================================================== which Python
@pytest.fixture(scope="module")
def unrecorded3(tmp_path_factory):
    """The FMI 3.0 Sum and PiezoActuator built with no interpreter recorded."""
    out = tmp_path_factory.mktemp("unrecorded3")
    return {m: build.build_fmu(m, out, python="", fmi=3) for m in ("Sum", "PiezoActuator")}


def test_no_python_at_all_is_one_logged_line(c_host3, unrecorded3, tmp_path):
    fmus = [_extract3(unrecorded3["Sum"], tmp_path / "Sum")]
    proc = _run(c_host3, fmus, env={"PATH": str(tmp_path)})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    errors = _errors(proc)
    assert len(errors) == 1 and "no Python interpreter found" in errors[0], proc.stderr


def test_a_found_python_without_scipy_is_refused_naming_scipy(c_host3, unrecorded3, tmp_path):
    python = _venv_without(tmp_path, "scipy")
    fmus = [_extract3(unrecorded3["PiezoActuator"], tmp_path / "PiezoActuator")]
    proc = _run(c_host3, fmus, env={"PZA_FMU_PYTHON": str(python)})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    errors = _errors(proc)
    assert len(errors) == 1, proc.stderr
    assert "cannot import scipy" in errors[0] and "pip install scipy" in errors[0], errors[0]


def test_a_found_python_without_numpy_is_refused(c_host3, unrecorded3, tmp_path):
    bare = tmp_path / "bare"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True)
    fmus = [_extract3(unrecorded3["Sum"], tmp_path / "Sum")]
    proc = _run(c_host3, fmus, env={"PATH": str(bare / "bin")})
    assert proc.returncode == 1
    errors = _errors(proc)
    assert len(errors) == 1 and "cannot import numpy and scipy" in errors[0] and \
        "pip install numpy scipy" in errors[0], proc.stderr


_FMPY3_WITHOUT_SCIPY = r"""
import json, sys
sys.modules['scipy'] = None  # no scipy here
from fmpy import read_model_description, extract
from fmpy.fmi3 import FMU3Slave
messages = []
def log(env, status, category, message):
    messages.append([status, category.decode(), message.decode()])
md = read_model_description(sys.argv[1])
fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1]),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
try:
    fmu.instantiate(logMessage=log)
    result = "instantiated"
except Exception as exc:
    result = str(exc)
print(json.dumps({"result": result, "messages": messages}))
"""


def test_a_python_host_without_scipy_is_refused_at_instantiation(clean_python, fmi3_dir,
                                                                 tmp_path):
    proc = subprocess.run([str(clean_python), "-c", _FMPY3_WITHOUT_SCIPY,
                           str(Path(fmi3_dir) / "PiezoActuator.fmu")],
                          capture_output=True, text=True, cwd=tmp_path, env=_clean_env(),
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.splitlines()[-1])
    assert got["result"] != "instantiated", got
    assert len(got["messages"]) == 1, got["messages"]
    status, category, message = got["messages"][0]
    assert status == 3 and category == "logStatusError" and "\n" not in message  # fmi3Error
    assert "cannot import scipy" in message and "pip install scipy" in message, message


def test_pza_fmu_python_takes_a_name_found_on_path(c_host3, unrecorded3, tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python3").symlink_to(Path(sys.executable).resolve())
    fmus = [_extract3(unrecorded3["Sum"], tmp_path / "Sum")]
    proc = _run(c_host3, fmus, env={"PZA_FMU_PYTHON": "python3", "PATH": str(bin_dir)})
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_pza_fmu_python_not_on_path_says_that_it_needs_a_path(c_host3, unrecorded3, tmp_path):
    fmus = [_extract3(unrecorded3["Sum"], tmp_path / "Sum")]
    proc = _run(c_host3, fmus, env={"PZA_FMU_PYTHON": "no-such-python3", "PATH": str(tmp_path)})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    errors = _errors(proc)
    assert len(errors) == 1 and "not found on PATH" in errors[0] and "full path" in errors[0], \
        proc.stderr


def test_a_python_older_than_supported_is_refused_with_its_version(c_host3, unrecorded3,
                                                                   tmp_path):
    """A fake interpreter that claims 3.8 with numpy and scipy: only the version refuses it."""
    fmus = [_extract3(unrecorded3["Sum"], tmp_path / "Sum")]
    proc = _run(c_host3, fmus, env={"PZA_FMU_PYTHON": str(_fake_python(tmp_path, "3.8"))})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    errors = _errors(proc)
    assert len(errors) == 1 and "Python 3.8" in errors[0] and "older than" in errors[0], \
        proc.stderr


def test_a_failed_instantiation_says_why(c_host3, fmi3_dir, tmp_path):
    """pythonfmu3 logs nothing when it cannot instantiate; the loader logs the import error."""
    folder, model, token = _extract3(Path(fmi3_dir) / "Sum.fmu", tmp_path / "Sum")
    script = next(Path(folder, "resources").glob("fmu_sum_*.py"))
    script.write_text(script.read_text() + "\nraise RuntimeError('broken on purpose')\n")
    proc = _run(c_host3, [(folder, model, token)], env=ONLY_PATH)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    errors = _errors(proc)
    assert len(errors) == 1 and "broken on purpose" in errors[0], proc.stderr
