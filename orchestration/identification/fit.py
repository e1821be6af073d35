r"""Identification of the PiezoActuator parameters from experiments (the paper's section 4).

Two methods, both working on measured records ``(time [s], u [V], x [m])``:

**Step method (Dahl parameters, eq. 26-28).**  From an open-loop step response the readings are
the step amplitude ``U``, the times ``t1 < t2`` of the first and second peaks (measured from the
step instant; ``t2 - t1`` is the period of the damped oscillation, as the paper's text says; the
paper's eq. 26 prints ``t1 - t2`` but its eq. 27 inserts ``0.021 - 0.015 > 0``, so the period is
used as a positive number), the peak heights ``H1``, ``H2``, the steady state ``Hs``,
``G_dc = Hs / U`` and the initial slope ``S0``.  Then

.. math::

    a_1 = \frac{2}{t_2 - t_1}\ln\frac{H_1 - H_s}{H_2 - H_s},\quad
    a_2 = \frac{4\pi^2}{(t_2 - t_1)^2} + \frac{a_1^2}{4},\quad
    b_1 = G_{dc}\,a_2,\quad b_0 = S_0 .

``a1 = 2 sigma`` (twice the decay rate) and ``a2 = omega_d^2 + sigma^2 = omega_n^2``: eq. 26 fits
the characteristic polynomial ``s^2 + a1 s + a2`` of a second-order step response.  Applied to a
record of the model of eq. 22-25 it therefore returns ``a1 = D/M``, ``a2 = K/M`` and
``G_dc = T/K`` of the *mechanical* part, not the Dahl parameters that the simulation uses (those
act on x as the independent variable, eq. 25); this module implements the paper's procedure as
written and says so in its result.

The computation from the readings themselves (and ``pza-cosim identify readings``, which takes
the paper's readings directly) is :mod:`orchestration.identification.step_readings`.  A record whose ``u``
is one nonzero level throughout is a step at its first sample from rest (the form of Fig. 7).

Unit convention of ``b1``: the paper computes ``G_dc = 21.1/75`` with ``Hs`` in micrometres, so
``G_dc`` is in um/V and ``b1 = 0.281 a2``; the PiezoActuator FMU's default ``b1 = 0.281*a2``
follows the paper.  By default (``b1_units="um/V"``) this module does the same: it converts the
heights of the SI record to micrometres before eq. 26, so the readings of Fig. 7 give the FMU's
default ``b1``; ``b0 = S0`` is then in um/s.  ``b1_units="m/V"`` keeps everything SI.  ``G_dc``
is always also reported in m/V.

Readings from a noisy record come either from the samples (``method="peaks"``: Savitzky-Golay
smoothing to locate them, :func:`scipy.signal.find_peaks` with a prominence of 5 noise standard
deviations (noise estimated from the median absolute second difference), a quartic through the
raw samples within +-period/6 of each peak, ``Hs`` the median of the last 20 % of the record,
``S0`` from a polynomial without constant term over the first fifth of ``t1``) or, by default, from a least-squares fit of the second-order step response to the whole
record (``method="fit"``, started from the peak readings): with eq. 31's damping (zeta = 0.64)
the second peak is only 0.04 % of ``Hs`` above the steady state and disappears in any realistic
sensor noise, while the whole-record fit still sees the decay.

**Sine method (M, D, K, T of eq. 31).**  The linear model ``x = T/(M s^2 + D s + K) u`` is
simulated for the recorded ``u`` (held constant over each sample interval, as the FMU receives
it: exact zero-order-hold discretization) and fitted to ``x`` by
:func:`scipy.optimize.least_squares`.  From input and output only the ratios are identifiable,
i.e. the normalized form of eq. 9/10,

.. math::

    G(s) = \frac{k}{\tau_{prod} s^2 + \tau_{sum} s + 1},\quad
    k = T/K,\ \tau_{prod} = M/K,\ \tau_{sum} = D/K,

so one of M, D, K, T must be fixed; the default fixes ``T`` to the paper's 0.0336 N/V, so that
``K = T/k`` and ``D = tau_sum K`` inherit only the accuracy of the well-determined ``k`` and
``tau_sum`` and only ``M = tau_prod K`` carries ``tau_prod``'s.  Any other choice is one argument.
At the paper's 1 Hz and 10 Hz the plant (resonance near 130 Hz) is nearly static: ``tau_prod``
changes the 10 Hz response by only ``tau_prod omega^2 = 0.6 %``, so it is the weakly identified
parameter; the result carries its standard deviation (from the Jacobian at the optimum) and the
standard deviation that a 0.5 %-of-range white sensor noise would give, so that a weak experiment
shows as such.  Records of any input (a chirp or a step, see :mod:`orchestration.identification.experiments`)
are accepted and identify ``tau_prod`` much better.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from orchestration.identification.step_readings import IdentificationError, dahl_from_readings
from pza_fmu_src.core import paper
from orchestration.util.limits import InputFileError, check_input_file
from orchestration.util.output import atomic_path, clean

__all__ = [
    "IdentificationError", "Record", "read_record", "write_record",
    "dahl_from_readings", "StepReadings", "StepIdentification", "identify_step",
    "LinearIdentification", "identify_linear", "simulate_linear", "PAPER_SCALE",
]

#: the paper's eq. 31 (used only as the default scale and as a unit reference)
PAPER_SCALE = {name: paper.PLANT[name] for name in ("M", "D", "K", "T")}
_UNITS = {"M": "kg", "D": "N.s/m", "K": "N/m", "T": "N/V", "k": "m/V", "tau_prod": "s2",
          "tau_sum": "s"}

#: a record needs at least this many samples
MIN_SAMPLES = 20


# ----------------------------------------------------------------------------------- records
@dataclass
class Record:
    """One measured experiment: ``time`` [s], input ``u`` [V], displacement ``x`` [m]."""

    time: np.ndarray
    u: np.ndarray
    x: np.ndarray
    name: str = "record"
    meta: Dict[str, object] = field(default_factory=dict)

    def __post_init__(self):
        self.time = np.asarray(self.time, dtype=float)
        self.u = np.asarray(self.u, dtype=float)
        self.x = np.asarray(self.x, dtype=float)

    def check(self, min_samples: int = MIN_SAMPLES, step_at_start: bool = False) -> "Record":
        """Raise :class:`IdentificationError` unless the record is usable; return it.

        ``step_at_start``: a constant nonzero ``u`` is a step at the first sample from rest
        (the form of Fig. 7), not a record without excitation."""
        n = {c: getattr(self, c).shape for c in ("time", "u", "x")}
        if any(len(s) != 1 for s in n.values()) or len({s[0] for s in n.values()}) != 1:
            raise IdentificationError(f"{self.name}: columns time, u, x must be 1-D and of equal "
                                      f"length (shapes {n})")
        for col in ("time", "u", "x"):
            bad = ~np.isfinite(getattr(self, col))
            if bad.any():
                i = int(np.argmax(bad))
                raise IdentificationError(
                    f"{self.name}: column '{col}' has {int(bad.sum())} NaN/inf value(s), the "
                    f"first at row {i} ({getattr(self, col)[i]!r}); remove or repair them")
        if len(self.time) < min_samples:
            raise IdentificationError(f"{self.name}: too short: {len(self.time)} samples, at "
                                      f"least {min_samples} needed")
        dt = np.diff(self.time)
        if (dt <= 0).any():
            i = int(np.argmax(dt <= 0))
            raise IdentificationError(
                f"{self.name}: time is not strictly increasing at row {i + 1} "
                f"(t={self.time[i]!r} then t={self.time[i + 1]!r})")
        if np.ptp(self.u) <= 1e-12 * max(1.0, float(np.max(np.abs(self.u)))) and not (
                step_at_start and self.u[0] != 0.0):
            raise IdentificationError(f"{self.name}: no excitation: u is constant "
                                      f"({self.u[0]!r} V) over the whole record")
        return self


def read_record(path: Path | str) -> Record:
    """Read a CSV record with the columns ``time`` [s], ``u`` [V], ``x`` [m] (more are ignored)."""
    path = Path(path)
    try:  # a FIFO or a device refused before it is opened, a file beyond the limit too
        check_input_file(path)
    except InputFileError as exc:
        raise IdentificationError(str(exc)) from None
    try:
        return _read_record(path)
    except (UnicodeDecodeError, csv.Error) as exc:
        raise IdentificationError(f"{path}: not a CSV text file ({exc})") from None


def _read_record(path: Path) -> Record:
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise IdentificationError(f"{path}: empty file (expected columns time, u, x)") from None
        missing = [c for c in ("time", "u", "x") if c not in header]
        if missing:
            raise IdentificationError(
                f"{path}: missing column(s) {', '.join(repr(c) for c in missing)}; the header is "
                f"{', '.join(header) or '(empty)'} (needed: time [s], u [V], x [m])")
        idx = [header.index(c) for c in ("time", "u", "x")]
        rows = []
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                rows.append([float(row[i]) for i in idx])
            except (ValueError, IndexError):
                raise IdentificationError(f"{path}: line {lineno} is not numeric in columns "
                                          f"time, u, x: {row!r}") from None
    data = np.array(rows, dtype=float).reshape(-1, 3)
    return Record(data[:, 0], data[:, 1], data[:, 2], name=str(path))


def write_record(path: Path | str, record: Record) -> Path:
    """Write ``record`` as CSV with the columns time, u, x (full float precision)."""
    path = Path(path)
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "u", "x"])
        for row in zip(record.time, record.u, record.x):
            w.writerow([repr(float(v)) for v in row])
    return path


def _noise_sigma(y: np.ndarray) -> float:
    """Robust white-noise level of an oversampled signal: MAD of the second differences."""
    d2 = np.diff(y, 2)
    if len(d2) == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


# ------------------------------------------------------------------------------ step method
@dataclass
class StepReadings:
    """What eq. 26 reads off a step response; times from the step instant, heights from the
    pre-step level, all SI (m, s, V)."""

    step: float
    t_step: float
    t1: float
    t2: float
    H1: float
    H2: float
    Hs: float
    S0: float
    baseline: float
    noise_sigma: float

    def as_dict(self) -> Dict[str, float]:
        return dict(self.__dict__)


@dataclass
class StepIdentification:
    """Result of :func:`identify_step`: the PiezoActuator Dahl parameters and how they came."""

    a1: float
    a2: float
    b1: float
    b0: float
    G_dc: float  # m/V, always SI
    readings: StepReadings
    peak_readings: Optional[StepReadings]
    method: str
    b1_units: str
    residual_rms: float
    std: Dict[str, float]

    def parameters(self) -> Dict[str, float]:
        return {"a1": self.a1, "a2": self.a2, "b1": self.b1, "b0": self.b0}

    def to_json(self) -> Dict[str, object]:
        out: Dict[str, object] = dict(self.parameters())
        lu = "um" if self.b1_units == "um/V" else "m"
        out["_meta"] = {
            "method": f"step ({self.method}): paper eq. 26-28",
            "units": {"a1": "1/s", "a2": "1/s2", "b1": f"a2 * ({lu}/V)",
                      "b0": f"{lu}/s (initial slope S0)"},
            "b1_convention": (
                f"b1 = G_dc * a2 with G_dc in {self.b1_units}"
                + (" (the paper's eq. 28, 21.1/75 = 0.281 um/V; PiezoActuator's default "
                   "b1 = 0.281*a2 follows it)" if self.b1_units == "um/V" else " (SI)")),
            "meaning": "eq. 26 fits s^2 + a1 s + a2 to the step response: a1 = 2*decay rate, "
                       "a2 = natural frequency^2 (for eq. 22-25: D/M and K/M)",
            "G_dc_m_per_V": self.G_dc,
            "readings_SI": self.readings.as_dict(),
            "peak_readings_SI": None if self.peak_readings is None
            else self.peak_readings.as_dict(),
            "period_s": self.readings.t2 - self.readings.t1,
            "fit_residual_rms_m": self.residual_rms,
            "std": self.std,
        }
        return clean(out)


def _detect_step(rec: Record) -> Tuple[int, float, float]:
    """Index of the first sample at the new level, the levels before and after.

    A record whose ``u`` has one nonzero level throughout starts with the step: the step is at
    its first sample, from rest at 0 V (index 0; ``x[0]`` is the rest position)."""
    if np.ptp(rec.u) <= 1e-12 * max(1.0, float(np.max(np.abs(rec.u)))):
        return 0, 0.0, float(rec.u[0])
    du = np.abs(np.diff(rec.u))
    i = int(np.argmax(du)) + 1
    before, after = float(np.median(rec.u[:i])), float(np.median(rec.u[i:]))
    step = after - before
    tol = 0.05 * abs(step)
    if np.max(np.abs(rec.u[i:] - after)) > tol or np.max(np.abs(rec.u[:i] - before)) > tol:
        raise IdentificationError(
            f"{rec.name}: u is not a single step: it varies by more than 5 % of the largest jump "
            f"({step!r} V at t={rec.time[i]!r}) before or after that jump")
    return i, before, step


def _peak_readings(rec: Record, i0: int, step: float) -> Tuple[StepReadings, float]:
    """Readings from the samples (smoothing, find_peaks, local quartic refinement) and the
    standard error of the initial slope."""
    from scipy import signal  # heavy: imported when used
    t = rec.time[i0:] - rec.time[i0]
    baseline = float(np.median(rec.x[:i0])) if i0 > 1 else float(rec.x[max(i0 - 1, 0)])
    y = rec.x[i0:] - baseline
    n = len(y)
    if n < MIN_SAMPLES:
        raise IdentificationError(f"{rec.name}: too short: {n} samples after the step, at least "
                                  f"{MIN_SAMPLES} needed")
    sigma = _noise_sigma(y)
    tail = y[int(0.8 * n):]
    Hs = float(np.median(tail))
    # first pass: light smoothing to locate the peaks and the period
    w = max(5, (n // 200) | 1)
    ys = signal.savgol_filter(y, w, 2) if n > w else y
    # prominence 5 sigma of the raw noise (light smoothing lowers it: conservative); a floor of
    # 1e-6 Hs keeps numerical ripple of noise-free records out
    prom = max(5.0 * sigma, 1e-6 * abs(Hs))
    sign = 1.0 if Hs >= 0 else -1.0  # negative steps give negative responses: flip
    pk, _ = signal.find_peaks(sign * (ys - Hs), prominence=prom)
    pk = [p for p in pk if sign * (ys[p] - Hs) > prom]
    if not pk:
        raise IdentificationError(
            f"{rec.name}: no oscillation: the step response has no peak above its steady state "
            f"(Hs={Hs:.6g} m) beyond the noise (5 sigma = {5 * sigma:.3g} m); the step method "
            f"needs an underdamped response")
    # refine: a quartic through the raw samples within +-period/6 of each peak (averages the
    # noise over a third of a period; the truncation error is ~(pi/3)^6/720 = 0.2 % of the
    # overshoot, nearly the same fraction for both peaks, so it cancels in eq. 26's ratio)
    dt = float(np.median(np.diff(t)))
    period_est = (t[pk[1]] - t[pk[0]]) if len(pk) > 1 else 2.0 * t[pk[0]]
    h = int(max(3, round(period_est / 6.0 / dt)))
    refined = []
    for p in pk[:2]:
        lo, hi = max(p - h, 0), min(p + h + 1, n)
        tt = (t[lo:hi] - t[p]) / (h * dt)
        c = np.polyfit(tt, y[lo:hi], 4 if hi - lo > 8 else 2)
        fine = np.linspace(tt[0], tt[-1], 4001)
        vals = np.polyval(c, fine)
        j = int(np.argmax(sign * vals))
        refined.append((t[p] + fine[j] * h * dt, float(vals[j])))
    t1, H1 = refined[0]
    t2, H2 = refined[1] if len(refined) > 1 else (math.nan, math.nan)
    # initial slope: y = S0 t + c2 t^2 + c3 t^3 + c4 t^4 (at rest at the step) over a fifth
    # of t1, with its standard error from the regression
    m = max(6, int(np.searchsorted(t, 0.2 * t1)))
    X = np.column_stack([(t[:m] / t[m - 1]) ** j for j in range(1, 5)])
    coef, *_ = np.linalg.lstsq(X, y[:m], rcond=None)
    S0 = float(coef[0] / t[m - 1])
    s2 = float(np.sum((X @ coef - y[:m]) ** 2)) / max(m - 4, 1)
    S0_std = float(math.sqrt(max(s2 * np.linalg.pinv(X.T @ X)[0, 0], 0.0)) / t[m - 1])
    return StepReadings(step=step, t_step=float(rec.time[i0]), t1=float(t1), t2=float(t2),
                        H1=float(H1), H2=float(H2), Hs=Hs, S0=S0, baseline=baseline,
                        noise_sigma=sigma), S0_std


def _step_model(tau: np.ndarray, a1: float, a2: float, Hs: float, S0: float) -> np.ndarray:
    """Step response (from 0 at tau=0) of (b0' s + b1')/(s^2 + a1 s + a2), underdamped."""
    sig = a1 / 2.0
    wd = math.sqrt(max(a2 - sig * sig, 1e-300))
    e = np.exp(-sig * tau)
    c, s = np.cos(wd * tau), np.sin(wd * tau)
    return Hs * (1.0 - e * (c + sig / wd * s)) + S0 * e * s / wd


def identify_step(record: Record, method: str = "fit", b1_units: str = "um/V"
                  ) -> StepIdentification:
    """Dahl parameters ``a1, a2, b1, b0`` from an open-loop step response (eq. 26-28).

    ``method="peaks"`` reads t1, t2, H1, H2 off the (smoothed) samples; ``method="fit"``
    (default) fits the second-order step response to the whole record, started from the peak
    readings, and reads them off the fitted curve.  ``b1_units`` is ``"um/V"`` (the paper's and
    the FMU default's convention) or ``"m/V"``.  Raises :class:`IdentificationError` for
    unusable data.
    """
    from scipy import optimize  # heavy: imported when used
    if method not in ("fit", "peaks"):
        raise ValueError(f"method must be 'fit' or 'peaks', not {method!r}")
    if b1_units not in ("um/V", "m/V"):
        raise ValueError(f"b1_units must be 'um/V' or 'm/V', not {b1_units!r}")
    rec = record.check(step_at_start=True)
    i0, _, step = _detect_step(rec)
    pr, S0_std = _peak_readings(rec, i0, step)
    tau = rec.time[i0:] - rec.time[i0]
    y = rec.x[i0:] - pr.baseline
    std: Dict[str, float] = {}
    if method == "peaks":
        if not math.isfinite(pr.t2):
            raise IdentificationError(
                f"{rec.name}: no oscillation: only one peak above the steady state is visible "
                f"beyond the noise (5 sigma = {5 * pr.noise_sigma:.3g} m); the peak readings need "
                f"two (use method='fit', which needs one)")
        readings = pr
        period = pr.t2 - pr.t1
        if tau[-1] < pr.t2 + period:
            raise IdentificationError(
                f"{rec.name}: too short: the record ends {tau[-1]:.4g} s after the step, before the "
                f"response has settled (at least t2 + one period = {pr.t2 + period:.4g} s needed)")
        resid = float("nan")
    else:
        # start: decay from the two peaks if both are seen, else zeta from the first overshoot
        ov = (pr.H1 - pr.Hs) / pr.Hs if pr.Hs != 0 else 0.1
        if math.isfinite(pr.t2) and (pr.H2 - pr.Hs) / (pr.H1 - pr.Hs) > 0:
            period = pr.t2 - pr.t1
            sig = math.log((pr.H1 - pr.Hs) / (pr.H2 - pr.Hs)) / period
        else:
            period = 2.0 * pr.t1
            lo = math.log(max(min(ov, 0.99), 1e-6))
            sig = -lo / (period / 2.0)
        wd = 2 * math.pi / period
        x0 = np.array([2 * sig, wd * wd + sig * sig, pr.Hs, pr.S0, 0.0])
        scale = np.array([abs(x0[0]) or 1.0, x0[1], abs(pr.Hs) or 1.0,
                          abs(pr.Hs) * wd or 1.0, abs(pr.Hs) or 1.0])
        xr = np.abs(np.ptp(y)) or 1.0

        def res(q):
            a1, a2, Hs, S0, c = q * scale
            return (_step_model(tau, a1, a2, Hs, S0) + c - y) / xr

        sol = optimize.least_squares(res, x0 / scale, method="lm", x_scale="jac")
        a1f, a2f, Hsf, S0f, cf = sol.x * scale
        if not (a1f > 0 and a2f > a1f ** 2 / 4):
            raise IdentificationError(
                f"{rec.name}: no oscillation: the best second-order fit is not underdamped "
                f"(a1={a1f:.4g}, a2={a2f:.4g}); eq. 26 needs a damped oscillation")
        sig, wd = a1f / 2, math.sqrt(a2f - a1f ** 2 / 4)
        period = 2 * math.pi / wd
        if tau[-1] < 3.0 / sig and tau[-1] < 3 * period:
            raise IdentificationError(
                f"{rec.name}: too short: the record ends {tau[-1]:.4g} s after the step; the "
                f"steady state needs about 3 decay times (3/sigma = {3 / sig:.4g} s)")
        # readings off the fitted curve (derivative ~ A sin(theta) + B cos(theta))
        # (for a negative step the overshoots are minima: flip the sign)
        sg = -1.0 if Hsf < 0 else 1.0
        A = Hsf * a2f / wd - S0f * sig / wd
        phi = math.atan2(sg * S0f, sg * A)
        th1 = math.pi - phi
        while th1 <= 0:
            th1 += 2 * math.pi
        t1f, t2f = th1 / wd, (th1 + 2 * math.pi) / wd
        H1f, H2f = (float(v) for v in _step_model(np.array([t1f, t2f]), a1f, a2f, Hsf, S0f))
        r = sol.fun * xr
        resid = float(np.sqrt(np.mean(r ** 2)))
        readings = StepReadings(step=step, t_step=pr.t_step, t1=t1f, t2=t2f, H1=H1f, H2=H2f,
                                Hs=float(Hsf), S0=float(S0f), baseline=pr.baseline + float(cf),
                                noise_sigma=pr.noise_sigma)
        # confidence of a1, a2 from the Jacobian at the optimum (residual taken as white)
        J = sol.jac  # d(res)/d(q), q = parameters / scale
        dof = max(len(y) - len(x0), 1)
        cov_q = np.linalg.pinv(J.T @ J) * float(np.sum(sol.fun ** 2) / dof)
    lf = 1e6 if b1_units == "um/V" else 1.0
    if method == "peaks":
        std = {"b0": S0_std * lf}  # a1, a2 of the peak readings carry no regression std
    else:
        cov = cov_q * np.outer(scale, scale)  # of a1, a2, Hs, S0, c
        g_b1 = np.array([0.0, Hsf, a2f, 0.0, 0.0]) * lf / step  # b1 = Hs lf / step * a2
        std = {"a1": float(math.sqrt(max(cov[0, 0], 0.0))),
               "a2": float(math.sqrt(max(cov[1, 1], 0.0))),
               "b1": float(math.sqrt(max(g_b1 @ cov @ g_b1, 0.0))),
               "b0": float(math.sqrt(max(cov[3, 3], 0.0)) * lf)}
    d = dahl_from_readings(readings.t1, readings.t2, readings.H1 * lf, readings.H2 * lf,
                           readings.Hs * lf, step, readings.S0 * lf)
    return StepIdentification(a1=d["a1"], a2=d["a2"], b1=d["b1"], b0=d["b0"],
                              G_dc=d["G_dc"] / lf, readings=readings, peak_readings=pr,
                              method=method, b1_units=b1_units, residual_rms=resid, std=std)


# ------------------------------------------------------------------------------ sine method
def _zoh(k: float, tp: float, ts: float, dt: float) -> Tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretization (Ad, Bd) of x'' = (k u - ts x' - x)/tp, state [x, x'].

    Closed form of the 2x2 matrix exponential: with mu = tr(A)/2 and d^2 = mu^2 - det(A),
    exp(A h) = exp(mu h) (cosh(d h) I + sinh(d h)/d (A - mu I)) (d complex when underdamped);
    Bd = A^-1 (Ad - I) B.
    """
    A = np.array([[0.0, 1.0], [-1.0 / tp, -ts / tp]])
    B = np.array([0.0, k / tp])
    mu = -ts / (2.0 * tp)
    d = np.sqrt(complex(mu * mu - 1.0 / tp))
    if abs(d * dt) < 1e-8:
        c, s = 1.0, dt
    else:
        c, s = np.cosh(d * dt).real, (np.sinh(d * dt) / d).real
    e = math.exp(mu * dt)
    Ad = e * (c * np.eye(2) + s * (A - mu * np.eye(2)))
    # A^-1 = [[-ts, -tp], [1, 0]]
    Ainv = np.array([[-ts, -tp], [1.0, 0.0]])
    Bd = Ainv @ ((Ad - np.eye(2)) @ B)
    return Ad, Bd


def simulate_linear(time: np.ndarray, u: np.ndarray, k: float, tau_prod: float, tau_sum: float,
                    x0: float = 0.0, v0: float = 0.0) -> np.ndarray:
    """x at the sample times of k/(tau_prod s^2 + tau_sum s + 1) driven by u held over each
    sample interval (exact zero-order hold), from the state (x0, v0) at ``time[0]``."""
    from scipy import signal  # heavy: imported when used
    time = np.asarray(time, float)
    u = np.asarray(u, float)
    dts = np.diff(time)
    dt = float(np.median(dts))
    if np.allclose(dts, dt, rtol=1e-6, atol=0):
        Ad, Bd = _zoh(k, tau_prod, tau_sum, dt)
        # transfer function of the discrete system: x[n] from u[n-1], u[n-2]
        a = np.array([1.0, -np.trace(Ad), np.linalg.det(Ad)])
        b = np.array([0.0, Bd[0], Ad[0, 1] * Bd[1] - Ad[1, 1] * Bd[0]])
        forced = signal.lfilter(b, a, u)
        # free response from (x0, v0): y0 = x0, y1 = first row of Ad @ [x0, v0]
        if x0 == 0.0 and v0 == 0.0:
            return forced
        y0, y1 = x0, Ad[0, 0] * x0 + Ad[0, 1] * v0
        free = np.empty_like(u)
        free[0] = y0
        if len(u) > 1:
            free[1] = y1
        if len(u) > 2:
            zi = signal.lfiltic([1.0], a, [y1, y0])
            free[2:] = signal.lfilter([1.0], a, np.zeros(len(u) - 2), zi=zi)[0]
        return forced + free
    # non-uniform sampling: step the state with one exact ZOH map per interval
    cache: Dict[float, Tuple[np.ndarray, np.ndarray]] = {}
    X = np.array([x0, v0])
    out = np.empty_like(u)
    out[0] = x0
    for n, h in enumerate(dts):
        key = float(h)
        if key not in cache:
            cache[key] = _zoh(k, tau_prod, tau_sum, key)
        Ad, Bd = cache[key]
        X = Ad @ X + Bd * u[n]
        out[n + 1] = X[0]
    return out


@dataclass
class LinearIdentification:
    """Result of :func:`identify_linear`."""

    k: float
    tau_prod: float
    tau_sum: float
    M: float
    D: float
    K: float
    T: float
    fixed: Tuple[str, float]
    rel_std: Dict[str, float]            # from the fit residual (Jacobian at the optimum)
    rel_std_at_noise: Dict[str, float]   # what 0.5 %-of-range white noise would give
    correlation: List[List[float]]
    residual_rms: List[float]            # per record, in m
    residual_rel: List[float]            # per record, rms / range of x
    records: List[str]
    initial_states: List[Tuple[float, float]]
    noise_reference: float = 0.005

    def parameters(self) -> Dict[str, float]:
        return {"M": self.M, "D": self.D, "K": self.K, "T": self.T}

    def normalized(self) -> Dict[str, float]:
        return {"k": self.k, "tau_prod": self.tau_prod, "tau_sum": self.tau_sum}

    def identifiable(self, tolerance: float = 1e-3) -> Dict[str, bool]:
        """Whether the experiment's noise-referenced std of each parameter is below
        ``tolerance`` (relative)."""
        return {p: s < tolerance for p, s in self.rel_std_at_noise.items()}

    def to_json(self) -> Dict[str, object]:
        out: Dict[str, object] = dict(self.parameters())
        name, value = self.fixed
        out["_meta"] = {
            "method": "sine (any input): least squares of x = T/(M s^2 + D s + K) u, exact "
                      "zero-order hold of the recorded u, initial state fitted",
            "scale_convention": f"{name} fixed to {value!r} {_UNITS[name]}; only k = T/K, "
                                f"tau_prod = M/K, tau_sum = D/K are identifiable from u and x",
            "normalized": {**self.normalized(),
                           "units": {p: _UNITS[p] for p in ("k", "tau_prod", "tau_sum")}},
            "units": {p: _UNITS[p] for p in ("M", "D", "K", "T")},
            "fit_residual_rms_m": dict(zip(self.records, self.residual_rms)),
            "fit_residual_relative_to_range": dict(zip(self.records, self.residual_rel)),
            "confidence": {
                "relative_std": self.rel_std,
                f"relative_std_at_{self.noise_reference * 100:g}pct_noise": self.rel_std_at_noise,
                "identifiable_to_0.1pct_at_that_noise": self.identifiable(1e-3),
                "correlation_k_tau_sum_tau_prod": self.correlation,
                "note": "relative_std from the residual and the Jacobian at the optimum (linear "
                        "approximation, white residual assumed); the second set is what white "
                        "sensor noise of the stated fraction of each record's range would give "
                        "with the same experiment: above ~1e-3 the experiment cannot give the "
                        "parameter to 0.1 %",
            },
        }
        return clean(out)


def _scale_parameters(k: float, tp: float, ts: float, fix: Tuple[str, float]) -> Dict[str, float]:
    name, value = fix
    if name == "T":
        K = value / k
    elif name == "K":
        K = value
    elif name == "M":
        K = value / tp
    elif name == "D":
        K = value / ts
    else:
        raise ValueError(f"the scale is fixed by one of M, D, K, T, not {name!r}")
    return {"M": tp * K, "D": ts * K, "K": K, "T": k * K}


# d log(M, D, K, T) / d log(k, tau_sum, tau_prod) for each choice of the fixed parameter
_LOG_MAP = {
    "T": np.array([[-1, 0, 1], [-1, 1, 0], [-1, 0, 0], [0, 0, 0]], float),
    "K": np.array([[0, 0, 1], [0, 1, 0], [0, 0, 0], [1, 0, 0]], float),
    "M": np.array([[0, 0, 0], [0, 1, -1], [0, 0, -1], [1, 0, -1]], float),
    "D": np.array([[0, -1, 1], [0, 0, 0], [0, -1, 0], [1, -1, 0]], float),
}


def identify_linear(records: Sequence[Record], fix: Tuple[str, float] = ("T", PAPER_SCALE["T"]),
                    noise_reference: float = 0.005) -> LinearIdentification:
    """M, D, K, T of eq. 31 from records of any input (the paper's sines, a chirp, a step).

    Least squares of the exact-ZOH simulation of ``k/(tau_prod s^2 + tau_sum s + 1)`` (in
    log-parameters) plus each record's initial state (x0, v0), each record weighted by
    1/range(x).  Started from the best point of a grid over natural frequency and damping (with
    the gain and the initial states solved linearly at each point), so no prior is needed.
    ``fix = (name, value)`` sets the scale, see the module documentation.
    """
    from scipy import optimize  # heavy: imported when used
    if not records:
        raise IdentificationError("no records given")
    name, value = fix
    if name not in _LOG_MAP:
        raise ValueError(f"the scale is fixed by one of M, D, K, T, not {name!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"the fixed {name} must be finite and > 0, not {value!r}")
    recs = [r.check() for r in records]
    ranges = []
    for r in recs:
        xr = float(np.ptp(r.x))
        if xr <= 0:
            raise IdentificationError(f"{r.name}: no response: x is constant ({r.x[0]!r} m)")
        ranges.append(xr)
    dt_min = min(float(np.min(np.diff(r.time))) for r in recs)
    t_max = max(float(r.time[-1] - r.time[0]) for r in recs)

    def basis(tp, ts, r):
        """Responses for k=1, x0=1, v0=1 (columns)."""
        f = simulate_linear(r.time, r.u, 1.0, tp, ts)
        z = np.zeros_like(r.u)
        fx = simulate_linear(r.time, z, 1.0, tp, ts, x0=1.0)
        fv = simulate_linear(r.time, z, 1.0, tp, ts, v0=1.0)
        return f, fx, fv

    # ---- grid start over natural frequency and damping
    w_lo, w_hi = 2 * math.pi / (10 * t_max), 0.5 * math.pi / dt_min
    best = None
    for wn in np.geomspace(w_lo, w_hi, 40):
        for zeta in (0.05, 0.15, 0.35, 0.7, 1.0, 2.0, 5.0):
            tp, ts = 1.0 / wn ** 2, 2 * zeta / wn
            cols, rhs, blocks = [], [], []
            for j, r in enumerate(recs):
                f, fx, fv = basis(tp, ts, r)
                blocks.append((f / ranges[j], fx / ranges[j], fv / ranges[j], r.x / ranges[j]))
            n_rec = len(recs)
            rows = sum(len(b[0]) for b in blocks)
            Amat = np.zeros((rows, 1 + 2 * n_rec))
            bvec = np.zeros(rows)
            o = 0
            for j, (f, fx, fv, y) in enumerate(blocks):
                m = len(f)
                Amat[o:o + m, 0] = f
                Amat[o:o + m, 1 + 2 * j] = fx
                Amat[o:o + m, 2 + 2 * j] = fv
                bvec[o:o + m] = y
                o += m
            nrm = np.linalg.norm(Amat, axis=0)
            nrm[nrm == 0] = 1.0
            An = Amat / nrm
            sol, *_ = np.linalg.lstsq(An.T @ An, An.T @ bvec, rcond=None)
            sol = sol / nrm
            if sol[0] <= 0:
                continue
            cost = float(np.sum((Amat @ sol - bvec) ** 2))
            if best is None or cost < best[0]:
                best = (cost, sol[0], tp, ts, sol[1:])
    if best is None:
        raise IdentificationError("no positive-gain second-order model fits the records (is x "
                                  "the response to u?)")
    _, k0, tp0, ts0, ics0 = best
    p0 = np.array([k0, ts0, tp0])
    wn0 = 1.0 / math.sqrt(tp0)

    def unpack(q):
        k, ts, tp = p0 * np.exp(q[:3])
        return k, ts, tp, q[3:]

    def res(q):
        k, ts, tp, ics = unpack(q)
        out = []
        for j, r in enumerate(recs):
            x0 = ics[2 * j] * ranges[j]
            v0 = ics[2 * j + 1] * ranges[j] * wn0
            out.append((simulate_linear(r.time, r.u, k, tp, ts, x0, v0) - r.x) / ranges[j])
        return np.concatenate(out)

    q0 = np.concatenate([np.zeros(3), np.ravel([[ics0[2 * j], ics0[2 * j + 1] / wn0]
                                                 for j in range(len(recs))])])
    sol = optimize.least_squares(res, q0, method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15,
                                 gtol=1e-15, max_nfev=2000)
    k, ts, tp, ics = unpack(sol.x)
    r_all = sol.fun
    J = sol.jac
    dof = max(len(r_all) - len(sol.x), 1)
    try:
        JtJ_inv = np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError:  # pragma: no cover
        JtJ_inv = np.full((len(sol.x),) * 2, np.inf)
    cov = JtJ_inv * float(np.sum(r_all ** 2) / dof)
    cov_ref = JtJ_inv * noise_reference ** 2
    names3 = ("k", "tau_sum", "tau_prod")
    lm = _LOG_MAP[name]

    def rel(c):
        c3 = c[:3, :3]
        d = {p: float(math.sqrt(max(c3[i, i], 0))) for i, p in enumerate(names3)}
        c4 = lm @ c3 @ lm.T
        for i, p in enumerate(("M", "D", "K", "T")):
            d[p] = float(math.sqrt(max(c4[i, i], 0)))
        return d

    sd = np.sqrt(np.maximum(np.diag(JtJ_inv)[:3], 1e-300))
    corr = (JtJ_inv[:3, :3] / np.outer(sd, sd)).tolist()
    with np.errstate(all="ignore"):  # an overflow is refused below, naming the parameters
        scaled = _scale_parameters(k, tp, ts, fix)
    tiny = np.finfo(float).tiny  # below it a double loses digits (subnormal)
    bad = {p: v for p, v in scaled.items() if not (math.isfinite(v) and abs(v) >= tiny)}
    if bad:  # --fix M=1e308: D and K overflow; the file would hold nulls
        raise IdentificationError(
            f"--fix {name}={value!r} scales the fit to "
            + ", ".join(f"{p} = {float(v):g}" for p, v in scaled.items())
            + f": {', '.join(bad)} "
            + ("is not a finite normal number" if len(bad) == 1 else
               "are not finite normal numbers")
            + f"; nothing was written; fix {name} nearer the paper's {PAPER_SCALE[name]!r}")
    res_rms, res_rel, offs = [], [], 0
    for j, r in enumerate(recs):
        m = len(r.time)
        rr = r_all[offs:offs + m]
        offs += m
        res_rel.append(float(np.sqrt(np.mean(rr ** 2))))
        res_rms.append(res_rel[-1] * ranges[j])
    return LinearIdentification(
        k=float(k), tau_prod=float(tp), tau_sum=float(ts), **scaled, fixed=(name, float(value)),
        rel_std=rel(cov), rel_std_at_noise=rel(cov_ref), correlation=corr,
        residual_rms=res_rms, residual_rel=res_rel, records=[r.name for r in recs],
        initial_states=[(float(ics[2 * j] * ranges[j]), float(ics[2 * j + 1] * ranges[j] * wn0))
                        for j in range(len(recs))],
        noise_reference=noise_reference)
