"""Parameter sweeps and stability maps of the paper's scenarios, on one machine or a Dask cluster.

A sweep is a list of *points*, each a ``{"instance.param": value}`` dict applied on top of a
scenario run (:meth:`~orchestration.paper.scenarios.Scenario.system`).  Points come from

* a grid: ``INSTANCE.PARAM=START:STOP:NUM`` (``numpy.linspace``, both ends included; several
  grids make their cartesian product) or ``INSTANCE.PARAM=V1,V2,...`` (listed values);
* random samples: ``INSTANCE.PARAM=LOW:HIGH`` drawn uniformly, ``samples`` of them, with a seed
  (combined with every grid point when both are given).

One task is one co-simulation (:func:`run_point`), in a worker *process*: the pythonfmu FMUs of
one process share one interpreter lock, so threads would not run co-simulations in parallel.
A point that fails (a bad parameter value, an FMU error, a worker that died) is recorded with its
error text; the sweep goes on.

``DIR/sweep.csv`` has one row per point: the swept parameters, then the metrics
(:data:`METRIC_COLUMNS`).  It is written as points finish (one flush per row), and a rerun
*resumes*: the points already in it (matched by the exact text of their parameter values, which
are written repr-exact) are not run again.  ``DIR/sweep.json`` holds the sweep's fixed settings;
a rerun with different settings is refused rather than mixed into the same file.

Executors (:class:`orchestration.util.executor.Executor`, as ``check`` and ``reproduce``):
``workers=0`` runs the points one after the other in this process (the reference for the
equivalence test); ``workers=N`` runs them on N local worker processes (capped by the cores and
the points; a worker that dies costs its point, which is a row with the cause; the workers die
with the sweep, and a Ctrl-C stops them at once); ``scheduler="tcp://host:port"`` uses an
existing Dask cluster (none is started; a silent address or one that is not Dask is an error
within the connect timeout).  The workers open the
FMUs from ``fmu_dir`` *by path*: on a remote cluster the same folder must exist at the same path
on every worker (a shared file system, or a copy), and the ``pza-cosim`` package must be installed
there.  Uploading FMUs is not supported (``Client.upload_file`` ships Python modules, not FMUs).
"""
from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from orchestration.components import catalogue
from orchestration.util.executor import Executor, TaskLost
from orchestration.util.limits import (MAX_GRID_VALUES, MAX_SWEEP_POINTS, LimitError,
                                      check_times)
from orchestration.paper.scenarios import get
from orchestration.engine.master import package_versions
from orchestration.util.output import atomic_write_text, check_replaceable, write_failed
from orchestration.paper import metrics as M
from orchestration.engine.master import DEFAULT_FMU_DIR
from orchestration.engine.master import simulate
from orchestration.tools.runner import OUTPUT
from orchestration.tools.runner import measure
from orchestration.tools.runner import window_cut
from orchestration.tools.runner import clean
from orchestration.util.output import atomic_path
from orchestration.engine.master import check_system

__all__ = ["check_point_count", "check_sweep", "parse_grid", "parse_range", "parse_value",
           "grid_points", "sample_points",
           "SweepSpec", "run_point", "sweep", "read_rows", "stability_map", "stability_boundary",
           "plot_stability_map", "delay_mismatch_map", "METRIC_COLUMNS", "SweepError"]

#: the columns after the parameters, in this order
METRIC_COLUMNS = ["settling_time", "overshoot", "iae", "stable", "verdict", "why", "error",
                  "wall_time_s"]

#: the controller parameter that holds the delay its model assumes, per run kind (None: the
#: controller's model is delay free), from the catalogue
MODEL_DELAY_PARAMETER = catalogue.model_delay_parameters()


class SweepError(ValueError):
    """A sweep that cannot be set up (bad grid text, an existing sweep.csv of another sweep)."""


# ====================================================================== points
def parse_value(text: str):
    """``"true"`` -> True, ``"3"`` -> 3, ``"2.5"`` -> 2.5, anything else stays text."""
    text = text.strip()
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def _name(item: str, what: str) -> Tuple[str, str]:
    name, sep, spec = item.partition("=")
    name = name.strip()
    if not sep or "." not in name or not spec.strip():
        raise SweepError(f"{what} {item!r}: expected INSTANCE.PARAM=...")
    return name, spec.strip()


def _clean_float(v: float) -> float:
    """linspace round-off removed (12 significant digits): 2.7000000000000002 -> 2.7."""
    return float(f"{float(v):.12g}")


def parse_grid(item: str) -> Tuple[str, List[Any]]:
    """``"delay.delay=2.5:3.8:14"`` -> ``("delay.delay", [2.5, 2.6, ..., 3.8])``.

    ``START:STOP:NUM`` is ``numpy.linspace(START, STOP, NUM)`` (both ends included, values
    rounded to 12 significant digits; integers when START and STOP are integers and every value
    is one); ``V1,V2,...`` lists the values (``true``/``false``, integers, floats).
    """
    name, spec = _name(item, "--grid")
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise SweepError(f"--grid {item!r}: expected START:STOP:NUM")
        try:
            start, stop, num = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise SweepError(f"--grid {item!r}: START and STOP must be numbers and NUM an "
                             "integer") from None
        if num < 1 or not (math.isfinite(start) and math.isfinite(stop)):
            raise SweepError(f"--grid {item!r}: NUM must be >= 1 and START, STOP finite")
        if num > MAX_GRID_VALUES:
            raise SweepError(f"--grid {item!r}: NUM = {num} is more than the limit of "
                             f"{MAX_GRID_VALUES} values per axis (docs/reliability.md)")
        values = [_clean_float(v) for v in np.linspace(start, stop, num)]
        ints = all(isinstance(parse_value(p), int) for p in parts[:2])
        if ints and all(v.is_integer() for v in values):
            return name, [int(v) for v in values]
        return name, values
    values = [parse_value(v) for v in spec.split(",") if v.strip()]
    if not values:
        raise SweepError(f"--grid {item!r}: no values")
    if len(values) > MAX_GRID_VALUES:
        raise SweepError(f"--grid {item!r}: {len(values)} values, more than the limit of "
                         f"{MAX_GRID_VALUES} per axis (docs/reliability.md)")
    bad = [v for v in values if isinstance(v, float) and not math.isfinite(v)]
    if bad:
        raise SweepError(f"--grid {item!r}: the value {bad[0]!r} is not finite")
    return name, values


def check_point_count(grids: Sequence[Tuple[str, Sequence[Any]]], samples: int = 0) -> int:
    """The number of points of the grids' product (times ``samples`` when > 0), computed
    without making them; above :data:`~orchestration.util.limits.MAX_SWEEP_POINTS` a
    :class:`SweepError`."""
    n = math.prod(len(g[1]) for g in grids) if grids else 1
    if samples:
        n *= int(samples)
    if n > MAX_SWEEP_POINTS:
        raise SweepError(f"the sweep has {n} points, more than the limit of "
                         f"{MAX_SWEEP_POINTS} (docs/reliability.md)")
    return n


def parse_range(item: str) -> Tuple[str, float, float]:
    """``"plant.K=1e5:1.4e5"`` -> ``("plant.K", 1e5, 1.4e5)`` (a uniform sampling range)."""
    name, spec = _name(item, "--range")
    parts = spec.split(":")
    try:
        low, high = float(parts[0]), float(parts[1])
        if len(parts) != 2:
            raise ValueError
    except (ValueError, IndexError):
        raise SweepError(f"--range {item!r}: expected LOW:HIGH") from None
    if not (math.isfinite(low) and math.isfinite(high) and high >= low):
        raise SweepError(f"--range {item!r}: LOW <= HIGH, both finite")
    return name, low, high


def grid_points(grids: Sequence[Tuple[str, Sequence[Any]]]) -> List[Dict[str, Any]]:
    """The cartesian product of the grids, the first one varying slowest."""
    names = [g[0] for g in grids]
    if len(set(names)) != len(names):
        raise SweepError(f"a parameter is swept twice: {names}")
    check_point_count(grids)
    return [dict(zip(names, combo)) for combo in itertools.product(*(g[1] for g in grids))]


def sample_points(ranges: Sequence[Tuple[str, float, float]], n: int,
                  seed: Optional[int] = 0) -> List[Dict[str, float]]:
    """``n`` points uniform in the ranges (``numpy.random.default_rng(seed)``), reproducible."""
    if n > MAX_SWEEP_POINTS:
        raise SweepError(f"{n} samples, more than the limit of {MAX_SWEEP_POINTS} points "
                         "(docs/reliability.md)")
    rng = np.random.default_rng(seed)
    return [{name: float(rng.uniform(lo, hi)) for name, lo, hi in ranges} for _ in range(n)]


# ====================================================================== one point
@dataclasses.dataclass
class SweepSpec:
    """What every point of a sweep shares.  ``stop``, ``step``, ``window`` (the event window
    whose metrics are reported) and ``quiet_from`` (start of the growth test's tail) default
    to the scenario's; ``growth`` is the growth test's ratio (:func:`metrics.is_stable`)."""

    scenario: str
    run: str
    fixed: Dict[str, Any] = dataclasses.field(default_factory=dict)
    stop: Optional[float] = None
    step: Optional[float] = None
    window: Optional[str] = None
    quiet_from: Optional[float] = None
    growth: float = 1.1
    fmu_dir: Optional[str] = None
    algorithm: str = "gauss-seidel"
    #: an undecided verdict (a tail rate within the margin of zero) reruns the point with the
    #: stop time doubled, at most this many times
    extend: int = 2

    def settings(self) -> Dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("fmu_dir")
        return d


def _scenario(spec: SweepSpec):

    scn = get(spec.scenario)
    scn.run(spec.run)  # KeyError naming the runs
    changes: Dict[str, Any] = {}
    if spec.stop is not None:
        changes["stop_time"] = float(spec.stop)
    if spec.step is not None:
        changes["step"] = float(spec.step)
    if spec.window is not None:
        scn.window(spec.window)
        changes["primary"] = spec.window
    if spec.quiet_from is not None:
        q, stop = float(spec.quiet_from), changes.get("stop_time", scn.stop_time)
        if not (math.isfinite(q) and 0.0 <= q < stop):
            raise SweepError(f"--quiet-from = {spec.quiet_from!r} must be finite, >= 0 and "
                             f"before the stop time ({stop:g} s)")
        changes["quiet_from"] = q
    try:
        check_times(changes.get("step", scn.step), changes.get("stop_time", scn.stop_time),
                    step_name="--step" if spec.step is not None else f"the step of {scn.id}",
                    stop_name="--stop" if spec.stop is not None else f"the stop time of {scn.id}")
    except LimitError as exc:
        raise SweepError(str(exc)) from None
    return dataclasses.replace(scn, **changes) if changes else scn


def run_point(spec: SweepSpec, point: Mapping[str, Any]) -> Dict[str, Any]:
    """One co-simulation of the sweep; never raises: a failure is the row's ``error``.

    Returns the metrics of :data:`METRIC_COLUMNS` (the parameters are added by the caller).
    """
    t0 = time.perf_counter()
    row: Dict[str, Any] = {k: None for k in METRIC_COLUMNS}
    try:

        import logging
        master_log = logging.getLogger("orchestration.engine.master")
        level = master_log.level
        master_log.setLevel(logging.CRITICAL)  # the row carries the error text
        scn = _scenario(spec)
        overrides = dict(spec.fixed)
        overrides.update(point)
        system = scn.system(spec.run, overrides)
        for extension in range(max(0, int(spec.extend)) + 1):
            res = simulate(system, scn.stop_time, scn.step, algorithm=spec.algorithm,
                           fmu_dir=spec.fmu_dir or DEFAULT_FMU_DIR,
                           guard={OUTPUT: scn.guard_bound}, on_message=None)
            if res.verdict == "error":
                break
            t, y = res.time, res.get(OUTPUT)
            met = measure(scn, t, y, res.verdict, run=spec.run)
            stab = met["stability"]
            if spec.growth != 1.1 and res.verdict == "ok":
                scale = max([abs(w.size) for w in scn.windows if w.size] + [1e-6])
                stab = M.is_stable(t, y, verdict=res.verdict, t_from=scn.quiet_from,
                                   target=scn.windows_of(spec.run)[-1].centre, scale=scale,
                                   growth=spec.growth, growth_test=scn.growth_test,
                                   min_tail=scn.tail)
            if stab["stable"] is not None or extension == spec.extend:
                break
            # undecided: the same point with a tail twice as long after the last event, and at
            # least the scenario's own tail (a --stop before the tail starts has none to double)
            own_tail = get(spec.scenario).tail
            scn = dataclasses.replace(scn, stop_time=scn.quiet_from + max(
                2.0 * (scn.stop_time - scn.quiet_from), own_tail))
        master_log.setLevel(level)
        row["verdict"] = res.verdict
        if res.verdict == "error":
            row["error"] = res.error
        else:
            why = res.reason if res.verdict == "unstable" else stab.get("why")
            if extension:
                why = f"{why} (run extended to {scn.stop_time:g} s)"
            # measured as far as the scenario's own stop (this scn's is the sweep's --stop)
            win = met["windows"][scn.primary]["window"]
            cut = window_cut(t, scn.primary, [win[0], min(float(win[1]), get(
                spec.scenario).stop_of(spec.run))])
            if cut:
                why = f"{why}; {cut}" if why else cut
            row.update(settling_time=met["settling_time"], overshoot=met["overshoot"],
                       iae=met["iae"], stable=stab["stable"], why=why)
    except Exception as exc:  # noqa: BLE001 - a failed point is a row, not the end of the sweep
        row["verdict"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["stable"] = None
    row["wall_time_s"] = time.perf_counter() - t0
    return row


# ====================================================================== the CSV
def _fmt(v) -> str:
    """Repr-exact text of a value ('' for None); floats as ``repr`` so they read back equal."""
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return str(v).replace("\r", " ").replace("\n", " | ")


def _key(point: Mapping[str, Any], names: Sequence[str]) -> Tuple[str, ...]:
    return tuple(_fmt(point[n]) for n in names)


def read_rows(path: Union[str, Path]) -> List[Dict[str, Any]]:
    """The rows of a sweep.csv, values parsed back (numbers, booleans, None for empty)."""
    rows = []
    with open(path, newline="", encoding="utf-8") as fh:
        for raw in csv.DictReader(fh):
            row = {}
            for k, v in raw.items():
                if k in ("verdict", "why", "error"):
                    row[k] = v if v != "" else None
                else:
                    row[k] = parse_value(v) if v != "" else None
            rows.append(row)
    return rows


def _existing(path: Path, names: Sequence[str]) -> Dict[Tuple[str, ...], Dict[str, str]]:
    """The finished rows of ``path`` by their parameter key; a damaged file is repaired first.

    A sweep killed while writing leaves a cut last line (or, on a crash of the file system, a
    damaged tail): every line from the first one that is not a complete row (wrong field count,
    no line end, an unknown verdict, NUL bytes) is dropped, the file rewritten atomically with
    the good rows, and their points run again.  A header of another sweep is refused."""
    if not path.is_file() or path.stat().st_size == 0:
        return {}
    expected = list(names) + METRIC_COLUMNS
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    complete = raw.endswith(b"\n")
    good: List[List[str]] = []
    header_ok = False
    dropped = 0
    for k, line in enumerate(lines[:-1] if complete else lines):
        last_cut = not complete and k == len(lines) - 1
        try:
            text = line.decode("utf-8")
            if text.endswith("\r"):  # csv.writer ends its lines with \r\n
                text = text[:-1]
            if "\x00" in text:
                raise ValueError("NUL")
            rec = next(csv.reader([text]), [])
        except (UnicodeDecodeError, ValueError, csv.Error):
            rec = None
        if k == 0:
            if rec == expected and not last_cut:
                header_ok = True
                continue
            cut_header = rec is not None and last_cut and 0 < len(rec) <= len(expected) and \
                expected[:len(rec) - 1] == rec[:-1] and expected[len(rec) - 1].startswith(rec[-1])
            if rec is not None and not cut_header:
                raise SweepError(f"{path} has the columns {rec}, this sweep writes "
                                 f"{expected}: use another --out folder")
            break  # a cut or undecodable header: nothing of the file can be trusted
        ok = (rec is not None and not last_cut and len(rec) == len(expected)
              and rec[len(names) + METRIC_COLUMNS.index("verdict")] in _VERDICTS)
        if not ok:
            dropped = (len(lines) - 1 if complete else len(lines)) - k
            break
        good.append(rec)
    if not header_ok or dropped or not complete:

        with atomic_path(path) as tmp:
            with open(tmp, "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(expected)
                w.writerows(good)
    return {tuple(rec[:len(names)]): dict(zip(expected, rec)) for rec in good}


#: the verdicts a finished row can have
_VERDICTS = ("ok", "unstable", "error")


# ====================================================================== executors
def _rows(executor: Executor, spec: SweepSpec, points: Sequence[Mapping[str, Any]]):
    """``(index, row)`` as the points finish; a point whose task failed or whose worker
    process died is a row with verdict ``error`` and the cause."""
    index = {executor.submit(run_point, spec, p, label=f"point {i} {dict(p)}"): i
             for i, p in enumerate(points)}
    for d in executor.results():
        row = d.value
        if d.error is not None:  # a worker that died, a pickling problem...
            row = {k: None for k in METRIC_COLUMNS}
            row.update(verdict="error", error=str(d.error) if isinstance(d.error, TaskLost)
                       else f"{type(d.error).__name__}: {d.error}")
        yield index[d.task], row


# ====================================================================== the sweep
def check_sweep(spec: SweepSpec, points: Sequence[Mapping[str, Any]]) -> List[str]:
    """Check a sweep before anything runs or is written; return the swept parameter names.

    A :class:`SweepError` names the problem: no swept parameter, a point that lacks one, a
    parameter both fixed and swept, a bad scenario / run / window / step, or (checked on the
    first point against the FMUs' model descriptions) a parameter that does not exist or a
    value of the wrong type.
    """
    names: List[str] = []
    for p in points:
        for n in p:
            if n not in names:
                names.append(n)
    if not names:
        raise SweepError("a sweep needs at least one swept parameter (--grid or --range)")
    for p in points:
        missing = [n for n in names if n not in p]
        if missing:
            raise SweepError(f"point {p} lacks {missing}: every point sets every parameter")
    clash = [n for n in names if n in spec.fixed]
    if clash:
        raise SweepError(f"{clash} both fixed (--set) and swept")
    scn = _scenario(spec)  # a bad scenario / run / window / step fails here, not in every point
    if points:

        # a typo'd parameter or a wrong type is one error now, not a failed row per point
        try:
            check_system(scn.system(spec.run, dict(spec.fixed, **points[0])),
                         spec.fmu_dir or DEFAULT_FMU_DIR)
        except (KeyError, ValueError) as exc:
            raise SweepError(f"point {points[0]}: {exc.args[0] if exc.args else exc}") from None

    return names


def sweep(spec: SweepSpec, points: Sequence[Mapping[str, Any]], out_dir: Union[str, Path], *,
          workers: int = 2, scheduler: Optional[str] = None, progress: bool = True,
          plot: bool = True, limit: Optional[int] = None,
          connect_timeout: Optional[float] = None) -> Dict[str, Any]:
    """Run the points not yet in ``out_dir/sweep.csv`` and append their rows as they finish.

    ``workers`` local worker processes (0: this process), or the workers of the Dask
    ``scheduler`` (reached within ``connect_timeout`` s,
    :func:`orchestration.util.executor.connect_timeout_s`); see
    :class:`orchestration.util.executor.Executor`.
    ``limit`` runs at most that many of the missing points (then stops: a later call resumes).
    Returns ``{"csv", "run", "skipped", "rows", "plots", "wall_time_s", "executor"}`` with
    ``rows`` every row of the file (parsed, see :func:`read_rows`) and ``executor`` where the
    points ran (and to how many workers ``workers`` was capped).
    """
    t_start = time.perf_counter()
    points = [dict(p) for p in points]
    names = check_sweep(spec, points)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    settings = {"scenario": spec.settings(), "parameters": names}
    cfg_path = out / "sweep.json"
    csv_path = out / "sweep.csv"
    for p in (cfg_path, csv_path):  # appended to and renamed over: regular files only
        check_replaceable(p, "sweep file")
    if csv_path.is_file() and csv_path.stat().st_size > 0 and not cfg_path.is_file():
        # sweep.json is written before the first row: rows without it were computed with
        # settings no one can tell, and are never reused as if they were this sweep's
        raise SweepError(f"{csv_path} has no sweep.json beside it: the settings its rows were "
                         "computed with are unknown, so they cannot be resumed; remove "
                         "sweep.csv or use another --out folder")
    if csv_path.is_file() and cfg_path.is_file():
        try:
            old = json.loads(cfg_path.read_text(encoding="utf-8"))
        except (ValueError, RecursionError) as exc:
            raise SweepError(f"{cfg_path}: not the JSON of a sweep ({type(exc).__name__}); "
                             "remove it or use another --out folder") from None
        if not isinstance(old, dict):
            raise SweepError(f"{cfg_path}: not the settings of a sweep; remove it or use "
                             "another --out folder")
        if old.get("settings") != json.loads(json.dumps(clean(settings), default=str)):
            raise SweepError(f"{out} holds a sweep with other settings ({old.get('settings')}); "
                             "use another --out folder")
    done = _existing(csv_path, names)
    seen = set()
    todo = []
    for p in points:
        k = _key(p, names)
        if k in done or k in seen:
            continue
        seen.add(k)
        todo.append(p)
    skipped = len(points) - len(todo)
    if limit is not None:
        todo = todo[:max(0, int(limit))]


    # at most one local worker per core and per point to run (the executor caps and says so)
    executor = Executor(workers, scheduler, tasks=len(todo), connect_timeout=connect_timeout,
                        unit="point")

    # strict JSON: a non-finite value is null, never a bare NaN another reader refuses
    atomic_write_text(cfg_path, json.dumps(clean({"settings": settings, "fmu_dir": spec.fmu_dir,
                                                  "executor": executor.summary,
                                                  "versions": package_versions()}),
                                           indent=2, default=str, allow_nan=False) + "\n")
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), desc=f"sweep {spec.scenario}/{spec.run}", unit="point")
    new_file = not csv_path.is_file() or csv_path.stat().st_size == 0
    n_run = 0
    try:
        with open(csv_path, "a", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            if new_file:
                writer.writerow(names + METRIC_COLUMNS)
                fh.flush()
            for i, row in _rows(executor, spec, todo):
                writer.writerow([_fmt(todo[i][n]) for n in names]
                                + [_fmt(row.get(c)) for c in METRIC_COLUMNS])
                fh.flush()
                n_run += 1
                if bar is not None:
                    bar.update(1)
    except BaseException as exc:
        executor.close(abort=True)  # a Ctrl-C: the workers stop now, not after their points
        failed = write_failed(exc, csv_path)  # a full disk names the file (a write has none)
        if failed is not None:
            raise failed from exc
        raise
    finally:
        if bar is not None:
            bar.close()
    executor.close()
    rows = read_rows(csv_path)
    plots: List[str] = []
    if plot and len(names) >= 1:
        try:
            plots.append(str(plot_stability_map(rows, names[0], names[1] if len(names) > 1
                                                else None, out,
                                                title=f"{spec.scenario}/{spec.run}")))
        except Exception as exc:  # noqa: BLE001 - a plot never loses the rows
            plots.append(f"(no plot: {exc})")
    return {"csv": str(csv_path), "run": n_run, "skipped": skipped, "rows": rows,
            "plots": plots, "wall_time_s": time.perf_counter() - t_start,
            "executor": executor.description}


# ====================================================================== maps
def stability_map(rows: Sequence[Mapping[str, Any]], x: str, y: Optional[str] = None,
                  value: Union[str, Callable[[Mapping[str, Any]], float]] = "stable"):
    """``(xs, ys, Z)``: the sorted distinct values of ``x`` and ``y`` and the matrix
    ``Z[j, i]`` of ``value`` at ``(xs[i], ys[j])`` (1 stable, 0 unstable, NaN failed/missing for
    ``"stable"``).  ``y=None``: one row.  ``y`` may be a callable of the row (a derived axis)."""
    def get_y(r):
        return 0.0 if y is None else (y(r) if callable(y) else r[y])

    def get_v(r):
        v = value(r) if callable(value) else r.get(value)
        if v is None:
            return math.nan
        return float(v)

    def number(v):
        return isinstance(v, (int, float, np.integer, np.floating))

    rows = [r for r in rows if number(r[x]) and number(get_y(r))]  # a text value has no axis
    xs = sorted({r[x] for r in rows})
    ys = sorted({get_y(r) for r in rows})
    Z = np.full((len(ys), len(xs)), math.nan)
    for r in rows:
        Z[ys.index(get_y(r)), xs.index(r[x])] = get_v(r)
    return np.array(xs, float), np.array(ys, float), Z


def stability_boundary(rows: Sequence[Mapping[str, Any]], x: str) -> List[Tuple[float, float]]:
    """Along ``x`` (rows sorted by it): every pair ``(last stable, first unstable)`` or the
    reverse where the verdict changes; failed points are skipped."""
    pts = sorted((r[x], r["stable"]) for r in rows if r.get("stable") is not None)
    return [(a[0], b[0]) for a, b in zip(pts, pts[1:]) if bool(a[1]) != bool(b[1])]


def _edges(v: np.ndarray) -> np.ndarray:
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def plot_stability_map(rows, x: str, y, out_dir: Union[str, Path], *, title: str = "",
                       name: Optional[str] = None, ylabel: Optional[str] = None,
                       ax=None) -> Path:
    """A heat map of the verdict over two swept parameters (one row when ``y`` is None):
    green stable, red unstable, grey failed or not run; the IAE of stable points written in
    the cells when there are few of them.  PNG in ``out_dir``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    xs, ys, Z = stability_map(rows, x, y)
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(7, 4.5 if y is not None else 2.2))
    cmap = ListedColormap(["#d62728", "#2ca02c"]).with_extremes(bad="#bbbbbb")
    ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(Z), cmap=cmap, vmin=0, vmax=1,
                  edgecolors="white", linewidth=0.5)
    ax.set_xlabel(x)
    ylab = ylabel or (y if isinstance(y, str) else (getattr(y, "__name__", "") if y else ""))
    ax.set_ylabel(ylab)
    if y is None:
        ax.set_yticks([])
    ax.set_title(title + "  (green stable, red unstable, grey failed)")
    if own:
        fig.tight_layout()
        stem = name or f"stability_{x}" + (f"_{ylab}" if y is not None else "")
        path = Path(out_dir) / f"{stem.replace('/', '_')}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)
        return path
    return Path(out_dir)


def delay_mismatch_map(out_dir: Union[str, Path], plant_delays: Sequence[float],
                       mismatches: Sequence[float], *, scenario: str = "fig17",
                       runs: Sequence[str] = ("IMC", "MIMC", "SP-MIMC"),
                       stop: float = 200.0, window: str = "step", quiet_from: float = 50.0,
                       step: Optional[float] = None, fixed: Optional[Mapping[str, Any]] = None,
                       workers: int = 2, scheduler: Optional[str] = None,
                       fmu_dir: Optional[str] = None, progress: bool = True) -> Dict[str, Any]:
    """Stability map of the plant delay against the model-delay mismatch, per controller.

    Plant delay ``theta`` = ``delay.delay``; mismatch ``delta = theta - model delay``, the model
    delay being ``controller.design_delay`` (MIMC, eq. 19) or ``controller.model_delay``
    (SP-MIMC).  Points with a negative model delay are left out.  The IMC controller has no
    delay in its model, so its mismatch is always the whole plant delay: its map is one row
    over ``theta``.  Each run sweeps into ``out_dir/<run>/``; one PNG with a panel per run in
    ``out_dir``.  ``stop`` 200 s of the scenario's unit step with the growth test on
    [``quiet_from``, ``stop``] and the master's guard: near a stability boundary the loops
    oscillate with periods of ~25 s (IMC: crossover 0.24 rad/s) and grow slowly, so the tail
    must hold several periods; with 40 s the IMC at a 6 s delay (beyond its 5.48 s delay
    margin) was called stable.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    results = {}
    for run in runs:
        model_param = MODEL_DELAY_PARAMETER.get(run, "?")
        if model_param == "?":
            raise SweepError(f"run {run!r}: no known model-delay parameter (known: "
                             f"{', '.join(MODEL_DELAY_PARAMETER)})")
        if model_param is None:
            points = [{"delay.delay": float(th)} for th in plant_delays]
        else:
            points = [{"delay.delay": float(th), model_param: _clean_float(th - d)}
                      for th in plant_delays for d in mismatches if th - d >= 0]
        spec = SweepSpec(scenario, run, dict(fixed or {}), stop=stop, step=step, window=window,
                         quiet_from=quiet_from, fmu_dir=fmu_dir)
        results[run] = sweep(spec, points, out / run, workers=workers, scheduler=scheduler,
                             progress=progress, plot=False)
    fig, axes = plt.subplots(1, len(runs), figsize=(4.5 * len(runs), 4), squeeze=False)
    for ax, run in zip(axes[0], runs):
        model_param = MODEL_DELAY_PARAMETER[run]
        rows = results[run]["rows"]

        def mismatch(r, p=model_param):
            return _clean_float(r["delay.delay"] - (r[p] if p else 0.0))

        plot_stability_map(rows, "delay.delay", mismatch if model_param else None, out,
                           title=run, ylabel="mismatch theta - model delay [s]", ax=ax)
        ax.set_title(f"{scenario}/{run}" + ("" if model_param else " (model delay 0)"))
    fig.suptitle("stability: plant delay vs model-delay mismatch (green stable, red unstable)")
    fig.tight_layout()
    path = out / "stability_delay_mismatch.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return {"runs": results, "plot": str(path)}
