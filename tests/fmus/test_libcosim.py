"""Cross-tool checks with libcosim (libcosimpy), the independent co-simulation engine.

1. The exported SSP archives of the ``fig11`` and ``fig17`` runs are opened by libcosim itself
   (``CosimExecution.from_ssp_file``: its own SSP parser, its own parameter handling, its own
   fixed-step master) and run with 0.01 s = 10_000_000 ns, a step it represents exactly.
2. Every catalogue FMU runs on its own in libcosim (a single-slave execution) and through the
   ``fmpy simulate`` command line, and the two hosts agree.

What libcosim's fixed-step algorithm does, found by running it (and consistent with its
``fixed_step_algorithm``): it is Jacobi-type, but it *transfers every connection once per
step*.  After the step ``t_n -> t_{n+1}`` it reads every output (and hands those values to the
observers), then sets them on the connected inputs, which are used in the next step.  It does
not re-read an output after setting the inputs it depends on directly.  Our master instead
propagates the values level by level along the direct-feedthrough graph at every communication
point (the ``output`` Sum and the controllers have direct feedthrough), so that recorded inputs
and outputs are consistent at ``t_n``.  Consequences:

* **sampling convention**: libcosim records a feedthrough output at ``t_{n+1}`` as computed
  from the inputs of ``t_n`` (``output.y`` shows a disturbance edge one sample late);
* **dynamics**: every feedthrough link in the loop adds one step of delay in libcosim
  (``plant.x -> output.y -> controller.u -> plant.u`` takes three steps instead of one).
* **initialization**: both masters propagate the initial values through the feedthrough
  chains before the first step (libcosim iterates its transfers as many times as it has
  slaves in initialization mode), so the samples at t = 0 agree exactly.
* **time grid**: libcosim's time is integer nanoseconds, ``t_n = n * 10_000_000 ns``; ours is
  ``start + n*h``; samples are compared by step index, and the time points agree.

Aligned, i.e. our master (same FMUs, same :class:`~orchestration.engine.master.Execution`) stepping
with libcosim's transfer convention (the master's ``jacobi-single-transfer`` algorithm, a Jacobi that sets
the inputs once from the outputs read right after the previous step), libcosim reproduces our
run to 1e-9 of every signal's range (measured: <= 3e-15).  Against our standard Jacobi and
Gauss-Seidel runs the difference is the coupling error of the two conventions (libcosim equals
the convention run, so the whole difference is the convention), measured at h = 0.01 s over
these runs, an output at the end of a chain of d feedthrough links compared d samples apart
(the sampling convention above):

* time-averaged |difference| / range: <= 1.3e-3 (Gauss-Seidel), <= 1.0e-3 (Jacobi); it halves
  with the step (first order: plant.x of fig11 MIMC, Jacobi 2.7e-4 -> 1.3e-4 and
  Gauss-Seidel 5.3e-4 -> 2.6e-4 from h = 0.01 s to 0.005 s);
* maximum |difference| / range of the state outputs (plant.x, delay.y): up to 0.32 (fig17
  MIMC), in the few samples after a set-point or disturbance edge, where the loops with a
  large high-frequency gain (PID: k*Kp = 0.21; M-IMC with design delay) react one or two steps
  later in libcosim.  It does not shrink with the step (it is a number of samples, not a
  time) and it is not an error of either engine.  For feedthrough outputs the maximum is not
  a meaningful bound: where paths of different lag meet (output.y = delay.y + disturbance.y:
  the 1.5 s delay hides its one-step lag, the disturbance does not) one sample of an edge is
  always compared against the other side of it (0.5 of the range for a pulse).
"""
from __future__ import annotations

import gc
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

libcosimpy = pytest.importorskip(
    "libcosimpy", reason="libcosimpy (libcosim's Python binding; cp311 manylinux wheels on "
                         "PyPI) cannot be imported on this platform")

from libcosimpy.CosimEnums import CosimVariableType  # noqa: E402
from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

from fmpy import read_model_description  # noqa: E402

from orchestration.paper import scenarios as sc  # noqa: E402
from orchestration.components.build import available_models  # noqa: E402
from orchestration.engine.master import simulate  # noqa: E402
from orchestration.engine.ssp import export_ssp  # noqa: E402
from orchestration.engine.system import output_dependencies  # noqa: E402

log_output_level(CosimLogLevel.ERROR)

STEP = 0.01
STEP_NS = 10_000_000
#: short stop times that keep every event inside: fig11 pulse 20..40 s, fig17 step at 0 and
#: pulse from 60 s
STOP = {"fig11": 42.0, "fig17": 62.0}
RUNS = [(s, r) for s in ("fig11", "fig17") for r in sc.get(s).run_names]


def _indices(execution):
    idx = {s.name.decode(): s.index for s in execution.slave_infos()}
    vrs = {i: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
           for i in idx.values()}
    return idx, vrs


def run_libcosim(execution, names, n_steps, step_ns=STEP_NS):
    """Run ``n_steps`` and return ``{name: (step indices, time ns, values)}``; the execution
    is destroyed before returning (its slaves are freed while nothing else runs)."""
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 16)
    execution.add_observer(observer)
    idx, vrs = _indices(execution)
    for name in names:
        inst, var = name.split(".", 1)
        observer.start_time_series(idx[inst], vrs[idx[inst]][var], CosimVariableType.REAL)
    assert execution.simulate_until(n_steps * step_ns), "libcosim simulation failed"
    out = {}
    for name in names:
        inst, var = name.split(".", 1)
        t, steps, values = observer.time_series_real_samples(
            idx[inst], vrs[idx[inst]][var], from_step=0, sample_count=n_steps + 1)
        out[name] = (np.asarray(steps), np.asarray(t, dtype=np.int64), np.asarray(values))
    del observer, execution
    gc.collect()
    return out


def _feedthrough_depths(system, fmu_dir):
    """``{"instance.output": d}``: the number of direct-feedthrough links on the longest chain
    that ends at the output (0 for an output that depends on no input).  libcosim samples an
    output ``d`` steps behind our propagated value of it."""
    deps = {c.name: output_dependencies(read_model_description(str(fmu_dir / f"{c.model}.fmu")))
            for c in system.components}
    into = {c.dst: c.src for c in system.connections}
    depth = {}

    def visit(name):
        if name not in depth:
            inst, var = name.split(".", 1)
            ins = deps[inst].get(var, [])
            depth[name] = 0 if not ins else 1 + max(
                (visit(into[f"{inst}.{i}"]) if f"{inst}.{i}" in into else 0) for i in ins)
        return depth[name]

    for comp in system.components:
        for out in deps[comp.name]:
            visit(f"{comp.name}.{out}")
    return depth


_CACHE = {}


def _runs(scenario, run, fmu_dir, tmp_dir: Path, step=STEP, step_ns=STEP_NS):
    key = (scenario, run, step)
    if key not in _CACHE:
        system = sc.get(scenario).system(run)
        stop = STOP[scenario]
        path = export_ssp(system, tmp_dir / f"{scenario}_{run}_{step_ns}.ssp", step, stop,
                          fmu_dir=fmu_dir)
        n_steps = int(round(stop / step))
        lib = run_libcosim(CosimExecution.from_ssp_file(str(path), step_size=step_ns),
                           system.record, n_steps, step_ns)
        ours = {name: simulate(system, stop, step, algorithm=algo, fmu_dir=fmu_dir)
                for name, algo in (("convention", "jacobi-single-transfer"), ("jacobi", "jacobi"),
                                   ("gauss-seidel", "gauss-seidel"))}
        _CACHE[key] = (system, lib, ours, _feedthrough_depths(system, fmu_dir))
    return _CACHE[key]


@pytest.fixture(scope="module")
def tmp_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("libcosim")


@pytest.mark.parametrize("scenario,run", RUNS, ids=[f"{s}-{r}" for s, r in RUNS])
def test_libcosim_runs_the_exported_ssp_as_our_master_in_its_convention(fmu_dir, tmp_dir,
                                                                        scenario, run):
    system, lib, ours, _ = _runs(scenario, run, fmu_dir, tmp_dir)
    result = ours["convention"]
    assert result.ok
    assert "controller.u" in lib and "plant.x" in lib
    for name in system.record:
        steps, t_ns, values = lib[name]
        assert len(steps) >= int(round(STOP[scenario] / STEP)) and steps[0] == 0
        np.testing.assert_array_equal(t_ns, np.round(result.time[steps] * 1e9).astype(np.int64))
        mine = result.get(name)[steps]
        scale = np.ptp(result.get(name))
        assert np.max(np.abs(values - mine)) <= 1e-9 * scale, name
    # the run has its events inside: the output moves
    assert np.ptp(result.get("output.y")) > 0.5e-6


def _coupling_differences(system, lib, result, depths, edges=(), step=STEP):
    """Per recorded variable: (max, mean) |libcosim - ours| / range, an output at the end of
    a feedthrough chain of ``d`` links compared ``d`` samples apart (libcosim samples it
    before the inputs it depends on are updated, once per link). The max leaves out the two
    samples after each source edge in ``edges``, where libcosim's single transfer delays the
    edge by a step per feedthrough link on its way to the plant (the output Sum, the
    controller): a plant that moves within a step differs there by its one-step response."""
    out = {}
    for name in system.record:
        steps, _, values = lib[name]
        full = result.get(name)
        d = depths.get(name, 0)
        mine, theirs = full[steps[d:] - d], values[d:]
        scale = np.ptp(full) or 1.0
        diff = np.abs(theirs - mine) / scale
        t = result.time[steps[d:] - d]
        keep = np.ones(len(t), dtype=bool)
        for e in edges:
            keep &= ~((t > e + 1e-9) & (t <= e + 2 * step * (1 + 1e-9)))
        out[name] = (float(diff[keep].max()), float(diff.mean()))
    return out


@pytest.mark.parametrize("scenario,run", RUNS, ids=[f"{s}-{r}" for s, r in RUNS])
def test_libcosim_vs_our_jacobi_and_gauss_seidel_within_the_coupling_error(
        fmu_dir, tmp_dir, scenario, run):
    system, lib, ours, feedthrough = _runs(scenario, run, fmu_dir, tmp_dir)
    for algo, mean_bound in (("jacobi", 1.5e-3), ("gauss-seidel", 2e-3)):
        assert ours[algo].ok
        # the Ziegler-Nichols PI (a reading run) moves the plant by 0.45-0.47 of its range
        # within the steps after an edge (k Kp = 0.45 on a plant of millisecond modes)
        for name, (dmax, dmean) in _coupling_differences(
                system, lib, ours[algo], feedthrough, sc.get(scenario).events).items():
            assert dmean <= mean_bound, (algo, name, dmean)
            if feedthrough.get(name, 0) == 0:  # state outputs: no sampling ambiguity
                assert dmax <= 0.4, (algo, name, dmax)


def test_coupling_difference_is_first_order_in_the_step(fmu_dir, tmp_dir):
    """Halving the step halves the time-averaged difference to our Jacobi and Gauss-Seidel
    runs (fig11 MIMC): the two conventions converge to the same solution."""
    means = {}
    for step, step_ns in ((0.01, 10_000_000), (0.005, 5_000_000)):
        system, lib, ours, ft = _runs("fig11", "MIMC", fmu_dir, tmp_dir, step, step_ns)
        for algo in ("jacobi", "gauss-seidel"):
            means[(algo, step)] = _coupling_differences(system, lib, ours[algo], ft)["plant.x"][1]
    for algo in ("jacobi", "gauss-seidel"):
        ratio = means[(algo, 0.01)] / means[(algo, 0.005)]
        assert 1.6 <= ratio <= 2.5, (algo, means)


# ---------------------------------------------------------------------- single FMUs
#: input start values that make each FMU's outputs move (the defaults are mostly zero)
START = {"PiezoActuator": {"u": 75.0}, "TransportDelay": {"u": 1.0, "delay": 0.205},
         "PIDController": {"r": 1e-6, "Ki": 1e3}, "IMCController": {"r": 1e-6},
         "MIMCController": {"r": 1e-6}, "SmithPredictorMIMC": {"r": 1e-6},
         "SignalSource": {"amplitude": 2.0, "start_time": 0.25},
         "Sum": {"u1": 1.0, "u2": 2.0}, "HysteresisCompensator": {"u": 50.0}}
SINGLE_STOP = 0.5
#: what glibc prints when it aborts a process over a damaged heap
_GLIBC_HEAP_ABORTS = {"corrupted double-linked list", "free(): invalid pointer",
                      "double free or corruption (out)", "double free or corruption (!prev)",
                      "malloc(): unaligned tcache chunk detected", "free(): invalid size"}


@pytest.mark.parametrize("model", available_models())
def test_each_fmu_runs_alone_in_fmpy_cli_and_libcosim_alike(fmu_dir, tmp_path, model):
    fmu = fmu_dir / f"{model}.fmu"
    md = read_model_description(str(fmu))
    outputs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    start = START[model]
    # fmpy's command line, in a fresh process (the step is the output interval)
    csv = tmp_path / "fmpy.csv"
    cmd = [sys.executable, "-m", "fmpy.cli", "simulate", str(fmu), "--stop-time",
           str(SINGLE_STOP), "--output-interval", str(STEP), "--output-file", str(csv)]
    if start:
        cmd += ["--start-values"] + [str(x) for kv in start.items() for x in kv]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        # pythonfmu 0.7.0's binary reads freed memory in its exit-time destructor (docs/fmus.md,
        # "Known problems"); glibc now and then aborts the process for it *after* fmpy wrote
        # the result.  Only that abort is let through, and the result is checked in full below.
        assert done.returncode in (-6, 134) and done.stderr.strip() in _GLIBC_HEAP_ABORTS, \
            done.stderr[-2000:]
    ref = np.genfromtxt(csv, delimiter=",", names=True, deletechars="")
    n_steps = int(round(SINGLE_STOP / STEP))
    assert len(ref) == n_steps + 1
    # libcosim, one slave
    ex = CosimExecution.from_step_size(STEP_NS)
    slave = CosimLocalSlave(fmu_path=str(fmu), instance_name="alone")
    index = ex.add_local_slave(slave)
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    for name, value in start.items():
        assert ex.real_initial_value(index, vrs[name], float(value))
    lib = run_libcosim(ex, [f"alone.{v.name}" for v in outputs], n_steps)
    moved = False
    for v in outputs:
        steps, _, values = lib[f"alone.{v.name}"]
        theirs = ref[v.name][steps]
        assert np.all(np.isfinite(values))
        scale = max(np.ptp(theirs), np.max(np.abs(theirs)), 1e-300)
        assert np.max(np.abs(values - theirs)) <= 1e-12 * scale, v.name
        moved |= np.ptp(theirs) > 0
    if model == "Sum":  # static: y = k1 u1 + k2 u2 + k3 u3 with the default gains 1, 1, 0
        np.testing.assert_array_equal(lib["alone.y"][2], 3.0)
    else:
        assert moved, f"{model}: no output moved; the check would be empty"
