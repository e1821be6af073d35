"""Host-side defects of the built FMUs (issue 25, item 4), checked from outside the checkout.

As in ``tests/test_portable.py`` (whose hosts and helpers are reused), every FMU runs in a clean
virtual environment with fmpy, numpy and scipy and no pza-cosim, or in a small C host with no
Python in it: an import of the checkout would hide the defects.

1. any unpack folder (spaces, ``%``, ``#``, non-ASCII, a long path) works in fmpy and in a C
   host, under the C and the C.UTF-8 locale, whatever form of file URI the host writes;
2. instantiating and freeing an FMU 1,000 times in a plain fmpy host leaves ``sys.path`` and
   the resident set flat;
3. a Python without numpy or scipy is refused at ``fmi2Instantiate`` with one logged line that
   says what to install;
4. ``PZA_FMU_PYTHON`` takes a name found on ``PATH`` (or says that it needs a path), and a
   Python older than the FMUs support is refused with its version.
"""
from __future__ import annotations

import glob
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import read_model_description

from orchestration import build
from test_portable import (CLEAN, HERE, _clean_env, _extract, _run_c_host,  # noqa: F401
                           c_host, clean_python)

#: the folder names an FMU is unpacked into (each under a parent of its own, so that a wrong
#: reading of one name can never find another test's folder)
FOLDERS = {
    "space": "with space",
    "percent": "100%pure",
    "percent20": "a%20b",
    "hash": "hash#tag",
    "uri-characters": "q?x;y=z&[1]",
    "non-ascii": "non-ascii é ü 日本",
    "not-utf-8": os.fsdecode(b"latin-1 \xe9t\xe9"),  # bytes a latin-1 system would write
}
LOCALES = ("C", "C.UTF-8")


def _folders(root: Path):
    """{key: folder} for every name of FOLDERS under ``root``, and a long one (~3,000 bytes,
    with non-ASCII components and spaces)."""
    out = {key: root / key / name for key, name in FOLDERS.items()}
    long = root / "long"
    while len(os.fsencode(long)) < 3000:
        long = long / ("é à " * 16 + "x" * 40)
    out["long"] = long
    return out


def _locale_env(locale: str, **extra):
    return {"LANG": locale, "LC_ALL": locale, **extra}


@pytest.fixture(scope="module")
def c_host_uri(tmp_path_factory) -> Path:
    """tests/native/c_host_uri.c compiled (a C host that writes the resource URI as told)."""
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    out = tmp_path_factory.mktemp("c_host_uri") / "c_host_uri"
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    subprocess.run([cc, "-O1", f"-I{headers}", str(HERE / "native" / "c_host_uri.c"), "-o",
                    str(out), "-ldl"], check=True)
    return out


# ====================================================================== 1. any unpack folder
@pytest.mark.parametrize("locale", LOCALES)
def test_fmpy_runs_an_fmu_unpacked_into_any_folder(clean_python, fmu_dir, tmp_path, locale):
    """fmpy writes the resource location as an RFC 8089 URI (``%23`` for ``#``, ``%C3%A9`` for
    ``é``); pythonfmu 0.7.0 decodes only ``%20``, finds no script and called through a null
    pointer (segmentation fault)."""
    folders = _folders(tmp_path)
    # fmpy cannot open a folder whose name is not UTF-8 itself (lxml refuses the path of its
    # modelDescription.xml, a UnicodeEncodeError before the FMU is loaded): the C host only
    del folders["not-utf-8"]
    proc = subprocess.run([str(clean_python), str(CLEAN / "run_in_folders.py"),
                           str(Path(fmu_dir) / "Sum.fmu"), *map(str, folders.values())],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300,
                          env=_clean_env(**_locale_env(locale)))
    assert proc.returncode == 0, (f"exit {proc.returncode} (a crash in the last folder named):"
                                  f"\n{proc.stderr[-3000:]}")
    got = {r["dir"]: r for r in json.loads(proc.stdout.splitlines()[-1])}
    for key, folder in folders.items():
        assert got[str(folder)].get("y") == [2.0] * 4, (key, got[str(folder)])


@pytest.mark.parametrize("form", ["rfc", "raw", "path"])
@pytest.mark.parametrize("locale", LOCALES)
def test_c_host_runs_an_fmu_unpacked_into_any_folder(c_host_uri, fmu_dir, tmp_path, locale,
                                                     form):
    """A C host with no Python, nothing but the locale in its environment, logging off: every
    folder works whether the host writes the URI encoded (rfc), as the bytes of the path (raw)
    or as a plain path (the folders with "%20" and with bytes that are not UTF-8 reach
    pythonfmu as /proc/self/fd/N/resources).  Under LANG=C the interpreter's filesystem encoding was ASCII, the
    non-ASCII folders failed with a UnicodeEncodeError and fmi2Instantiate returned NULL with
    no message."""
    folders = _folders(tmp_path)
    args = []
    for folder in folders.values():
        args += _extract(Path(fmu_dir) / "Sum.fmu", folder)
    proc = subprocess.run([str(c_host_uri), form, *args], capture_output=True, text=True,
                          errors="surrogateescape", env=_locale_env(locale), timeout=300)
    lines = proc.stdout.splitlines()
    assert proc.returncode == 0 and len(lines) == len(folders), proc.stdout + proc.stderr[-3000:]
    assert all(line.startswith("ok 0 ") for line in lines), proc.stdout + proc.stderr[-3000:]


def test_a_missing_resources_folder_is_a_logged_refusal_not_a_crash(c_host_uri, fmu_dir,
                                                                    tmp_path):
    """A resource location that names no FMU's resources (here: deleted after the unpack) is
    refused at fmi2Instantiate with one line that names it, logging off (pythonfmu 0.7.0 called
    through a null pointer there)."""
    folder, mid, guid = _extract(Path(fmu_dir) / "Sum.fmu", tmp_path / "gone")
    shutil.rmtree(Path(folder) / "resources")
    proc = subprocess.run([str(c_host_uri), "rfc", folder, mid, guid], capture_output=True,
                          text=True, env={}, timeout=120)
    assert proc.returncode == 1 and proc.stdout.startswith("failed fmi2Instantiate"), \
        proc.stdout + proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("[logStatusError]")]
    assert len(errors) == 1 and "resources" in errors[0] and folder in errors[0], proc.stderr


# ====================================================================== 2. 1,000 cycles
def test_a_thousand_instantiations_leave_sys_path_and_memory_flat(clean_python, fmu_dir,
                                                                  tmp_path):
    """A plain fmpy host, 500 cycles of warm-up (imports, allocator pools) then 1,000 measured.
    pythonfmu 0.7.0 inserts the resources folder into sys.path at every instantiation (1,000
    entries after 1,000 cycles), and its search for the model class leaked ~1 kB a cycle
    (+1.3 MB of resident set over 1,000 cycles, 70-250 kB every 100); the loader takes the
    entry back when the instance is freed and the entry script leaves pythonfmu no class to
    walk (docs/fmus.md has the figures).  Bounds: the median growth over 100 cycles below 25 kB
    (0.25 kB a cycle: a steady leak shows in every 100, a one-off step of the allocator in one)
    and below 2 MB over the 1,000."""
    folder, _, _ = _extract(Path(fmu_dir) / "Sum.fmu", tmp_path / "Sum")
    proc = subprocess.run([str(clean_python), str(CLEAN / "cycle_fmu.py"), folder, "1500"],
                          capture_output=True, text=True, cwd=tmp_path, env=_clean_env(),
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    marks = {int(k): v for k, v in json.loads(proc.stdout.splitlines()[-1])["cycles"].items()}
    assert [marks[k][0] for k in sorted(marks)] == [marks[0][0]] * len(marks), marks
    steps = sorted(marks[k + 100][1] - marks[k][1] for k in range(500, 1500, 100))
    assert steps[len(steps) // 2] < 25, (steps, marks)
    assert marks[1500][1] - marks[500][1] < 2048, marks


# ====================================================================== 3. numpy and scipy
@pytest.fixture(scope="module")
def unrecorded(tmp_path_factory):
    """Sum and PiezoActuator built with no interpreter recorded (PZA_FMU_PYTHON or PATH only)."""
    out = tmp_path_factory.mktemp("unrecorded")
    return {m: build.build_fmu(m, out, python="") for m in ("Sum", "PiezoActuator")}


_FMPY_WITHOUT = r"""
import json, sys
{block}
from fmpy import read_model_description, extract
from ctypes import byref
from fmpy import calloc, free
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
    fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy.logging import addLoggerProxy
messages = []
def log(env, name, status, category, message):
    messages.append([status, category.decode(), message.decode()])
callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(log)
callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
addLoggerProxy(byref(callbacks))  # formats the message as fmpy's own logger does
md = read_model_description(sys.argv[1])
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1]),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
try:
    fmu.instantiate(callbacks=callbacks, loggingOn=sys.argv[2] == "on")
    result = "instantiated"
except Exception as exc:
    result = str(exc)
print(json.dumps({{"result": result, "messages": messages}}))
"""


@pytest.mark.parametrize("logging", ["off", "on"])
def test_a_python_host_without_scipy_is_refused_at_instantiation(clean_python, fmu_dir,
                                                                 tmp_path, logging):
    """fmpy in a Python where scipy cannot be imported (blocked in sys.modules, as if it were
    not installed): PiezoActuator used to instantiate and fail at its first step (fmi2Fatal);
    now fmi2Instantiate returns NULL after one error line that says what to install."""
    script = _FMPY_WITHOUT.format(block="sys.modules['scipy'] = None  # no scipy here")
    proc = subprocess.run([str(clean_python), "-c", script,
                           str(Path(fmu_dir) / "PiezoActuator.fmu"), logging],
                          capture_output=True, text=True, cwd=tmp_path, env=_clean_env(),
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.splitlines()[-1])
    assert got["result"] == "Failed to instantiate model", got
    assert len(got["messages"]) == 1, got["messages"]
    status, category, message = got["messages"][0]
    assert status == 3 and category == "logStatusError" and "\n" not in message  # fmi2Error
    assert "cannot import scipy" in message and "pip install scipy" in message, message
    assert "cannot import numpy" not in message, message


def test_a_preloaded_python_without_numpy_is_refused_at_instantiation(c_host, unrecorded,
                                                                      tmp_path):
    """The old recipe (libpython preloaded, PYTHONHOME/PYTHONPATH set) with a PYTHONPATH whose
    numpy cannot be imported: refused at fmi2Instantiate with what to install."""
    import sysconfig

    lib = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    if not lib.is_file():
        pytest.skip(f"this Python has no shared libpython ({lib})")
    fake = tmp_path / "site" / "numpy"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('No module named numpy (test)')\n")
    fmus = [_extract(unrecorded["Sum"], tmp_path / "Sum")]
    proc = _run_c_host(c_host, fmus, env={"LD_PRELOAD": str(lib), "PYTHONHOME": sys.base_prefix,
                                          "PYTHONPATH": str(fake.parent)})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("[logStatusError]")]
    assert len(errors) == 1 and "cannot import numpy" in errors[0] and \
        "pip install numpy" in errors[0], proc.stderr


def _venv_without(tmp_path: Path, module: str) -> Path:
    """A venv on this Python (which has numpy and scipy) where ``module`` cannot be imported."""
    root = tmp_path / f"without-{module}"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", "--system-site-packages",
                    str(root)], check=True)
    site = glob.glob(str(root / "lib" / "python3*" / "site-packages"))[0]
    Path(site, "block.pth").write_text(f"import sys; sys.modules['{module}'] = None\n")
    return root / "bin" / "python"


def test_a_found_python_without_scipy_is_refused_naming_scipy(c_host, unrecorded, tmp_path):
    python = _venv_without(tmp_path, "scipy")
    fmus = [_extract(unrecorded["PiezoActuator"], tmp_path / "PiezoActuator")]
    proc = _run_c_host(c_host, fmus, env={"PZA_FMU_PYTHON": str(python)})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("[logStatusError]")]
    assert len(errors) == 1, proc.stderr
    assert "cannot import scipy" in errors[0] and "pip install scipy" in errors[0], errors[0]
    assert "cannot import numpy" not in errors[0], errors[0]


# ====================================================================== 4. which Python
def test_pza_fmu_python_takes_a_name_found_on_path(c_host, unrecorded, tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python3").symlink_to(Path(sys.executable).resolve())
    fmus = [_extract(unrecorded["Sum"], tmp_path / "Sum")]
    proc = _run_c_host(c_host, fmus, env={"PZA_FMU_PYTHON": "python3", "PATH": str(bin_dir)})
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_pza_fmu_python_not_on_path_says_that_it_needs_a_path(c_host, unrecorded, tmp_path):
    fmus = [_extract(unrecorded["Sum"], tmp_path / "Sum")]
    proc = _run_c_host(c_host, fmus, env={"PZA_FMU_PYTHON": "no-such-python3",
                                          "PATH": str(tmp_path)})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("[logStatusError]")]
    assert len(errors) == 1 and "no-such-python3" in errors[0], proc.stderr
    assert "not found on PATH" in errors[0] and "full path" in errors[0], errors[0]


def _fake_python(tmp_path: Path, version: str) -> Path:
    """A script that answers the loader's interpreter query (``python -c QUERY``, one
    ``PZA:<key> <value>`` line per fact) as a Python ``version`` with numpy and scipy would."""
    fake = tmp_path / f"fake-python{version}"
    fake.write_text("#!/bin/sh\n"
                    f"echo 'PZA:version {version}'\n"
                    f"echo 'PZA:lib /nonexistent/libpython{version}.so'\n"
                    "echo 'PZA:home /nonexistent'\n"
                    "echo \"PZA:path ['/nonexistent']\"\n"
                    f"echo \"PZA:executable '{fake}'\"\n"
                    "echo 'PZA:ok numpy 1.24.4 scipy 1.10.1'\n")
    fake.chmod(0o755)
    return fake


def _old_pythons():
    found = {}
    for version in ("2.7", "3.8"):
        for pattern in (f"~/.pyenv/versions/{version}*/bin/python{version}",
                        f"/usr/bin/python{version}", f"/usr/local/bin/python{version}"):
            hits = sorted(glob.glob(os.path.expanduser(pattern)))
            if hits:
                found[version] = hits[0]
                break
    return found


@pytest.mark.parametrize("kind", ["fake-3.8", "real-2.7", "real-3.8"])
def test_a_python_older_than_supported_is_refused_with_its_version(c_host, unrecorded, tmp_path,
                                                                   kind):
    """A fake interpreter that claims 3.8 with numpy and scipy (so only the version can refuse
    it), and the real 2.7 and 3.8 where this machine has them."""
    origin, version = kind.split("-")
    if origin == "fake":
        python = _fake_python(tmp_path, version)
    else:
        python = _old_pythons().get(version)
        if python is None:
            pytest.skip(f"no Python {version} on this machine")
    fmus = [_extract(unrecorded["Sum"], tmp_path / "Sum")]
    proc = _run_c_host(c_host, fmus, env={"PZA_FMU_PYTHON": str(python)})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("[logStatusError]")]
    assert len(errors) == 1, proc.stderr
    assert f"Python {version}" in errors[0] and "older than" in errors[0] and \
        "3.9" in errors[0], errors[0]
