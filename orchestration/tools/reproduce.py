"""``pza-cosim reproduce``: every paper scenario, its plots, metrics.json, readings.json and the
report (report.md and the self-contained report.html)."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Union

from orchestration.engine.master import DEFAULT_FMU_DIR, shared_factory
from orchestration.paper import readings_table
from orchestration.paper.scenarios import SCENARIOS, Scenario, get
from orchestration.tools import report_html
from orchestration.tools.report import plot_scenario, write_report
from orchestration.tools.runner import (RunResult, _banded, _reference_step, analysis, clean, run,
                                        write_metrics)
from orchestration.util import threads
from orchestration.util.executor import Executor
from orchestration.util.output import atomic_write_text

__all__ = ["reproduce", "reproduce_step", "REPRODUCE_STEP", "REPRODUCE_STEPS", "REPRODUCE_FAST",
           "REPRODUCE_ALGORITHM"]


#: the communication step of ``reproduce`` for each closed loop [s] (a number, or per run
#: with ``"*"`` for the others), from the scenarios themselves (``Scenario.reproduce_step``):
#: the largest of 20, 12.5 and 10 ms at which the run agrees with its monolithic reference with
#: a margin (max |co-sim - ref| at most 0.6 of the 2 % band, settling time at most 0.6 of its
#: limit; ``benchmarks/bench_main_job.py``, docs/performance.md section 5b, which also says why
#: fig14/SP-MIMC and fig12 keep 10 ms).  The steps divide every event time and delay of their
#: scenarios.  ``reproduce --step scenario`` keeps the scenarios' 1 ms; fig7 (the plant alone, a
#: 10 ms period) its 10 us
REPRODUCE_STEPS: Dict[str, Union[float, Dict[str, float]]] = {
    sid: scn.reproduce_step for sid, scn in SCENARIOS.items() if scn.reproduce_step is not None}
#: the finest of them
REPRODUCE_STEP = min(min(v.values()) if isinstance(v, dict) else v
                     for v in REPRODUCE_STEPS.values())
#: the algorithm of the main job: fixed steps, refined to 2.5 ms for 30 ms after every edge
#: and its echoes through the delays, where the derivative kicks are (docs/performance.md)
REPRODUCE_ALGORITHM = "refined-step"
#: the closed-loop scenarios that ``reproduce`` runs at :data:`REPRODUCE_STEPS`
REPRODUCE_FAST = tuple(REPRODUCE_STEPS)


def reproduce_step(scn: Scenario, step: Union[None, float, str] = None,
                   run: Optional[str] = None) -> float:
    """The communication step ``reproduce`` uses for a scenario (or one of its runs).

    Parameters
    ----------
    scn : Scenario
    step : float, ``"scenario"`` or None
        A number for every scenario, ``"scenario"`` for the scenario's (run's) own step, None
        for :data:`REPRODUCE_STEPS` on the closed loops and the scenario's (run's) own step on
        the others.
    run : str, optional
        A run with a step of its own (:attr:`~orchestration.paper.scenario.Run.step`).

    Returns
    -------
    float
        The step [s].
    """
    if isinstance(step, (int, float)):
        return float(step)
    own = scn.step if run is None else scn.step_of(run)
    if step == "scenario" or scn.id not in REPRODUCE_STEPS:
        return own
    h = REPRODUCE_STEPS[scn.id]
    if isinstance(h, dict):
        h = h.get(run, h["*"]) if run is not None else min(h.values())
    return max(own, h)


def _task(args) -> RunResult:
    sid, run_name, out_dir, step, algorithm, fmu_dir = args[:6]
    band = args[6] if len(args) > 6 else None
    # one extraction and load of each FMU per worker process, not per run
    return run(sid, run_name, out_dir, step=step, algorithm=algorithm, fmu_dir=fmu_dir,
               factory=shared_factory(fmu_dir), band=band).light()


def _in_run_order(sid: str, runs: Mapping[str, RunResult]) -> Dict[str, RunResult]:
    return {rn: runs[rn] for rn in get(sid).run_names}


def _plot_task(sid: str, runs: Mapping[str, RunResult], out_dir: str) -> str:
    return str(plot_scenario(get(sid), runs, out_dir))


def reproduce(out_dir: Union[str, Path], *, workers: int = 2, fmu_dir=None,
              scenarios: Optional[Sequence[str]] = None, step: Union[None, float, str] = None,
              algorithm: str = REPRODUCE_ALGORITHM, progress: bool = True,
              band: Optional[float] = None) -> Dict[str, Any]:
    """Every run of every scenario (or of ``scenarios``): CSVs, PNGs, ``metrics.json``,
    ``readings.json`` (:func:`orchestration.paper.readings_table.readings_rows`), ``report.md`` and the
    self-contained ``report.html`` (:mod:`orchestration.tools.report_html`) in ``out_dir``.

    Parameters
    ----------
    out_dir : path
        The output folder (made if missing).
    workers : int
        Worker processes; 1 runs everything in this process.
    fmu_dir : path, optional
        Where the FMUs are.
    scenarios : sequence of str, optional
        Scenario ids (default: all, in declared order).
    step : float, ``"scenario"`` or None
        See :func:`reproduce_step`.
    algorithm : str
        The master's algorithm.
    progress : bool
        A tqdm bar of the runs.
    band : float, optional
        The settling band, a fraction of the event size (default 0.02, the paper's 2 %).

    Returns
    -------
    dict
        ``results`` (``{scenario: {run: RunResult}}``, light copies), ``analysis`` (the facts
        of :func:`analysis`) and ``wall_time_s``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_dir = str(fmu_dir or DEFAULT_FMU_DIR)
    ids = list(scenarios or [sid for sid, scn in SCENARIOS.items() if scn.in_reproduce])
    if band is not None:
        _banded(get(ids[0]), band)  # a bad band fails here, before any run
    tasks = [(sid, r, str(out_dir), reproduce_step(get(sid), step, r), algorithm, fmu_dir,
              band) for sid in ids for r in get(sid).run_names]

    def cost(a) -> float:  # rough seconds: co-simulation steps and reference steps
        scn = get(a[0])
        h_ref = _reference_step(scn.system(a[1]), scn, a[3], scn.step_of(a[1]))
        again = 2.0 if scn.run_metrics is not None else 1.0  # the run with hysteresis off
        return scn.stop_of(a[1]) * (again * 90e-6 / a[3] + 12e-6 / h_ref)

    tasks.sort(key=lambda a: -cost(a))  # longest first: the two workers end together
    # no more processes than cores or runs; 1: everything in this process
    ex = Executor(0 if workers <= 1 else workers, tasks=len(tasks))
    workers = max(1, ex.workers)
    t0 = time.perf_counter()
    results: Dict[str, Dict[str, RunResult]] = {sid: {} for sid in ids}
    bar = None
    if progress:
        try:
            from tqdm import tqdm
            bar = tqdm(total=len(tasks), desc="reproduce", unit="run")
        except ImportError:  # pragma: no cover
            bar = None
    facts = None
    parallel = ex.kind != "here"
    try:
        with ex, threads.blas_threads(1):
            # the analyses (references only) run beside the co-simulations, first
            facts_task = ex.submit(analysis, ids, label="the analyses") if parallel else None
            runs = {ex.submit(_task, a, label=f"{a[0]}/{a[1]}"): a for a in tasks}
            for d in ex.results():
                if d.error is not None:
                    raise d.error
                if d.task == facts_task:
                    facts = d.value
                    continue
                if d.task not in runs:  # a plot
                    continue
                r = d.value
                results[r.scenario][r.run] = r
                if parallel and len(results[r.scenario]) == len(get(r.scenario).run_names):
                    # a scenario complete: its plot is drawn by a worker while the others run
                    ex.submit(_plot_task, r.scenario,
                              _in_run_order(r.scenario, results[r.scenario]), str(out_dir),
                              label=f"the plot of {r.scenario}")
                if bar:
                    bar.update(1)
                    if parallel:
                        bar.set_postfix_str(f"{r.scenario}/{r.run}")
    finally:  # closed before the command's own line, which is then the last one (an error)
        if bar:
            bar.close()
    sim_wall = time.perf_counter() - t0
    # keep the declared run order
    results = {sid: _in_run_order(sid, results[sid]) for sid in ids}
    if not parallel:
        for sid in ids:
            plot_scenario(get(sid), results[sid], out_dir)
    if facts is None:
        facts = analysis(ids)
    # atomic: a failed or killed reproduce never leaves a half-written summary
    write_metrics(out_dir / "metrics.json", results)
    atomic_write_text(out_dir / "readings.json",
                      json.dumps(clean(readings_table.readings_rows(results)), indent=2) + "\n")
    total = time.perf_counter() - t0
    write_report(out_dir, results, facts, {"simulation_wall_s": sim_wall, "total_wall_s": total,
                                           "workers": workers, "cpus": os.cpu_count(),
                                           "band": 0.02 if band is None else band})
    report_html.write_html(out_dir)
    return {"results": results, "analysis": facts, "wall_time_s": total}
