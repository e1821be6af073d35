"""The one executor (orchestration.util.executor) and what it gives check, sweep and reproduce.

Issue 26, items 2 and 5: a check always reports, whatever a system's FMU does (ends its process
with ``os._exit(0)``, dies of SIGSEGV, hangs past the timeout), and the other systems are still
checked; workers die with their parent (kill -9) and one Ctrl-C ends everything within 5 s with
exit 130 and one line; the worker count is capped; a Dask scheduler address that is silent or
answers HTTP is a clear error within the connect timeout.  The rogue FMU is
``tests/faulty_fmu/fmu_rogue_block.py`` (built like a catalogue FMU), put in an SSP archive.
"""
from __future__ import annotations

import faulthandler
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from orchestration.components.build import build_script
from orchestration.engine.ssp import export_ssp
from orchestration.engine.system import Component, Connection, System
from orchestration.util.executor import Executor, SchedulerError, TaskLost, process_end

ROOT = Path(__file__).resolve().parents[2]
ROGUE_SCRIPT = ROOT / "tests" / "faulty_fmu" / "fmu_rogue_block.py"
MODES = {"clean": 0, "exits": 1, "segfaults": 2, "hangs": 3, "marks": 4, "marks_too": 4}


# ====================================================================== the executor alone
def _task(k):
    """0, 10, 20 ...; 1 ends the process (status 0), 2 SIGSEGV, 3 hangs, 4 raises."""
    if k == 1:
        os._exit(0)
    if k == 2:
        faulthandler.disable()  # pytest's handler would print every thread's stack to the log
        os.kill(os.getpid(), signal.SIGSEGV)
    if k == 3:
        time.sleep(600)
    if k == 4:
        raise ValueError("task 4 raised")
    return 10 * k


def _pid(_=None):
    return os.getpid()


def test_a_lost_worker_costs_its_task_only():
    t0 = time.monotonic()
    with Executor(2, tasks=7) as ex:
        for k in range(7):
            ex.submit(_task, k, label=f"system s{k}", timeout=3.0)
        done = {d.task: d for d in ex.results()}
    assert time.monotonic() - t0 < 30
    assert [done[k].value for k in (0, 5, 6)] == [0, 50, 60]
    assert isinstance(done[1].error, TaskLost)
    assert str(done[1].error) == "the process ended with exit code 0 while running system s1"
    assert str(done[2].error) == ("the process ended with signal 11 (SIGSEGV) while running "
                                  "system s2")
    assert str(done[3].error) == ("the process was killed after the timeout of 3 s while "
                                  "running system s3")
    assert isinstance(done[4].error, ValueError) and "task 4 raised" in str(done[4].error)


def test_in_this_process_the_tasks_run_here_in_order():
    ex = Executor(0)
    for k in (5, 4, 0):
        ex.submit(_task, k)
    got = [(d.task, d.value, type(d.error).__name__) for d in ex.results()]
    assert got == [(0, 50, "NoneType"), (1, None, "ValueError"), (2, 0, "NoneType")]
    ex.submit(_pid)
    assert next(ex.results()).value == os.getpid()


def test_the_worker_count_is_capped_by_cores_and_tasks():
    cores = os.cpu_count() or 1
    with Executor(1000, tasks=3, unit="system") as ex:
        for _ in range(6):
            ex.submit(_pid)
        pids = {d.value for d in ex.results()}
    assert ex.workers == min(3, cores) and len(pids) <= ex.workers
    assert f"--workers 1000 capped to {ex.workers}" in ex.description
    assert "core(s)" in ex.description or "3 system(s)" in ex.description
    assert os.getpid() not in pids
    with pytest.raises(ValueError, match="--workers = -1"):
        Executor(-1)


def test_process_end_texts():
    assert process_end(-9) == "the process ended with signal 9 (SIGKILL)"
    assert process_end(3) == "the process ended with exit code 3"


# ====================================================================== scheduler timeouts
def _server(answer: bytes = b""):
    """A TCP server on loopback that accepts and sends ``answer`` (nothing: silent)."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(8)
    held = []

    def serve():
        while True:
            try:
                conn, _ = sock.accept()
            except OSError:
                return
            held.append(conn)
            if answer:
                conn.sendall(answer)

    threading.Thread(target=serve, daemon=True).start()
    return sock, f"tcp://127.0.0.1:{sock.getsockname()[1]}"


@pytest.mark.parametrize("answer,words", [
    (b"", ["sent no handshake within 2 s", "--connect-timeout"]),
    (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n", ["not a Dask handshake",
                                                                  "HTTP"])],
    ids=["silent", "http"])
def test_a_scheduler_that_is_silent_or_not_dask_is_a_clear_error(answer, words):
    pytest.importorskip("distributed")
    sock, address = _server(answer)
    try:
        t0 = time.monotonic()
        with pytest.raises(SchedulerError) as err:
            Executor(2, address, connect_timeout=2.0)
        assert time.monotonic() - t0 < 10
    finally:
        sock.close()
    text = str(err.value)
    assert address in text and "EiB" not in text, text
    for w in words:
        assert w in text, text


@pytest.mark.parametrize("command", ["check", "sweep"])
def test_commands_end_on_a_silent_scheduler(tmp_path, fmu_dir, command):
    pytest.importorskip("distributed")
    sock, address = _server()
    spec = tmp_path / "spec.toml"
    spec.write_text('[[system]]\nscenario = "fig11"\nrun = "MIMC"\nstep = 0.05\nstop = 1\n'
                    '[[assert]]\nsystem = "fig11/MIMC"\nmetric = "overshoot"\nmax = 100\n')
    argv = {"check": ["check", spec, "--fmu-dir", fmu_dir],
            "sweep": ["sweep", "fig11", "--run", "MIMC", "--grid", "plant.M=0.1,0.2", "--stop",
                      "1", "--step", "0.05", "--out", tmp_path / "S", "--fmu-dir", fmu_dir]}
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg", PZA_COSIM_CONNECT_TIMEOUT="3")
    try:
        t0 = time.monotonic()
        p = subprocess.run([sys.executable, "-m", "orchestration.cli", *map(str, argv[command]),
                            "--scheduler", address], env=env, capture_output=True, text=True,
                           timeout=60)
        wall = time.monotonic() - t0
    finally:
        sock.close()
    assert p.returncode == 2, p.stderr
    assert wall < 30, wall
    last = p.stderr.strip().splitlines()[-1]
    assert address in last and "no handshake within 3 s" in last, p.stderr
    assert "Traceback" not in p.stderr


def test_a_task_past_its_timeout_on_dask_is_lost_and_the_others_run():
    """Before: the timeout was not applied on a scheduler (a hung run hung the command).
    Standard-library tasks, so that the Dask workers need nothing of the tests."""
    import operator

    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        t0 = time.monotonic()
        with Executor(scheduler=cluster.scheduler_address) as ex:
            ex.submit(time.sleep, 600, label="system hangs", timeout=3.0)
            for k in range(3):
                ex.submit(operator.mul, k, 7, label=f"system s{k}", timeout=30.0)
            done = {d.label: d for d in ex.results()}
        wall = time.monotonic() - t0
        assert wall < 30, wall
        assert isinstance(done["system hangs"].error, TaskLost), done
        assert "timeout of 3 s on the Dask scheduler" in str(done["system hangs"].error)
        assert [done[f"system s{k}"].value for k in range(3)] == [0, 7, 14], done
    # its one thread held by a hung task: the next task is lost, not waited for
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        with Executor(scheduler=cluster.scheduler_address) as ex:
            ex.submit(time.sleep, 600, label="system hangs", timeout=2.0)
            ex.submit(operator.mul, 1, 7, label="system late", timeout=30.0)
            done = {d.label: d for d in ex.results()}
    assert "timeout of 2 s" in str(done["system hangs"].error), done
    assert isinstance(done["system late"].error, TaskLost), done
    assert "held by a task cancelled past its timeout" in str(done["system late"].error)


# ====================================================================== a check always reports
@pytest.fixture(scope="module")
def rogue_ssps(fmu_dir, tmp_path_factory):
    """An SSP per mode: a square wave through the rogue block into a Sum, 1 s at 10 ms."""
    out = tmp_path_factory.mktemp("rogue")
    fmu = build_script(ROGUE_SCRIPT, "RogueBlock", out, extra=True)
    paths = {}
    for name, mode in MODES.items():
        comps = [Component("source", "SignalSource", {"waveform": 4, "frequency": 3.0}),
                 Component("rogue", "RogueBlock", {"mode": mode, "at": 3}, fmu=str(fmu)),
                 Component("output", "Sum", {"k1": 1.0, "k2": 0.0, "k3": 0.0})]
        cons = [Connection("source.y", "rogue.u"), Connection("rogue.y", "output.u1")]
        system = System(f"rogue_{name}", comps, cons, record=["source.y", "output.y"])
        paths[name] = export_ssp(system, out / f"{name}.ssp", step=0.01, stop_time=1.0,
                                 fmu_dir=fmu_dir)
    return paths


def _spec(tmp_path: Path, ssps, names) -> Path:
    text = ""
    for n in names:
        text += f'[[system]]\nname = "{n}"\nssp = "{ssps[n]}"\n\n'
    for n in names:
        text += (f'[[assert]]\nname = "{n} bounded"\nsystem = "{n}"\nsignal = "output.y"\n'
                 f'window = [0.0, 1.0]\nmin = -2.0\nmax = 2.0\n\n')
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    return spec


def _check(argv, timeout=240.0):
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "orchestration.cli", "check", *map(str, argv)],
                       env=env, capture_output=True, text=True, timeout=timeout)
    return p, time.monotonic() - t0


WHY = {"exits": "the process ended with exit code 0 while running system exits",
       "segfaults": "the process ended with signal 11 (SIGSEGV) while running system segfaults",
       "hangs": "the process was killed after the timeout of 8 s while running system hangs"}


def test_a_check_reports_every_system_whatever_its_fmu_does(rogue_ssps, fmu_dir, tmp_path):
    names = ["exits", "segfaults", "hangs", "clean"]
    junit = tmp_path / "junit.xml"
    p, wall = _check([_spec(tmp_path, rogue_ssps, names), "--fmu-dir", fmu_dir, "--junit",
                      junit, "--timeout", "8", "--workers", "2"])
    assert p.returncode == 1, (p.returncode, p.stdout, p.stderr[-2000:])
    lines = p.stdout.splitlines()
    for n in ("exits", "segfaults", "hangs"):
        line = next((x for x in lines if x.startswith(f"ERROR {n} bounded")), None)
        assert line is not None and WHY[n] in line, p.stdout
    assert any(x.startswith("PASS  clean bounded") for x in lines), p.stdout
    assert "1/4 assertion(s) passed, 0 failed, 3 error(s)" in p.stdout, p.stdout
    cases = {c.get("name"): c for c in ET.parse(junit).getroot().iter("testcase")}
    rogues = ("exits", "segfaults", "hangs")
    assert {n for n, c in cases.items() if c.find("error") is not None} == \
        {f"{n} bounded" for n in rogues} | {f"{n}: run" for n in rogues}  # + the failed runs
    assert cases["clean bounded"].find("error") is None
    assert wall < 120, wall


@pytest.mark.parametrize("rogue", ["exits", "segfaults"])
def test_a_one_system_check_reports_by_default(rogue_ssps, fmu_dir, tmp_path, rogue):
    """Before: ``os._exit(0)`` in the FMU gave exit 0 with no line, no summary, no JUnit;
    SIGSEGV gave 139 with no line (the one system ran in the check's own process)."""
    junit = tmp_path / "junit.xml"
    p, _ = _check([_spec(tmp_path, rogue_ssps, [rogue]), "--fmu-dir", fmu_dir, "--junit",
                   junit])
    assert p.returncode == 1, (p.returncode, p.stdout, p.stderr[-2000:])
    assert f"ERROR {rogue} bounded" in p.stdout and WHY[rogue] in p.stdout, p.stdout
    assert "0/1 assertion(s) passed" in p.stdout and junit.is_file()


def test_each_system_runs_in_a_fresh_process(rogue_ssps, fmu_dir, tmp_path):
    """Before: one local worker ran both systems, and the second saw what the first one's FMU
    had left in the process (its mark: a RuntimeError, an ERROR line)."""
    p, _ = _check([_spec(tmp_path, rogue_ssps, ["marks", "marks_too"]), "--fmu-dir", fmu_dir,
                   "--workers", "1"])
    assert p.returncode == 0, (p.returncode, p.stdout, p.stderr[-2000:])
    assert "PASS  marks bounded" in p.stdout and "PASS  marks_too bounded" in p.stdout
    # the same two systems in one process: the mark is seen, so the rogue block does work
    p, _ = _check([_spec(tmp_path, rogue_ssps, ["marks", "marks_too"]), "--fmu-dir", fmu_dir,
                   "--workers", "0"])
    assert p.returncode == 1 and "another system ran in this process" in p.stdout, p.stdout


def test_fresh_workers_alone():
    with Executor(1, tasks=3, tasks_per_worker=1) as ex:
        for k in range(3):
            ex.submit(_pid, label=f"t{k}")
        pids = [d.value for d in ex.results()]
    with Executor(1, tasks=3) as ex:
        for k in range(3):
            ex.submit(_pid, label=f"t{k}")
        reused = [d.value for d in ex.results()]
    assert len(set(pids)) == 3 and os.getpid() not in pids, pids
    assert len(set(reused)) == 1, reused


def test_workers_0_runs_in_the_check_process(rogue_ssps, fmu_dir, tmp_path):
    """What --workers 0 gives up (docs/check.md): an FMU that ends the process ends the
    check, with no line and no JUnit file."""
    junit = tmp_path / "junit.xml"
    p, _ = _check([_spec(tmp_path, rogue_ssps, ["exits"]), "--fmu-dir", fmu_dir, "--junit",
                   junit, "--workers", "0"])
    assert p.returncode == 0 and "assertion(s) passed" not in p.stdout
    assert not junit.exists()


# ====================================================================== workers die with parent
def _children(pid: int):
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True,
                         text=True).stdout
    return [int(x) for x in out.split()]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _workers_of(p, n: int = 2, within: float = 60.0) -> list:
    """The child processes of ``p`` once there are ``n`` of them (or what there is after
    ``within`` [s])."""
    deadline = time.monotonic() + within
    workers = []
    while time.monotonic() < deadline and len(workers) < n:
        time.sleep(0.5)
        workers = _children(p.pid)
    return workers


def _ctrl_c(pids) -> None:
    """SIGINT to every one of ``pids``, as a terminal sends Ctrl-C to its foreground group."""
    for pid in pids:
        try:
            os.kill(pid, signal.SIGINT)
        except ProcessLookupError:
            pass


def _outliving(workers, within: float) -> list:
    """The workers still alive after ``within`` [s] (0: now), killed so that they are not left
    to the next test."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    left = [w for w in workers if _alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    return left


def _start_hanging_check(rogue_ssps, fmu_dir, tmp_path):
    spec = _spec(tmp_path, rogue_ssps, ["hangs", "clean"])
    (tmp_path / "tmp").mkdir()  # the check's own temporary folder: what is left is seen here
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg", TMPDIR=str(tmp_path / "tmp"))
    p = subprocess.Popen([sys.executable, "-m", "orchestration.cli", "check", str(spec),
                          "--fmu-dir", str(fmu_dir), "--workers", "2"], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    workers = _workers_of(p)
    assert len(workers) == 2, "the check did not start its two workers"
    time.sleep(3.0)  # the hanging system reaches its sleep in FMU code
    return p, workers


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and ps --ppid")
def test_kill_9_of_check_takes_its_workers_with_it(rogue_ssps, fmu_dir, tmp_path):
    p, workers = _start_hanging_check(rogue_ssps, fmu_dir, tmp_path)
    p.kill()
    p.communicate(timeout=30)
    left = _outliving(workers, 5.0)
    assert not left, f"workers {left} outlived their parent"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and ps --ppid")
def test_one_ctrl_c_ends_check_and_its_workers_within_5_s(rogue_ssps, fmu_dir, tmp_path):
    p, workers = _start_hanging_check(rogue_ssps, fmu_dir, tmp_path)
    t0 = time.monotonic()
    _ctrl_c([p.pid] + workers)
    try:
        _, err = p.communicate(timeout=30)
    finally:
        p.kill()
    wall = time.monotonic() - t0
    left = _outliving(workers, 0.0)
    assert p.returncode == 130, err
    assert wall < 5.0, wall
    assert not left
    # before: the worker killed in FMU code left its pza_check_* folder (the SSP unpacked)
    assert not list((tmp_path / "tmp").iterdir()), list((tmp_path / "tmp").iterdir())
    lines = [x for x in err.splitlines() if x.strip() and not x.startswith("pza-cosim check: [")
             and "system(s)" not in x]
    assert lines == ["pza-cosim check: interrupted (a run in progress, if any, is left as "
                     "<name>.partial.csv; finished results are complete)"], err
    assert "Traceback" not in err


def test_sweep_workers_are_capped_and_said(tmp_path, fmu_dir):
    import json

    from orchestration.tools import sweep as S

    spec = S.SweepSpec("fig11", "MIMC", {}, stop=1.0, step=0.05, fmu_dir=str(fmu_dir))
    done = S.sweep(spec, [{"plant.M": 0.1}, {"plant.M": 0.2}], tmp_path / "out",
                   workers=1000, plot=False, progress=False)
    assert done["run"] == 2 and all(r["verdict"] == "ok" for r in done["rows"])
    ex = json.loads((tmp_path / "out" / "sweep.json").read_text())["executor"]
    assert ex["workers"] == min(2, os.cpu_count() or 1) and ex["requested"] == 1000, ex


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and ps --ppid")
@pytest.mark.parametrize("how", ["kill-9", "ctrl-c"])
@pytest.mark.parametrize("command", ["sweep", "reproduce"])
def test_sweep_and_reproduce_take_their_workers_with_them(fmu_dir, tmp_path, command, how):
    """Before (measured at f4353bc): ``reproduce``'s ProcessPoolExecutor workers outlived a
    kill -9, and one Ctrl-C left it running past 60 s; ``sweep``'s LocalCluster took 5.2 s
    on one Ctrl-C and printed its tracebacks (CancelledError), though its nannies did follow
    a kill -9."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    argv = {"sweep": ["sweep", "fig11", "--run", "MIMC", "--grid", "plant.M=0.1,0.2,0.3,0.4",
                      "--stop", "600", "--step", "0.001", "--out", str(tmp_path / "S")],
            "reproduce": ["reproduce", "--out", str(tmp_path / "R"), "--step", "scenario",
                          "fig14", "fig17"]}[command]
    p = subprocess.Popen([sys.executable, "-m", "orchestration.cli", *argv, "--fmu-dir",
                          str(fmu_dir), "--workers", "2", "--quiet"], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    workers = _workers_of(p)
    assert len(workers) >= 2, f"the {command} did not start its workers"
    time.sleep(2.0)
    t0 = time.monotonic()
    if how == "kill-9":
        p.kill()
    else:
        _ctrl_c([p.pid] + workers)
    try:
        _, err = p.communicate(timeout=30)
    finally:
        p.kill()
    left = _outliving(workers, 5.0)
    wall = time.monotonic() - t0
    assert not left, f"workers {left} outlived the {command}"
    assert wall < 5.0, wall
    if how == "ctrl-c":
        assert p.returncode == 130 and "Traceback" not in err, err
        assert err.strip().splitlines()[-1].startswith(f"pza-cosim {command}: interrupted"), err
