"""The built FMUs outside this checkout: clean Python hosts, a C host, several versions at once.

Everything here runs the FMUs as a user of another tool would: in a virtual environment with only
fmpy, numpy, scipy and libcosimpy (no pza-cosim, no pythonfmu; made once and cached, see
``clean_python``), with the working directory outside the checkout, or in a small C host with no
Python in it (``tests/native/c_host.c``) and nothing in its environment.  What would hide a
broken FMU in the other tests (the editable install of pza_fmu_src) is absent there.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from orchestration.components import build
from orchestration.paper import scenarios as sc
from orchestration.engine.ssp import export_ssp

HERE = Path(__file__).resolve().parents[1]  # tests/: clean_host/, native/
CLEAN = HERE / "clean_host"
#: what the clean environment holds (and nothing of this project); ecospy's binaries need the
#: system's libtbb12 (Debian: apt-get install libtbb12), the ecos test is skipped without it
CLEAN_PACKAGES = ("fmpy", "numpy", "scipy", "libcosimpy", "ecospy")


# ====================================================================== the hosts
def _clean_env(**extra):
    """The environment of a clean host: no PYTHONPATH/PYTHONHOME, nothing of this checkout."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV")}
    env.update(extra)
    return env


@pytest.fixture(scope="session")
def clean_python() -> Path:
    """The python of a virtual environment with only :data:`CLEAN_PACKAGES`: made once per
    machine under ``~/.cache/pza-cosim`` (or ``$PZA_CLEAN_VENV``) and reused."""
    tag = f"py{sys.version_info[0]}{sys.version_info[1]}-" + "-".join(CLEAN_PACKAGES)
    root = Path(os.environ.get("PZA_CLEAN_VENV",
                               Path.home() / ".cache" / "pza-cosim" / f"clean-venv-{tag}"))
    python = root / "bin" / "python"
    ok = root / ".complete"
    if not ok.is_file():
        shutil.rmtree(root, ignore_errors=True)
        subprocess.run([sys.executable, "-m", "venv", str(root)], check=True)
        proc = subprocess.run([str(python), "-m", "pip", "install", "--quiet",
                               "--disable-pip-version-check", *CLEAN_PACKAGES],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            pytest.fail(f"could not make the clean venv {root}: {proc.stderr[-2000:]}")
        ok.write_text("ok\n")
    # it is clean: neither this project nor pythonfmu can be imported there
    probe = subprocess.run([str(python), "-c", "import importlib.util as u; print("
                            "[n for n in ('pza_fmu_src', 'orchestration', 'pythonfmu') "
                            "if u.find_spec(n)])"], capture_output=True, text=True,
                           cwd=root, env=_clean_env())
    assert probe.stdout.strip() == "[]", probe.stdout + probe.stderr
    return python


def run_clean(python: Path, script: str, *args, cwd: Path):
    """Run ``tests/clean_host/<script>`` in the clean environment; its JSON output."""
    proc = subprocess.run([str(python), str(CLEAN / script), *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, env=_clean_env(),
                          timeout=600)
    return _clean_output(script, proc.returncode, proc.stdout, proc.stderr)


def _clean_output(script: str, returncode: int, stdout: str, stderr: str):
    assert returncode == 0, (f"{script} exited {returncode}:\n"
                             f"{stdout[-2000:]}\n{stderr[-4000:]}")
    return json.loads(stdout.splitlines()[-1])


class _CleanProcess:
    """``tests/clean_host/<script>`` started in the clean environment and left to run (its
    output to files, so that a full pipe never stalls it); :meth:`result` waits for it."""

    def __init__(self, python: Path, script: str, *args, cwd: Path):
        self.script = script
        self.out, self.err = (cwd / f"{Path(script).stem}.{s}" for s in ("stdout", "stderr"))
        with open(self.out, "w") as out, open(self.err, "w") as err:
            self.proc = subprocess.Popen([str(python), str(CLEAN / script), *map(str, args)],
                                         stdout=out, stderr=err, text=True, cwd=cwd,
                                         env=_clean_env())

    def result(self, timeout: float):
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f"{self.script} did not finish within {timeout} s")
        return _clean_output(self.script, self.proc.returncode, self.out.read_text(),
                             self.err.read_text())

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture(scope="session")
def c_host(tmp_path_factory) -> Path:
    """tests/native/c_host.c compiled with the system's C compiler."""
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.fail("no C compiler (cc/gcc) on this machine: the build needs one too")
    out = tmp_path_factory.mktemp("c_host") / "c_host"
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    subprocess.run([cc, "-O1", f"-I{headers}", str(HERE / "native" / "c_host.c"), "-o",
                    str(out), "-ldl"], check=True)
    return out


def _extract(fmu: Path, dest: Path):
    """(folder, modelIdentifier, GUID) of ``fmu`` extracted into ``dest``."""
    md = read_model_description(str(fmu))
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(dest)
    for so in (dest / "binaries" / "linux64").glob("*.so"):
        so.chmod(0o755)
    return str(dest), md.coSimulation.modelIdentifier, md.guid


def _run_c_host(c_host: Path, fmus, env, steps=100):
    args = [str(c_host), str(steps)]
    for fmu in fmus:
        args += list(fmu)
    return subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)


# ====================================================================== 1. self-contained
def test_all_eight_fmus_run_together_in_one_clean_process(clean_python, fmu_dir, tmp_path):
    """Every FMU of the catalogue in one fmpy process of the clean environment, each after the
    others (pythonfmu's module names used to clash there), gives what it gives here."""
    fmus = sorted(Path(fmu_dir).glob("*.fmu"))
    assert len(fmus) == len(build.available_models()) >= 8
    got = run_clean(clean_python, "run_fmus.py", 0.02, 1e-3, *fmus, cwd=tmp_path)
    for fmu, outputs_there in zip(fmus, got):
        md = read_model_description(str(fmu))
        outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        here = simulate_fmu(str(fmu), stop_time=0.02, step_size=1e-3, output_interval=1e-3,
                            output=outputs)
        for name in outputs:
            assert outputs_there[name] == here[name].tolist(), (fmu.name, name)


def _other_version(tmp_path: Path) -> Path:
    """A copy of the source tree whose Sum adds 1 to its output (another version of it)."""
    src = tmp_path / "src" / "pza_fmu_src"
    shutil.copytree(build.SRC, src, ignore=shutil.ignore_patterns("__pycache__"))
    script = src / "fmu_sum.py"
    text = script.read_text()
    assert "+ self.k3 * self.u3\n" in text
    script.write_text(text.replace("+ self.k3 * self.u3\n", "+ self.k3 * self.u3 + 1.0\n"))
    return src


@pytest.fixture(scope="module")
def two_versions(fmu_dir, tmp_path_factory):
    """(this version's Sum.fmu, another version's Sum.fmu)."""
    tmp = tmp_path_factory.mktemp("versions")
    src = _other_version(tmp)
    other = build.build_script(src / "fmu_sum.py", "Sum", tmp / "other", src=src)
    return Path(fmu_dir) / "Sum.fmu", other


def _sum_outputs(fmu: Path):
    res = simulate_fmu(str(fmu), stop_time=0.003, step_size=1e-3, output=["y"],
                       start_values={"u1": 2.0, "u2": 3.0})
    return res["y"].tolist()


def test_two_versions_of_an_fmu_run_side_by_side_in_a_clean_process(clean_python, two_versions,
                                                                    tmp_path):
    ours, other = two_versions
    assert read_model_description(str(ours)).guid != read_model_description(str(other)).guid
    got = run_clean(clean_python, "run_fmus.py", 0.003, 1e-3, ours, other, ours, cwd=tmp_path)
    # run_fmus.py uses the default inputs (0): this version gives 0, the other 1
    assert [g["y"] for g in got] == [[0.0] * 4, [1.0] * 4, [0.0] * 4]


def test_an_fmu_runs_the_code_it_was_built_from_not_the_checkouts(two_versions):
    """This process has imported the checkout's pza_fmu_src (the editable install): the FMU built
    from other sources still runs its own code, and the checkout's FMU the checkout's."""
    import pza_fmu_src.fmu_sum  # noqa: F401  (the checkout's version, imported first)

    ours, other = two_versions
    assert _sum_outputs(other) == [6.0] * 4  # 2 + 3 + 1 (its code)
    assert _sum_outputs(ours) == [5.0] * 4
    assert _sum_outputs(other) == [6.0] * 4


def test_the_package_name_follows_the_sources(tmp_path):
    """Two trees that differ in one byte pack under different names; the same tree under one."""
    src = _other_version(tmp_path)
    assert build.package_name("Sum") == build.package_name("Sum")
    assert build.package_name("Sum") != build.package_name("Sum", src=src)
    assert build.package_name("Sum") != build.package_name("PIDController")


# ====================================================================== 3-4. C host, exit
def test_c_host_with_nothing_in_its_environment_runs_two_fmus_and_exits_0(c_host, fmu_dir,
                                                                         tmp_path):
    """No Python in the host, no variable set at all: the loader finds the interpreter the FMUs
    were built with, and the host exits 0 every time (it used to abort at exit with 'free():
    corrupted unsorted chunks', and to fail at dlopen without a preloaded libpython)."""
    fmus = [_extract(Path(fmu_dir) / f"{m}.fmu", tmp_path / m)
            for m in ("PiezoActuator", "MIMCController")]
    for _ in range(5):
        proc = _run_c_host(c_host, fmus, env={})
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "c_host: 2 FMUs, 100 steps, ok" in proc.stdout


def test_c_host_with_libpython_preloaded_the_old_way_exits_0(c_host, fmu_dir, tmp_path):
    """The recipe the docs gave before (LD_PRELOAD of libpython, PYTHONHOME, PYTHONPATH) still
    works, and no longer aborts at exit: the loader starts the preloaded interpreter itself."""
    import sysconfig

    lib = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    if not lib.is_file():
        pytest.skip(f"this Python has no shared libpython ({lib})")
    fmus = [_extract(Path(fmu_dir) / f"{m}.fmu", tmp_path / m)
            for m in ("PiezoActuator", "MIMCController")]
    import numpy

    env = {"LD_PRELOAD": str(lib), "PYTHONHOME": sys.base_prefix,
           "PYTHONPATH": str(Path(numpy.__file__).resolve().parent.parent)}
    for _ in range(3):
        proc = _run_c_host(c_host, fmus, env=env)
        assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def unrecorded_fmus(tmp_path_factory):
    """Sum and PiezoActuator built with no interpreter recorded: they must find one on PATH."""
    out = tmp_path_factory.mktemp("unrecorded")
    return [build.build_fmu(m, out, python="") for m in ("Sum", "PiezoActuator")]


def test_c_host_finds_python3_on_path(c_host, unrecorded_fmus, tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python3").symlink_to(Path(sys.executable).resolve())
    fmus = [_extract(f, tmp_path / f.stem) for f in unrecorded_fmus]
    proc = _run_c_host(c_host, fmus, env={"PATH": str(bin_dir)})
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_c_host_without_any_python_gets_a_logged_reason_not_a_crash(c_host, unrecorded_fmus,
                                                                   tmp_path):
    fmus = [_extract(unrecorded_fmus[0], tmp_path / "Sum")]
    proc = _run_c_host(c_host, fmus, env={})
    assert proc.returncode == 1, proc.stdout + proc.stderr  # fmi2Instantiate failed, no signal
    assert "no Python interpreter found" in proc.stderr and "PZA_FMU_PYTHON" in proc.stderr
    proc = _run_c_host(c_host, fmus, env={"PZA_FMU_PYTHON": "/nonexistent/python3"})
    assert proc.returncode == 1 and "/nonexistent/python3 (PZA_FMU_PYTHON) does not run" in \
        proc.stderr


def test_c_host_names_a_python_without_numpy(c_host, unrecorded_fmus, tmp_path):
    bare = tmp_path / "bare"  # a venv without numpy, on PATH
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True)
    fmus = [_extract(unrecorded_fmus[0], tmp_path / "Sum")]
    proc = _run_c_host(c_host, fmus, env={"PATH": str(bare / "bin")})
    assert proc.returncode == 1
    assert "cannot import numpy and scipy" in proc.stderr and "pip install numpy scipy" in \
        proc.stderr, proc.stderr


# ====================================================================== 2. SSP in clean hosts
ALL_RUNS = [(s.id, r) for s in sc.SCENARIOS.values() for r in s.run_names]
STEP = 0.01
#: how long the archives run after their scenario's first event (t = 0 for a scenario without
#: a marked event: a noise or a sine from the start) [s]: the event, the longest delay of any
#: loop (5 s, fig14) and the response after it, where every connection has carried a signal
#: and a wrong parameter, connection, start value or transfer shows; the samples are compared
#: one by one (to 1e-9 of the range), not a settling time.  It was 30 s for every scenario
#: (still so for fig11 and fig14, whose first event is at 20 s); what came after repeated the
#: loops' dynamics and was half of this fixture's time
RESPONSE = 10.0


def _stop(scenario: str) -> float:
    """The stop time of a scenario's exported archives [s]: its first event plus
    :data:`RESPONSE`, at most the scenario's own stop time."""
    scn = sc.get(scenario)
    return min(scn.stop_time, (min(scn.events) if scn.events else 0.0) + RESPONSE)


@pytest.fixture(scope="module")
def ssp_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("clean_ssp")


ENGINES = ("run_ssp_libcosim.py", "run_ssp_fmpy.py", "run_ssp_ecos.py")


def _engine_available(python: Path, engine: str) -> bool:
    module = {"run_ssp_ecos.py": "ecospy"}.get(engine)
    return module is None or subprocess.run([str(python), "-c", f"import {module}"],
                                            capture_output=True, env=_clean_env()).returncode == 0


def _jobs(path: Path, jobs):
    path.write_text(json.dumps(jobs))
    return path


@pytest.fixture(scope="module")
def ssp_runs(clean_python, fmu_dir, ssp_dir):
    """Every run of every scenario exported as SSP (once) and run by each engine of the clean
    environment, all archives in one process per engine, the engines' processes at the same
    time (each is a process of its own, independent of the others); meanwhile this process runs
    every archive with ``pza-cosim run FILE.ssp``'s function (:func:`run_ssp`) under libcosim's
    transfer convention (jacobi-single-transfer).

    Returns ``({(scenario, run): (job, {engine: results})}, {(scenario, run): Result})``."""
    from orchestration.engine.ssp import run_ssp

    jobs, keys = [], []
    for scenario, run in ALL_RUNS:
        system = sc.get(scenario).system(run)
        stop = _stop(scenario)
        path = export_ssp(system, ssp_dir / f"{scenario}_{run}.ssp", STEP, stop,
                          fmu_dir=fmu_dir)
        jobs.append({"ssp": str(path), "stop": stop, "step": STEP, "names": list(system.record)})
        keys.append((scenario, run))
    jobs_file = _jobs(ssp_dir / "jobs.json", jobs)
    engines = [e for e in ENGINES if _engine_available(clean_python, e)]
    started = [_CleanProcess(clean_python, e, jobs_file, cwd=ssp_dir) for e in engines]
    try:
        ours = {}
        for key, job in zip(keys, jobs):
            ours[key] = run_ssp(job["ssp"], algorithm="jacobi-single-transfer", on_message=None)
            assert ours[key].ok, (key, ours[key].error)
        results = {p.script: p.result(timeout=1200) for p in started}
    finally:
        for p in started:
            p.stop()
    return ({key: (job, {e: results[e][k] for e in results})
             for k, (key, job) in enumerate(zip(keys, jobs))}, ours)


@pytest.fixture(scope="module")
def clean_ssp_runs(ssp_runs):
    """{(scenario, run): (job, {engine: results})} of :func:`ssp_runs`."""
    return ssp_runs[0]


def _state_outputs(system, fmu_dir):
    """The recorded outputs that depend on no input directly (no direct feedthrough)."""
    from orchestration.engine.system import output_dependencies

    deps = {c.name: output_dependencies(read_model_description(str(Path(fmu_dir) /
                                                                   f"{c.model}.fmu")))
            for c in system.components}
    return [n for n in system.record
            if deps[n.split(".", 1)[0]].get(n.split(".", 1)[1], ["?"]) == []]


def _compare(got, ours, names, n):
    m = len(got["time"])  # libcosim's observer may lack the sample at the stop time
    assert m >= n, (m, n)
    np.testing.assert_allclose(got["time"], ours.time[:m], rtol=0, atol=1e-9)
    for name in names:
        mine = ours.get(name)[:m]
        scale = max(float(np.ptp(mine)), 1e-300)
        diff = np.max(np.abs(np.asarray(got[name]) - mine))
        assert diff <= 1e-9 * scale, (name, diff, scale)


@pytest.fixture(scope="module")
def convention_runs(ssp_runs):
    """``pza-cosim run FILE.ssp`` of every exported archive (:func:`run_ssp`, the command's
    function) with libcosim's transfer convention (jacobi-single-transfer), made by
    :func:`ssp_runs` while the clean engines ran."""
    return ssp_runs[1]


@pytest.mark.parametrize("scenario,run", ALL_RUNS, ids=[f"{s}-{r}" for s, r in ALL_RUNS])
@pytest.mark.parametrize("engine", ENGINES[:2], ids=["libcosim", "fmpy-minimal"])
def test_every_exported_ssp_runs_in_libcosim_and_a_minimal_fmpy_master(
        clean_ssp_runs, convention_runs, engine, scenario, run):
    """In the clean environment, libcosim (its own SSP reader and master) and a minimal fmpy
    master written as a user would (tests/clean_host/run_ssp_fmpy.py) run the archive, and both
    give what our master gives under their transfer convention (jacobi-single-transfer)."""
    job, got = clean_ssp_runs[(scenario, run)]
    _compare(got[engine], convention_runs[(scenario, run)], job["names"],
             int(round(job["stop"] / STEP)))


@pytest.mark.parametrize("scenario,run", ALL_RUNS, ids=[f"{s}-{r}" for s, r in ALL_RUNS])
def test_every_exported_ssp_runs_in_ecos_with_its_parameters(
        clean_ssp_runs, convention_runs, fmu_dir, scenario, run):
    """ecos applies the archive's parameters (one set name for all components) and steps like
    libcosim: every output without direct feedthrough equals ours under that convention (ecos
    samples feedthrough outputs after its input transfer, a convention of its own)."""
    job, got = clean_ssp_runs[(scenario, run)]
    if "run_ssp_ecos.py" not in got:
        pytest.skip("ecospy does not load in the clean venv (its binaries need libtbb12: "
                    "apt-get install libtbb12)")
    system = sc.get(scenario).system(run)
    states = _state_outputs(system, fmu_dir)
    assert "plant.x" in states
    _compare(got["run_ssp_ecos.py"], convention_runs[(scenario, run)], states,
             int(round(job["stop"] / STEP)))


# ====================================================================== no crash at exit
def test_parallel_clean_hosts_never_abort_at_exit(clean_python, fmu_dir, ssp_dir):
    """20 runs of the minimal fmpy master, two at a time, all exit 0 (the 100-run stress with
    pza-cosim run FILE.ssp too is benchmarks/exit_stress.py; docs/fmus.md has its counts)."""
    system = sc.get("fig11").system("MIMC")
    path = export_ssp(system, ssp_dir / "stress.ssp", STEP, 1.0, fmu_dir=fmu_dir)
    jobs = _jobs(ssp_dir / "stress.json", [{"ssp": str(path), "stop": 1.0, "step": STEP,
                                            "names": ["plant.x"]}])

    def one(_):
        proc = subprocess.run([str(clean_python), str(CLEAN / "run_ssp_fmpy.py"), str(jobs)],
                              capture_output=True, text=True,
                              cwd=ssp_dir, env=_clean_env(), timeout=300)
        return proc.returncode, proc.stderr[-500:]

    with ThreadPoolExecutor(2) as pool:
        codes = list(pool.map(one, range(20)))
    assert all(rc == 0 for rc, _ in codes), codes


# ====================================================================== FMI 3.0
def test_the_fmi3_set_runs_in_one_clean_process_with_the_fmi2_set(clean_python, fmu_dir,
                                                                   fmi3_dir, tmp_path):
    """Every FMI 3.0 FMU and every FMI 2.0 FMU in one fmpy process of the clean environment
    (no pza-cosim, no pythonfmu, no pythonfmu3 there), one after the other: each FMI 3.0 FMU
    gives, through fmpy's FMI 3 API, what the FMI 2.0 FMU of the same model gives."""
    probe = subprocess.run([str(clean_python), "-c", "import importlib.util as u; "
                            "print(u.find_spec('pythonfmu3') is None)"],
                           capture_output=True, text=True, cwd=tmp_path, env=_clean_env())
    assert probe.stdout.strip() == "True"
    models = build.available_models()
    fmus3 = [Path(fmi3_dir) / f"{m}.fmu" for m in models]
    fmus2 = [Path(fmu_dir) / f"{m}.fmu" for m in models]
    got = run_clean(clean_python, "run_fmus.py", 0.02, 1e-3, *fmus3, *fmus2, *fmus3[:2],
                    cwd=tmp_path)
    n = len(models)
    assert len(got) == 2 * n + 2
    for k, model in enumerate(models):
        assert got[k] == got[n + k], model
        assert got[k], model
    assert got[2 * n:] == got[:2]  # a second instance of the first two, after all the others


def test_two_versions_of_an_fmi3_fmu_run_side_by_side_in_a_clean_process(clean_python, fmi3_dir,
                                                                        tmp_path):
    src = _other_version(tmp_path)
    other = build.build_script(src / "fmu_sum.py", "Sum", tmp_path / "other", src=src, fmi=3)
    ours = Path(fmi3_dir) / "Sum.fmu"
    assert read_model_description(str(ours)).guid != read_model_description(str(other)).guid
    got = run_clean(clean_python, "run_fmus.py", 0.003, 1e-3, ours, other, ours, cwd=tmp_path)
    assert [g["y"] for g in got] == [[0.0] * 4, [1.0] * 4, [0.0] * 4]
