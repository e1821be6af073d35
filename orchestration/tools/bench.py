"""``pza-cosim bench``: the benchmarks, each side by side with its reference.

One run measures, on the same FMUs and the same communication steps:

a. **master overhead** -- :func:`orchestration.engine.master.simulate` against a bare hand-written loop
   on fmpy's ``FMU2Slave`` that makes the same FMI calls in the same order (checked: the two
   records are bit-identical), on the M-IMC loop of fig11.  Two bare loops are timed: the
   Pythonic fmpy API (``getReal``/``setReal``/``doStep``, what a hand-written fmpy loop looks
   like) and the raw ctypes functions with arrays built once (the floor for these calls from
   Python).  Ratios master / bare, whole run and stepping loop alone;
b. **libcosim** -- the same loop exported as SSP (:func:`orchestration.engine.ssp.export_ssp`) and run
   by libcosim (``libcosimpy``, fixed-step Jacobi-type algorithm), against our Jacobi master on
   the same archive's system; wall times and the largest difference of the recorded output.
   Skipped, with the reason, when libcosimpy is not importable;
c. **monolithic reference** -- each chosen run against :func:`orchestration.paper.references.reference`
   (independent linear model of the same diagram): largest error and both wall times;
d. **per-FMU step cost** -- one communication step of every FMU, split into the FMI call
   overhead (a trivial FMU's ``doStep`` + ``setReal`` + ``getReal``: the Sum FMU, which computes
   nothing), the FMU's own Python numerics (its bare core's step) and the rest (the slave
   layer: checks of inputs and outputs), reusing the ``run()`` functions of :mod:`orchestration.tools.benchmarks`.

Figures go to JSON; nothing is asserted (timings are not tests).  ``--convergence`` adds the
order study of :func:`convergence` (max error against the monolithic reference over a range
of steps, Jacobi and Gauss-Seidel, with and without input extrapolation) and its log-log PNG.
"""
from __future__ import annotations

import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from orchestration.engine import ssp
from orchestration.engine.master import (
    DEFAULT_FMU_DIR,
    Execution,
    FMUFactory,
    GaussSeidel,
    Observer,
    VariableStep,
    exact_delay_order,
    package_versions,
    simulate,
)
from orchestration.paper import references as R
from orchestration.paper.scenarios import K_PLANT, UNIT, get
from orchestration.tools.benchmarks import fmu_blocks, fmu_controllers, fmu_plant
from orchestration.tools.runner import clean
from orchestration.util.output import atomic_path, atomic_write_text
from orchestration.util.archive import extract_fmu

__all__ = ["bare_loop_mimc", "bench_master", "bench_libcosim", "bench_reference",
           "bench_fmus", "convergence", "observed_order", "plot_convergence", "run_bench",
           "LoopTimer", "bench_variable_step", "loop_scales"]

OUTPUT = "output.y"
ROOT = Path(__file__).resolve().parents[2]


class LoopTimer(Observer):
    """Wall time of the stepping loop alone: from the first sample (after initialization) to
    the end of the run."""

    def start(self, names, types, n_max):
        self.t_first = None
        self.t_end = None

    def sample(self, n, t, row):
        if n == 0:
            self.t_first = time.perf_counter()

    def finish(self):
        self.t_end = time.perf_counter()

    @property
    def seconds(self) -> float:
        return self.t_end - self.t_first


# ====================================================================== (a) bare loop
def bare_loop_mimc(fmu_dir: Union[str, Path], stop: float, h: float, *, raw: bool = False,
                   scenario: str = "fig11", run: str = "MIMC") -> Tuple[np.ndarray, float, float]:
    """The M-IMC loop of ``scenario`` written by hand on fmpy's ``FMU2Slave``.

    The FMI calls and their order are those the master makes for this diagram (Gauss-Seidel
    order reference, disturbance, plant, output, controller; each instance's outputs passed on
    right after its step; then controller.u -> plant.u; then the five recorded outputs read).
    ``raw`` calls the shared library's ctypes functions with arrays built once instead of the
    Pythonic ``getReal``/``setReal``/``doStep``.  Returns (record, total s, loop s); the record's
    columns are time and reference.y, disturbance.y, controller.u, plant.x, output.y.
    """
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference

    t_start = time.perf_counter()
    system = get(scenario).system(run)
    comps = {c.name: c for c in system.components}
    names = [c.name for c in system.components]  # instantiation order of the master
    fmu_dir = Path(fmu_dir)
    md, unzip, slaves = {}, {}, {}
    for name in names:
        path = str(fmu_dir / f"{comps[name].model}.fmu")
        if comps[name].model not in unzip:
            unzip[comps[name].model] = extract_fmu(path)
            md[comps[name].model] = read_model_description(path)
    try:
        for name in names:
            m = md[comps[name].model]
            s = FMU2Slave(guid=m.guid, unzipDirectory=unzip[comps[name].model],
                          modelIdentifier=m.coSimulation.modelIdentifier, instanceName=name)
            s.instantiate(loggingOn=True)
            slaves[name] = s

        def vr(inst: str, var: str) -> int:
            for v in md[comps[inst].model].modelVariables:
                if v.name == var:
                    return v.valueReference
            raise KeyError(var)

        # parameters, as the master sets them (grouped by type, in declaration order)
        for name in names:
            groups: Dict[str, Tuple[List[int], List]] = {}
            variables = {v.name: v for v in md[comps[name].model].modelVariables}
            for k, val in comps[name].parameters.items():
                typ = variables[k].type
                groups.setdefault(typ, ([], []))[0].append(variables[k].valueReference)
                groups[typ][1].append(val)
            for typ, (vrs, vals) in groups.items():
                s = slaves[name]
                if typ == "Real":
                    s.setReal(vrs, [float(v) for v in vals])
                elif typ in ("Integer", "Enumeration"):
                    s.setInteger(vrs, [int(v) for v in vals])
                else:
                    s.setBoolean(vrs, [bool(v) for v in vals])
        ref, dist, ctrl, plant, out = (slaves[n] for n in
                                       ("reference", "disturbance", "controller", "plant", "output"))
        v_ref, v_dist = vr("reference", "y"), vr("disturbance", "y")
        v_r, v_y, v_u = vr("controller", "r"), vr("controller", "y"), vr("controller", "u")
        v_pu, v_x = vr("plant", "u"), vr("plant", "x")
        v_u1, v_u2, v_out = vr("output", "u1"), vr("output", "u2"), vr("output", "y")

        if raw:
            def getter(s, v):
                fn, c = s.dll.fmi2GetReal, s.component
                a, val = (fmi2ValueReference * 1)(v), (fmi2Real * 1)()

                def get_() -> float:
                    if fn(c, a, 1, val) > 1:
                        raise RuntimeError("fmi2GetReal failed")
                    return val[0]
                return get_

            def setter(s, vs):
                fn, c, n = s.dll.fmi2SetReal, s.component, len(vs)
                a, val = (fmi2ValueReference * n)(*vs), (fmi2Real * n)()

                def set_(*x) -> None:
                    val[:] = x
                    if fn(c, a, n, val) > 1:
                        raise RuntimeError("fmi2SetReal failed")
                return set_

            def stepper(s):
                fn, c = s.dll.fmi2DoStep, s.component

                def step_(t, hh) -> None:
                    if fn(c, t, hh, 1) > 1:
                        raise RuntimeError("fmi2DoStep failed")
                return step_
        else:
            def getter(s, v):
                lst = [v]
                return lambda: s.getReal(lst)[0]

            def setter(s, vs):
                vs = list(vs)
                return lambda *x: s.setReal(vs, list(x))

            def stepper(s):
                return lambda t, hh: s.doStep(t, hh)

        g_ref, g_dist, g_u, g_x, g_out = (getter(ref, v_ref), getter(dist, v_dist),
                                          getter(ctrl, v_u), getter(plant, v_x),
                                          getter(out, v_out))
        s_r, s_y, s_pu = setter(ctrl, [v_r]), setter(ctrl, [v_y]), setter(plant, [v_pu])
        s_u21, s_u1, s_u2 = setter(out, [v_u2, v_u1]), setter(out, [v_u1]), setter(out, [v_u2])
        d_ref, d_dist, d_plant, d_out, d_ctrl = (stepper(s) for s in (ref, dist, plant, out, ctrl))

        def propagate() -> None:  # the three propagation levels of the diagram
            a, b, c = g_ref(), g_dist(), g_x()
            s_r(a)
            s_u21(b, c)
            s_y(g_out())
            s_pu(g_u())

        for name in names:
            slaves[name].setupExperiment(startTime=0.0, stopTime=stop)
            slaves[name].enterInitializationMode()
        propagate()
        propagate()  # the master repeats until nothing changes: twice for this loop
        for name in names:
            slaves[name].exitInitializationMode()
        propagate()
        propagate()
        n_steps = int(round(stop / h))
        rec = np.empty((n_steps + 1, 6))
        t_loop = time.perf_counter()
        rec[0] = (0.0, g_ref(), g_dist(), g_u(), g_x(), g_out())
        for n in range(n_steps):
            t = n * h
            d_ref(t, h)
            s_r(g_ref())
            d_dist(t, h)
            s_u2(g_dist())
            d_plant(t, h)
            s_u1(g_x())
            d_out(t, h)
            s_y(g_out())
            d_ctrl(t, h)
            s_pu(g_u())
            rec[n + 1] = ((n + 1) * h, g_ref(), g_dist(), g_u(), g_x(), g_out())
        loop = time.perf_counter() - t_loop
    finally:
        for s in slaves.values():
            try:
                s.terminate()
            finally:
                s.freeInstance()
        import shutil
        for d in unzip.values():
            shutil.rmtree(d, ignore_errors=True)
    return rec, time.perf_counter() - t_start, loop


def _simulate(system, *args, **kwargs):
    """:func:`~orchestration.engine.master.simulate`, but a run that ended in an FMU error is an error
    here (a benchmark of half a run would print wrong figures); an unstable verdict is a result."""
    res = simulate(system, *args, **kwargs)
    if res.verdict == "error":
        raise RuntimeError(f"bench: the run of {system.name} failed: {res.error}")
    return res


#: the loop of (a) and (b): M-IMC, unit set-point step at t = 0, pulse disturbance at 20 s,
#: plant parameters 10 % off (fig13), so that every signal moves from the first step
BENCH_LOOP = ("fig13", "MIMC")


def bench_master(fmu_dir, stop: float = 20.0, h: float = 1e-3, repeat: int = 3) -> Dict[str, Any]:
    """(a) the master against the bare loops on the M-IMC loop (best of ``repeat``)."""
    system = get(BENCH_LOOP[0]).system(BENCH_LOOP[1])
    best = {k: (math.inf, math.inf) for k in ("master", "fmpy", "raw")}
    identical = {}
    cols = ["reference.y", "disturbance.y", "controller.u", "plant.x", "output.y"]
    for _ in range(repeat):
        timer = LoopTimer()
        t0 = time.perf_counter()
        res = _simulate(system, stop, h, fmu_dir=fmu_dir, observers=[timer], on_message=None)
        total = time.perf_counter() - t0
        best["master"] = min(best["master"], (total, timer.seconds))
        mrec = np.column_stack([res.time] + [res[c] for c in cols])
        for kind in ("fmpy", "raw"):
            rec, tot, loop = bare_loop_mimc(fmu_dir, stop, h, raw=kind == "raw",
                                            scenario=BENCH_LOOP[0], run=BENCH_LOOP[1])
            best[kind] = min(best[kind], (tot, loop))
            identical[kind] = bool(np.array_equal(rec, mrec))
    n = int(round(stop / h))
    out = {"loop": "/".join(BENCH_LOOP), "stop": stop, "step": h, "steps": n, "repeat": repeat,
           "fmi_calls_per_step": {"doStep": 5, "setReal": 5, "getReal": 10},
           "records_bit_identical": identical}
    for k, (tot, loop) in best.items():
        out[k] = {"total_s": tot, "loop_s": loop, "us_per_step": loop / n * 1e6}
    for k in ("fmpy", "raw"):
        out[f"ratio_master_over_{k}"] = {"total": best["master"][0] / best[k][0],
                                         "loop": best["master"][1] / best[k][1]}
    return out


# ====================================================================== (b) libcosim
def bench_libcosim(fmu_dir, stop: float = 10.0, h: float = 1e-3) -> Dict[str, Any]:
    """(b) libcosim on the SSP archive of the M-IMC loop against our master (Jacobi, G-S)."""
    try:
        from libcosimpy.CosimEnums import CosimVariableType
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except Exception as exc:  # noqa: BLE001 - any import failure is a reason to skip
        return {"skipped": f"libcosimpy is not importable: {type(exc).__name__}: {exc}"}

    system = get(BENCH_LOOP[0]).system(BENCH_LOOP[1])
    n = int(round(stop / h))
    with tempfile.TemporaryDirectory(prefix="pza_bench_ssp_") as tmp:
        path = ssp.export_ssp(system, Path(tmp) / "loop.ssp", h, stop, fmu_dir=fmu_dir)
        log_output_level(CosimLogLevel.ERROR)
        t0 = time.perf_counter()
        ex = CosimExecution.from_ssp_file(ssp_path=str(path), step_size=int(round(h * 1e9)))
        idx = ex.slave_index_from_instance_name("output")
        vref = next(v.reference for v in ex.slave_variables(idx) if v.name == b"y")
        series = CosimObserver.create_time_series()
        ex.add_observer(series)
        series.start_time_series(idx, vref, CosimVariableType.REAL)
        t_load = time.perf_counter() - t0
        t1 = time.perf_counter()
        ex.simulate_until(int(round(stop * 1e9)))
        t_run = time.perf_counter() - t1
        samples = series.time_series_real_samples(idx, vref, 0, n + 1)
        # (time points [ns], step numbers, values)
        times = np.asarray(samples[0], float) * 1e-9
        values = np.asarray(samples[2], float)
        del ex
    out: Dict[str, Any] = {
        "loop": "/".join(BENCH_LOOP) + " (SSP archive from orchestration.engine.ssp.export_ssp)",
        "stop": stop,
        "step": h, "steps": n,
        "libcosim": {"load_s": t_load, "run_s": t_run, "us_per_step": t_run / n * 1e6,
                     "samples": int(len(values))}}
    for algo in ("jacobi", "gauss-seidel"):
        timer = LoopTimer()
        t0 = time.perf_counter()
        res = _simulate(system, stop, h, fmu_dir=fmu_dir, algorithm=algo, observers=[timer],
                       on_message=None)
        total = time.perf_counter() - t0
        ours = np.interp(times, res.time, res[OUTPUT]) if len(times) else np.array([np.nan])
        diff = float(np.max(np.abs(ours - values))) if len(values) else math.nan
        # libcosim does not pass the initial outputs along the connections before its first
        # step (the plant steps from u = its start value): its record lags by one step
        lag = (float(np.max(np.abs(ours[:-1] - values[1:]))) if len(values) > 1 else math.nan)
        out[algo] = {"total_s": total, "loop_s": timer.seconds,
                     "us_per_step": timer.seconds / n * 1e6,
                     "max_abs_diff_to_libcosim_um": diff / UNIT,
                     "max_abs_diff_to_libcosim_one_step_later_um": lag / UNIT,
                     "max_abs_output_um": float(np.max(np.abs(res[OUTPUT]))) / UNIT,
                     "libcosim_run_over_ours_loop": t_run / timer.seconds}
    out["note"] = ("libcosim steps every FMU in its own worker thread; pythonfmu FMUs hold one "
                   "interpreter lock, so the threads serialize and pay for the hand-overs")
    return out


# ====================================================================== (c) references
REFERENCE_RUNS = (("fig11", "MIMC"), ("fig17", "SP-MIMC"))


def bench_reference(fmu_dir, runs: Sequence[Tuple[str, str]] = REFERENCE_RUNS,
                    algorithm: str = "gauss-seidel") -> Dict[str, Any]:
    """(c) co-simulation (scenario step, ``algorithm``) against the monolithic reference."""

    out: Dict[str, Any] = {}
    for sid, run in runs:
        scn = get(sid)
        for hyst in (True, False):
            system = scn.system(run, {"plant.hysteresis": hyst})
            t0 = time.perf_counter()
            res = _simulate(system, scn.stop_time, scn.step, fmu_dir=fmu_dir, on_message=None,
                            algorithm=algorithm)
            t_co = time.perf_counter() - t0
            t0 = time.perf_counter()
            ref = R.reference(system, scn.stop_time, min(scn.step, 1e-3), record=[OUTPUT])
            t_ref = time.perf_counter() - t0
            err = np.abs(np.interp(res.time, ref.time, ref[OUTPUT]) - res[OUTPUT])
            out[f"{sid}/{run} hysteresis={'on' if hyst else 'off'}"] = {
                "stop": scn.stop_time, "step": scn.step, "algorithm": algorithm,
                "max_abs_error_um": float(err.max() / UNIT),
                "cosim_wall_s": t_co, "reference_wall_s": t_ref}
    return out


# ====================================================================== (d) per FMU
#: the per-FMU benchmarks (installed with the package) by name
FMU_BENCHMARKS = {"blocks": fmu_blocks.run, "controllers": fmu_controllers.run,
                  "plant": fmu_plant.run}


def _bench_run(name: str, steps: int, repeat: int) -> Dict[str, Any]:
    return FMU_BENCHMARKS[name](steps, repeat)


def _fresh_process(fn, *args):
    """``fn(*args)`` (a function of this module, JSON in and out) in a new interpreter, so that
    pythonfmu's builder is the installed one (docs/pythonfmu-workarounds.md, "The resources
    folder is put on sys.path")."""
    import subprocess

    code = ("import json, sys; from orchestration.tools import bench; "
            f"print('\\n@@' + json.dumps(bench.{fn.__name__}(*json.loads(sys.argv[1]))))")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    done = subprocess.run([sys.executable, "-c", code, json.dumps(list(args))], cwd=str(ROOT),
                          env=env, capture_output=True, text=True)
    marker = done.stdout.rfind("\n@@")
    if done.returncode != 0 or marker < 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-3:]
        if any("FileNotFoundError" in line for line in tail):
            raise FileNotFoundError(" ".join(tail))
        raise RuntimeError(f"{fn.__name__}{args}: exit {done.returncode}: {' | '.join(tail)}")
    return json.loads(done.stdout[marker + 3:])


def bench_fmus(steps: int = 5000, repeat: int = 3) -> Dict[str, Any]:
    """(d) one communication step per FMU: FMI overhead, own numerics, slave layer."""
    def one(name):
        try:
            return _fresh_process(_bench_run, name, steps, repeat)
        except FileNotFoundError:
            raise
        except Exception:  # noqa: BLE001 - once more (a temporary folder gone under us)
            return _fresh_process(_bench_run, name, steps, repeat)

    try:
        blocks = one("blocks")
        ctrls = one("controllers")
        plant = one("plant")
    except FileNotFoundError as exc:
        return {"skipped": str(exc)}
    except Exception as exc:  # noqa: BLE001
        return {"skipped": f"failed twice: {type(exc).__name__}: {exc}"}
    rows: Dict[str, Dict[str, Any]] = {}
    for group in (plant, ctrls, blocks):
        rows.update(group["results"])
    trivial = rows["Sum"]
    fmi = trivial["exchange_us"] - trivial["core_us"]  # Sum computes (almost) nothing
    fmi_step = trivial["doStep_us"] - trivial["core_us"]
    table = {}
    for label, r in rows.items():
        core = r["core_us"]
        table[label] = {
            "exchange_us": r["exchange_us"], "doStep_us": r["doStep_us"], "core_us": core,
            "fmi_overhead_us": fmi,
            "slave_layer_us": max(0.0, r["exchange_us"] - fmi - core),
            "share_core": core / r["exchange_us"] if r["exchange_us"] else None}
    return {"h": blocks["h"], "steps": steps, "repeat": repeat,
            "trivial_fmu": "Sum (setReal + getReal + doStep of a block that computes nothing)",
            "fmi_overhead_exchange_us": fmi, "fmi_overhead_doStep_us": fmi_step,
            "fmus": table}


# ====================================================================== convergence
#: the closed loops of the paper scenarios used by the order study (each has a reference);
#: hysteresis off, so that the reference is the very model the FMUs integrate
CONVERGENCE_LOOPS = (("fig11", "MIMC"), ("fig11", "PID"), ("fig13", "IMC"),
                     ("fig15", "SP-MIMC"), ("fig16", "MIMC"), ("fig17", "MIMC"))
CONVERGENCE_STEPS = (0.1, 0.03, 0.01, 0.003, 0.001)
#: (algorithm, coupling) of the order study (None: the zero-order hold); "+rates": through
#: the FMUs' rate inputs
CONVERGENCE_MODES = (("gauss-seidel", None), ("jacobi", None), ("gauss-seidel", "linear"),
                     ("gauss-seidel", "quadratic"), ("gauss-seidel", "linear+rates"),
                     ("jacobi", "linear+rates"), ("gauss-seidel", "quadratic+rates"),
                     ("jacobi", "quadratic+rates"))


def observed_order(steps: Sequence[float], errors: Sequence[float]) -> float:
    """Least-squares slope of log(error) over log(step)."""
    h = np.log(np.asarray(steps, float))
    e = np.log(np.asarray(errors, float))
    return float(np.polyfit(h, e, 1)[0])


def max_error(system, stop: float, h: float, fmu_dir, *, algorithm: str = "gauss-seidel",
              coupling: Optional[str] = None, ref=None) -> Tuple[float, float, Any]:
    """(max |y_cosim - y_ref| over the communication points [m], wall time [s], reference)."""

    if ref is None:
        ref = R.reference(system, stop, min(h, 1e-3) / 2 if h < 2e-3 else 1e-3, record=[OUTPUT])
    t0 = time.perf_counter()
    res = _simulate(system, stop, h, fmu_dir=fmu_dir, algorithm=algorithm, on_message=None,
                    coupling=coupling)
    wall = time.perf_counter() - t0
    err = np.abs(np.interp(res.time, ref.time, ref[OUTPUT]) - res[OUTPUT])
    return float(err.max()), wall, ref


def convergence(fmu_dir, loops=CONVERGENCE_LOOPS, steps=CONVERGENCE_STEPS,
                stop: Optional[float] = None, modes=None) -> Dict[str, Any]:
    """Max error against the monolithic reference for each loop, step and master mode.

    A mode is ``(algorithm, coupling)``, a name of
    :data:`~orchestration.engine.master.COUPLINGS` or None (the zero-order hold);
    ``"linear+rates"`` or ``"quadratic+rates"`` is the first-order hold through the FMUs' rate
    inputs (``simulate(..., coupling="linear+rates")``)."""

    modes = modes or CONVERGENCE_MODES
    out: Dict[str, Any] = {"steps": list(steps), "loops": {}}
    for sid, run in loops:
        scn = get(sid)
        system = scn.system(run, {"plant.hysteresis": False})
        t_stop = float(stop or scn.stop_time)
        t0 = time.perf_counter()
        ref = R.reference(system, t_stop, 5e-4, record=[OUTPUT])
        entry: Dict[str, Any] = {"stop": t_stop, "reference_wall_s": time.perf_counter() - t0,
                                 "modes": {}}
        for algo, extra in modes:
            key = f"{algo}/{extra or 'zoh'}"
            errs, walls = [], []
            for h in steps:
                e, w, _ = max_error(system, t_stop, h, fmu_dir, algorithm=algo,
                                    coupling=extra, ref=ref)
                errs.append(e)
                walls.append(w)
            entry["modes"][key] = {"max_abs_error_um": [e / UNIT for e in errs],
                                   "wall_s": walls, "order": observed_order(steps, errs)}
        out["loops"][f"{sid}/{run}"] = entry
    return out


def plot_convergence(conv: Mapping[str, Any], path: Union[str, Path]) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    loops = conv["loops"]
    n = len(loops)
    cols = min(3, n)
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.8 * rows), squeeze=False)
    h = np.asarray(conv["steps"])
    for ax, (name, entry) in zip(axes.flat, loops.items()):
        for key, m in entry["modes"].items():
            ax.loglog(h, m["max_abs_error_um"], "o-", label=f"{key} (p = {m['order']:.2f})")
        ax.set_title(f"{name}, 0..{entry['stop']:g} s")
        ax.set_xlabel("communication step h [s]")
        ax.set_ylabel("max |y - y_ref| [um]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


# ====================================================================== all together
def _machine() -> Dict[str, Any]:

    return {"platform": platform.platform(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "versions": package_versions(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}


def run_bench(fmu_dir=None, *, out: Optional[Union[str, Path]] = None, quick: bool = False,
              with_convergence: bool = False, png: Optional[Union[str, Path]] = None,
              with_variable_step: bool = False, echo=print,
              algorithm: str = "gauss-seidel") -> Dict[str, Any]:
    """Every benchmark; the figures as a dict (and JSON at ``out``); ``algorithm`` (a spec of
    :func:`orchestration.engine.master.make_algorithm`) is that of (c)."""
    fmu_dir = Path(fmu_dir or DEFAULT_FMU_DIR)
    report: Dict[str, Any] = {"machine": _machine(), "fmu_dir": str(fmu_dir)}
    stop = 5.0 if quick else 20.0
    echo(f"(a) master against a bare fmpy loop, {'/'.join(BENCH_LOOP)} ...")
    report["master_vs_bare"] = a = bench_master(fmu_dir, stop=stop, repeat=1 if quick else 3)
    echo(f"    master {a['master']['us_per_step']:.1f} us/step, bare fmpy "
         f"{a['fmpy']['us_per_step']:.1f}, bare ctypes {a['raw']['us_per_step']:.1f}; "
         f"ratio master/fmpy {a['ratio_master_over_fmpy']['total']:.3f} (loop "
         f"{a['ratio_master_over_fmpy']['loop']:.3f}), master/ctypes "
         f"{a['ratio_master_over_raw']['total']:.3f} (loop "
         f"{a['ratio_master_over_raw']['loop']:.3f}); identical records "
         f"{a['records_bit_identical']}")
    echo("(b) libcosim on the same SSP archive ...")
    report["libcosim"] = b = bench_libcosim(fmu_dir, stop=2.0 if quick else 10.0)
    if "skipped" in b:
        echo(f"    skipped: {b['skipped']}")
    else:
        echo(f"    libcosim {b['libcosim']['us_per_step']:.1f} us/step, ours (jacobi) "
             f"{b['jacobi']['us_per_step']:.1f}, (gauss-seidel) "
             f"{b['gauss-seidel']['us_per_step']:.1f}; max |diff| jacobi "
             f"{b['jacobi']['max_abs_diff_to_libcosim_um']:.3g} um")
    echo("(c) co-simulation against the monolithic references ...")
    report["reference"] = c = bench_reference(
        fmu_dir, REFERENCE_RUNS[:1] if quick else REFERENCE_RUNS, algorithm=algorithm)
    for k, v in c.items():
        echo(f"    {k}: max error {v['max_abs_error_um']:.3g} um, co-sim {v['cosim_wall_s']:.2f} s,"
             f" reference {v['reference_wall_s']:.2f} s")
    echo("(d) one communication step per FMU ...")
    report["per_fmu"] = d = bench_fmus(1000 if quick else 5000, 2 if quick else 3)
    if "skipped" in d:
        echo(f"    skipped: {d['skipped']}")
    else:
        echo(f"    FMI call overhead (trivial FMU): {d['fmi_overhead_exchange_us']:.1f} us/exchange")
        for label, r in d["fmus"].items():
            echo(f"    {label:34s} {r['exchange_us']:7.1f} us = FMI {r['fmi_overhead_us']:5.1f} "
                 f"+ numerics {r['core_us']:6.1f} + slave layer {r['slave_layer_us']:5.1f}")
    if with_convergence:
        echo("convergence against the monolithic references ...")
        loops = CONVERGENCE_LOOPS[:2] if quick else CONVERGENCE_LOOPS
        report["convergence"] = conv = convergence(fmu_dir, loops=loops,
                                                   stop=30.0 if quick else None)
        for name, entry in conv["loops"].items():
            for key, m in entry["modes"].items():
                echo(f"    {name:14s} {key:26s} order {m['order']:.2f}, errors [um] "
                     + " ".join(f"{e:.2e}" for e in m["max_abs_error_um"]))
        if png is not None:
            report["convergence"]["png"] = str(plot_convergence(conv, png))
            echo(f"    plot -> {png}")
    if with_variable_step:
        echo("variable step against fixed steps on the delayed loops ...")
        report["variable_step"] = bench_variable_step(
            fmu_dir, runs=VARIABLE_STEP_RUNS[:1] if quick else VARIABLE_STEP_RUNS,
            stop=10.0 if quick else None, echo=echo)
    if out is not None:
        out = atomic_write_text(out, json.dumps(clean(report), indent=2) + "\n")
        echo(f"figures -> {out}")
    return report


# ====================================================================== variable step
#: the delayed loops of the variable-step comparison (hysteresis off: the reference is the model)
VARIABLE_STEP_RUNS = (("fig17", "IMC"), ("fig17", "SP-MIMC"))
#: the fixed steps tried, coarse to fine (the pulse edge at 60 s is on each of their grids)
FIXED_STEPS = (1e-3, 5e-4, 2.5e-4)


def loop_scales(system) -> Dict[str, float]:
    """The size of each connected output of a closed loop of the paper for a 1 um response:
    1 um for the displacements and the sources, 1 um / k (the plant's static gain) for the
    controller's voltage.  Passed to :class:`~orchestration.engine.master.VariableStep` as ``scales``,
    they make its tolerance an error in um per um of response."""

    out = {}
    for con in system.connections:
        inst = con.src.split(".")[0]
        out[con.src] = UNIT / K_PLANT if inst == "controller" else UNIT
    return out


def bench_variable_step(fmu_dir, runs: Sequence[Tuple[str, str]] = VARIABLE_STEP_RUNS, *,
                        target: float = 1e-4, tolerances: Sequence[float] = (1e-4, 5e-5, 3e-5),
                        output: float = 0.1,
                        stop: Optional[float] = None,
                        fixed_steps: Sequence[float] = FIXED_STEPS,
                        fixed_modes: Sequence[str] = ("exact-delay", "gauss-seidel", "jacobi"),
                        echo=None) -> Dict[str, Any]:
    """The variable-step master against fixed steps on delayed loops, hysteresis off.

    For each run: the variable step (each tolerance of ``tolerances`` in turn, relative to
    :func:`loop_scales`, until one reaches ``target`` um; outputs every ``output`` s) and, for
    each fixed-step master (``"exact-delay"``: Gauss-Seidel in the
    variable step's base order, :func:`orchestration.engine.master.exact_delay_order`; the default
    ``"gauss-seidel"``; ``"jacobi"``), the steps of ``fixed_steps`` from coarse to fine until
    one reaches ``target`` um.  Max |y - y_ref| [um] at the output points of the variable step
    (the same points for every master) and, for the fixed steps, at all their points; FMU
    sweeps (instances stepped once each; a variable step costs three per substep, rejected
    ones included) and wall time of the whole run.  Nothing is asserted.
    """

    out: Dict[str, Any] = {"target_um": target, "tolerances": list(tolerances), "output_s": output,
                           "runs": {}}
    for sid, run in runs:
        scn = get(sid)
        system = scn.system(run, {"plant.hysteresis": False})
        t_stop = float(stop or scn.stop_time)
        ref = R.reference(system, t_stop, 5e-4, record=[OUTPUT])
        grid = np.round(np.arange(0.0, t_stop + 0.5 * output, output), 9)

        def errors(res):
            # at every point on the reference's 0.5 ms grid (between them an edge is a ramp)
            t = res.time
            on_ref = np.abs(t / 5e-4 - np.round(t / 5e-4)) < 1e-6
            e = np.abs(np.interp(t, ref.time, ref[OUTPUT]) - res[OUTPUT]) / UNIT
            on = np.abs(np.interp(grid, t, e))
            return float(on.max()), float(e[on_ref].max())

        tried = []
        for tolerance in tolerances:
            algo = VariableStep(tolerance, scales=loop_scales(system))
            t0 = time.perf_counter()
            res = _simulate(system, t_stop, output, fmu_dir=fmu_dir, algorithm=algo,
                           on_message=None)
            wall = time.perf_counter() - t0
            e_grid, _ = errors(res)
            tried.append({"tolerance": tolerance, "max_abs_error_um": e_grid,
                          "sweeps": algo.stats["sweeps"], "accepted": algo.stats["accepted"],
                          "rejected": algo.stats["rejected"],
                          "min_step": algo.stats["min_step"], "wall_s": wall})
            if echo:
                echo(f"    {sid}/{run} variable tol {tolerance:g}: {e_grid:.3g} um, "
                     f"{algo.stats['sweeps']} sweeps, {wall:.1f} s")
            if e_grid <= target:
                break
        entry: Dict[str, Any] = {"stop": t_stop, "variable": tried[-1], "variable_tried": tried,
                                 "fixed": {}}
        with Execution(system, FMUFactory(fmu_dir), on_message=None) as ex:
            order = exact_delay_order(ex)
        for mode in fixed_modes:
            rows = []
            for h in fixed_steps:
                base = GaussSeidel(order=order) if mode == "exact-delay" else mode
                t0 = time.perf_counter()
                res = _simulate(system, t_stop, h, fmu_dir=fmu_dir, algorithm=base,
                               on_message=None)
                wall = time.perf_counter() - t0
                e_grid, e_all = errors(res)
                rows.append({"h": h, "max_abs_error_um": e_grid, "max_abs_error_all_um": e_all,
                             "sweeps": int(round(t_stop / h)), "wall_s": wall})
                if echo:
                    echo(f"    {sid}/{run} fixed {mode} h {h:g}: {e_grid:.3g} um "
                         f"(all points {e_all:.3g}), {rows[-1]['sweeps']} sweeps, {wall:.1f} s")
                if e_grid <= target:
                    break
            entry["fixed"][mode] = rows
            ok = [r for r in rows if r["max_abs_error_um"] <= target]
            if ok:
                ratio = entry["fixed"][mode + " ratio"] = {
                    "sweeps_fixed_over_variable": ok[-1]["sweeps"] / entry["variable"]["sweeps"],
                    "wall_fixed_over_variable": ok[-1]["wall_s"] / entry["variable"]["wall_s"]}
                if echo:
                    echo(f"    {sid}/{run} fixed {mode} h {ok[-1]['h']:g} / variable: sweeps "
                         f"{ratio['sweeps_fixed_over_variable']:.2f}x, wall "
                         f"{ratio['wall_fixed_over_variable']:.2f}x")
            elif echo:
                echo(f"    {sid}/{run} fixed {mode}: no step down to {fixed_steps[-1]:g} s "
                     f"reaches {target:g} um")
        out["runs"][f"{sid}/{run}"] = entry
    return out
