"""The oldest Python pyproject claims (requires-python >= 3.10) runs `check` from a wheel.

Python 3.10 has no tomllib: the package reads specs with tomli there (a dependency with the
marker python_version < "3.11").  A fresh 3.10 venv installs the wheel of this checkout with
its dependencies from the package index (the machine's packages are built for another
Python), builds the FMUs and runs a one-assertion spec.  Skipped when no Python 3.10 is on
this machine (``python3.10`` on PATH or pyenv's).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _python310():
    pyenv = sorted(Path(os.path.expanduser("~/.pyenv/versions")).glob("3.10.*/bin/python"))
    for py in [str(p) for p in pyenv] + [shutil.which("python3.10")]:
        if py and subprocess.run([py, "-c", "import sys; assert sys.version_info[:2] == "
                                  "(3, 10)"], capture_output=True).returncode == 0:
            return py  # a pyenv shim for a version not selected fails here
    return None


def _env():
    return {k: v for k, v in os.environ.items()
            if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PZA_FMU_PYTHON")}


def test_requires_python_is_the_version_tested_here():
    text = (ROOT / "pyproject.toml").read_text()
    assert re.search(r'requires-python = ">=3.10"', text)
    assert "tomli>=1.1; python_version < '3.11'" in text


def test_check_runs_on_python_3_10_from_a_wheel(checkout_wheel, tmp_path):
    py = _python310()
    if py is None:
        pytest.skip("no Python 3.10 on this machine")
    wheel = checkout_wheel  # pure Python (py3-none-any): the same wheel as for 3.11
    venv = tmp_path / "v310"
    subprocess.run([py, "-m", "venv", str(venv)], check=True)
    inst = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet",
                           "--disable-pip-version-check", str(wheel)], env=_env(),
                          capture_output=True, text=True, timeout=1200)
    assert inst.returncode == 0, inst.stderr[-3000:]
    (tmp_path / "spec.toml").write_text(textwrap.dedent('''
        [[system]]
        scenario = "fig11"
        run = "MIMC"
        step = 0.02

        [[assert]]
        name = "M-IMC settles at 20 + 2 ln 50"
        system = "fig11/MIMC"
        metric = "settling_time"
        min = 27.7
        max = 27.95
        '''))
    cli = str(venv / "bin" / "pza-cosim")
    subprocess.run([cli, "build", "--out", "fmus"], cwd=tmp_path, env=_env(), check=True,
                   capture_output=True, timeout=900)
    done = subprocess.run([cli, "check", "spec.toml", "--fmu-dir", "fmus"], cwd=tmp_path,
                          env=_env(), capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "1/1 assertion(s) passed" in done.stdout
