"""Every command from a built wheel, installed non-editable, outside the checkout.

An editable install (what the suite itself runs on) lets a module the wheel forgot be borrowed
from the source tree; here the wheel is built, installed into a fresh virtual environment whose
only other packages are the machine's (reached through a path entry, so that the editable
install's finder of the checkout is *not* active), and every command runs from a scratch folder.
"""
from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


def _env():
    return {k: v for k, v in os.environ.items()
            if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PZA_FMU_PYTHON")}


@pytest.fixture(scope="module")
def wheel_venv(checkout_wheel, tmp_path_factory) -> Path:
    """bin/ of a venv with the wheel of this checkout installed (non-editable)."""
    tmp = tmp_path_factory.mktemp("wheel")
    wheel = checkout_wheel
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    site = next((venv / "lib").glob("python3*/site-packages"))
    # the machine's packages (numpy, fmpy, pythonfmu, ...) as a plain path entry: their .pth
    # files, the editable install's among them, are not run
    (site / "machine.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    inst = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet",
                           "--no-deps", "--disable-pip-version-check", str(wheel)],
                          capture_output=True, text=True, env=_env())
    assert inst.returncode == 0, inst.stderr[-3000:]
    return venv / "bin"


def _run(bin_dir: Path, cwd: Path, *args, ok=(0,), timeout=600):
    env = _env()
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    done = subprocess.run([str(bin_dir / "pza-cosim"), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert done.returncode in ok, f"pza-cosim {' '.join(args)}: exit {done.returncode}\n" \
        f"{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return done


def test_the_wheel_runs_from_its_own_files(wheel_venv, tmp_path):
    probe = subprocess.run([str(wheel_venv / "python"), "-c",
                            "import orchestration, pza_fmu_src, sys; "
                            "print(orchestration.__file__); print(pza_fmu_src.__file__)"],
                           cwd=tmp_path, env=_env(), capture_output=True, text=True)
    assert probe.returncode == 0, probe.stderr
    for line in probe.stdout.split():
        assert str(ROOT) not in line and "site-packages" in line, probe.stdout


def test_every_command_runs_from_the_wheel(wheel_venv, tmp_path):
    fmus = tmp_path / "fmus"
    _run(wheel_venv, tmp_path, "--help")
    assert "fig17" in _run(wheel_venv, tmp_path, "list").stdout
    _run(wheel_venv, tmp_path, "build", "PiezoActuator", "SignalSource", "Sum", "MIMCController",
         "--out", str(fmus))
    _run(wheel_venv, tmp_path, "validate", *map(str, sorted(fmus.glob("*.fmu"))))
    _run(wheel_venv, tmp_path, "run", "fig7", "--out", "fig7", "--fmu-dir", str(fmus),
         "--stop", "0.01")
    assert (tmp_path / "fig7" / "metrics.json").is_file()
    _run(wheel_venv, tmp_path, "export-ssp", "fig7", "-o", "fig7.ssp", "--fmu-dir", str(fmus))
    _run(wheel_venv, tmp_path, "run", "fig7.ssp", "--out", "ssp", "--stop", "0.01")
    _run(wheel_venv, tmp_path, "identify", "readings", "--t1", "0.015", "--t2", "0.021",
         "--H1", "28.6", "--H2", "26.4", "--Hs", "21.1", "--step", "75", "-o", "params.json")
    spec = tmp_path / "spec.toml"
    spec.write_text('step = 0.01\n\n[[system]]\nscenario = "fig11"\nrun = "MIMC"\n'
                    'stop = 60.0\n\n[[assert]]\nsystem = "fig11/MIMC"\nmetric = "stable"\n'
                    'equals = true\n')
    _run(wheel_venv, tmp_path, "check", str(spec), "--fmu-dir", str(fmus), "--workers", "0")
    _run(wheel_venv, tmp_path, "sweep", "fig11", "--run", "MIMC", "--grid",
         "controller.alpha=1.5:2.5:2", "--out", "sweep", "--fmu-dir", str(fmus), "--stop", "30",
         "--workers", "1")
    assert (tmp_path / "sweep" / "sweep.csv").is_file()
    _run(wheel_venv, tmp_path, "bench", "--quick", "--fmu-dir", str(fmus), "--out",
         "bench.json", timeout=900)
    figures = (tmp_path / "bench.json").read_text()
    assert "skipped" not in figures and "doStep_us" in figures, figures[:2000]
