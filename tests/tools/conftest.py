"""Fixtures of the tool tests: the wheel of this checkout, built once per session."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def checkout_wheel(tmp_path_factory) -> Path:
    """``pip wheel --no-deps`` of this checkout (pure Python: one wheel serves every Python
    the tests install it into), built once for test_wheel.py, test_ci_templates.py and
    test_oldest_python.py, which each install it into a fresh virtual environment of their own."""
    out = tmp_path_factory.mktemp("dist")
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PZA_FMU_PYTHON",
                        "PZA_FMU_DIR")}
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                            "--disable-pip-version-check", "-w", str(out), str(ROOT)],
                           capture_output=True, text=True, env=env)
    assert built.returncode == 0, built.stderr[-3000:]
    (whl,) = out.glob("pza_cosim-*.whl")
    assert whl.name.endswith("-py3-none-any.whl"), whl.name
    return whl
