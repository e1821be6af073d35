"""Evaluating assertions on runs and on their monolithic references; one line per outcome; plots."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import numpy as np

from orchestration.tools.check.lines import KeyLines, _Where
from orchestration.tools.check.model import Assertion, SystemSpec, Window
from orchestration.tools.check.execution import RunData
from orchestration.tools.check.spec import _read_expected
from orchestration.paper import metrics as M
from orchestration.util.output import atomic_path

__all__ = ["Outcome", "Undecided", "evaluate", "format_outcome", "plot_outcome"]


class Undecided(str):
    """A verdict the data cannot support (``stable`` on too short a tail, a window or expected
    rows the run does not reach): the text is why.  It satisfies no bound: the assertion fails
    with this reason."""


def _run_end(run: RunData) -> str:
    """How the run ends, for a reason: its last time, and the guard if it stopped the run."""
    end = float(run.time[-1])
    if run.verdict == "unstable":
        return f"the guard stopped the run (unstable) at {end:g} s"
    return f"the run ends at {end:g} s"


def _not_covered(run: RunData, t0: float, t1: float, what: str) -> Optional[Undecided]:
    """Why the run's samples do not cover ``[t0, t1)`` (None when they do): the window is
    covered when the next sample after the run's last would lie at or beyond ``t1`` (and the
    run starts at or before ``t0``).  An assertion on the part the run has would judge data
    the run does not have (issue 26: no vacuous pass)."""
    t = run.time
    if t.size == 0:
        return Undecided(f"the run has no samples, so none in {what}")
    dt = float(t[-1] - t[-2]) if t.size > 1 else 0.0
    eps = 1e-9 * max(1.0, abs(t1), abs(t0))
    if float(t[-1]) + dt < t1 - eps:
        where = "before" if float(t[-1]) < t0 - eps else "inside"
        return Undecided(f"{_run_end(run)}, {where} {what}: it is judged only on data the "
                         "run has")
    if t0 < float(t[0]) - dt - eps:
        return Undecided(f"the run starts at {float(t[0]):g} s, after the start of {what}")
    return None


@dataclass
class Outcome:
    """The verdict of one assertion: ``status`` ``"pass"``, ``"fail"`` or ``"error"``;
    ``measured`` the value(s) measured on the co-simulation; ``reference`` the same
    assertion on the monolithic reference (``(status, measured)``, on failure)."""

    assertion: Assertion
    status: str
    measured: Any = None
    detail: str = ""
    reference: Optional[Tuple[str, Any]] = None
    reference_note: str = ""
    plot: Optional[Path] = None
    #: the wall time of this assertion in JUnit: its evaluation, plus the runs (co-simulation
    #: and reference) of each system it is the first assertion of, so that a system's run is
    #: counted once in the suite, never once per assertion on it
    time_s: float = 0.0

    @property
    def passed(self) -> bool:
        return self.status == "pass"

    def diagnosis(self) -> str:
        """Coupling error or regression, from the reference verdict."""
        values = self.measured.values() if isinstance(self.measured, dict) else [self.measured]
        undecided = [v for v in values if isinstance(v, Undecided)]
        if self.status == "fail" and undecided:
            if any("the guard stopped the run" in v for v in undecided):
                return ("too little data for a verdict: the loop is unstable, the guard "
                        "stopped it before the data the assertion needs")
            return "too little data for a verdict: a longer run (stop) decides"
        if self.status != "fail" or self.reference is None:
            return self.reference_note
        status, value = self.reference
        a = self.assertion
        shown = _show(value, a)
        if status == "pass":
            return (f"holds on the monolithic reference ({shown}): a co-simulation (coupling) "
                    f"error; try a smaller step or another algorithm")
        if status == "fail":
            return (f"fails on the monolithic reference too ({shown}): the loop itself misses "
                    f"the bound (a regression or a wrong bound), not the coupling")
        return self.reference_note or "no monolithic reference"


def _show(value, a: Assertion) -> str:
    unit = a.unit()
    u = f" {unit}" if unit else ""
    if isinstance(value, Undecided):
        return f"undecided ({value.removeprefix('undecided: ')})"
    if value is None:
        return "not settled" if a.metric == "settling_time" else "none"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return ", ".join(_show(v, a) for v in value)
    if isinstance(value, dict):
        return ", ".join(f"{k} {_show(v, a)}" for k, v in value.items())
    return f"{float(value):.6g}{u}"


def _window_of(s: SystemSpec, a: Assertion) -> Window:
    return s.windows[a.window or s.primary]


def _mask(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    eps = 1e-9 * max(1.0, abs(t1))
    return (t >= t0 - eps) & (t < t1 - eps)


def _metric(s: SystemSpec, run: RunData, metric: str, window: Optional[Window],
            reference: Optional[RunData]) -> Any:
    """One metric of one run (None: not defined here, e.g. not settled)."""

    t, y = run.time, run.get(s.output)
    if metric == "stable":
        if run.verdict == "unstable":
            return False
        targets = [w.centre for w in s.windows.values()]
        scale = max([abs(w.size) for w in s.windows.values() if w.size] + [1e-6])
        stab = M.is_stable(t, y, verdict=run.verdict, t_from=s.quiet_from,
                           target=targets[-1] if targets else 0.0, scale=scale,
                           growth_test=s.growth_test, min_tail=s.min_tail)
        if stab["stable"] is None:  # never a pass: the data cannot support a verdict
            return Undecided(stab["why"])
        return bool(stab["stable"])
    assert window is not None
    cut = _not_covered(run, window.start, window.end,
                       f"the window {window.name!r} [{window.start:g}, {window.end:g}) s")
    if cut is not None:
        return cut
    if metric == "max_reference_diff":
        if reference is None or reference.verdict == "error":
            raise RuntimeError(reference.error if reference is not None
                               else "no monolithic reference")
        short = _not_covered(reference, window.start, window.end,
                             f"the window {window.name!r} [{window.start:g}, {window.end:g}) s")
        if short is not None:  # np.interp would hold the reference's last value beyond it
            return Undecided(f"the monolithic reference: {short}")
        m = _mask(t, window.start, window.end)
        if not np.any(m):
            return None
        yr = np.interp(t[m], reference.time, reference.get(s.output))
        return float(np.max(np.abs(y[m] - yr)))
    if metric == "max_error":
        m = _mask(t, window.start, window.end)
        return float(np.max(np.abs(y[m] - window.target))) if np.any(m) else None
    wm = M.window_metrics(t, y, window)
    if metric == "rms":
        return M.rms(t, y, window.start, window.end, window.target)
    value = wm.get(metric)
    if metric in ("settling_time", "overshoot") and (
            run.verdict == "unstable" or _metric(s, run, "stable", None, None) is False):
        return None  # an unstable loop does not stay anywhere (as runner.measure has it)
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else value


def _within(value, a: Assertion) -> bool:
    if value is None or isinstance(value, Undecided):
        return False
    if a.equals is not None:
        return bool(value) == a.equals
    if isinstance(value, bool):
        value = float(value)
    ok = True
    if a.min is not None:
        ok &= value >= a.min
    if a.max is not None:
        ok &= value <= a.max
    return bool(ok)


def _measure(a: Assertion, systems: Mapping[str, SystemSpec], runs: Mapping[str, RunData],
             refs: Mapping[str, RunData]) -> Tuple[bool, Any]:
    """``(holds, measured)`` of ``a`` on ``runs`` (co-simulations or references)."""
    if a.kind in ("metric", "order"):
        values = []
        for name in a.systems:
            s = systems[name]
            win = None if a.metric == "stable" else _window_of(s, a)
            values.append(_metric(s, runs[name], a.metric, win, refs.get(name)))
        if a.kind == "metric":
            return _within(values[0], a), values[0]
        ok = all(v is not None and not isinstance(v, Undecided) for v in values) and all(
            float(x) < float(y) for x, y in zip(values, values[1:]))
        return ok, dict(zip(a.systems, values))
    s, run = systems[a.system], runs[a.system]
    t, y = run.time, run.get(a.signal)
    if a.kind == "signal":
        if a.span:
            cut = _not_covered(run, a.span[0], a.span[1],
                               f"the window [{a.span[0]:g}, {a.span[1]:g}] s")
            if cut is not None:
                return False, cut
        m = _mask(t, *a.span) if a.span else np.ones(t.shape, bool)
        if a.span and a.span[1] >= t[-1]:
            m |= np.isclose(t, t[-1])  # the window's end at the stop time includes it
        if not np.any(m):
            raise RuntimeError(f"no sample of {a.signal} in the window {list(a.span or [])}")
        yw = y[m]
        if not np.all(np.isfinite(yw)):
            return False, None
        lo, hi = float(np.min(yw)), float(np.max(yw))
        ok = True
        shown: Dict[str, float] = {}
        if a.min is not None:
            ok &= lo >= a.min
            shown["min"] = lo
        if a.max is not None:
            ok &= hi <= a.max
            shown["max"] = hi
        if a.abs_max is not None:
            am = float(np.max(np.abs(yw)))
            ok &= am <= a.abs_max
            shown["max |.|"] = am
        return bool(ok), shown
    # tracking
    te, ve = _read_expected_plain(a)
    m = _mask(te, *a.span) if a.span else np.ones(te.shape, bool)
    eps = 1e-9 * max(1.0, abs(float(t[-1])))
    outside = m & ((te < t[0] - eps) | (te > t[-1] + eps))
    if np.any(outside):
        # every expected row the assertion asks about must be judged, never dropped: a run
        # that does not reach them cannot pass (issue 26: a 5 m error beyond the run passed)
        to = te[outside]
        return False, Undecided(
            f"{int(outside.sum())} of the {int(m.sum())} rows of {Path(a.expected).name} "
            f"(t = {to.min():g} ... {to.max():g} s) lie outside the run "
            f"[{float(t[0]):g}, {float(t[-1]):g}] s ({_run_end(run)})")
    if not np.any(m):
        raise RuntimeError(f"no expected time of {Path(a.expected).name} lies within the run")
    err = np.abs(np.interp(te[m], t, y) - ve[m])
    worst = float(np.max(err)) if np.all(np.isfinite(err)) else math.inf
    return worst <= a.tolerance, worst


def _read_expected_plain(a: Assertion) -> Tuple[np.ndarray, np.ndarray]:
    w = _Where(Path(a.expected), KeyLines(""))
    return _read_expected(Path(a.expected), a.column, w)


def evaluate(a: Assertion, systems: Mapping[str, SystemSpec], runs: Mapping[str, RunData],
             refs: Mapping[str, RunData]) -> Outcome:
    """The outcome of one assertion on the co-simulations ``runs`` (``refs``: the monolithic
    references known so far, keyed by system name)."""
    bad = [runs[n] for n in a.systems if runs[n].verdict == "error"]
    if bad:
        return Outcome(a, "error", detail="; ".join(f"run {r.system} failed: {r.error}"
                                                    for r in bad))
    try:
        ok, value = _measure(a, systems, runs, refs)
    except Exception as exc:  # noqa: BLE001 - reported as the assertion's error
        return Outcome(a, "error", detail=f"{type(exc).__name__}: {exc}")
    return Outcome(a, "pass" if ok else "fail", value)


def _against_reference(o: Outcome, systems, refs: Mapping[str, RunData]) -> None:
    a = o.assertion
    missing = [refs[n] for n in a.systems if refs[n].verdict == "error"]
    if missing:
        o.reference_note = "; ".join(r.error or "no reference" for r in missing)
        return
    if a.metric == "max_reference_diff":
        o.reference_note = "measured against the reference itself"
        return
    if a.metric != "stable":
        # a diverging or growing reference has no settling time, overshoot or error worth
        # quoting: it is reported as unstable, and nothing of it is compared
        notes = []
        for n in a.systems:
            r = refs[n]
            if r.verdict == "unstable":
                notes.append(f"the monolithic reference of {n} is unstable "
                             f"({r.error or 'not finite'}): it cannot judge this assertion")
            elif _metric(systems[n], r, "stable", None, None) is False:
                notes.append(f"the monolithic reference of {n} is unstable (a growing "
                             "tail): it cannot judge this assertion")
        if notes:
            o.reference_note = "; ".join(notes)
            return
    try:
        ok, value = _measure(a, systems, refs, refs)
    except Exception as exc:  # noqa: BLE001
        o.reference_note = f"on the monolithic reference: {type(exc).__name__}: {exc}"
        return
    o.reference = ("pass" if ok else "fail", value)


def format_outcome(o: Outcome) -> str:
    """One line: verdict, name, measured value, bound (and the diagnosis of a failure)."""
    a = o.assertion
    tag = {"pass": "PASS ", "fail": "FAIL ", "error": "ERROR"}[o.status]
    if o.status == "error":
        return f"{tag} {a.name}: {o.detail}"
    line = f"{tag} {a.name}: measured {_show(o.measured, a)}; bound {a.bound_text()}"
    if o.status == "fail":
        diag = o.diagnosis()
        if diag:
            line += f"; {diag}"
        if o.plot:
            line += f" (plot {o.plot})"
    return line


# ====================================================================== plots
def plot_outcome(o: Outcome, systems: Mapping[str, SystemSpec], runs: Mapping[str, RunData],
                 refs: Mapping[str, RunData], path: Union[str, Path]) -> Path:
    """A PNG of the signal(s) an assertion is about: co-simulation, monolithic reference,
    expected values, bounds and window."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = o.assertion
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=100)
    for name in a.systems:
        s = systems[name]
        signal = a.signal or s.output
        for data, style in ((runs.get(name), "-"), (refs.get(name), "--")):
            if data is not None and signal in data.signals:
                ax.plot(data.time, data.signals[signal], style, lw=1.2,
                        label=f"{name} {signal} ({data.source})")
        if a.kind in ("metric", "order") and a.metric != "stable":
            win = _window_of(s, a)
            ax.axvspan(win.start, win.end, color="0.9", zorder=0)
    if a.kind == "tracking":
        te, ve = _read_expected_plain(a)
        ax.plot(te, ve, ":", color="k", lw=1.2, label=f"expected ({Path(a.expected).name})")
    if a.kind == "signal":
        for b in (a.min, a.max, a.abs_max, -a.abs_max if a.abs_max else None):
            if b is not None:
                ax.axhline(b, color="r", lw=0.8)
        if a.span:
            ax.axvspan(*a.span, color="0.9", zorder=0)
    if a.metric == "settling_time":  # the bounds and the measured times on the time axis
        for b in (a.min, a.max):
            if b is not None:
                ax.axvline(b, color="r", lw=0.8, ls="--")
        values = o.measured.values() if isinstance(o.measured, dict) else [o.measured]
        for v in values:
            if v is not None:
                ax.axvline(v, color="k", lw=0.8, ls=":")
    first = systems[a.systems[0]]
    unit = first.units.get(a.signal or first.output, "")
    ax.set_ylabel(f"{a.signal or first.output}" + (f" [{unit}]" if unit else ""))
    ax.set_xlabel("time [s]")
    ax.set_title(f"{o.status.upper()}: {a.name}\nmeasured {_show(o.measured, a)}; bound "
                 f"{a.bound_text()}", fontsize=9)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return path


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "assertion"
