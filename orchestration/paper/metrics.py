r"""Step- and disturbance-response metrics as the paper quotes them.

Every metric is computed inside a *window* ``[t0, t1)`` that holds one event of the scenario
(a set-point step, the onset or the end of a disturbance pulse, ...), so that the next event
does not spoil it.

settling time
    The *absolute* time (as the paper quotes it: "settles at 28 s") after which the output stays
    within a band of half-width ``tol`` (2 %) of the event's size around the value the loop
    *converges to*, up to the end of the window.  That centre is the window's set point
    ``target`` for a loop with integral action (every closed loop of the paper: tracking and
    disturbance windows alike), or ``converges_to`` where the window states it (an open loop:
    the steady state of its monolithic reference, analytic); never the window's last sample,
    which for an output still moving would centre the band on where it happens to be.  The
    event's size: for a set-point step, the distance from the output just before the step to
    the centre; for a disturbance, its amplitude.  The crossing is linearly interpolated between
    samples.  The output must have stayed inside the band for good: when it is still outside
    in the last 5 % of the window (``hold``), counted back from the window's last *sample* (a
    window cut by the end of the run holds only as far as the data go), it has not settled:
    the settling time is ``None`` and :func:`settling` says why.

overshoot [percent]
    Step: the largest excursion beyond the centre in the direction of the step, in percent of
    the step size.  Disturbance: the largest excursion beyond the centre on the side *opposite*
    to the push of the disturbance, in percent of its amplitude (the output is pushed away by
    ``d``, returns, and may overshoot through the set point).

IAE
    :math:`\int_{t_0}^{t_1} |y - r| \, dt` (trapezoidal rule), with ``r`` the set point.

stability
    A run is unstable when the master's guard stopped it (verdict ``"unstable"``), when its
    output is not finite, or when the *rate* of its tail is positive: after the last event
    (``t_from``), the envelope of ``|y - target|`` (its peaks, or the samples themselves when
    the tail does not oscillate) is fitted by ``exp(sigma t)`` (:func:`tail_rate`).  The tail is
    stable when ``sigma`` is below ``-margin``, unstable above ``+margin``, and *undecided*
    within (``stable`` None: a longer run decides; :func:`orchestration.tools.sweep.run_point` extends
    its run), where ``margin`` is the larger of twice the fit's standard error and
    ``ln(growth) / T`` (``T`` the tail's length: an envelope that changes by less than the
    factor ``growth`` over the whole tail).  A tail that has decayed to below 1e-9 of the event
    size, or that does not change, is stable; a tail that does not oscillate is judged by the
    rate of ``|dy/dt|`` instead (an open-loop step response settles away from the target).  (A stationary random disturbance has no quiet tail; its scenario skips the
    test and relies on the guard.)  The tail must be long enough to measure a rate: a run
    that ends before ``t_from``, or a tail shorter than ``min_tail`` (a scenario's own
    tail, :attr:`orchestration.paper.scenario.Scenario.min_tail`), is *undecided*, never
    stable: a slow oscillation seen for a fraction of its period looks like a decay.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

__all__ = ["settling", "settling_time", "overshoot", "iae", "rms", "growth_ratio", "tail_rate", "is_stable",
           "window_metrics", "EventWindow", "fmt", "ranked"]


@dataclass(frozen=True)
class EventWindow:
    """One event of a scenario and how to measure it.

    ``kind`` is ``"step"`` (set-point step or open-loop step; ``size`` is then measured from
    the data), ``"disturbance"`` (``size`` = the disturbance amplitude, signed) or ``"noise"``
    (no settling; RMS and peak instead).  ``target`` is the set point in the window.
    ``converges_to`` is the value the output converges to when that is not the set point (a
    loop without integral action, an open loop: the steady state of its reference); None: the
    set point.  :attr:`centre` is the value the settling band and the overshoot are measured
    from.
    """

    name: str
    start: float
    end: float
    kind: str = "step"
    size: Optional[float] = None
    target: float = 0.0
    tol: float = 0.02
    converges_to: Optional[float] = None

    @property
    def centre(self) -> float:
        """The value the loop converges to in this window (the band's centre)."""
        return float(self.target if self.converges_to is None else self.converges_to)

    def to_dict(self) -> Dict[str, object]:
        return asdict(self)


def _window(t: np.ndarray, y: np.ndarray, t0: float, t1: float):
    eps = 1e-9 * max(1.0, abs(t1))
    m = (t >= t0 - eps) & (t < t1 - eps)
    return t[m], y[m]


def _before(t: np.ndarray, y: np.ndarray, t0: float) -> float:
    eps = 1e-9 * max(1.0, abs(t0))
    idx = np.where(t < t0 - eps)[0]
    return float(y[idx[-1]]) if idx.size else float(y[0])


def settling(t, y, t0: float, t1: float, band: float, centre: float,
             hold: float = 0.05) -> Tuple[Optional[float], str]:
    """``(time, why)``: the absolute time after which ``|y - centre| <= band`` until the end of
    the window's data, or ``(None, the reason)`` when the output has not settled.

    Parameters
    ----------
    t, y : array_like
        The samples.
    t0, t1 : float
        The window ``[t0, t1)`` [s].
    band : float
        The band's half-width (> 0).
    centre : float
        What the output converges to (the set point for a loop with integral action).
    hold : float
        The fraction of the window (of its nominal length) the output must have stayed inside
        the band before the window's last sample, to count as settled.

    Returns
    -------
    (float or None, str)
        ``why`` is empty when settled.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    tw, yw = _window(t, y, t0, t1)
    if tw.size < 2:
        return None, f"not settled: {tw.size} sample(s) in the window [{t0:g}, {t1:g}) s"
    if not np.all(np.isfinite(yw)):
        return None, "not settled: the output is not finite"
    # the data's end: the window's, or the run's when the run stops inside the window
    eps = 1e-9 * max(1.0, abs(t1))
    cut = bool(t[-1] < t1 - eps - (tw[-1] - tw[-2]) * 1.5)
    t_end = float(tw[-1])
    need = hold * (t1 - t0)
    where = (f"the run ends at {t_end:g} s, inside the window [{t0:g}, {t1:g}) s" if cut
             else f"the window [{t0:g}, {t1:g}) s")
    dev = np.abs(yw - float(centre))
    out = np.where(dev > band)[0]
    if out.size == 0:
        ts = float(tw[0])
    else:
        i = int(out[-1])
        if i + 1 >= tw.size:
            return None, (f"not settled: outside the band {centre:.4g} +- {band:.3g} at "
                          f"{tw[i]:g} s, the last sample of {where}")
        # interpolate where the deviation crosses the band between samples i and i+1
        d0, d1 = dev[i], dev[i + 1]
        frac = (d0 - band) / (d0 - d1) if d0 != d1 else 1.0
        ts = float(tw[i] + frac * (tw[i + 1] - tw[i]))
    if ts > t_end - need + 1e-12 * max(1.0, abs(t_end)):
        return None, (f"not settled: inside the band {centre:.4g} +- {band:.3g} only from "
                      f"{ts:.4g} s, less than the {need:.3g} s hold before the end of {where}")
    return ts, ""


def settling_time(t, y, t0: float, t1: float, band: float, final: float,
                  hold: float = 0.05) -> Optional[float]:
    """Absolute time after which ``|y - final| <= band`` until the window's end; None if not
    settled (:func:`settling` says why).

    ``final`` is what the output converges to (the set point for a loop with integral
    action), never a sample of the response; ``hold`` is the fraction of the window the output
    must have stayed inside the band at its end to count as settled.
    """
    return settling(t, y, t0, t1, band, final, hold)[0]


def overshoot(t, y, t0: float, t1: float, kind: str, size: Optional[float] = None,
              before: Optional[float] = None, *, centre: float) -> float:
    """Overshoot in percent beyond ``centre``, the value the loop converges to (see the module
    docstring); 0 when there is none."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    tw, yw = _window(t, y, t0, t1)
    if tw.size == 0:
        return math.nan
    c = float(centre)
    if kind == "step":
        y0 = _before(t, y, t0) if before is None else before
        span = c - y0
        if span == 0:
            return 0.0
        exc = np.max(np.sign(span) * (yw - c))
        return float(max(0.0, exc) / abs(span) * 100.0)
    if kind == "disturbance":
        if not size:
            return 0.0
        exc = np.max(-np.sign(size) * (yw - c))
        return float(max(0.0, exc) / abs(size) * 100.0)
    raise ValueError(f"overshoot of a {kind!r} window is not defined")


def iae(t, y, t0: float, t1: float, target: float = 0.0) -> float:
    """Integral of the absolute error ``|y - target|`` over the window (trapezoidal)."""
    tw, yw = _window(np.asarray(t, float), np.asarray(y, float), t0, t1)
    if tw.size < 2:
        return 0.0
    e = np.abs(yw - target)
    return float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(tw)))


def rms(t, y, t0: float, t1: float, target: float = 0.0) -> float:
    tw, yw = _window(np.asarray(t, float), np.asarray(y, float), t0, t1)
    return float(np.sqrt(np.mean((yw - target) ** 2))) if tw.size else math.nan


def growth_ratio(t, y, t_from: float, target: float = 0.0) -> Dict[str, float]:
    """Largest ``|y - target|`` in the last quarter of ``[t_from, end]`` and the quarter before."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    t_end = float(t[-1])
    q = (t_end - t_from) / 4.0
    if q <= 0:
        return {"last": math.nan, "previous": math.nan, "ratio": math.nan}
    last = np.abs(y[(t >= t_end - q)] - target)
    prev = np.abs(y[(t >= t_end - 2 * q) & (t < t_end - q)] - target)
    a = float(np.max(last)) if last.size else math.nan
    b = float(np.max(prev)) if prev.size else math.nan
    return {"last": a, "previous": b, "ratio": a / b if b > 0 else (math.inf if a > 0 else 1.0)}


def tail_rate(t, y, t_from: float, target: float = 0.0,
              floor: float = 0.0) -> Dict[str, object]:
    """The growth (> 0) or decay (< 0) rate ``sigma`` [1/s] of ``|y - target|`` after ``t_from``.

    Parameters
    ----------
    t, y : array_like
        The samples.
    t_from : float
        The start of the tail [s].
    target : float
        What the output tends to.
    floor : float
        Peaks at or below this size are left out (round-off once a tail has decayed).

    Returns
    -------
    dict
        ``rate`` and its standard error ``stderr`` [1/s], the fitted points ``n``, the tail's
        length ``span`` [s], ``method`` (``"peaks"``: least squares of the log of the
        envelope's peaks, with a prominence of at least a fifth of their height, so that
        ripples do not count, the first of four or more left out; ``"slope"``: of the log of
        ``|dy/dt|``, for a tail that does not oscillate; None: too few points, or a tail at
        rest) and ``last`` (the largest
        deviation in the tail's last tenth).
    """
    from scipy.signal import find_peaks

    t = np.asarray(t, float)
    y = np.asarray(y, float)
    keep = t >= t_from
    tt, a = t[keep], np.abs(y[keep] - target)
    out: Dict[str, object] = {"rate": math.nan, "stderr": math.inf, "n": 0, "method": None,
                              "span": float(tt[-1] - tt[0]) if tt.size else 0.0,
                              "last": math.nan}
    if tt.size < 4:
        return out
    out["last"] = float(np.max(a[tt >= tt[-1] - 0.1 * out["span"]]))
    # the peaks of the whole record (so that the first peak of the tail has its left side)
    full = np.abs(y - target)
    idx, props = find_peaks(full, prominence=0.0)
    height = full[idx]
    left = height - np.array([full[lb:i + 1].min() for lb, i in zip(props["left_bases"], idx)])
    right = height - np.array([full[i:rb + 1].min() for i, rb in zip(idx, props["right_bases"])])
    # a ripple drops little on both sides; the last peak is cut by the end of the run
    deep = np.minimum(left, right) >= 0.2 * height
    if idx.size:
        deep[-1] = deep[-1] or left[-1] >= 0.2 * height[-1]
    sel = idx[deep & (height > floor) & (t[idx] >= t_from)]
    if sel.size >= 4:
        sel = sel[1:]  # the first may still be the event's own response, not the loop's mode
    if sel.size >= 3:
        x, v, method = t[sel], np.log(full[sel]), "peaks"
    else:
        # no oscillation: the rate of the output's *change*, which decays both for a tail
        # that settles at the target and for one that settles elsewhere (an open-loop step)
        dt = np.diff(tt)
        d = np.abs(np.diff(y[keep])) / np.where(dt > 0, dt, np.inf)
        ok = d > floor / max(out["span"], 1e-300)
        x, v, method = (0.5 * (tt[1:] + tt[:-1]))[ok], np.log(np.where(ok, d, 1.0)[ok]), \
            "slope"
    if x.size < 3 or x[-1] <= x[0]:
        return out
    A = np.vstack([x - x.mean(), np.ones_like(x)]).T
    sol, res, _, _ = np.linalg.lstsq(A, v, rcond=None)
    dof = max(x.size - 2, 1)
    s2 = float(res[0]) / dof if res.size else 0.0
    stderr = math.sqrt(s2 / float(np.sum((x - x.mean()) ** 2)))
    out.update(rate=float(sol[0]), stderr=stderr, n=int(x.size), method=method)
    return out


def is_stable(t, y, *, verdict: str = "ok", t_from: float = 0.0, target: float = 0.0,
              scale: float = 1.0, growth: float = 1.1,
              growth_test: bool = True, min_tail: float = 0.0) -> Dict[str, object]:
    """The stability verdict of a run (see the module docstring).

    Parameters
    ----------
    t, y : array_like
        The output's samples.
    verdict : str
        The run's verdict (``"unstable"``: the guard stopped it).
    t_from : float
        The start of the quiet tail [s] (after the last event).
    target : float
        What the output tends to in the tail.
    scale : float
        The size of the events (the floor of the fit is 1e-9 of it).
    growth : float
        The factor of change over the whole tail within which the rate is undecided.
    growth_test : bool
        False: no tail test (a stationary random disturbance).
    min_tail : float
        The shortest tail [s] whose rate counts (the scenario's own tail): a shorter one, or a
        run that ends before ``t_from``, is undecided.

    Returns
    -------
    dict
        ``stable`` (True, False, or None for undecided), ``verdict`` (``"stable"``,
        ``"unstable"``, ``"undecided"``), ``why``, and the fit of :func:`tail_rate` with its
        ``margin`` [1/s].
    """
    y = np.asarray(y, float)
    if verdict == "unstable":
        return {"stable": False, "verdict": "unstable", "why": "stopped by the guard"}
    if not np.all(np.isfinite(y)):
        return {"stable": False, "verdict": "unstable", "why": "non-finite output"}
    if not growth_test:
        return {"stable": True, "verdict": "stable",
                "why": "bounded (guard); no growth test for this scenario"}
    t = np.asarray(t, float)
    t_end = float(t[-1]) if t.size else -math.inf
    if t_end <= t_from:
        return {"stable": None, "verdict": "undecided",
                "why": f"undecided: the run ends at {t_end:g} s, before its quiet tail starts "
                       f"at {t_from:g} s", "span": 0.0}
    if t_end - t_from < min_tail * (1.0 - 1e-9):
        return {"stable": None, "verdict": "undecided",
                "why": f"undecided: a tail of {t_end - t_from:g} s (from {t_from:g} s) is too "
                       f"short to measure its rate; it needs {min_tail:g} s (a stop time of "
                       f"{t_from + min_tail:g} s)", "span": t_end - t_from}
    floor = 1e-9 * abs(scale)
    r = tail_rate(t, y, t_from, target, floor=floor)
    if not (r["last"] > floor):
        return {"stable": True, "verdict": "stable",
                "why": "the tail has decayed to round-off", **r}
    if r["method"] is None:
        if r["span"] > 0 and r["n"] == 0 and np.asarray(t, float).size >= 8:
            return {"stable": True, "verdict": "stable", "why": "at rest (the tail does not "
                    "change)", **r}
        return {"stable": None, "verdict": "undecided", "why": "too short a tail to fit", **r}
    span = max(float(r["span"]), 1e-300)
    margin = max(2.0 * float(r["stderr"]), math.log(max(growth, 1.0 + 1e-12)) / span)
    rate = float(r["rate"])
    r["margin"] = margin
    if rate > margin:
        return {"stable": False, "verdict": "unstable",
                "why": f"growing tail (rate {rate:.3g}/s > {margin:.2g}/s)", **r}
    if rate < -margin:
        return {"stable": True, "verdict": "stable",
                "why": f"decaying tail (rate {rate:.3g}/s < -{margin:.2g}/s)", **r}
    return {"stable": None, "verdict": "undecided",
            "why": f"undecided: tail rate {rate:.3g}/s within +-{margin:.2g}/s of zero over "
                   f"{span:.3g} s", **r}


def window_metrics(t, y, w: EventWindow) -> Dict[str, object]:
    """Every metric of one event window."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    tw, yw = _window(t, y, w.start, w.end)
    out: Dict[str, object] = {"window": [w.start, w.end], "kind": w.kind}
    if tw.size == 0:
        out.update(settling_time=None, overshoot=None, iae=None, final_value=None)
        return out
    out["final_value"] = float(yw[-1])
    out["iae"] = iae(t, y, w.start, w.end, w.target)
    out["peak"] = float(yw[np.argmax(np.abs(yw - w.target))])
    if w.kind == "noise":
        out.update(settling_time=None, overshoot=None,
                   rms=rms(t, y, w.start, w.end, w.target))
        return out
    c = w.centre
    out["centre"] = c
    if w.kind == "step":
        y0 = _before(t, y, w.start)
        size = c - y0
    else:
        size = float(w.size or 0.0)
    band = w.tol * abs(size)
    out["band"] = band
    if band > 0:
        out["settling_time"], why = settling(t, y, w.start, w.end, band, c)
    else:
        out["settling_time"], why = None, "no band: the event has no size"
    if why:
        out["settling_why"] = why
    out["overshoot"] = overshoot(t, y, w.start, w.end, w.kind,
                                 size if w.kind == "disturbance" else None, centre=c)
    return out


# ====================================================================== for the report's text
def loop_opening(u, x, inner: float = 0.05, bins: int = 400) -> float:
    """The largest opening of one period's loop x(u) at equal u inside the stroke, relative to
    the period's peak to peak of x (issue 23 item 4): x falling minus x rising, each branch
    interpolated on a voltage grid over the range both cover less ``inner`` of it at each end
    (where an unclosed period's start and end meet, the gap is :func:`loop_closure`, not
    opening).  Signed: > 0 counter-clockwise (x falling above x rising), the largest in
    magnitude."""
    u = np.asarray(u, dtype=float)
    x = np.asarray(x, dtype=float)
    ptp = float(np.ptp(x))
    du = np.diff(u)
    um, xm = 0.5 * (u[1:] + u[:-1]), 0.5 * (x[1:] + x[:-1])
    up, down = du > 0, du < 0
    if up.sum() < 2 or down.sum() < 2 or ptp == 0.0:
        return 0.0
    ua, xa, ud, xd = um[up], xm[up], um[down], xm[down]
    oa, od = np.argsort(ua), np.argsort(ud)
    lo, hi = max(ua.min(), ud.min()), min(ua.max(), ud.max())
    span = hi - lo
    grid = np.linspace(lo + inner * span, hi - inner * span, bins)
    w = np.interp(grid, ud[od], xd[od]) - np.interp(grid, ua[oa], xa[oa])
    return float(w[np.argmax(np.abs(w))] / ptp)


def loop_closure(x) -> float:
    """``x(end) - x(start)`` of one period, relative to its peak to peak (0: the loop closes;
    a ratchet's creep per period otherwise)."""
    x = np.asarray(x, dtype=float)
    ptp = float(np.ptp(x))
    return float((x[-1] - x[0]) / ptp) if ptp else 0.0


def fmt(value, spec: str = "{:.3g}", none: str = "-") -> str:
    """A metric as report text: ``none`` for None, yes/no for a boolean, ``spec`` for a number.

    Parameters
    ----------
    value : object
        The metric (None, bool, int, float or anything with a ``str``).
    spec : str
        ``str.format`` specification of a number.
    none : str
        The text of a missing value.

    Returns
    -------
    str
    """
    if value is None:
        return none
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        return spec.format(value)
    return str(value)


def ranked(metrics: Dict[str, Dict[str, object]], runs: Sequence[str]) -> bool:
    """True when the ``runs`` settle in this order, each of them settled.

    Parameters
    ----------
    metrics : dict
        Run name -> its metrics (``settling_time``).
    runs : sequence of str
        Run names, the fastest expected first.

    Returns
    -------
    bool
    """
    ts = [metrics[r].get("settling_time") for r in runs]
    return all(v is not None for v in ts) and all(a < b for a, b in zip(ts, ts[1:]))
