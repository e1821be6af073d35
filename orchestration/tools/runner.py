"""Run a scenario: its co-simulation, its monolithic reference and their measurement.

What the command line (``run``, ``reproduce``), the sweeps, the benchmarks and the tests share:

* :func:`measure`: the metrics of one response of a scenario (every event window, the primary
  window's at the top level, the stability verdict, the scenario's own extra metrics);
* :func:`run`: one run of a scenario co-simulated (CSV ``<scenario>_<run>.csv`` with its
  provenance ``<scenario>_<run>.json`` beside it), measured and compared with its reference
  (:mod:`orchestration.paper.references`); a :class:`RunResult`;
* :func:`reproduce`: every run of the chosen scenarios on worker processes (pythonfmu FMUs
  share one interpreter lock per process), their plots, the scenarios' analyses,
  ``metrics.json`` and ``report.md`` (laid out by :mod:`orchestration.tools.report`).
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from orchestration.paper import metrics as M
from orchestration.util import interrupts
from orchestration.paper import references as R
from orchestration.util.output import (Interrupted, RunFailed, RunFiles,
                                       atomic_write_text, check_finite, clean, first_nonfinite,
                                       write_failed)
from orchestration.paper.scenarios import SCENARIOS, UNIT, Scenario, get
from orchestration.paper.scenarios import readings as RD
from orchestration.engine.master import make_algorithm
from orchestration.engine.master.algorithms.base import algorithm_options
from orchestration.engine.master.algorithms.base import parse_options
from orchestration.engine.master import DEFAULT_FMU_DIR
from orchestration.engine.master import simulate
from orchestration.engine.master.coupling import coupling_argument

__all__ = ["OUTPUT", "SETTLING_DEFINITION", "clean", "measure", "window_cut", "reference_verdict", "RunResult", "run", "analysis", "agrees_with_reference"]

#: the variable the paper plots and the metrics are measured on
OUTPUT = "output.y"

#: what ``settling_time`` means, as metrics.json states it beside every run
SETTLING_DEFINITION = (
    "absolute time [s] after which the output stays within the window's band (2 % of the "
    "event's size) around the value the loop converges to: the set point for a loop with "
    "integral action, the steady state of the monolithic reference (analytic) for an open "
    "loop; never the window's last sample.  null, with settling_why, when the output has not "
    "stayed in the band for the last 5 % of the window before the window's (or the run's) "
    "last sample, or the run is unstable.  Overshoot is measured from the same value.")


# ====================================================================== measuring
def window_cut(t: np.ndarray, name: str, window) -> Optional[str]:
    """Why the metrics of the window ``name`` (``[start, end)`` [s]) are not the whole
    window's when the run (its ``--stop``, or the guard) ends inside or before it (None when
    the run's next sample would lie at or after its end), issue 26."""
    if not window or len(t) == 0:
        return None
    dt = float(t[-1] - t[-2]) if len(t) > 1 else 0.0
    start, end = float(window[0]), float(window[1])
    if float(t[-1]) + dt >= end - 1e-9 * max(1.0, abs(end)):
        return None
    where = "before" if float(t[-1]) < start else "inside"
    what = "are not measured" if where == "before" else "are of the part the run has"
    return (f"the run ends at {float(t[-1]):g} s, {where} the window {name!r} [{start:g}, "
            f"{end:g}) s: its settling time, overshoot, IAE and final value {what}")


def _banded(scn: Scenario, band: Optional[float], run: Optional[str] = None):
    """The scenario's windows (as ``run`` is measured) with the settling band ``band`` (a
    fraction; None: their own, 2 %)."""
    windows = scn.windows_of(run)
    if band is None:
        return windows
    if not (isinstance(band, (int, float)) and math.isfinite(band) and 0.0 < band < 1.0):
        raise ValueError(f"settling band = {band!r} is invalid: must be a fraction in (0, 1) "
                         "(0.02 is the paper's 2 %)")
    return [dataclasses.replace(w, tol=float(band)) for w in windows]


def measure(scn: Scenario, t: np.ndarray, y: np.ndarray, verdict: str = "ok",
            band: Optional[float] = None, run: Optional[str] = None) -> Dict[str, Any]:
    """The metrics of one response of a scenario.

    Parameters
    ----------
    scn : Scenario
        Gives the event windows, the primary window, the growth test's tail and the scenario's
        own extra metrics (:attr:`Scenario.extra_metrics`).
    t, y : numpy.ndarray
        The times [s] and the measured output (:data:`OUTPUT`) [m].
    verdict : str
        The co-simulation's verdict (``"ok"``, ``"unstable"``): an unstable run has no settling
        time and no overshoot.
    band : float, optional
        The settling band as a fraction of the event size (default: the windows' 2 %).
    run : str, optional
        The run measured (its own :attr:`~orchestration.paper.scenario.Run.converges_to`).

    Returns
    -------
    dict
        ``settling_time``, ``overshoot``, ``stable``, ``iae``, ``final_value``, ``verdict``,
        ``stability`` (:func:`orchestration.paper.metrics.is_stable`), ``windows`` (every window's
        :func:`orchestration.paper.metrics.window_metrics`), ``rms`` for a noise window, and the
        scenario's extra metrics.
    """
    wins = _banded(scn, band, run)
    if len(t) and wins:
        # a run longer than the scenario (--stop): its last window extends to the run's end,
        # so final_value and every window metric come from the run that was made (issue 23)
        last = max(range(len(wins)), key=lambda i: wins[i].end)
        end = wins[last].end
        if t[-1] > end + 1e-9 * max(1.0, abs(end)):  # (at the scenario's stop: unchanged)
            wins = list(wins)
            wins[last] = dataclasses.replace(
                wins[last], end=float(t[-1] + 1e-8 * max(1.0, abs(t[-1]))))
    windows = {w.name: M.window_metrics(t, y, w) for w in wins}
    prim = windows[scn.primary]
    target_end = wins[-1].centre
    scale = max([abs(w.size) for w in scn.windows if w.size] + [UNIT])
    stab = M.is_stable(t, y, verdict=verdict, t_from=scn.quiet_from, target=target_end,
                       scale=scale, growth_test=scn.growth_test, min_tail=scn.tail)
    out: Dict[str, Any] = {
        "settling_time": prim.get("settling_time"),
        "settling_why": prim.get("settling_why"),
        "settling_definition": SETTLING_DEFINITION,
        "overshoot": prim.get("overshoot"),
        "stable": stab["stable"],  # None: undecided (metrics.is_stable)
        "iae": prim.get("iae"),
        "final_value": prim.get("final_value"),
        "verdict": verdict,
        "stability": stab,
        "windows": windows,
    }
    own = scn.stop_of(run) if run is not None else scn.stop_time
    win = prim.get("window")  # as far as the run's own stop (a hysteresis run's 2 s of [0, 20))
    cut = window_cut(t, scn.primary, win and [win[0], min(float(win[1]), float(own))])
    if cut:  # what the run does not cover is said, never measured as if it were there
        out["window_cut"] = cut
    if prim.get("kind") == "noise":
        out["rms"] = prim.get("rms")
    if scn.extra_metrics is not None:
        out.update(scn.extra_metrics(t, y))
    if verdict == "unstable" or stab["stable"] is False:  # it does not stay anywhere
        why = f"not settled: the run is unstable ({stab.get('why')})"
        out.update(settling_time=None, overshoot=None, settling_why=why)
        for w in windows.values():
            if w.get("settling_time") is not None:
                w.update(settling_time=None, overshoot=None, settling_why=why)
    if out["settling_why"] is None:
        del out["settling_why"]
    return out


# ====================================================================== one run
@dataclasses.dataclass
class RunResult:
    """One run of a scenario: the co-simulation, its reference, their metrics and provenance.

    Attributes
    ----------
    scenario, run : str
        The scenario id and the run name.
    metrics : dict
        :func:`measure` of the co-simulation, with ``wall_time_s``, ``step`` and ``algorithm``
        (JSON-safe).
    reference_metrics : dict
        The reference's metrics (``settling_time``, ``overshoot``, ``stable``, ``iae``,
        ``final_value``, ``rms``, ``windows``), ``max_abs_diff`` [m] and
        ``max_abs_diff_units`` (paper units) of the co-simulation from it, its ``step`` and
        ``wall_time_s``; ``{"error": text}`` when the reference cannot do the diagram; empty
        when no reference was asked for.
    provenance : dict
        FMU model names, GUIDs and SHA-256, parameters, step, algorithm, seeds, versions.
    csv, reference_csv : pathlib.Path or None
        The run's time series and the reference's (``time``, :data:`OUTPUT`), when written.
    result : orchestration.engine.master.Result or None
        The co-simulation (None in a :meth:`light` copy).
    reference : orchestration.paper.references.ReferenceResult or None
        The reference response (None in a :meth:`light` copy, or without a reference).
    """

    scenario: str
    run: str
    metrics: Dict[str, Any]
    reference_metrics: Dict[str, Any]
    provenance: Dict[str, Any]
    csv: Optional[Path] = None
    reference_csv: Optional[Path] = None
    result: Any = None
    reference: Optional[R.ReferenceResult] = None

    @property
    def time(self) -> np.ndarray:
        """The co-simulation's communication times [s]."""
        return self._result().time

    @property
    def y(self) -> np.ndarray:
        """The co-simulation's measured output :data:`OUTPUT` [m]."""
        return self._result().get(OUTPUT)

    def _result(self):
        if self.result is None:
            raise ValueError(f"{self.scenario}/{self.run}: this copy keeps no data (read "
                             f"{self.csv} instead)")
        return self.result

    def light(self) -> "RunResult":
        """A copy without the data (what a worker process sends back: the CSVs hold it)."""
        return dataclasses.replace(self, result=None, reference=None)


def scenario_algorithm(scn: Scenario, algorithm, coupling: Optional[str] = None, *,
                       extrapolation: Optional[str] = None, input_rates: bool = False,
                       run: Optional[str] = None):
    """``algorithm`` with the scenario's :attr:`~orchestration.paper.scenario.Scenario.coupling`
    (``run``'s own, :meth:`~orchestration.paper.scenario.Scenario.coupling_of`, when given)
    when the scenario has one and none was chosen (an algorithm given by name, without a
    ``coupling`` option, and no ``coupling``), and the algorithm takes one.

    Parameters
    ----------
    scn : Scenario
    algorithm : str or Algorithm
        A spec (``"refined-step"``, ``"gauss-seidel:coupling=zoh"``) or an object (returned
        as it is).
    coupling : str or None
        As given to :func:`run`: a coupling chosen there.
    extrapolation, input_rates
        Deprecated spellings of ``coupling`` (a :class:`DeprecationWarning`).

    Returns
    -------
    str or Algorithm
    """
    coupling = coupling_argument(coupling, extrapolation, input_rates,
                                 where="scenario_algorithm")
    own = scn.coupling_of(run)
    if own is None or coupling is not None or not isinstance(algorithm, str):
        return algorithm

    try:  # the registry's own reading of the name (aliases, case, "_" for "-")
        cls = type(make_algorithm(algorithm))
    except ValueError:
        return algorithm  # an unknown name or option fails in simulate, naming the known ones
    name, _, opts = algorithm.partition(":")
    chosen = parse_options(opts, f"algorithm {algorithm!r}") if opts.strip() else {}
    if "coupling" not in algorithm_options(cls) or "coupling" in chosen or "base" in chosen:
        return algorithm
    return f"{name}:" + ",".join(filter(None, (opts.strip(), f"coupling={own}")))


def write_columns(path, names: Sequence[str], *columns: np.ndarray) -> None:
    """A CSV of float columns under the header ``names``, each value as ``repr`` writes it (the
    shortest text that reads back to the same double, as the co-simulation's CSVs), joined at
    once (``np.savetxt`` formats row by row, which is slower)."""
    rows = zip(*(np.asarray(c, dtype=float).tolist() for c in columns))
    text = "\n".join(",".join(map(repr, row)) for row in rows)
    atomic_write_text(path, ",".join(names) + "\n" + text + ("\n" if text else ""))


def _reference_step(system, scn: Scenario, h_run: Optional[float] = None,
                    own: Optional[float] = None) -> float:
    """1 ms (or the run's own step ``own``, default the scenario's, if finer); the run's
    step ``h_run`` for a diagram without a delay, whose reference is then exact on the run's
    grid already (exact discretization, sources' edges on the grid) and needs no finer one."""
    h = min(scn.step if own is None else own, 1e-3)
    if h_run is not None and h_run > h:
        try:
            if not R.system_lti(system).delays:
                return float(h_run)
        except (ValueError, NotImplementedError):
            pass
    return h


def reference_verdict(y: np.ndarray, guard: Optional[float]) -> Tuple[str, str]:
    """``("unstable", why)`` when a reference response leaves the guard's bound
    ``|y| <= guard`` (or is not finite), as the master's guard stops a co-simulation; else
    ``("ok", "")``."""
    y = np.asarray(y, float)
    if y.size and not np.all(np.isfinite(y)):
        return "unstable", "the reference is not finite"
    peak = float(np.max(np.abs(y))) if y.size else 0.0
    if guard is not None and peak > guard:
        return "unstable", (f"the reference diverges: max |y| = {peak:.3g} beyond the guard's "
                            f"{guard:.3g}")
    return "ok", ""


def _compare(scn: Scenario, system, t: np.ndarray, y: np.ndarray, stop: float, h: float,
             label: Optional[str] = None, band: Optional[float] = None,
             own: Optional[float] = None, run: Optional[str] = None,
             guard: Optional[float] = None):
    """The reference of ``system`` and its comparison with the co-simulated ``(t, y)``
    (``own``: the run's own step, see :func:`_reference_step`)."""
    t1 = time.perf_counter()
    h_ref = _reference_step(system, scn, h, own)
    try:
        ref = R.reference(system, stop, h_ref)
    except (ValueError, NotImplementedError) as exc:  # a diagram the reference cannot do
        return None, {"error": str(exc)}
    except KeyError as exc:  # a catalogue FMU with no linear model (HysteresisCompensator)
        return None, {"error": f"no linear reference model for {exc.args[0]!r}"}
    yr = ref[OUTPUT]
    bad = first_nonfinite(ref.time, {OUTPUT: yr})
    if bad is not None:  # never measured, never written: the run's report says error
        return None, {"error": f"the reference of {label or scn.id} has {bad}",
                      "nonfinite": True}
    # the co-simulation's guard applies to the reference too: a diverging reference is
    # unstable, and none of its metrics is quoted
    verdict, why = reference_verdict(yr, scn.guard_bound if guard is None else guard)
    rm = measure(scn, ref.time, yr, verdict, band, run)
    if verdict == "ok" and rm["stable"] is False:
        verdict, why = "unstable", f"the reference is unstable: {rm['stability']['why']}"
    diff = np.abs(np.interp(t, ref.time, yr) - y) if len(t) else np.array([np.nan])
    out = {"max_abs_diff": float(np.max(diff)),
           "max_abs_diff_units": float(np.max(diff) / UNIT)}
    if verdict == "unstable":
        out.update(verdict="unstable", stable=False, why=why,
                   settling_time=None, overshoot=None, iae=None, final_value=None,
                   rms=None, windows={}, step=h_ref,
                   wall_time_s=time.perf_counter() - t1)
        return ref, out
    return ref, {**out, "verdict": rm["stability"]["verdict"],
                 "why": rm["stability"].get("why"),
                 "settling_time": rm["settling_time"], "overshoot": rm["overshoot"],
                 "stable": rm["stable"], "iae": rm["iae"],
                 "final_value": rm["final_value"], "rms": rm.get("rms"),
                 "windows": rm["windows"], "step": h_ref,
                 "wall_time_s": time.perf_counter() - t1}


def run(scenario: Union[str, Scenario], run_name: str,
        out_dir: Union[str, Path, None] = None, *, step: Optional[float] = None,
        stop: Optional[float] = None, overrides: Optional[Mapping[str, object]] = None,
        algorithm: str = "gauss-seidel", fmu_dir=None, progress=False,
        with_reference: bool = True, factory=None, extrapolation: Optional[str] = None,
        input_rates: bool = False, band: Optional[float] = None,
        guard: Optional[float] = None, coupling: Optional[str] = None) -> RunResult:
    """Co-simulate one run of a scenario, measure it and compare it with its reference.

    Parameters
    ----------
    scenario : str or Scenario
        The scenario (or its id).
    run_name : str
        One of its runs.
    out_dir : path, optional
        Where ``<scenario>_<run>.csv`` (with its ``.json`` provenance) and
        ``<scenario>_<run>_reference.csv`` are written; None keeps the data in memory only.
    step, stop : float, optional
        Communication step and stop time [s] (default: the scenario's).
    overrides : mapping, optional
        ``{"instance.parameter": value}`` on top of the run's diagram.
    algorithm, coupling, factory, progress
        Passed to :func:`orchestration.engine.master.simulate` (``coupling``: a name of
        :data:`~orchestration.engine.master.COUPLINGS`; None: the scenario's own, if any).
    extrapolation, input_rates
        Deprecated spellings of ``coupling`` (a :class:`DeprecationWarning`).
    fmu_dir : path, optional
        Where the FMUs are (default: the master's).
    guard : float, optional
        The bound on |output| beyond which the run is stopped as unstable [m] (default: the
        scenario's ``guard_bound``); it judges the reference too.
    with_reference : bool
        Also compute the monolithic reference and compare.

    Returns
    -------
    RunResult

    Raises
    ------
    orchestration.util.output.RunFailed
        When an FMU error stops the co-simulation or a recorded value is NaN or infinite (the
        message names the run and the error); the output is then left as
        ``<scenario>_<run>.partial.csv`` with a provenance saying why, and a finished result
        of the same run in ``out_dir`` is left as it was.
    """

    scn = get(scenario) if isinstance(scenario, str) else scenario
    system = scn.system(run_name, overrides)
    # 0 is an error of simulate, not a default
    h = float(scn.step_of(run_name) if step is None else step)
    stop = float(scn.stop_of(run_name) if stop is None else stop)
    coupling = coupling_argument(coupling, extrapolation, input_rates, where="run")
    algorithm = scenario_algorithm(scn, algorithm, coupling, run=run_name)
    bound = scn.guard_bound if guard is None else float(guard)
    csv_path = files = res = None
    if out_dir is not None:  # atomic: streamed to <stem>.partial.csv, renamed when finished
        out_dir = Path(out_dir)
        files = RunFiles(out_dir, f"{scn.id}_{run_name}").begin()
    t0 = time.perf_counter()
    n_interrupts = interrupts.raised()
    try:
        res = simulate(system, stop, h, algorithm=algorithm, fmu_dir=fmu_dir or DEFAULT_FMU_DIR,
                       csv_path=files and files.partial_csv, guard={OUTPUT: bound},
                       progress=progress, factory=factory, coupling=coupling)
        if res.verdict == "error" and interrupts.raised() > n_interrupts:
            raise KeyboardInterrupt  # Ctrl-C inside an FMU call, returned as its error
        if res.verdict == "error":
            raise RunFailed(f"{scn.id}/{run_name}: {res.error}")
        check_finite(res.data, f"{scn.id}/{run_name}")
        if files is not None:
            csv_path = res.csv_path = files.commit(res.provenance)
    except BaseException as exc:
        label = f"{scn.id}/{run_name}"
        # a full disk is no bad input: a failed run (exit 1) naming the file, its partial kept
        failed = write_failed(exc, files and files.partial_csv, label)
        if files is not None:
            files.fail(str(failed) if failed is not None else f"{type(exc).__name__}: {exc}",
                       res and res.provenance)
        if failed is not None and failed is not exc:
            raise failed from exc
        if isinstance(exc, KeyboardInterrupt) and not isinstance(exc, Interrupted):
            kept = files is not None and files.partial_csv.exists()
            raise Interrupted(f"{label} interrupted" + (
                f"; its partial output is kept as {files.partial_csv}" if kept
                else "; no partial output was left")) from None
        raise
    try:
        return _measured(scn, run_name, system, res, csv_path, out_dir, t0, h, stop, bound,
                         algorithm, band, with_reference, fmu_dir, factory, coupling)
    except KeyboardInterrupt:
        if csv_path is None:
            raise
        raise Interrupted(f"{scn.id}/{run_name} interrupted after its result {csv_path} was "
                          "complete, while it was measured: no partial output was left, and "
                          "its metrics are not written") from None


def _measured(scn, run_name, system, res, csv_path, out_dir, t0, h, stop, bound, algorithm,
              band, with_reference, fmu_dir, factory, coupling) -> RunResult:
    """The rest of :func:`run` once the co-simulation is in: its metrics, its reference."""
    wall = time.perf_counter() - t0
    t = res.time
    y = res.get(OUTPUT)
    met = measure(scn, t, y, res.verdict, band, run_name)
    if scn.run_metrics is not None:  # a scenario's own metrics (hysteresis, compensation)
        def again(values):
            return simulate(system.with_parameters(values), stop, h, algorithm=algorithm,
                            fmu_dir=fmu_dir or DEFAULT_FMU_DIR, factory=factory,
                            coupling=coupling)
        met.update(scn.run_metrics(run_name, system, res, again))
    if res.verdict == "unstable":  # what the guard saw and when: metrics.json says so
        met["guard"] = {"stopped_at": float(res.end_time), "reason": res.reason,
                        "bound": bound}
    met["wall_time_s"] = wall
    met["step"] = h
    met["algorithm"] = res.provenance.get("algorithm")
    ref, ref_info, ref_csv = None, {}, None
    if with_reference:
        ref, ref_info = _compare(scn, system, t, y, stop, h, f"{scn.id}/{run_name}", band,
                                 scn.step_of(run_name), run_name, guard=bound)
        if ref is not None and out_dir is not None:
            ref_csv = out_dir / f"{scn.id}_{run_name}_reference.csv"
            # atomic itself: through a second temporary file, a full disk named that one
            write_columns(ref_csv, ("time", OUTPUT), ref.time, ref[OUTPUT])
    return RunResult(scn.id, run_name, clean(met), clean(ref_info), clean(dict(res.provenance)),
                     csv_path, ref_csv, res, ref)


# ====================================================================== analyses
def analysis(scenario_ids: Optional[Sequence[str]] = None) -> Dict[str, Any]:
    """The facts from the references that the scenarios' explanations quote.

    Parameters
    ----------
    scenario_ids : sequence of str, optional
        Whose analyses (default: every scenario's).

    Returns
    -------
    dict
        ``delay_margins`` and ``alternatives`` (merged over the scenarios), and any other key
        a scenario's :attr:`Scenario.analysis` gives, JSON-safe.
    """
    out: Dict[str, Any] = {"delay_margins": {}, "alternatives": {}}
    for sid in scenario_ids or list(SCENARIOS):
        scn = get(sid)
        if scn.analysis is None:
            continue
        for key, value in scn.analysis().items():
            if key in ("delay_margins", "alternatives"):
                out[key].update(value)
            else:
                out[key] = value
    return clean(out)


def agrees_with_reference(scn: Scenario, info: "RunResult") -> Optional[bool]:
    """Whether a closed-loop run agrees with its reference: max |co-sim - ref| within the 2 %
    band of the primary event, and the settling time within max(1 % of the time after the
    event, 0.05 s) of the reference's.  Two diverging responses (co-simulation and reference
    both unstable) agree when the difference is within 2 % of the co-simulation's largest
    excursion from the centre: the absolute difference of a growing oscillation grows with
    it, so the band of the event says nothing there.  None where that does not apply (no band,
    no reference)."""
    m, ref = info.metrics or {}, info.reference_metrics or {}
    w = (m.get("windows") or {}).get(scn.primary) or {}
    band = w.get("band")
    if not band or "max_abs_diff" not in ref:
        return None
    if m.get("stable") is False and ref.get("stable") is False:
        excursion = max((abs(v["peak"] - v.get("centre", 0.0))
                         for v in (m.get("windows") or {}).values()
                         if v.get("peak") is not None), default=0.0)
        return bool(ref["max_abs_diff"] <= 0.02 * excursion)
    if not ref["max_abs_diff"] <= band:
        return False
    st, st_ref = m.get("settling_time"), ref.get("settling_time")
    if (st is None) != (st_ref is None):
        return False
    if st is not None:
        start = scn.window(scn.primary).start
        return abs(st - st_ref) <= max(0.01 * (st_ref - start), 0.05)
    return True


def metrics_entry(info: "RunResult") -> Dict[str, Any]:
    """A run's entry of metrics.json, the same for ``run`` and ``reproduce``: its metrics, its
    reference's under ``reference`` (their windows aside) and, for a reading run, which paper
    run it is another reading of under ``reading``."""
    entry = dict(info.metrics or {})
    entry["reference"] = {k: v for k, v in (info.reference_metrics or {}).items()
                          if k != "windows"}
    reading = RD.reading_of(info.scenario, info.run)
    if reading is not None:
        entry["reading"] = {"of": reading.of, "what": reading.what}
    return entry


def write_metrics(path, results: Mapping[str, Mapping[str, "RunResult"]],
                  merge: bool = False) -> Path:
    """metrics.json of ``results`` (``{scenario: {run: RunResult}}``), written atomically;
    ``merge`` keeps the entries of an existing file that ``results`` does not replace (a
    damaged file is rewritten from what is known)."""
    path = Path(path)
    data: Dict[str, Any] = {}
    if merge and path.is_file():
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (ValueError, OSError, RecursionError):
            data = {}
        if not isinstance(data, dict):
            data = {}
    for sid, runs in results.items():
        data.setdefault(sid, {})
        if not isinstance(data[sid], dict):
            data[sid] = {}
        data[sid].update({rn: metrics_entry(r) for rn, r in runs.items()})
    return atomic_write_text(path, json.dumps(clean(data), indent=2) + "\n")
