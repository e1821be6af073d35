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
simulated exactly for the recorded ``u`` and its model between the samples (held, linear, or
extrapolated from the last two samples: :data:`INPUT_HOLDS`, read from the file beside the
record where it says, :func:`record_input_hold`) and fitted to ``x`` by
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
parameter; the result carries its standard deviation (from the Jacobian at the optimum), the
standard deviation that a 0.5 %-of-range white sensor noise would give, the 95 % interval of
every parameter and the condition number, and a warning for each parameter the records cannot
give to within 50 % (docs/identification.md), so that a weak experiment shows as such.
Records of any input (a chirp or a step, see :mod:`orchestration.identification.experiments`)
are accepted and identify ``tau_prod`` much better.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from orchestration.components.catalogue import model_for_role
from orchestration.engine.master.coupling import extrapolation_restarts, is_jump
from orchestration.identification.step_readings import IdentificationError, dahl_from_readings
from pza_fmu_src.core import paper
from orchestration.util.limits import InputFileError, check_input_file, read_input
from orchestration.util.output import atomic_path, atomic_write_text, clean

__all__ = [
    "IdentificationError", "Record", "read_record", "write_record",
    "dahl_from_readings", "StepReadings", "StepIdentification", "identify_step",
    "LinearIdentification", "identify_linear", "simulate_linear", "PAPER_SCALE",
    "INPUT_HOLDS", "DEFAULT_INPUT_HOLD", "record_input_hold", "sidecar_path",
    "identifiability", "normal_inverse",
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


def sidecar_path(path: Path | str) -> Path:
    """The JSON file beside a CSV record that says how its u varied between the samples:
    ``<stem>.json``, the provenance ``pza-cosim run`` writes beside each run's CSV, or the one
    :func:`write_record` writes (``{"input_hold": ...}``)."""
    return Path(path).with_suffix(".json")


#: a sidecar larger than this is not one [bytes]
_SIDECAR_BYTES = 16 << 20


def _from_sidecar(path: Path) -> Dict[str, object]:
    """What the file beside ``path`` says: ``input_hold`` (or ``input_hold_unknown``, why not)
    and ``input_hold_source``; for a run's provenance also the columns of the plant's input and
    displacement (``u_column``, ``x_column``) and the connection's gain and offset."""
    side = sidecar_path(path)
    if side == path or not side.is_file():
        return {}
    try:
        data = json.loads(read_input(side, "", _SIDECAR_BYTES).decode("utf-8"))
    except (InputFileError, OSError, UnicodeDecodeError, ValueError, RecursionError):
        return {}  # not ours to judge: the record is read as one that does not say
    if not isinstance(data, dict):
        return {}
    if data.get("input_hold") in INPUT_HOLDS:
        out = {"input_hold": data["input_hold"], "input_hold_source": f"{side.name}"}
        rs = data.get("restarts")
        if data["input_hold"] == "extrapolated" and isinstance(rs, list) \
                and all(isinstance(i, int) and not isinstance(i, bool) for i in rs):
            out["restarts"] = rs
        return out
    comps, cons = data.get("components"), data.get("connections")
    if not (isinstance(comps, dict) and isinstance(cons, list)):
        return {}
    plants = [i for i, c in comps.items() if isinstance(c, dict)
              and c.get("model") == model_for_role("plant")]
    for con in cons:
        if not (isinstance(con, dict) and isinstance(con.get("src"), str)
                and con.get("dst") in [f"{i}.u" for i in plants]):
            continue
        inst = con["dst"][:-2]
        link = f"{con['src']} -> {con['dst']}"
        out: Dict[str, object] = {"u_column": con["src"], "x_column": f"{inst}.x",
                                  "u_gain": con.get("gain", 1.0),
                                  "u_offset": con.get("offset", 0.0)}
        details = data.get("algorithm_details") or {}
        algorithm = data.get("algorithm")
        coupling = details.get("coupling") if isinstance(details, dict) else None
        ext = details.get("extrapolation") if isinstance(details, dict) else None
        ext = ext if isinstance(ext, dict) else {}

        def listed(key):
            return any(isinstance(e, str) and (e == link or e.startswith(link + " "))
                       for e in ext.get(key) or [])

        where = f"{side.name}: {algorithm}, coupling {coupling!r} on {link}"
        if algorithm not in ("gauss-seidel", "jacobi"):
            out["input_hold_unknown"] = (f"the run that made it ({where}) changes u within "
                                         f"the communication steps")
        elif listed("rated") and not listed("backward") and algorithm != "jacobi":
            # Gauss-Seidel's forward connection: the ramp ends at the source's actual value;
            # Jacobi extrapolates every end value (no "backward" list in its provenance)
            out.update(input_hold="foh", input_hold_source=where)
        elif listed("rated") and ext.get("degree") == 1:
            out.update(input_hold="extrapolated", input_hold_source=where)
            # where the master's history showed a jump it made a predictor-corrector step
            # instead (engine.master.coupling.extrapolation_restarts): the connections whose
            # history its jump test reads, Jacobi every one, Gauss-Seidel the backward ones
            tested = [c for c in cons if isinstance(c, dict) and isinstance(c.get("src"), str)
                      and (algorithm == "jacobi" or any(
                          isinstance(e, str) and (e == f"{c['src']} -> {c.get('dst')}"
                                                  or e.startswith(f"{c['src']} -> "
                                                                  f"{c.get('dst')} "))
                          for e in ext.get("backward") or []))]
            if len(tested) == ext.get("inputs") or algorithm != "jacobi":
                out["restart_links"] = [(c["src"], float(c.get("gain", 1.0)),
                                         float(c.get("offset", 0.0))) for c in tested]
        elif coupling in (None, "zoh") and not ext:
            out.update(input_hold="zoh", input_hold_source=where)
        else:
            out["input_hold_unknown"] = (f"the run that made it ({where}) drove the plant "
                                         f"with an extrapolated u that is neither held nor "
                                         f"linear between the samples")
        return out
    return {}


def read_record(path: Path | str) -> Record:
    """Read a CSV record with the columns ``time`` [s], ``u`` [V], ``x`` [m] (more are ignored).

    The JSON file beside it (:func:`sidecar_path`) may say how u varied between the samples
    (``meta["input_hold"]``, :func:`record_input_hold`); for the CSV of a ``pza-cosim run``,
    whose provenance names the plant, ``u`` and ``x`` are the plant's input (its source column
    through the connection's gain and offset) and ``<plant>.x``."""
    path = Path(path)
    try:  # a FIFO or a device refused before it is opened, a file beyond the limit too
        check_input_file(path)
    except InputFileError as exc:
        raise IdentificationError(str(exc)) from None
    side = _from_sidecar(path)
    try:
        rec = _read_record(path, side)
    except (UnicodeDecodeError, csv.Error) as exc:
        raise IdentificationError(f"{path}: not a CSV text file ({exc})") from None
    for key in ("input_hold", "input_hold_source", "input_hold_unknown", "restarts"):
        if key in side:
            rec.meta[key] = side[key]
    if "restarts" in side:
        rec.meta["input_hold_source"] = (
            f"{rec.meta['input_hold_source']}; the master restarted the extrapolation "
            f"(a predictor-corrector step) at {len(side['restarts'])} of "
            f"{len(rec.time) - 1} steps, where its history showed a jump")
    return rec


def _read_record(path: Path, side: Dict[str, object]) -> Record:
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise IdentificationError(f"{path}: empty file (expected columns time, u, x)") from None
        names = ["time", "u", "x"]
        gain, offset = 1.0, 0.0
        if any(c not in header for c in names) and "u_column" in side \
                and all(c in header for c in ("time", side["u_column"], side["x_column"])):
            names = ["time", str(side["u_column"]), str(side["x_column"])]  # a run's own CSV
            gain, offset = float(side["u_gain"]), float(side["u_offset"])
        missing = [c for c in names if c not in header]
        if missing:
            raise IdentificationError(
                f"{path}: missing column(s) {', '.join(repr(c) for c in missing)}; the header is "
                f"{', '.join(header) or '(empty)'} (needed: time [s], u [V], x [m])")
        # the columns the master's jump test read (a run's own CSV that has them all)
        links = side.get("restart_links") if names[1] != "u" else None
        links = links if links and all(c in header for c, _, _ in links) else []
        cols = names + [c for c, _, _ in links]
        idx = [header.index(c) for c in cols]
        rows = []
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                rows.append([float(row[i]) for i in idx])
            except (ValueError, IndexError):
                raise IdentificationError(f"{path}: line {lineno} is not numeric in columns "
                                          f"{', '.join(cols)}: {row!r}") from None
    data = np.array(rows, dtype=float).reshape(-1, len(cols))
    if links:
        received = data[:, 3:] * np.array([g for _, g, _ in links]) \
            + np.array([o for _, _, o in links])
        side["restarts"] = extrapolation_restarts(received.tolist())
    return Record(data[:, 0], gain * data[:, 1] + offset, data[:, 2], name=str(path))


def write_record(path: Path | str, record: Record) -> Path:
    """Write ``record`` as CSV with the columns time, u, x (full float precision), and, when
    ``record.meta`` says how u varied between the samples, that beside it
    (:func:`sidecar_path`), so that :func:`read_record` gives it back."""
    path = Path(path)
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "u", "x"])
        for row in zip(record.time, record.u, record.x):
            w.writerow([repr(float(v)) for v in row])
    hold = record.meta.get("input_hold") if isinstance(record.meta, dict) else None
    if hold in INPUT_HOLDS:
        side: Dict[str, object] = {"input_hold": hold}
        if hold == "extrapolated" and record.meta.get("restarts") is not None:
            side["restarts"] = [int(i) for i in record.meta["restarts"]]  # the master's
        atomic_write_text(sidecar_path(path), json.dumps(side) + "\n")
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
    warnings: List[str] = field(default_factory=list)  # what the record cannot give
    noise_reference: float = 0.005       # the reference sensor noise, fraction of the range
    ci95: Dict[str, List[float]] = field(default_factory=dict)    # with that noise at least
    rel_ci95: Dict[str, float] = field(default_factory=dict)      # half-width / value (or scale)
    identified: Dict[str, bool] = field(default_factory=dict)     # rel_ci95 <= MAX_RELATIVE_CI
    condition_number: float = math.nan   # of the fit's Jacobian, in its relative variables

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
            "ci95": {p: [getattr(self, p) - _Z95 * sd, getattr(self, p) + _Z95 * sd]
                     for p, sd in self.std.items()},
            "identifiability": identifiability_json(
                self, "95 % intervals from the Jacobian of the step-response fit at the "
                        "optimum, (J^T J)^-1 s^2 with s the larger of the fit's residual and "
                        f"the reference sensor noise ({self.noise_reference * 100:g} % of the "
                        "record's range); the half-width relative to the parameter (b0, whose "
                        "value is 0 for a second-order step: relative to |Hs| sqrt(a2), the "
                        "slope that reaches the steady state in 1/omega_n); identified when at "
                        f"most {MAX_RELATIVE_CI * 100:g} %; the condition number is that of the "
                        "Jacobian in the fit's variables (parameters relative to their start, "
                        "residual relative to the range)"
                        + ("; the peak readings give a1, a2, b1 no interval (--readings fit "
                           "does)" if self.method == "peaks" else ""),
            ),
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


def _peak_readings(rec: Record, i0: int, step: float) -> Tuple[StepReadings, float, float]:
    """Readings from the samples (smoothing, find_peaks, local quartic refinement), the
    standard error of the initial slope, and that error for a white noise of 1 m."""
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
    S0_unit = float(math.sqrt(max(np.linalg.pinv(X.T @ X)[0, 0], 0.0)) / t[m - 1])
    S0_std = float(math.sqrt(max(s2, 0.0))) * S0_unit
    return StepReadings(step=step, t_step=float(rec.time[i0]), t1=float(t1), t2=float(t2),
                        H1=float(H1), H2=float(H2), Hs=Hs, S0=S0, baseline=baseline,
                        noise_sigma=sigma), S0_std, S0_unit


def _step_model(tau: np.ndarray, a1: float, a2: float, Hs: float, S0: float) -> np.ndarray:
    """Step response (from 0 at tau=0) of (b0' s + b1')/(s^2 + a1 s + a2), underdamped."""
    sig = a1 / 2.0
    wd = math.sqrt(max(a2 - sig * sig, 1e-300))
    e = np.exp(-sig * tau)
    c, s = np.cos(wd * tau), np.sin(wd * tau)
    return Hs * (1.0 - e * (c + sig / wd * s)) + S0 * e * s / wd


def identify_step(record: Record, method: str = "fit", b1_units: str = "um/V",
                  noise_reference: float = 0.005) -> StepIdentification:
    """Dahl parameters ``a1, a2, b1, b0`` from an open-loop step response (eq. 26-28).

    ``method="peaks"`` reads t1, t2, H1, H2 off the (smoothed) samples; ``method="fit"``
    (default) fits the second-order step response to the whole record, started from the peak
    readings, and reads them off the fitted curve.  ``b1_units`` is ``"um/V"`` (the paper's and
    the FMU default's convention) or ``"m/V"``.  Raises :class:`IdentificationError` for
    unusable data.

    The result carries the 95 % interval of each parameter (from the residual, or from
    ``noise_reference`` times the record's range where the record is cleaner) and the condition
    number of the fit, and a warning for each parameter the record cannot give to within
    :data:`MAX_RELATIVE_CI` (:func:`identifiability`, the rule of ``identify sine`` too).
    """
    from scipy import optimize  # heavy: imported when used
    if method not in ("fit", "peaks"):
        raise ValueError(f"method must be 'fit' or 'peaks', not {method!r}")
    if b1_units not in ("um/V", "m/V"):
        raise ValueError(f"b1_units must be 'um/V' or 'm/V', not {b1_units!r}")
    rec = record.check(step_at_start=True)
    i0, _, step = _detect_step(rec)
    pr, S0_std, S0_unit = _peak_readings(rec, i0, step)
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
        JtJ_inv = normal_inverse(J)
        cov_q = JtJ_inv * float(np.sum(sol.fun ** 2) / dof)
        with np.errstate(all="ignore"):
            cond = float(np.linalg.cond(J)) if np.all(np.isfinite(J)) else math.inf
    lf = 1e6 if b1_units == "um/V" else 1.0

    def stds(cq):
        cov = cq * np.outer(scale, scale)  # of a1, a2, Hs, S0, c
        g_b1 = np.array([0.0, Hsf, a2f, 0.0, 0.0]) * lf / step  # b1 = Hs lf / step * a2
        return {"a1": float(math.sqrt(max(cov[0, 0], 0.0))),
                "a2": float(math.sqrt(max(cov[1, 1], 0.0))),
                "b1": float(math.sqrt(max(g_b1 @ cov @ g_b1, 0.0))),
                "b0": float(math.sqrt(max(cov[3, 3], 0.0)) * lf)}

    if method == "peaks":
        std = {"b0": S0_std * lf}  # a1, a2 of the peak readings carry no regression std
        sd_ref = {"b0": S0_unit * lf * noise_reference * float(np.ptp(y))}
        cond = math.nan
    else:
        std = stds(cov_q)
        sd_ref = stds(JtJ_inv * noise_reference ** 2)
    d = dahl_from_readings(readings.t1, readings.t2, readings.H1 * lf, readings.H2 * lf,
                           readings.Hs * lf, step, readings.S0 * lf)
    # the 95 % interval with at least the reference sensor noise (as identify sine's); b0 = S0
    # is 0 for a second-order step, so its half-width is measured against the slope scale
    # |Hs| sqrt(a2) (the initial slope that would reach Hs in 1/omega_n), not against b0
    sigma = {p: max(std[p], sd_ref[p]) for p in std}
    ref = {p: abs(d[p]) for p in ("a1", "a2", "b1")}
    ref["b0"] = max(abs(d["b0"]), abs(readings.Hs) * lf * math.sqrt(abs(d["a2"])))
    ci = {p: [d[p] - _Z95 * sg, d[p] + _Z95 * sg] for p, sg in sigma.items()}
    rel_ci = {p: _Z95 * sg / ref[p] if ref[p] > 0 else math.inf for p, sg in sigma.items()}
    units = {"a1": "1/s", "a2": "1/s2", "b1": f"{'um' if lf != 1.0 else 'm'}/(V s2)",
             "b0": f"{'um' if lf != 1.0 else 'm'}/s"}
    identified, warnings = identifiability(
        {p: d[p] for p in ("a1", "a2", "b1", "b0") if p in rel_ci}, ci, rel_ci, units, cond,
        noise_reference, {"": _step_remedy(tau[-1], d["a1"] / 2.0, std, sd_ref)},
        scale_of={"b0": f"|Hs| sqrt(a2) = {ref['b0']:.3g} {units['b0']}"})
    return StepIdentification(a1=d["a1"], a2=d["a2"], b1=d["b1"], b0=d["b0"],
                              G_dc=d["G_dc"] / lf, readings=readings, peak_readings=pr,
                              method=method, b1_units=b1_units, residual_rms=resid, std=std,
                              warnings=warnings, noise_reference=noise_reference, ci95=ci,
                              rel_ci95=rel_ci, identified=identified, condition_number=cond)


def _step_remedy(duration: float, decay: float, std: Dict[str, float],
                 sd_ref: Dict[str, float]) -> str:
    """Why a step record cannot give a parameter, and what would: ``duration`` [s] after the
    step, ``decay`` = a1/2 [1/s]."""
    if duration * decay < 3.0:
        return (f"the record is too short to show the decay: it ends {duration:.3g} s after "
                f"the step, where the oscillation has decayed by "
                f"{100 * -math.expm1(-duration * decay):.2g} % (1/sigma = {1 / decay:.3g} s); "
                f"a longer record identifies it")
    if any(std[p] > sd_ref[p] for p in std):
        return ("the record's own noise (the fit's residual) is above the reference sensor's: "
                "a larger step or a quieter sensor identifies it")
    return "a longer record at a finer sampling identifies it"


# ------------------------------------------------------------------------------ sine method
#: the input models between the samples of a record: ``zoh`` holds u[n] over [t_n, t_n+1)
#: (a DAC, the master's default coupling); ``foh`` is linear from u[n] to u[n+1] (a continuous
#: drive sampled; the master's ``linear+rates`` coupling on a forward connection; MATLAB's
#: c2d 'foh', scipy's lsim); ``extrapolated`` continues the line through u[n-1] and u[n] over
#: [t_n, t_n+1) (``linear+rates`` on a backward connection, as the sine scenario drives the
#: plant: its signal source steps after the plant)
INPUT_HOLDS = ("zoh", "foh", "extrapolated")


def _check_hold(hold: str) -> str:
    if hold not in INPUT_HOLDS:
        raise ValueError(f"the input hold is one of {', '.join(INPUT_HOLDS)}, not {hold!r}")
    return hold


def _discretize(k: float, tp: float, ts: float, dt: float
                ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretization of x'' = (k u - ts x' - x)/tp, state X = [x, x'], over a step
    ``dt`` for an input linear over the step, u(t_n + s) = u[n] + w s:
    ``X[n+1] = Ad X[n] + G0 u[n] + G1 w`` (G1 = int_0^dt e^{A(dt-s)} B s ds).

    Closed form of the 2x2 exponential, written so that it cannot overflow (both exponents of
    an overdamped pair are negative; the form with cosh/sinh before overflowed for a strongly
    overdamped trial point of the fit and turned its Jacobian NaN), and its Taylor series for
    a step short against the dynamics, where A^-1 (Ad - I) would cancel.  Not
    :func:`scipy.linalg.expm`: it costs 1.6 ms a call here against 30 us, and the fit calls it
    at every evaluation."""
    A = np.array([[0.0, 1.0], [-1.0 / tp, -ts / tp]])
    B = np.array([0.0, k / tp])
    if float(np.abs(A).sum(axis=1).max()) * dt < 0.1:
        Ah, term = A * dt, np.eye(2)
        Ad, S0, S1 = np.eye(2), np.zeros((2, 2)), np.zeros((2, 2))
        for j in range(14):  # term = (A dt)^j / j!; error < 0.1^15 / 15!
            S0 += term * (dt / (j + 1))               # A^j dt^(j+1) / (j+1)!
            S1 += term * (dt * dt / ((j + 1) * (j + 2)))  # A^j dt^(j+2) / (j+2)!
            term = term @ Ah / (j + 1)
            Ad += term
        return Ad, S0 @ B, S1 @ B
    mu = -ts / (2.0 * tp)
    disc = mu * mu - 1.0 / tp
    if disc >= 0:  # real pair mu +- d, both < 0
        d = math.sqrt(disc)
        e1, e2 = math.exp((mu + d) * dt), math.exp((mu - d) * dt)
        c = 0.5 * (e1 + e2)  # e^(mu dt) cosh(d dt)
        sd = 0.5 * (e1 - e2) / d if d * dt > 1e-3 else \
            math.exp(mu * dt) * dt * (1.0 + (d * dt) ** 2 / 6.0)  # e^(mu dt) sinh(d dt)/d
    else:
        w = math.sqrt(-disc)
        e = math.exp(mu * dt)
        c, sd = e * math.cos(w * dt), e * math.sin(w * dt) / w
    Ad = c * np.eye(2) + sd * (A - mu * np.eye(2))
    Ainv = np.array([[-ts, -tp], [1.0, 0.0]])
    G0 = Ainv @ ((Ad - np.eye(2)) @ B)
    G1 = Ainv @ (G0 - dt * B)  # int_0^dt e^{Ar} (dt - r) dr B, by parts
    return Ad, G0, G1


def _free_response(Ad: np.ndarray, a: np.ndarray, X: np.ndarray, n: int) -> np.ndarray:
    """x of X[j+1] = Ad X[j] from X[0] = X, j = 0 .. n-1 (``a``: det(zI - Ad) in 1/z)."""
    from scipy import signal  # heavy: imported when used
    out = np.zeros(n)
    if n > 0:
        out[0] = X[0]
    if n > 1:
        out[1] = Ad[0, 0] * X[0] + Ad[0, 1] * X[1]
    if n > 2:
        zi = signal.lfiltic([1.0], a, [out[1], out[0]])
        out[2:] = signal.lfilter([1.0], a, np.zeros(n - 2), zi=zi)[0]
    return out


def _restarted_input(time: np.ndarray, u: np.ndarray, restarts: Sequence[int]
                     ) -> Tuple[np.ndarray, np.ndarray]:
    """u over each interval of the ``extrapolated`` model as the master makes it: the value
    ``v[n]`` at ``t_n`` and the slope ``w[n]``.  The line through the last two samples, except
    at the steps in ``restarts`` (:func:`~orchestration.engine.master.coupling.\
extrapolation_restarts`), where the master stepped with u held over two half steps and then
    drove the line through the values at ``t_n + h/2`` and ``t_n+1``
    (:meth:`~orchestration.engine.master.coupling.InputRates.step`); the value at the middle,
    which the record does not hold, is the cubic through the four nearest samples (after a
    jump of u itself: through the four from ``t_n`` on), an error of h^4 (d4u/dt4) / 128."""
    n = len(u)
    h = np.diff(time)
    v, w = _interval_input(time, u, "extrapolated")
    for j in restarts:
        if not 0 <= j < n - 1:
            continue
        after_jump = j >= 2 and is_jump(u[j - 2], u[j - 1], u[j])
        lo = min(max(j if after_jump else j - 1, 0), max(n - 4, 0))
        pts = range(lo, min(lo + 4, n))
        tm = time[j] + 0.5 * h[j]
        mid = 0.0
        for i in pts:  # Lagrange weights of the cubic at tm
            wi = 1.0
            for m in pts:
                if m != i:
                    wi *= (tm - time[m]) / (time[i] - time[m])
            mid += wi * u[i]
        v[j] = 2.0 * mid - u[j + 1]
        w[j] = 2.0 * (u[j + 1] - mid) / h[j]
    return v, w


def simulate_linear(time: np.ndarray, u: np.ndarray, k: float, tau_prod: float, tau_sum: float,
                    x0: float = 0.0, v0: float = 0.0, hold: str = "zoh",
                    restarts: Optional[Sequence[int]] = None) -> np.ndarray:
    """x at the sample times of k/(tau_prod s^2 + tau_sum s + 1) driven by u, from the state
    (x0, v0) at ``time[0]``, exactly for the input model ``hold`` (:data:`INPUT_HOLDS`):
    ``"zoh"`` (u[n] held over each sample interval, as the FMU receives it from the default
    coupling), ``"foh"`` (u linear from sample to sample) or ``"extrapolated"`` (u continues
    the line through the last two samples; the first interval is linear to the second
    sample).  ``restarts`` (``"extrapolated"`` only): the steps at which the master that made
    the record restarted its extrapolation (:func:`_restarted_input`)."""
    from scipy import signal  # heavy: imported when used
    _check_hold(hold)
    time = np.asarray(time, float)
    u = np.asarray(u, float)
    n = len(u)
    dts = np.diff(time)
    dt = float(np.median(dts))
    if restarts is not None and hold == "extrapolated" and n > 1:
        v, w = _restarted_input(time, u, restarts)
        if np.allclose(dts, dt, rtol=1e-6, atol=0):
            # X[n+1] = Ad X[n] + G0 v[n] + G1 w[n]: x = C (zI - Ad)^-1 (G0 V + G1 W)
            Ad, G0, G1 = _discretize(k, tau_prod, tau_sum, dt)
            a = np.array([1.0, -np.trace(Ad), np.linalg.det(Ad)])
            out = np.zeros(n)
            for Bv, q in ((G0, v), (G1, w)):
                b = np.array([0.0, Bv[0], Ad[0, 1] * Bv[1] - Ad[1, 1] * Bv[0]])
                out += signal.lfilter(b, a, np.append(q, 0.0))
            if x0 or v0:
                out += _free_response(Ad, a, np.array([x0, v0]), n)
            return out
        return _step_intervals(dts, v, w, k, tau_prod, tau_sum, x0, v0)
    u_before = 2.0 * u[0] - u[1] if n > 1 else u[0]  # u[-1] of "extrapolated"
    if np.allclose(dts, dt, rtol=1e-6, atol=0):
        Ad, G0, G1 = _discretize(k, tau_prod, tau_sum, dt)
        # X[n+1] = Ad X[n] + Bp u[n+1] + B0 u[n] + Bm u[n-1]
        zero = np.zeros(2)
        Bp, B0, Bm = {"zoh": (zero, G0, zero), "foh": (G1 / dt, G0 - G1 / dt, zero),
                      "extrapolated": (zero, G0 + G1 / dt, -G1 / dt)}[hold]

        def c(Bv):  # C adj(zI - Ad) Bv = c0 z + c1, C = [1, 0]
            return Bv[0], Ad[0, 1] * Bv[1] - Ad[1, 1] * Bv[0]

        cp, c0, cm = c(Bp), c(B0), c(Bm)
        a = np.array([1.0, -np.trace(Ad), np.linalg.det(Ad)])
        b = np.array([cp[0], cp[1] + c0[0], c0[1] + cm[0], cm[1]])
        out = signal.lfilter(b, a, u)
        # lfilter starts from rest with u[j < 0] = 0: that put Bp u[0] into the state at
        # time[0] and left Bm u[-1] out of the first step; free responses put both right
        X = np.array([x0, v0]) - Bp * u[0]
        if X.any():
            out += _free_response(Ad, a, X, n)
        if hold == "extrapolated" and n > 1 and u_before != 0.0:
            out[1:] += _free_response(Ad, a, Bm * u_before, n - 1)
        return out
    # non-uniform sampling: step the state with one exact map per interval
    if n < 2:
        return np.full(n, float(x0))
    v, w = _interval_input(time, u, hold)
    return _step_intervals(dts, v, w, k, tau_prod, tau_sum, x0, v0)


def _interval_input(time: np.ndarray, u: np.ndarray, hold: str
                    ) -> Tuple[np.ndarray, np.ndarray]:
    """u over each interval ``[t_n, t_n+1)`` of the model ``hold``: its value ``v[n]`` at
    ``t_n`` and its slope ``w[n]`` (``extrapolated``: linear to the second sample over the
    first interval)."""
    h = np.diff(time)
    w = np.zeros(len(u) - 1)
    if hold == "foh":
        w = (u[1:] - u[:-1]) / h
    elif hold == "extrapolated":
        w[0] = (u[1] - u[0]) / h[0]
        w[1:] = (u[1:-1] - u[:-2]) / h[:-1]
    return u[:-1].copy(), w


def _step_intervals(dts: np.ndarray, v: np.ndarray, w: np.ndarray, k: float, tau_prod: float,
                    tau_sum: float, x0: float, v0: float) -> np.ndarray:
    """x at the sample times for u = v[n] + w[n] (t - t_n) on each interval, from (x0, v0):
    one exact map per interval (:func:`_discretize`, cached by the interval's length)."""
    cache: Dict[float, Tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    X = np.array([x0, v0])
    out = np.empty(len(v) + 1)
    out[0] = x0
    for j, h in enumerate(dts):
        key = float(h)
        if key not in cache:
            cache[key] = _discretize(k, tau_prod, tau_sum, key)
        Ad, G0, G1 = cache[key]
        X = Ad @ X + G0 * v[j] + G1 * w[j]
        out[j + 1] = X[0]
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
    ci95: Dict[str, List[float]] = field(default_factory=dict)    # 95 % interval per parameter
    rel_ci95: Dict[str, float] = field(default_factory=dict)      # its half-width / value
    identified: Dict[str, bool] = field(default_factory=dict)     # rel_ci95 <= MAX_RELATIVE_CI
    condition_number: float = math.nan   # of the fit's Jacobian, in the fit's variables
    warnings: List[str] = field(default_factory=list)             # what the records cannot give
    input_holds: List[str] = field(default_factory=list)          # per record (INPUT_HOLDS)
    input_hold_sources: List[str] = field(default_factory=list)   # where that came from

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
                      "for the input model of each record (input_hold), initial state fitted",
            "input_hold": {rec: {"hold": h, "source": src} for rec, h, src in
                           zip(self.records, self.input_holds, self.input_hold_sources)},
            "identifiability": identifiability_json(
                self, "95 % intervals from the Jacobian at the optimum, (J^T J)^-1 s^2 with s "
                        "the larger of the fit's residual and the reference sensor noise "
                        f"({self.noise_reference * 100:g} % of each record's range); a "
                        "parameter is identified when the half-width is at most "
                        f"{MAX_RELATIVE_CI * 100:g} % of its value; the condition number is "
                        "that of the Jacobian in the fit's variables (log-parameters, initial "
                        "states relative to each record's range)",
            ),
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


def record_input_hold(record: Record, input_hold: Optional[str] = None) -> Tuple[str, str]:
    """The input model of ``record`` and where it comes from: ``input_hold`` when given (the
    command's ``--input-hold``), else what the record says (``meta["input_hold"]``, read by
    :func:`read_record` from the file beside the CSV), else :data:`DEFAULT_INPUT_HOLD`.

    Raises :class:`IdentificationError` when the record says its input was neither held nor
    linear between the samples (``meta["input_hold_unknown"]``, e.g. a run with the
    ``linear`` coupling, which holds an extrapolated value) and no ``input_hold`` is given."""
    if input_hold is not None:
        return _check_hold(input_hold), "given (--input-hold)"
    meta = record.meta if isinstance(record.meta, dict) else {}
    if meta.get("input_hold") in INPUT_HOLDS:
        return str(meta["input_hold"]), str(meta.get("input_hold_source", "the record"))
    if meta.get("input_hold_unknown"):
        raise IdentificationError(
            f"{record.name}: {meta['input_hold_unknown']}; say how u varies between the "
            f"samples with --input-hold zoh (held), foh (linear) or extrapolated (the line "
            f"through the last two samples)")
    return DEFAULT_INPUT_HOLD, ("assumed: the record does not say (u linear between the "
                                "samples; --input-hold zoh if it was held)")


#: the input model of a record that does not say: a measured drive is continuous, and linear
#: interpolation follows it to O(h^2) where a hold lags it by half a sample (a bias of
#: h K / (2 D) in D: 31 % at 1 ms for eq. 31); it is also the project's sine scenario's
DEFAULT_INPUT_HOLD = "foh"

#: a parameter whose 95 % interval is wider than this fraction of its value is reported as
#: not identified by the records (warning, and ``identified: false`` in the result)
MAX_RELATIVE_CI = 0.5

#: a condition number of the fit's Jacobian beyond this is reported (half the 16 digits of a
#: double: the least determined direction then moves the residual by less than 1e-8)
MAX_CONDITION = 1e8

#: the two-sided 95 % quantile of the normal distribution
_Z95 = 1.959963984540054


def normal_inverse(J: np.ndarray) -> np.ndarray:
    """``(J^T J)^-1`` of a fit's Jacobian, for its parameters' covariance: from the singular
    values of ``J`` with no cutoff (a zero one gives inf).  Not ``pinv(J^T J)``: its cutoff
    (1e-15 of the largest eigenvalue) drops exactly the direction a record cannot see and
    reports it as known; on the sine scenario's 1 Hz record of the paper plant, log tau_prod's
    singular value is 7e-10 of the largest, and pinv gave M +-40 % instead of +-5e7 %."""
    try:
        _, S, Vt = np.linalg.svd(J, full_matrices=False)
    except np.linalg.LinAlgError:  # pragma: no cover (NaN in J)
        return np.full((J.shape[1],) * 2, np.inf)
    with np.errstate(divide="ignore", over="ignore"):
        inv = np.where(S > 0, 1.0 / S ** 2, np.inf)
    lost = ~np.isfinite(inv)
    out = (Vt.T * np.where(lost, 0.0, inv)) @ Vt
    if lost.any():  # the parameters that a direction of no information reaches: unbounded
        reach = (Vt[lost] != 0).any(axis=0)
        out[np.ix_(reach, reach)] = np.inf
    return out


def identifiability_json(fit, note: str) -> Dict[str, object]:
    """The ``_meta.identifiability`` record of a fit (step or sine): its intervals, their
    half-widths, what is identified, the condition number, the warnings and ``note``, how
    the intervals were made."""
    return {"ci95": fit.ci95, "relative_ci95_half_width": fit.rel_ci95,
            "identified": fit.identified, "max_relative_ci95": MAX_RELATIVE_CI,
            "condition_number": fit.condition_number, "warnings": fit.warnings, "note": note}


def identifiability(values: Dict[str, float], ci: Dict[str, List[float]],
                    rel_ci: Dict[str, float], units: Dict[str, str], condition: float,
                    noise_reference: float, remedy: Dict[str, str],
                    skip: Sequence[str] = (), scale_of: Optional[Dict[str, str]] = None
                    ) -> Tuple[Dict[str, bool], List[str]]:
    """The rule of every ``identify`` method: which parameters the records identify, and the
    warnings (docs/identification.md).

    ``ci``: the 95 % interval of each parameter; ``rel_ci``: its half-width relative to the
    parameter (or to the scale ``scale_of[p]`` names, for a parameter whose value may be 0);
    ``condition``: of the fit's Jacobian in its own, relative variables.  A parameter is
    identified when ``rel_ci`` is at most :data:`MAX_RELATIVE_CI`; each one that is not (and
    not in ``skip``, a parameter fixed by the caller) gives a warning naming its value, its
    interval, the half-width and why (``remedy[p]``, else ``remedy[""]``); a condition number
    beyond :data:`MAX_CONDITION` gives one more (NaN: not computed).  Returns ``(identified, warnings)``."""
    scale_of = scale_of or {}
    identified = {p: bool(rel_ci[p] <= MAX_RELATIVE_CI) for p in rel_ci}
    warnings: List[str] = []
    for p, v in values.items():
        if p in skip or identified.get(p, True):
            continue
        of = f" of {scale_of[p]}" if p in scale_of else ""
        warnings.append(
            f"{p} = {v:.4g} {units[p]} is not identified by these records: its 95 % "
            f"interval is {ci[p][0]:.3g} to {ci[p][1]:.3g} {units[p]} (+-"
            f"{100 * rel_ci[p]:.3g} %{of}, beyond {100 * MAX_RELATIVE_CI:g} %) with "
            f"{100 * noise_reference:g} % sensor noise; {remedy.get(p, remedy.get('', ''))}")
    if not (math.isnan(condition) or condition <= MAX_CONDITION):  # nan: not computed
        warnings.append(f"the fit is ill-conditioned: condition number {condition:.3g} of its "
                        f"Jacobian (beyond {MAX_CONDITION:g}): two parameters change x alike, "
                        f"or some combination of them hardly changes it")
    return identified, warnings


def identify_linear(records: Sequence[Record], fix: Tuple[str, float] = ("T", PAPER_SCALE["T"]),
                    noise_reference: float = 0.005, input_hold: Optional[str] = None
                    ) -> LinearIdentification:
    """M, D, K, T of eq. 31 from records of any input (the paper's sines, a chirp, a step).

    Least squares of the exact-ZOH simulation of ``k/(tau_prod s^2 + tau_sum s + 1)`` (in
    log-parameters) plus each record's initial state (x0, v0), each record weighted by
    1/range(x).  Started from the best point of a grid over natural frequency and damping (with
    the gain and the initial states solved linearly at each point), so no prior is needed.
    ``fix = (name, value)`` sets the scale, see the module documentation.  ``input_hold``
    (``"zoh"`` or ``"foh"``) is how u varies between the samples of every record; ``None``: what
    each record says, else :data:`DEFAULT_INPUT_HOLD` (:func:`record_input_hold`).

    The result carries the 95 % interval of each parameter and the condition number of the
    fit, and a warning for each parameter that the records cannot give to within
    :data:`MAX_RELATIVE_CI` (:attr:`LinearIdentification.warnings`).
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
    holds = [record_input_hold(r, input_hold) for r in recs]
    # the steps where the master that made a record restarted its extrapolation (read_record)
    restarts = [r.meta.get("restarts") if h == "extrapolated" and isinstance(r.meta, dict)
                else None for r, (h, _) in zip(recs, holds)]
    ranges = []
    for r in recs:
        xr = float(np.ptp(r.x))
        if xr <= 0:
            raise IdentificationError(f"{r.name}: no response: x is constant ({r.x[0]!r} m)")
        ranges.append(xr)
    dt_min = min(float(np.min(np.diff(r.time))) for r in recs)
    t_max = max(float(r.time[-1] - r.time[0]) for r in recs)

    def basis(tp, ts, r, hold, rs):
        """Responses for k=1, x0=1, v0=1 (columns)."""
        f = simulate_linear(r.time, r.u, 1.0, tp, ts, hold=hold, restarts=rs)
        z = np.zeros_like(r.u)
        fx = simulate_linear(r.time, z, 1.0, tp, ts, x0=1.0, hold=hold, restarts=rs)
        fv = simulate_linear(r.time, z, 1.0, tp, ts, v0=1.0, hold=hold, restarts=rs)
        return f, fx, fv

    # ---- grid start over natural frequency and damping
    w_lo, w_hi = 2 * math.pi / (10 * t_max), 0.5 * math.pi / dt_min
    best = None
    for wn in np.geomspace(w_lo, w_hi, 40):
        for zeta in (0.05, 0.15, 0.35, 0.7, 1.0, 2.0, 5.0):
            tp, ts = 1.0 / wn ** 2, 2 * zeta / wn
            blocks = []
            for j, r in enumerate(recs):
                f, fx, fv = basis(tp, ts, r, holds[j][0], restarts[j])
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
            out.append((simulate_linear(r.time, r.u, k, tp, ts, x0, v0, holds[j][0],
                                        restarts[j]) - r.x) / ranges[j])
        return np.concatenate(out)

    q0 = np.concatenate([np.zeros(3), np.ravel([[ics0[2 * j], ics0[2 * j + 1] / wn0]
                                                 for j in range(len(recs))])])
    sol = optimize.least_squares(res, q0, method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15,
                                 gtol=1e-15, max_nfev=2000)
    k, ts, tp, ics = unpack(sol.x)
    r_all = sol.fun
    J = sol.jac
    dof = max(len(r_all) - len(sol.x), 1)
    JtJ_inv = normal_inverse(J)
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
    # condition number of the Jacobian in the fit's own variables (log-parameters: relative
    # changes; initial states relative to each record's range): large when a parameter
    # hardly changes x (M at 1 Hz) or when two change it alike
    with np.errstate(all="ignore"):
        cond = float(np.linalg.cond(J)) if np.all(np.isfinite(J)) else math.inf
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
    rs, rs_ref = rel(cov), rel(cov_ref)
    values = {**scaled, "k": float(k), "tau_sum": float(ts), "tau_prod": float(tp)}
    # the 95 % interval of each parameter: from the fit's residual, or from the reference
    # sensor noise where the record is cleaner than that (a noise-free record is not evidence
    # that a real sensor would identify the parameter); the fit is in log-parameters, so the
    # interval is value * exp(+-1.96 sigma)
    sigma = {p: max(rs[p], rs_ref[p]) if all(map(math.isfinite, (rs[p], rs_ref[p])))
             else math.inf for p in rs}
    ci = {p: [values[p] * math.exp(-min(_Z95 * sg, 700.0)),
              values[p] * math.exp(min(_Z95 * sg, 700.0))] for p, sg in sigma.items()}
    rel_ci = {p: _Z95 * sg for p, sg in sigma.items()}  # relative half-width, linearized
    identified, warnings = identifiability(
        {p: values[p] for p in ("M", "D", "K", "T")}, ci, rel_ci, _UNITS, cond, noise_reference,
        {"": "a record that excites the dynamics (a chirp or a step through the resonance) "
             "identifies it"}, skip=(name,))
    return LinearIdentification(
        k=float(k), tau_prod=float(tp), tau_sum=float(ts), **scaled, fixed=(name, float(value)),
        rel_std=rs, rel_std_at_noise=rs_ref, correlation=corr,
        ci95=ci, rel_ci95=rel_ci, identified=identified, condition_number=cond,
        warnings=warnings, input_holds=[h for h, _ in holds],
        input_hold_sources=[src for _, src in holds],
        residual_rms=res_rms, residual_rel=res_rel, records=[r.name for r in recs],
        initial_states=[(float(ics[2 * j] * ranges[j]), float(ics[2 * j + 1] * ranges[j] * wn0))
                        for j in range(len(recs))],
        noise_reference=noise_reference)
