"""Running the systems of a spec: the one adapter to the runs and the references, and
:func:`run_tasks`, which hands them to the project's executor
(:class:`orchestration.util.executor.Executor`: this process, a child process per system by
default, a Dask scheduler)."""
from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from orchestration.tools.check.model import SystemSpec
from orchestration.engine.master import read_csv
from orchestration.tools import runner
from orchestration.engine.ssp import run_ssp
from orchestration.engine.master import shared_factory
from orchestration.paper import references as R
from orchestration.paper.scenarios import get
from orchestration.engine.ssp import load_ssp
from orchestration.util.executor import Executor, TaskLost

__all__ = ["RunData", "run_system", "reference_run", "run_tasks"]


@dataclass
class RunData:
    """What one run gave, reduced to what the assertions need (picklable, for workers)."""

    system: str
    source: str                      # "co-simulation" or "reference"
    verdict: str                     # "ok", "unstable" or "error"
    time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    signals: Dict[str, np.ndarray] = field(default_factory=dict)
    error: Optional[str] = None
    step: Optional[float] = None
    algorithm: Optional[str] = None
    wall_time_s: float = 0.0
    provenance: Dict[str, Any] = field(default_factory=dict)

    def get(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"{self.system}: {name!r} was not kept (kept: "
                           f"{', '.join(self.signals)})") from None


def _cosimulate(s: SystemSpec, fmu_dir: Union[str, Path], out_dir: Path, factory=None):
    """Run one system; ``(verdict, error, structured array, provenance)``.

    The one place that makes a run (:func:`orchestration.tools.runner.run` for a scenario,
    :func:`orchestration.engine.ssp.run_ssp` for an SSP file).
    """

    if s.ssp:

        guard = {s.output: s.guard} if s.guard else None
        res = run_ssp(s.ssp, out=out_dir, step=s.step, stop_time=s.stop, algorithm=s.algorithm,
                      guard=guard, on_message=None)
        data = res.data if res.data is not None else read_csv(res.csv_path)
        return res.verdict, res.error, data, res.provenance

    try:
        out = runner.run(s.scenario, s.run, None, step=s.step, stop=s.stop,
                         overrides=s.set or None, algorithm=s.algorithm, fmu_dir=fmu_dir,
                         with_reference=False, factory=factory, guard=s.guard)
    except RuntimeError as exc:  # runner.run's "the run ended in an FMU error"
        return "error", str(exc), None, {}
    return out.metrics["verdict"], None, out.result.data, out.provenance


def run_system(s: SystemSpec, fmu_dir: Union[str, Path], signals: Sequence[str],
               shared: bool = True) -> RunData:
    """Co-simulate one system and keep ``signals``; never raises (an error is the verdict)."""
    import logging

    t0 = time.perf_counter()
    data = RunData(s.name, "co-simulation", "error", step=s.step, algorithm=s.algorithm)
    master_log = logging.getLogger("orchestration.engine.master")
    level = master_log.level
    master_log.setLevel(logging.CRITICAL)  # the verdict carries the error text
    try:

        factory = shared_factory(fmu_dir) if (shared and s.scenario) else None
        with tempfile.TemporaryDirectory(prefix="pza_check_") as tmp:
            verdict, error, arr, prov = _cosimulate(s, fmu_dir, Path(tmp), factory)
            data.verdict, data.error = verdict, error
            if arr is not None:
                data.time = np.array(arr["time"], float)
                for name in signals:
                    if name in arr.dtype.names:
                        data.signals[name] = np.array(arr[name], float)
            data.provenance = {k: prov.get(k) for k in ("system", "algorithm", "step",
                                                         "stop_time", "verdict", "end_time",
                                                         "versions") if k in prov}
            data.provenance["components"] = {
                k: {kk: v.get(kk) for kk in ("model", "guid") if kk in v}
                for k, v in (prov.get("components") or {}).items()}
    except Exception as exc:  # noqa: BLE001 - a failed run is a verdict, not the end of the check
        data.verdict, data.error = "error", f"{type(exc).__name__}: {exc}"
    finally:
        master_log.setLevel(level)
    data.wall_time_s = time.perf_counter() - t0
    return data


def _reference_step(s: SystemSpec) -> float:
    """1 ms, or the run's step when finer (the reference is exact on its grid; 1 ms resolves
    every loop of the catalogue, as ``reproduce`` uses it)."""
    return min(1e-3, float(s.step)) if s.step else 1e-3


def reference_run(s: SystemSpec, signals: Sequence[str]) -> RunData:
    """The monolithic reference of one system (:func:`orchestration.paper.references.reference`:
    linear, hysteresis off, exact delays); never raises."""
    t0 = time.perf_counter()
    h = _reference_step(s)
    data = RunData(s.name, "reference", "error", step=h, algorithm="monolithic")
    workdir = None
    try:

        if s.scenario:

            system = get(s.scenario).system(s.run, s.set or None)
        else:

            system, _, exp = load_ssp(s.ssp)
            workdir = exp.workdir
        stop = float(s.stop)
        ref = R.reference(system, stop, h, record=list(signals))
        data.time = np.asarray(ref.time, float)
        for name in signals:
            if name in ref.values:
                data.signals[name] = np.asarray(ref.values[name], float)
        y = data.signals.get(s.output)
        if y is not None:  # the co-simulation's guard judges the reference too
            data.verdict, why = runner.reference_verdict(y, s.guard)
            data.error = why or None
        else:
            data.verdict = "ok"
    except Exception as exc:  # noqa: BLE001 - a diagram the reference cannot do
        data.verdict, data.error = "error", f"no monolithic reference: {type(exc).__name__}: {exc}"
    finally:
        if workdir is not None:
            import shutil

            shutil.rmtree(workdir, ignore_errors=True)
    data.wall_time_s = time.perf_counter() - t0
    return data


def _task(args) -> RunData:
    kind, s, fmu_dir, signals = args
    if kind == "reference":
        return reference_run(s, signals)
    return run_system(s, fmu_dir, signals)


def run_tasks(ex: Executor, tasks: Sequence[Tuple[Any, ...]], *,
              timeout: Optional[float] = None,
              done: Optional[Callable[[int, RunData], None]] = None) -> List[RunData]:
    """The tasks' results in the order of the tasks; ``done(k, result)`` as each one is
    collected (the progress of ``check``).  A task whose process died or ran past
    ``timeout`` [s] (:class:`orchestration.util.executor.TaskLost`), or that raised, is a
    RunData with verdict ``"error"`` naming the cause."""
    if not tasks:
        return []
    out: List[Optional[RunData]] = [None] * len(tasks)
    index = {}
    for k, t in enumerate(tasks):
        what = f"system {t[1].name}" if t[0] != "reference" else \
            f"the monolithic reference of system {t[1].name}"
        index[ex.submit(_task, t, label=what, timeout=timeout)] = k
    n = 0
    for d in ex.results():
        k = index[d.task]
        kind, s = tasks[k][0], tasks[k][1]
        if d.error is not None:
            text = str(d.error) if isinstance(d.error, TaskLost) else \
                f"{type(d.error).__name__}: {d.error}"
            r = RunData(s.name, kind, "error", error=text, step=s.step, algorithm=s.algorithm)
        else:
            r = d.value
        out[k] = r
        if done is not None:
            done(n, r)
        n += 1
    return out
