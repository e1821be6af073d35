"""The CI templates of examples/ci/ as a user's repository runs them (issue 24 item 4).

A scratch git repository that is not this checkout holds a copy of examples/ci/ (the user's spec
and tests) and nothing of pza-cosim; a fresh virtual environment holds a wheel of this checkout,
installed by the template's own install command with ``PZA_COSIM`` set to that wheel (a wheel
is one of the two sources the templates name; the git URL is the other and needs a published
repository).  Then every command of the template runs there, in the template's order and shell
semantics: GitHub's steps one by one (``if: always()`` steps run after a failure), GitLab's
script as one shell that stops at the first failing line.  The machine's packages are reachable
from the venv as a plain path entry (no index is needed; their .pth files, the editable install
of pza-cosim among them, are not run).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

yaml = pytest.importorskip("yaml")

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "ci"

pytestmark = pytest.mark.slow


def _env() -> dict:
    return {k: v for k, v in os.environ.items()
            if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PZA_FMU_PYTHON",
                         "PZA_FMU_DIR")}


def _commands(name: str):
    """``(commands, one_shell)`` of a template, in its order."""
    data = yaml.safe_load((EXAMPLES / name).read_text())
    if name == "github-actions.yml":
        steps = data["jobs"]["cosim"]["steps"]
        return [s["run"] for s in steps if "run" in s], False
    return list(data["cosim-checks"]["script"]), True


TEMPLATES = ("github-actions.yml", "gitlab-ci.yml")


def _run_template(name: str, wheel: Path, tmp: Path):
    """Every command of the template ``name`` in a scratch repository and a fresh venv of its
    own under ``tmp``, up to the first that fails: ``(repo, venv, env, [(script, done)])``."""
    repo = tmp / "user-project"
    shutil.copytree(EXAMPLES, repo / "examples" / "ci")
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    site = next((venv / "lib").glob("python3*/site-packages"))
    (site / "machine.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = _env()
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["PZA_COSIM"] = str(wheel)  # the template's variable, pointed at the wheel
    commands, one_shell = _commands(name)
    assert commands[0].startswith('python -m pip install "$PZA_COSIM"')
    scripts = ["set -e\n" + "\n".join(commands)] if one_shell else commands
    done = []
    for script in scripts:
        done.append((script, subprocess.run(["bash", "-c", script], cwd=repo, env=env,
                                            capture_output=True, text=True, timeout=900)))
        if done[-1][1].returncode != 0:
            break
    return repo, venv, env, done


@pytest.fixture(scope="module")
def template_runs(checkout_wheel, tmp_path_factory):
    """Both templates run at the same time, each in a repository, a venv and processes of its
    own (they share nothing but the wheel they install; waiting on subprocesses, the two
    threads do not contend for the interpreter): {name: what :func:`_run_template` gives}."""
    dirs = {name: tmp_path_factory.mktemp(name.split(".")[0]) for name in TEMPLATES}
    with ThreadPoolExecutor(len(TEMPLATES)) as pool:
        futures = {name: pool.submit(_run_template, name, checkout_wheel, dirs[name])
                   for name in TEMPLATES}
        return {name: f.result() for name, f in futures.items()}


@pytest.mark.parametrize("name", TEMPLATES)
def test_the_template_installs_and_checks_in_a_scratch_repository(name, template_runs):
    repo, venv, env, done = template_runs[name]
    commands, one_shell = _commands(name)
    for script, proc in done:
        assert proc.returncode == 0, f"{script}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    assert len(done) == (1 if one_shell else len(commands))  # every step ran
    # pza-cosim came from the wheel in the venv, not from this checkout
    where = subprocess.run([str(venv / "bin" / "python"), "-c",
                            "import orchestration; print(orchestration.__file__)"],
                           cwd=repo, env=env, capture_output=True, text=True, check=True)
    assert where.stdout.strip().startswith(str(venv)), where.stdout
    for xml in ("check.xml", "pytest.xml"):
        suite = ET.parse(repo / "reports" / xml).getroot().find("testsuite")
        assert int(suite.get("tests")) >= 5 and suite.get("failures") == "0", xml
    assert sorted(p.name for p in (repo / "fmus").glob("*.fmu"))


def test_the_templates_carry_what_their_reporting_needs():
    gh = yaml.safe_load((EXAMPLES / "github-actions.yml").read_text())
    assert gh["permissions"]["checks"] == "write"  # mikepenz/action-junit-report
    assert "pip install ." not in (EXAMPLES / "github-actions.yml").read_text()
    gl = yaml.safe_load((EXAMPLES / "gitlab-ci.yml").read_text())
    job = gl["cosim-checks"]
    assert job["artifacts"]["when"] == "always" and "reports/" in job["artifacts"]["paths"]
    assert job["artifacts"]["reports"]["junit"] == "reports/*.xml"
    assert any("junit_logging=system-out" in line for line in job["script"])
