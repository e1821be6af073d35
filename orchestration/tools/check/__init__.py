"""``pza-cosim check SPEC.toml``: co-simulation tests with a verdict, for CI pipelines.

A spec (TOML) lists *systems* (a scenario run with ``set`` overrides, or an SSP archive) and
*assertions* on them: metrics of the measured output in an event window (settling time,
overshoot, IAE, RMS, final value, stability, max |y - r|, max |y - y_ref| against the
monolithic reference), bounds on a recorded signal over a time window, tracking of a CSV of
expected values, and orderings of a metric across systems.  :func:`load_spec` reads and
validates a spec (every error names the file, line and key, before anything runs);
:func:`run_check` runs the systems (local worker processes or a Dask scheduler) and evaluates
the assertions; :func:`write_junit` writes the JUnit XML a CI server shows.

The spec format is the typed model of :mod:`.model` (:class:`Spec`, :class:`SystemSpec`,
:class:`Assertion`, :class:`Window`); docs/check.md describes every key.  Co-simulation
tolerances: an assertion may state the step and algorithm it was written for
(``requires``), and a failing assertion is evaluated again on the system's monolithic
reference (:mod:`orchestration.paper.references`), so that the verdict says whether the loop itself
misses the bound (a regression) or only its co-simulation does (a coupling error).

Modules: :mod:`.lines` (where keys are), :mod:`.model` (the typed spec), :mod:`.spec`
(reading and validating), :mod:`.run` (running systems and references), :mod:`.outcomes`
(assertions, lines, plots), :mod:`.junit`; this module ties them into :func:`run_check` and
the command.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional, Union

from orchestration.tools.check.outcomes import (Outcome, _against_reference, _metric, _safe, _show,
                                           evaluate, format_outcome, plot_outcome)
from orchestration.tools.check.junit import write_junit
from orchestration.tools.check.lines import KeyLines, SpecError
from orchestration.tools.check.model import METRICS, Assertion, Requires, Spec, SystemSpec, Window
from orchestration.tools.check.execution import RunData, reference_run, run_system, run_tasks
from orchestration.tools.check.spec import (_ASSERT_KEYS, _REQUIRES_KEYS, _SYSTEM_KEYS, _TOP_KEYS,
                                       _WINDOW_KEYS, assertion, load_spec, spec_schema,
                                       system_spec)
from orchestration.util.output import OutputError, check_out_dir, check_out_file
from orchestration.util.executor import DEFAULT_CONNECT_TIMEOUT, CONNECT_TIMEOUT_ENV, Executor

__all__ = ["SpecError", "KeyLines", "Window", "Requires", "SystemSpec", "Assertion", "Spec",
           "METRICS", "load_spec", "spec_schema", "system_spec", "assertion", "RunData",
           "Outcome", "run_system", "reference_run", "evaluate", "run_check", "CheckReport",
           "write_junit", "format_outcome", "plot_outcome", "add_command", "command"]


@dataclass
class CheckReport:
    """Everything a check found: the outcomes in spec order, the runs, the wall time."""

    spec: Spec
    outcomes: List[Outcome]
    runs: Dict[str, RunData]
    references: Dict[str, RunData]
    wall_time_s: float
    executor: str

    @property
    def failed(self) -> List[Outcome]:
        return [o for o in self.outcomes if o.status == "fail"]

    @property
    def errors(self) -> List[Outcome]:
        return [o for o in self.outcomes if o.status == "error"]

    @property
    def run_errors(self) -> List[RunData]:
        return [r for r in self.runs.values() if r.verdict == "error"]

    @property
    def ok(self) -> bool:
        return not self.failed and not self.errors and not self.run_errors

    def summary(self) -> str:
        n = len(self.outcomes)
        n_pass = sum(o.passed for o in self.outcomes)
        return (f"{self.spec.path}: {n_pass}/{n} assertion(s) passed, {len(self.failed)} "
                f"failed, {len(self.errors)} error(s); {len(self.runs)} run(s) "
                f"({len(self.run_errors)} failed) {self.executor} in {self.wall_time_s:.1f} s")


def _needed_signals(spec: Spec) -> Dict[str, List[str]]:
    need = {name: [s.output] for name, s in spec.systems.items()}
    for a in spec.assertions:
        for name in a.systems:
            for sig in a.signals():
                if sig not in need[name]:
                    need[name].append(sig)
    return need


def _stderr_progress(text: str) -> None:
    print(f"pza-cosim check: {text}", file=sys.stderr, flush=True)


#: what every run imports on its first use (the metrics, the FMUs' cores): imported once before
#: the fresh worker processes are forked, each of which would import them again
WORKER_MODULES = ("scipy.signal", "scipy.stats", "scipy.integrate", "scipy.interpolate",
                  "scipy.optimize")
#: the default limit of one system's run (co-simulation or reference) in a child process [s]
DEFAULT_TIMEOUT = 900.0


def run_check(spec: Spec, *, workers: Optional[int] = None, scheduler: Optional[str] = None,
              plots: Union[str, Path, None] = None, with_reference: bool = True,
              progress: Optional[Callable[[str], None]] = None,
              timeout: Optional[float] = DEFAULT_TIMEOUT,
              connect_timeout: Optional[float] = None) -> CheckReport:
    """Run every system of ``spec`` and evaluate every assertion.

    Parameters
    ----------
    workers : local worker processes, each system in one of them (default: one per core, at
        most one per system, at least one: a system that crashes or ends its process is an
        error of its assertions, not the end of the check); ``0`` runs in this process.
    scheduler : address of a Dask scheduler (its workers need pza-cosim and the FMUs at the
        spec's FMU folder); replaces the local processes.
    timeout : seconds one run may take in a worker process before it is killed and its
        assertions are errors (None or 0: no limit; not applied with ``workers=0``; on a
        ``scheduler`` the task is cancelled and reported, as Dask cannot stop a running
        task).
    connect_timeout : seconds to reach the scheduler
        (:func:`orchestration.util.executor.connect_timeout_s`).
    plots : folder for a PNG of every failed assertion.
    with_reference : evaluate failed assertions on the monolithic reference too.
    progress : called with one line of text as each run starts and ends (the command prints
        them on stderr unless ``--quiet``).
    """
    say = progress or (lambda text: None)
    t0 = time.perf_counter()
    if workers is None:
        workers = max(1, min(os.cpu_count() or 1, len(spec.systems)))
    need = _needed_signals(spec)
    fmu_dir = str(Path(spec.fmu_dir).resolve())
    # --workers 1000: not 1000 processes (the description says to what it was capped)
    # each system (and reference) in a fresh process: what one system's FMU leaves in its
    # process (a global, a loaded library, a handler) is never seen by the next
    ex = Executor(workers, scheduler, tasks=len(spec.systems), connect_timeout=connect_timeout,
                  unit="system", tasks_per_worker=1, preload=WORKER_MODULES)
    limit = timeout or None
    try:
        names = list(spec.systems)
        ref_first = [n for n in names if any(a.metric == "max_reference_diff" and n in a.systems
                                             for a in spec.assertions)] if with_reference else []
        tasks = [("co-simulation", spec.systems[n], fmu_dir, need[n]) for n in names]
        tasks += [("reference", spec.systems[n], fmu_dir, need[n]) for n in ref_first]
        say(f"{len(names)} system(s), {len(tasks) - len(names)} reference(s) first, "
            f"{ex.description}")

        def ran(k: int, d: RunData) -> None:
            say(f"[{k + 1}/{len(tasks)}] {d.source} {d.system}: {d.verdict}, "
                f"{d.wall_time_s:.1f} s")

        done = run_tasks(ex, tasks, timeout=limit, done=ran)
        runs = {d.system: d for d in done[:len(names)]}
        refs = {d.system: d for d in done[len(names):]}
        outcomes = []
        for a in spec.assertions:
            t1 = time.perf_counter()
            outcomes.append(evaluate(a, spec.systems, runs, refs))
            outcomes[-1].time_s = time.perf_counter() - t1
        if with_reference:
            # a failure is judged on the monolithic reference: coupling error or regression
            more = sorted({n for o in outcomes if o.status == "fail"
                           for n in o.assertion.systems if n not in refs})
            if more:
                say(f"{len(more)} reference(s) to judge the failures")
            for d in run_tasks(ex, [("reference", spec.systems[n], fmu_dir, need[n])
                                    for n in more], timeout=limit,
                               done=lambda k, d: say(f"[{k + 1}/{len(more)}] reference "
                                                     f"{d.system}: {d.verdict}, "
                                                     f"{d.wall_time_s:.1f} s")):
                refs[d.system] = d
            for o in outcomes:
                if o.status == "fail":
                    _against_reference(o, spec.systems, refs)
    except BaseException:
        ex.close(abort=True)  # a Ctrl-C: every worker stopped now, not after its run
        raise
    ex.close()
    charged = set()  # each system's runs count once: on the first assertion naming it
    for o in outcomes:
        for n in o.assertion.systems:
            if n not in charged:
                charged.add(n)
                o.time_s += sum(r[n].wall_time_s for r in (runs, refs) if n in r)
    if plots is not None:
        for k, o in enumerate(outcomes):
            if o.status == "fail":
                try:
                    png = Path(plots) / f"{k + 1:02d}_{_safe(o.assertion.name)}.png"
                    o.plot = plot_outcome(o, spec.systems, runs, refs, png)
                except Exception as exc:  # noqa: BLE001 - a plot never hides the verdict
                    o.detail += f" (no plot: {exc})"
    return CheckReport(spec, outcomes, runs, refs, time.perf_counter() - t0, ex.description)


# ====================================================================== command line
def add_command(sub) -> None:
    """Register ``pza-cosim check`` on an argparse subparsers object."""
    p = sub.add_parser("check", help="co-simulation tests from a spec (TOML): one line per "
                                     "assertion, JUnit XML, non-zero exit on any failure")
    p.add_argument("spec", nargs="?", help="the spec file (docs/check.md)")
    p.add_argument("--schema", action="store_true",
                   help="print the spec format as a JSON Schema and exit")
    p.add_argument("--junit", metavar="FILE", help="write JUnit XML here")
    p.add_argument("--workers", type=int,
                   help="local worker processes, each system in a child process (default: "
                        "one per core, at most one per system); 0: this process, where an FMU "
                        "that crashes or exits ends the check and --timeout does not apply")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT, metavar="SECONDS",
                   help=f"the longest one system's run may take in its worker process; past "
                        f"it the process is killed (on a --scheduler: the task cancelled) and "
                        f"its assertions are errors (default {DEFAULT_TIMEOUT:g}; 0: no limit)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a Dask scheduler (tcp://host:port) instead of local processes; its "
                        "workers need pza-cosim installed and the FMUs at the FMU folder")
    p.add_argument("--connect-timeout", type=float, metavar="SECONDS",
                   help=f"seconds to reach the --scheduler and get its handshake (default "
                        f"{DEFAULT_CONNECT_TIMEOUT:g}, or ${CONNECT_TIMEOUT_ENV})")
    p.add_argument("--fmu-dir", help="where the FMUs are (default: the spec's fmu_dir, else "
                                     "the package's fmus/)")
    p.add_argument("--plots", metavar="DIR", help="a PNG of every failed assertion here")
    p.add_argument("--no-reference", action="store_true",
                   help="do not judge failures on the monolithic reference")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (the outcome lines and the summary stay)")
    p.set_defaults(func=command)


def command(args) -> int:
    """``check``: 0 when every assertion passed, 1 on a failure or a failed run, 2 on a bad
    spec (nothing is run then)."""
    if args.schema:
        import json

        print(json.dumps(spec_schema(), indent=2))
        return 0
    if args.spec is None:
        print("pza-cosim check: give a SPEC.toml (or --schema)", file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.spec, fmu_dir=args.fmu_dir)
    except SpecError as exc:
        print(f"pza-cosim check: {exc}", file=sys.stderr)
        return 2
    for warning in spec.warnings:  # the spec is valid; what it cuts is said before it runs
        print(f"pza-cosim check: warning: {warning}", file=sys.stderr)
    if args.workers is not None and args.workers < 0:
        print(f"pza-cosim check: --workers {args.workers} must be >= 0", file=sys.stderr)
        return 2
    if not 0 <= args.timeout < float("inf"):
        print(f"pza-cosim check: --timeout {args.timeout!r} must be a finite number of "
              "seconds >= 0 (0: no limit)", file=sys.stderr)
        return 2
    if args.connect_timeout is not None and not 0 < args.connect_timeout < float("inf"):
        print(f"pza-cosim check: --connect-timeout {args.connect_timeout!r} must be a finite "
              "number of seconds > 0", file=sys.stderr)
        return 2
    try:  # the output paths before anything runs: a regular file, a folder that can be made
        if args.junit:
            check_out_file(args.junit, "--junit")
        if args.plots:
            check_out_dir(args.plots, "--plots")
    except OutputError as exc:
        print(f"pza-cosim check: {exc}", file=sys.stderr)
        return 2
    report = run_check(spec, workers=args.workers, scheduler=args.scheduler, plots=args.plots,
                       with_reference=not args.no_reference,
                       progress=None if getattr(args, "quiet", False) else _stderr_progress,
                       timeout=args.timeout, connect_timeout=args.connect_timeout)
    for run in report.run_errors:
        print(f"ERROR {run.system}: run failed: {run.error}")
    for o in report.outcomes:
        print(format_outcome(o))
    print(report.summary())
    if args.junit:
        print(f"JUnit XML -> {write_junit(report, args.junit)}")
    return 0 if report.ok else 1
