r"""The steady Dahl form (PiezoActuator's ``hysteresis_law`` = 1) fitted to a measured loop x(u).

``pza-cosim identify loop LOOP.csv -o PARAMS.json`` (issue 23 item 6).  The record is a CSV
with a voltage column and a displacement column (by default those of a ``pza-cosim run`` CSV of
an open-loop run: ``plant.u``, else ``compensator.u_c``, ``controller.u``, ``reference.y``;
and ``plant.x``), taken slowly enough to be quasi-static: the fit models the rest position

.. math::  K x + b_1 P_1 + b_0 P_2 = T u

at each sample (:func:`quasi_static_steady`), the Dahl state advanced exactly in the path
length along each monotone piece, from rest at the first sample.  ``M``, ``D``, ``K`` and
``u_p`` are kept (the paper's, or those of ``--base``): at rest only ``T/K``, ``b1/K``,
``b0/K`` and the lengths ``1/a1``, ``1/sqrt(a2)`` show, and ``u_p`` only scales ``P``.  Fitted:
``T``, ``a1``, ``a2``, ``b1`` and ``b0 = q b1/a1`` with ``q >= 1`` (small loops stay
counter-clockwise, docs/hysteresis.md 3), by :func:`scipy.optimize.least_squares` on the
log-parameters, the residual x_model - x over the record relative to its peak-to-peak, mean
removed (a recorded loop's zero is arbitrary, a sensor's; the removed mean is the reported
offset), or not (``free_offset=False``, ``--zero rest``: the record starts at rest at x = 0, as
a ``pza-cosim run`` record does; a compensator applies the model in absolute terms, and an
offset the fit was free to take is then an error: 12 nm rms instead of 19 on the Bouc-Wen
stack's record).

Start (:func:`steady_start`): docs/hysteresis.md 8.2's law-1 loop (21.8 um over 0-100 V, a
12.6 % loop) scaled exactly to the record's stroke and voltage span (x -> c x: ``T c``,
``a1/c``, ``a2/c^2``, ``b1/c``, ``b0``; u -> v u: ``T/v``) and its force to the record's loop
width.  The record is refused (:class:`LoopError`, naming the file and the value) when it has
no loop: too few samples, a value that is not a finite number, u that only rises or only falls,
or x constant.

A record with more than ``max_samples`` samples is thinned to about that many, keeping every
reversal of u (the turning points are where the law's branches start).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Callable, Dict, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from orchestration.identification.step_readings import IdentificationError
from orchestration.util.limits import InputFileError, check_input_file
from pza_fmu_src.core.plant import PAPER_PARAMETERS, dahl_step

__all__ = ["LoopError", "quasi_static_steady", "identify_steady_loop", "hysteresis_width",
           "steady_start", "read_loop", "check_loop", "thin", "identify_loop_record",
           "params_document", "U_COLUMNS", "X_COLUMN", "MIN_SAMPLES", "FIT_NAMES",
           "newton_in_bracket"]

#: the voltage columns tried in turn when none is named (a ``pza-cosim run`` CSV)
U_COLUMNS = ("plant.u", "compensator.u_c", "controller.u", "reference.y")
#: the displacement column when none is named
X_COLUMN = "plant.x"
#: a loop needs at least this many samples
MIN_SAMPLES = 20
#: the parameters the fit moves (b0 through q = b0 a1 / b1)
FIT_NAMES = ("T", "a1", "a2", "b1", "b0")

#: docs/hysteresis.md 8.2's law-1 set (with the paper's T, K, u_p): its stroke over 0-100 V and
#: its loop width
_START = {"a1": 1e6, "a2": 1e11, "b1": 1.5e9, "b0": 1.5e3, "stroke_m": 21.84e-6, "span_V": 100.0,
          "width": 0.126}


class LoopError(IdentificationError):
    """A loop record that cannot be fitted; the message names the file and the value."""


# ----------------------------------------------------------------------------- the model
def quasi_static_steady(u: Sequence[float], params: Mapping[str, float]) -> np.ndarray:
    """The rest position of PiezoActuator's law 1 (steady Dahl) for each voltage sample:
    ``K x + b1 P1 + b0 P2 = T u``, the state advanced exactly in the path length along each
    monotone piece (``dP/ds = A P + B u_p sgn(dx)``; :func:`dahl_step` with ``|dx|`` and
    ``u_p sgn(dx)``), from rest at the first sample.  x by Newton's method on the branch
    (``d/dx`` of the residual from the law itself), kept inside a bracket by bisection: the
    residual increases with x for a passive loop (``b0 >= b1/a1``)."""
    K, T = params["K"], params["T"]
    a1, a2, b1, b0, up = (params["a1"], params["a2"], params["b1"], params.get("b0", 0.0),
                          params["u_p"])
    rho = a1 + math.sqrt(a2)
    x, p1, p2 = 0.0, 0.0, 0.0
    out = np.empty(len(u))

    def g(xn):
        """Residual at xn, its slope, and the state there."""
        if xn >= x:
            q1, q2 = dahl_step(p1, p2, xn - x, a1, a2, up, rho)
            d1, d2 = q2, up - a2 * q1 - a1 * q2
        else:
            q1, q2 = dahl_step(p1, p2, x - xn, a1, a2, -up, rho)
            d1, d2 = -q2, up + a2 * q1 + a1 * q2  # d/dxn = -d/ds, s = x - xn
        return K * xn + b1 * q1 + b0 * q2 - target, K + b1 * d1 + b0 * d2, q1, q2

    span = 4.0 * abs(T) * (float(np.max(np.abs(u))) + 1.0) / K
    tol = 1e-15 * span
    for k, uk in enumerate(np.asarray(u, dtype=float)):
        target = T * uk
        r0 = K * x + b1 * p1 + b0 * p2 - target
        if r0 == 0.0:
            out[k] = x
            continue
        lo, hi = (x - span, x) if r0 > 0 else (x, x + span)
        xn = newton_in_bracket(g, min(max(x - r0 / K, lo), hi), lo, hi, atol=tol,
                               max_iter=100)
        _, _, q1, q2 = g(xn)
        x, p1, p2 = xn, q1, q2
        out[k] = x
    return out


def newton_in_bracket(g: Callable[[float], Tuple[float, ...]], x: float, lo: float, hi: float,
                      *, atol: float = 0.0, rtol: float = 0.0, floor: float = 0.0,
                      max_iter: int = 100, closed: bool = True) -> float:
    """The zero of an increasing residual inside ``[lo, hi]`` (its sign changes there): Newton's
    method from ``x`` with the slope ``g`` gives, each step shrinking the bracket to the side
    of the zero, a step that leaves the bracket (``closed``: ``[lo, hi]``, else ``(lo, hi)``)
    or a non-positive slope replaced by bisection.  ``g(x)`` returns ``(residual, slope, ...)``.
    Stops when a step is at most ``atol + rtol * max(|x|, floor)`` or the bracket at most
    ``atol`` wide, else after ``max_iter`` steps; returns the last point.

    The rest position of both quasi-static models, :func:`quasi_static_steady` (law 1) and
    :func:`orchestration.paper.presets.quasi_static_x` (eq. 22-25), one sample at a time.
    Hand-written, not :func:`scipy.optimize.newton` or ``brentq``: those take no bracket and
    a slope together, and this runs once per sample of every fit evaluation."""
    for _ in range(max_iter):
        r, dr = g(x)[:2]
        if r > 0:
            hi = x
        else:
            lo = x
        nxt = x - r / dr if dr > 0 else 0.5 * (lo + hi)
        if not ((lo <= nxt <= hi) if closed else (lo < nxt < hi)):
            nxt = 0.5 * (lo + hi)
        if abs(nxt - x) <= atol + rtol * max(abs(x), floor) or hi - lo <= atol:
            return nxt
        x = nxt
    return x


def hysteresis_width(u: Sequence[float], x: Sequence[float], bins: int = 200) -> float:
    """Largest width of the loop x(u) at equal u, relative to the peak-to-peak of x.

    ``u``, ``x``: one period or more (rising and falling branches); each branch is
    interpolated on a common voltage grid inside the range both cover."""
    u = np.asarray(u, dtype=float)
    x = np.asarray(x, dtype=float)
    du = np.diff(u)
    um, xm = 0.5 * (u[1:] + u[:-1]), 0.5 * (x[1:] + x[:-1])
    up, down = du > 0, du < 0
    if up.sum() < 2 or down.sum() < 2 or np.ptp(x) == 0.0:
        return 0.0
    ua, xa = um[up], xm[up]
    ud, xd = um[down], xm[down]
    oa, od = np.argsort(ua), np.argsort(ud)
    lo, hi = max(ua.min(), ud.min()), min(ua.max(), ud.max())
    grid = np.linspace(lo, hi, bins)
    w = np.interp(grid, ud[od], xd[od]) - np.interp(grid, ua[oa], xa[oa])
    return float(np.max(np.abs(w)) / np.ptp(x))


def identify_steady_loop(u: Sequence[float], x: Sequence[float], base: Mapping[str, float],
                         start: Mapping[str, float], fit_from: int = 0,
                         max_nfev: int = 60, bound: float = 10.0,
                         free_offset: bool = True) -> Dict[str, object]:
    """Fit ``T``, ``a1``, ``a2``, ``b1`` and ``b0 = q b1/a1`` (q >= 1: small loops stay
    counter-clockwise, docs/hysteresis.md 3) of law 1 to a quasi-static loop ``x(u)``
    (:func:`quasi_static_steady` from rest; residual from sample ``fit_from`` on, mean
    removed unless not ``free_offset``: a recorded loop's zero is arbitrary), each
    log-parameter within a factor ``bound`` of ``start``.  Returns the parameters, the RMS and largest residual relative to
    the peak-to-peak of x, the offset [m] (model minus record), the optimizer's message, its
    number of evaluations and whether it converged (False: it stopped at ``max_nfev``)."""
    from scipy.optimize import least_squares

    x = np.asarray(x, dtype=float)
    scale = np.ptp(x[fit_from:])

    def params(z):
        T, a1, a2, b1, q = (float(math.exp(v)) for v in z)
        p = dict(base)
        p.update(T=T, a1=a1, a2=a2, b1=b1, b0=q * b1 / a1)
        return p

    def residual(z):
        r = (quasi_static_steady(u, params(z))[fit_from:] - x[fit_from:]) / scale
        return r - r.mean() if free_offset else r

    z0 = np.log([start["T"], start["a1"], start["a2"], start["b1"],
                 max(start["b0"] * start["a1"] / start["b1"], 1.0)])
    lo = z0 - math.log(bound)
    lo[4] = 0.0
    hi = z0 + math.log(bound)
    hi[4] = max(hi[4], math.log(20.0))
    z0[4] = min(max(z0[4], lo[4] + 1e-9), hi[4] - 1e-9)
    sol = least_squares(residual, z0, bounds=(lo, hi), diff_step=1e-5, max_nfev=max_nfev)
    p = params(sol.x)
    offset = float(np.mean(quasi_static_steady(u, p)[fit_from:] - x[fit_from:]))
    return {"parameters": p, "rms_residual": float(np.sqrt(np.mean(sol.fun ** 2))),
            "max_residual": float(np.max(np.abs(sol.fun))), "offset_m": offset,
            "message": sol.message, "nfev": int(sol.nfev), "converged": bool(sol.status > 0),
            "at_bound": [n for n, z, a, b in zip(("T", "a1", "a2", "b1", "q"), sol.x, lo, hi)
                         if min(z - a, b - z) < 1e-6]}


def steady_start(u: Sequence[float], x: Sequence[float],
                 base: Mapping[str, float]) -> Dict[str, float]:
    """The fit's start for the record ``(u, x)``: docs/hysteresis.md 8.2's loop scaled exactly
    to the record's stroke and voltage span, its force ``b1``, ``b0`` to the record's width."""
    u = np.asarray(u, dtype=float)
    x = np.asarray(x, dtype=float)
    c = float(np.ptp(x)) / _START["stroke_m"]
    v = float(np.ptp(u)) / _START["span_V"]
    w = hysteresis_width(u, x) / _START["width"]
    w = min(max(w, 0.1), 3.0)  # within the fit's reach of the start's loop
    t_start = PAPER_PARAMETERS["T"] * base["K"] / PAPER_PARAMETERS["K"]
    return {"T": t_start * c / v, "a1": _START["a1"] / c, "a2": _START["a2"] / c ** 2,
            "b1": w * _START["b1"] / c, "b0": w * _START["b0"]}


# ----------------------------------------------------------------------------- the record
def read_loop(path: Union[str, Path], u_column: Optional[str] = None,
              x_column: Optional[str] = None) -> Tuple[np.ndarray, np.ndarray, str, str]:
    """``(u [V], x [m], u column, x column)`` of the CSV record at ``path``.

    ``u_column`` None: the first of :data:`U_COLUMNS` in the header; ``x_column`` None:
    :data:`X_COLUMN`.  :class:`LoopError` for a missing file or column, a value that is not a
    finite number (naming the line), or a record without a loop (:func:`check_loop`)."""
    path = Path(path)
    try:
        check_input_file(path)
    except InputFileError as exc:
        raise LoopError(str(exc)) from None
    try:
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            try:
                header = [h.strip() for h in next(reader)]
            except StopIteration:
                raise LoopError(f"{path}: empty file (expected a header with a voltage and a "
                                "displacement column)") from None
            if u_column is None:
                found = [c for c in U_COLUMNS if c in header]
                if not found:
                    raise LoopError(f"{path}: none of the voltage columns "
                                    f"{', '.join(U_COLUMNS)} in the header "
                                    f"({', '.join(header) or 'empty'}); name it with --u-column")
                u_column = found[0]
            x_column = x_column or X_COLUMN
            for what, name in (("voltage", u_column), ("displacement", x_column)):
                if name not in header:
                    raise LoopError(f"{path}: no {what} column {name!r}; the header is "
                                    f"{', '.join(header) or '(empty)'}")
            iu, ix = header.index(u_column), header.index(x_column)
            rows = []
            for lineno, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                try:
                    pair = (float(row[iu]), float(row[ix]))
                except (ValueError, IndexError):
                    raise LoopError(f"{path}: line {lineno} is not numeric in columns "
                                    f"{u_column}, {x_column}: {row!r}") from None
                for name, value in zip((u_column, x_column), pair):
                    if not math.isfinite(value):
                        raise LoopError(f"{path}: line {lineno}: {name} = {value!r} is not a "
                                        "finite number")
                rows.append(pair)
    except (UnicodeDecodeError, csv.Error) as exc:
        raise LoopError(f"{path}: not a CSV text file ({exc})") from None
    data = np.array(rows, dtype=float).reshape(-1, 2)
    check_loop(data[:, 0], data[:, 1], f"{path}", u_column, x_column)
    return data[:, 0], data[:, 1], u_column, x_column


def check_loop(u: Sequence[float], x: Sequence[float], source: str = "record",
               u_name: str = "u", x_name: str = "x") -> None:
    """:class:`LoopError` unless ``(u, x)`` can hold a loop: at least :data:`MIN_SAMPLES`
    finite samples, u rising and falling over a common range of at least a fifth of its span,
    x not constant."""
    u = np.asarray(u, dtype=float)
    x = np.asarray(x, dtype=float)
    if len(u) < MIN_SAMPLES:
        raise LoopError(f"{source}: {len(u)} samples; a loop needs at least {MIN_SAMPLES}")
    for name, a in ((u_name, u), (x_name, x)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise LoopError(f"{source}: {name} = {a[bad[0]]!r} at sample {int(bad[0])} is not a "
                            "finite number")
    du = np.diff(u)
    span = float(np.ptp(u))
    if span == 0.0:
        raise LoopError(f"{source}: {u_name} is constant ({u[0]!r} V): no loop")
    rising, falling = du > 0, du < 0
    if not rising.any() or not falling.any():
        raise LoopError(f"{source}: {u_name} only {'rises' if rising.any() else 'falls'} (from "
                        f"{u[0]:g} V to {u[-1]:g} V): a loop needs u to rise and fall")
    um = 0.5 * (u[1:] + u[:-1])
    common = min(um[rising].max(), um[falling].max()) - max(um[rising].min(), um[falling].min())
    if common < 0.2 * span:
        raise LoopError(f"{source}: {u_name} rises and falls over a common range of only "
                        f"{max(common, 0.0):g} V of its {span:g} V span: no loop (at least a "
                        "fifth of the span is needed)")
    if np.ptp(x) == 0.0:
        raise LoopError(f"{source}: {x_name} is constant ({x[0]!r} m): no loop")


def thin(u: np.ndarray, x: np.ndarray, max_samples: int) -> Tuple[np.ndarray, np.ndarray]:
    """About ``max_samples`` of the samples, evenly, and every reversal of ``u``."""
    n = len(u)
    if n <= max_samples:
        return u, x
    keep = np.zeros(n, dtype=bool)
    keep[np.linspace(0, n - 1, max_samples).round().astype(int)] = True
    du = np.sign(np.diff(u))
    nz = np.flatnonzero(du)
    turns = nz[1:][du[nz[1:]] != du[nz[:-1]]]  # first sample after a change of direction
    keep[turns] = True  # the sample at the extremum
    keep[[0, n - 1]] = True
    return u[keep], x[keep]


# ----------------------------------------------------------------------------- the fit
def identify_loop_record(u: Sequence[float], x: Sequence[float],
                         base: Optional[Mapping[str, float]] = None, *,
                         max_nfev: int = 100, max_samples: int = 600,
                         source: str = "record", free_offset: bool = True) -> Dict[str, object]:
    """Law 1 fitted to the quasi-static record ``(u [V], x [m])`` (the module docstring).

    ``base``: ``M``, ``D``, ``K``, ``u_p`` kept (default the paper's); ``free_offset``: the
    record's zero is arbitrary (the residual's mean removed) or not.  Returns the fitted
    parameters (with ``hysteresis_law`` = 1), the residual (``rms_residual``,
    ``max_residual``: relative to the record's peak-to-peak x; ``rms_residual_m``; its mean
    removed when ``free_offset``), the offset,
    the loop widths measured and fitted, the start, ``nfev``, ``converged`` and the message."""
    u = np.asarray(u, dtype=float)
    x = np.asarray(x, dtype=float)
    check_loop(u, x, source)
    b = {k: float(PAPER_PARAMETERS[k]) for k in ("M", "D", "K", "u_p")}
    b.update({k: float(v) for k, v in (base or {}).items() if k in b})
    ut, xt = thin(u, x, max_samples)
    start = steady_start(ut, xt, b)
    fit = identify_steady_loop(ut, xt, b, start, max_nfev=max_nfev, free_offset=free_offset)
    p = dict(fit["parameters"])
    p["hysteresis_law"] = 1
    xm = quasi_static_steady(u, p)
    r = xm - x
    if free_offset:
        r = r - r.mean()
    ptp = float(np.ptp(x))
    return {"parameters": p, "start": start,
            "rms_residual": float(np.sqrt(np.mean(r ** 2))) / ptp,
            "max_residual": float(np.max(np.abs(r))) / ptp,
            "rms_residual_m": float(np.sqrt(np.mean(r ** 2))),
            "offset_m": float(np.mean(xm - x)), "stroke_m": ptp,
            "measured_width": hysteresis_width(u, x), "fitted_width": hysteresis_width(u, xm),
            "samples": int(len(u)), "samples_fitted": int(len(ut)), "free_offset": free_offset,
            "nfev": fit["nfev"], "converged": fit["converged"], "message": fit["message"],
            "at_bound": fit["at_bound"]}


def params_document(result: Mapping[str, object], source: str, u_column: str,
                    x_column: str) -> Dict[str, object]:
    """The PARAMS.json content of a fit: the parameters and a ``_meta`` saying how."""
    keys = ("M", "D", "K", "T", "a1", "a2", "b1", "b0", "u_p", "hysteresis_law")
    p = result["parameters"]
    meta = {"what": "PiezoActuator's steady Dahl law (hysteresis_law = 1) fitted to a "
                    "quasi-static loop x(u); M, D, K, u_p kept",
            "source": f"pza-cosim identify loop {source} (columns {u_column}, {x_column})",
            "method": "orchestration.identification.loop: scipy.optimize.least_squares on the "
                      "rest position K x + b1 P1 + b0 P2 = T u, from rest at the first sample, "
                      + ("residual mean removed (the record's zero free)"
                         if result["free_offset"] else "x = 0 at rest (the record's zero)"),
            **{k: result[k] for k in ("rms_residual", "max_residual", "rms_residual_m",
                                      "offset_m", "stroke_m", "measured_width",
                                      "fitted_width", "samples", "samples_fitted",
                                      "free_offset", "nfev",
                                      "converged", "message")}}
    doc: Dict[str, object] = {"_meta": meta}
    doc.update({k: p[k] for k in keys})
    return doc
