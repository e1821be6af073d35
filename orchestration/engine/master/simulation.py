"""Running a system: :func:`simulate`, :func:`check_system` and the provenance of a run."""
from __future__ import annotations

import datetime as _dt
import functools
import logging
import math
import platform
import sys
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Union

from orchestration.engine.fmu import FMUError, LogMessage
from orchestration.engine.master.algorithms import Algorithm, make_algorithm
from orchestration.engine.master.algorithms.base import algorithm_options
from orchestration.engine.master.coupling import coupling_argument, make_coupling
from orchestration.engine.master.execution import Execution, RunError
from orchestration.util.limits import MAX_STEPS, check_steps  # noqa: F401 (MAX_STEPS: its docs name it here)
from orchestration.engine.master.factory import DEFAULT_FMU_DIR, FMUFactory, log_message
from orchestration.engine.master.observers import ArrayRecorder, CSVRecorder, Guard, Observer, \
    Sampler, Unstable
from orchestration.engine.master.result import Result
from orchestration.engine.system import System, SystemDescriptionError, run_times, split_name

log = logging.getLogger("orchestration.engine.master")

#: the most communication steps one run may take: a run asking for more is refused before
#: anything is loaded or allocated (docs/reliability.md)


class NonFiniteOutput(RunError):
    """A recorded output became NaN or infinite: the run is an error (which variable, when)."""


def _check_finite(names: Sequence[str], row: Sequence, t: float) -> None:
    for name, v in zip(names, row):
        if not math.isfinite(v):
            raise NonFiniteOutput(f"recorded output {name} = {v!r} at t = {t!r} s")


def package_versions() -> Dict[str, Optional[str]]:
    """The versions of the packages a result depends on, for its provenance.

    Read once per process (``importlib.metadata`` scans every ``sys.path`` entry on each
    lookup).

    Returns
    -------
    dict of str to str or None
        ``python``, ``fmpy``, ``pythonfmu``, ``numpy``, ``scipy``, ``control``, ``pza-cosim``
        (None: not installed).
    """
    return dict(_package_versions())


@functools.lru_cache(maxsize=1)
def _package_versions() -> Dict[str, Optional[str]]:
    from importlib import metadata

    out: Dict[str, Optional[str]] = {"python": sys.version.split()[0]}
    for dist in ("fmpy", "pythonfmu", "numpy", "scipy", "control", "pza-cosim"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


# ====================================================================== simulate
def check_system(system: System, fmu_dir: Union[str, Path] = DEFAULT_FMU_DIR,
                 factory=None) -> List[str]:
    """:meth:`System.check` against the FMUs in ``fmu_dir`` (no instance is made).

    Parameters
    ----------
    system : System
        The system description.
    fmu_dir : str or Path
        Where ``<model>.fmu`` are found (ignored when ``factory`` is given).
    factory : object or None
        The factory whose model descriptions are checked against.

    Returns
    -------
    list of str
        The warnings (an error raises :class:`~orchestration.engine.system.SystemDescriptionError`).
    """
    factory = factory if factory is not None else FMUFactory(fmu_dir)
    try:
        return system.check({c.name: factory.model_description(c) for c in system.components})
    finally:
        factory.close()


def _n_steps(start: float, stop: float, h: float) -> int:
    span = stop - start
    n = int(round(span / h))
    if abs(start + n * h - stop) > 1e-9 * max(1.0, abs(stop), abs(start)):
        n = int(math.floor(span / h))
        log.warning("stop time %r is not start + n*step (step %r); the run ends at %r",
                    stop, h, start + n * h)
    return n



def _algorithm(algorithm: Union[str, Algorithm], coupling) -> Algorithm:
    """The algorithm of a run; ``coupling`` only with an algorithm given by name (an algorithm
    object carries its own coupling and is not changed)."""
    if isinstance(algorithm, Algorithm):
        if coupling is not None:
            raise ValueError(
                f"algorithm {algorithm.name!r} was given as an object: give it its coupling "
                f"(e.g. GaussSeidel(coupling={str(coupling)!r})), not coupling= here")
        return algorithm
    algo = make_algorithm(algorithm)  # an unknown name is an error before the coupling's
    if coupling is None:
        return algo
    made = make_coupling(coupling)
    if "coupling" not in algorithm_options(type(algo)):
        raise ValueError(f"algorithm {algo.name!r} does not extrapolate its inputs "
                         f"(coupling={made.name!r})")
    # the spec's other options kept (``"gauss-seidel:order=feedthrough"``); a spec that names
    # a coupling too is refused by make_algorithm ("given twice")
    return make_algorithm(algorithm, coupling=made)


def _finish_interval(algo: Algorithm, t: float, h: float, taken: float) -> None:
    """Call ``algo.step`` until it has covered ``[t, t + h]`` (an algorithm that took less)."""
    done = taken
    while True:
        if not (taken > 0.0 and math.isfinite(taken)) or done > h * (1 + 1e-12):
            raise RunError(f"algorithm {algo.name!r} took a step of {taken!r} s at "
                               f"t = {t + done - taken!r} s (asked for at most {h!r} s)")
        if done >= h * (1 - 1e-12):
            return
        taken = algo.step(t + done, h - done)
        done += taken


def simulate(system: System, stop_time: float, step: float, start_time: float = 0.0,
             algorithm: Union[str, Algorithm] = "gauss-seidel",
             fmu_dir: Union[str, Path] = DEFAULT_FMU_DIR,
             csv_path: Optional[Union[str, Path]] = None, record_array: bool = True,
             guard: Union[None, Mapping[str, float], Callable, Guard] = None,
             progress: Union[bool, Callable[[int, int], None]] = False,
             on_message: Optional[Callable[[LogMessage], None]] = log_message,
             factory=None, observers: Sequence[Observer] = (), raise_on_error: bool = False,
             csv_chunk_rows: int = 4096, extrapolation: Optional[str] = None,
             input_rates: bool = False, coupling: Optional[str] = None) -> Result:
    """Co-simulate ``system`` from ``start_time`` to ``stop_time``, sampled every ``step``.

    Parameters
    ----------
    system : System
        The system description.
    stop_time, step, start_time : float
        The run [s]: the communication points (and samples) are ``start_time + n*step``.
    algorithm : str or Algorithm
        A name of :data:`~orchestration.engine.master.algorithms.ALGORITHMS` (default
        ``"gauss-seidel"``) or an :class:`~orchestration.engine.master.algorithms.Algorithm`.
    fmu_dir : str or Path
        Where ``<model>.fmu`` are found (ignored when ``factory`` is given).
    csv_path : str, Path or None
        Stream the recorded values to this CSV (and the provenance to ``<stem>.json``).
    record_array : bool
        Keep the values in memory as ``Result.data`` (structured array).
    guard : mapping, callable, Guard or None
        ``{"instance.variable": bound}``, a callable ``guard(t, values) -> bool | str`` or a
        :class:`~orchestration.engine.master.observers.Guard`; when it trips the run stops with
        ``Result.verdict == "unstable"``.
    progress : bool or callable
        True for a tqdm bar, or a callable ``progress(n, n_total)``.
    on_message : callable or None
        Receives every FMU log message (:class:`~orchestration.engine.fmu.LogMessage`); by default
        they go to the ``orchestration.engine.master`` logger.
    factory : object or None
        Makes the slaves (default :class:`~orchestration.engine.master.factory.FMUFactory` on
        ``fmu_dir``); the hook for mocks.
    observers : sequence of Observer
        More observers of the recorded values.
    raise_on_error : bool
        Raise the :class:`~orchestration.engine.fmu.FMUError` instead of returning the partial result
        (the CSV and provenance are written first either way).
    csv_chunk_rows : int
        Rows the CSV recorder buffers between writes.
    coupling : str or None
        With an algorithm given by name: how the inputs are held over a step, a name of
        :data:`~orchestration.engine.master.coupling.COUPLINGS` (``"zoh"``, ``"linear"``,
        ``"quadratic"``: :class:`~orchestration.engine.master.coupling.Extrapolation`;
        ``"linear+rates"``, ``"quadratic+rates"``: the first-order hold through the FMUs'
        ``X_rate`` inputs, :class:`~orchestration.engine.master.coupling.FirstOrderHold`);
        None: the algorithm's own (the zero-order hold).
    extrapolation, input_rates
        Deprecated (a :class:`DeprecationWarning`): the older spelling of ``coupling``
        (``extrapolation="linear", input_rates=True`` is ``coupling="linear+rates"``).

    Returns
    -------
    Result
        ``verdict`` ``"ok"``, ``"unstable"`` or ``"error"`` (with ``partial`` and ``error``:
        an FMU error, a recorded NaN or inf (:class:`NonFiniteOutput`), a variable step that
        cannot meet its tolerance, ...).

    Raises
    ------
    ValueError
        For bad times (a step longer than the run, more than :data:`MAX_STEPS` steps), an
        unknown algorithm or coupling, or a coupling given both to an algorithm object and
        here.
    SystemDescriptionError
        When the system does not fit its FMUs.
    """
    step, stop_time, start_time = run_times(step, stop_time, start_time)
    check_steps(step, stop_time, start_time, step_name="step", stop_name="stop time")
    algo = _algorithm(algorithm, coupling_argument(coupling, extrapolation, input_rates,
                                                   where="simulate"))
    n_total = _n_steps(start_time, stop_time, step)
    grid_end = start_time + n_total * step
    off_grid = abs(grid_end - stop_time) > 1e-9 * max(1.0, abs(stop_time), abs(start_time))
    if isinstance(guard, Guard):
        guard_obs = guard
    elif callable(guard):
        guard_obs = Guard(check=guard)
    elif guard:
        guard_obs = Guard(bounds=guard)
    else:
        guard_obs = None
    csv_path = Path(csv_path) if csv_path is not None else None

    execution = Execution(system, factory if factory is not None else FMUFactory(fmu_dir),
                          start_time=start_time, stop_time=stop_time, on_message=on_message)
    try:
        recorded = system.recorded(execution.graph)
        observed = list(recorded)
        if guard_obs is not None:
            for name in guard_obs.needs:
                inst, var = split_name(name, "guarded variable")
                if var not in execution.graph.variables.get(inst, {}):
                    raise SystemDescriptionError(
                        f"system '{system.name}': guarded variable {name!r} does not exist")
                if name not in observed:
                    observed.append(name)
        n_rec = len(recorded)
        types = [execution.graph.variable(name).type for name in observed]

        array_rec = ArrayRecorder() if record_array else None
        csv_rec = CSVRecorder(csv_path, csv_chunk_rows) if csv_path is not None else None
        recorders: List[Observer] = [o for o in (array_rec, csv_rec) if o is not None]
        recorders += list(observers)

        provenance: Dict[str, Any] = {
            "system": system.name,
            "description": system.description,
            "algorithm": algo.name,
            "start_time": start_time,
            # the end of the step grid, where the run ends (a stop time that is not
            # start + n*step is cut to it): never a time the result does not reach
            "stop_time": grid_end if off_grid else stop_time,
            "step": step,
            "n_steps": n_total,
            **({"requested_stop_time": stop_time} if off_grid else {}),
            "components": {},
            "parameters": {f"{c.name}.{k}": v for c in system.components
                           for k, v in c.parameters.items()},
            "seeds": {f"{c.name}.{k}": v for c in system.components
                      for k, v in c.parameters.items() if "seed" in k.lower()},
            "connections": [{"src": c.src, "dst": c.dst, "gain": c.gain, "offset": c.offset}
                            for c in system.connections],
            "recorded": recorded,
            "guard": ({"bounds": guard_obs.bounds, "callable": guard_obs.check is not None}
                      if guard_obs is not None else None),
            "versions": package_versions(),
            "platform": platform.platform(),
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        }
        for comp in system.components:
            entry = {"model": comp.model, "parameters": dict(comp.parameters)}
            describe = getattr(execution.factory, "describe", None)
            if describe is not None:
                entry.update(describe(comp))
            provenance["components"][comp.name] = entry
    except BaseException:
        execution.close()
        raise

    partial_run, error, exc_kept, verdict, reason = False, None, None, "ok", None
    n_done = 0
    interrupted: Optional[BaseException] = None
    escaping: Optional[BaseException] = None
    bar = None
    try:
        try:
            for obs in recorders:
                obs.start(recorded, types[:n_rec], n_total)
            if guard_obs is not None:
                guard_obs.start(observed, types, n_total)
            execution.instantiate()
            execution.initialize()
            algo.prepare(execution)
            provenance["algorithm_details"] = algo.describe()
            sampler = Sampler(execution, observed) if (recorders or guard_obs) else None
            rec_samples = [o.sample for o in recorders]
            guard_sample = guard_obs.sample if guard_obs is not None else None
            trim = n_rec < len(observed)

            # progress reporting every ~0.5 %
            report = None
            if progress is True:
                try:
                    from tqdm import tqdm
                    bar = tqdm(total=n_total, desc=system.name, unit="step", leave=False)
                    report = lambda n, total: bar.update(n - bar.n)  # noqa: E731
                except ImportError:  # pragma: no cover
                    log.warning("tqdm is not installed: no progress bar")
            elif callable(progress):
                report = progress
            every = max(1, n_total // 200)
            next_report = every if report is not None else n_total + 1

            def observe(n: int, t: float) -> None:
                if sampler is None:
                    return
                row = sampler()
                rec_row = row[:n_rec] if trim else row
                for s in rec_samples:
                    s(n, t, rec_row)
                total = sum(rec_row)  # NaN or inf when a value is (or, rarely, an overflow)
                if total - total != 0.0:
                    _check_finite(recorded, rec_row, t)
                if guard_sample is not None:
                    guard_sample(n, t, row)

            observe(0, start_time)
            algo_step = algo.step
            h = step
            t0 = start_time
            for n in range(n_total):
                t = t0 + n * h
                taken = algo_step(t, h)
                if taken != h:
                    _finish_interval(algo, t, h, taken)
                n1 = n + 1
                n_done = n1
                if sampler is not None:
                    observe(n1, t0 + n1 * h)
                if n1 >= next_report:
                    report(n1, n_total)
                    next_report += every
        except Unstable as exc:
            verdict, reason = "unstable", str(exc)
            log.info("%s: stopped, unstable: %s", system.name, reason)
        except (FMUError, RunError) as exc:
            partial_run, error, exc_kept, verdict = True, str(exc), exc, "error"
            log.error("%s: run stopped at t = %r s: %s", system.name,
                      start_time + n_done * step, exc)
        except KeyboardInterrupt as exc:
            partial_run, error, verdict = True, "interrupted (KeyboardInterrupt)", "error"
            interrupted = exc
        except BaseException as exc:  # e.g. a sample's write on a full disk: on to the caller
            escaping = exc
            raise
        finally:
            if bar is not None:
                bar.close()
            # what already ended the run (its error, an interruption, an exception on its
            # way out: a full disk mid-run) is its reason; a recorder that then fails to
            # finish (the same full disk) adds no line of its own, only a debug record
            ended = escaping if escaping is not None else exc_kept or interrupted
            unfinished = None
            for obs in recorders:
                try:
                    obs.finish()
                except Exception as exc:  # noqa: BLE001
                    log.debug("%s: observer %r failed to finish: %s", system.name, obs, exc)
                    unfinished = unfinished or exc
            if unfinished is not None and ended is None and not partial_run:
                # nothing else ended the run: its record is cut (the last rows' write failed),
                # so it is no finished result: the caller names the file (write_failed)
                raise unfinished
    finally:
        execution.close()

    end_time = start_time + n_done * step
    if "algorithm_details" in provenance:
        provenance["algorithm_details"] = algo.describe()  # with what the run counted
    provenance.update({"verdict": verdict, "partial": partial_run, "error": error,
                       "reason": reason, "end_time": end_time, "steps_done": n_done,
                       "warnings": execution.warnings})
    result = Result(system, recorded, array_rec.result() if array_rec is not None else None,
                    csv_path, provenance, partial=partial_run, error=error, exception=exc_kept,
                    verdict=verdict, reason=reason, end_time=end_time,
                    warnings=execution.warnings)
    if csv_path is not None:
        result.write_provenance(csv_path.with_suffix(".json"))
    if interrupted is not None:
        interrupted.result = result  # type: ignore[attr-defined]
        raise interrupted
    if exc_kept is not None and raise_on_error:
        exc_kept.result = result  # type: ignore[attr-defined]
        raise exc_kept
    return result
