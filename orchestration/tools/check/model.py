"""The spec format as a typed model: systems, assertions, windows, what a bound requires."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple
from orchestration.paper.metrics import EventWindow

__all__ = ["METRICS", "Window", "Requires", "SystemSpec", "Assertion", "Spec"]

#: the metrics an assertion can bound: name -> (unit, what)
METRICS: Dict[str, Tuple[str, str]] = {
    "settling_time": ("s", "absolute time after which the output stays in the window's band "
                           "(2 % of the event size) around the value the loop converges to "
                           "(the window's set point 'target', or its 'converges_to')"),
    "overshoot": ("%", "largest excursion beyond the value the loop converges to, percent of "
                       "the event size"),
    "iae": ("m s", "integral of |y - r| over the window, r the window's set point"),
    "rms": ("m", "root mean square of y - r over the window"),
    "final_value": ("m", "the output at the end of the window"),
    "max_error": ("m", "max |y - r| over the window, r the window's set point"),
    "max_reference_diff": ("m", "max |y - y_ref| over the window, y_ref the monolithic "
                                "reference of the same diagram"),
    "stable": ("", "the run's stability verdict (guard, finite output, non-growing tail)"),
}

_WINDOW_KINDS = ("step", "disturbance", "noise")
_DEFAULT_OUTPUT = "output.y"


#: An event window ``[start, end)``: the metrics' own
#: :class:`orchestration.paper.metrics.EventWindow` (``kind`` step / disturbance / noise,
#: ``size`` the disturbance amplitude [m], ``target`` the set point [m], ``tol`` the settling
#: band as a fraction of the event size, ``converges_to`` [m] what the output converges to
#: when it is not the set point), so that a spec's window is measured as a scenario's is.
Window = EventWindow


@dataclass(frozen=True)
class Requires:
    """What an assertion's bound was written for: the largest communication step [s] and the
    master algorithms at which it is expected to hold."""

    max_step: Optional[float] = None
    algorithms: Optional[Tuple[str, ...]] = None


@dataclass
class SystemSpec:
    """One system of a spec: a scenario run (``scenario``, ``run``, ``set``; ``set`` holds the
    values of the ``params`` file too, ``params`` names them) or an SSP file (``ssp``).
    ``step``, ``stop`` and ``algorithm`` default to the spec's, then to the scenario's (or the
    SSP file's experiment).  ``output`` is the signal the metrics measure; ``windows`` the
    event windows (a scenario's own, plus or replaced by these by name); ``primary`` the
    default window; ``quiet_from`` the start of the growth test's tail, ``min_tail`` [s] the
    shortest tail whose rate decides ``stable`` (a scenario's own tail by default)."""

    name: str
    scenario: Optional[str] = None
    run: Optional[str] = None
    ssp: Optional[str] = None
    set: Dict[str, Any] = field(default_factory=dict)
    params: Tuple[str, ...] = ()
    step: Optional[float] = None
    stop: Optional[float] = None
    algorithm: str = "gauss-seidel"
    output: str = _DEFAULT_OUTPUT
    windows: Dict[str, Window] = field(default_factory=dict)
    primary: Optional[str] = None
    quiet_from: float = 0.0
    min_tail: float = 0.0
    growth_test: bool = True
    guard: Optional[float] = None
    recorded: Tuple[str, ...] = ()
    units: Dict[str, str] = field(default_factory=dict)
    line: Optional[int] = None


@dataclass
class Assertion:
    """One assertion.  ``kind``: ``"metric"`` (``metric`` in ``window`` of ``system``, bounded
    by ``min``/``max``/``equals``), ``"signal"`` (``signal`` over the time span ``span``
    bounded by ``min``/``max``/``abs_max``), ``"tracking"`` (max |signal - expected| at the
    times of the CSV ``expected`` within ``tolerance``) or ``"order"`` (``metric`` strictly
    increasing along ``systems``)."""

    name: str
    kind: str
    systems: Tuple[str, ...]
    metric: Optional[str] = None
    window: Optional[str] = None
    signal: Optional[str] = None
    span: Optional[Tuple[float, float]] = None
    min: Optional[float] = None
    max: Optional[float] = None
    abs_max: Optional[float] = None
    equals: Optional[bool] = None
    expected: Optional[str] = None
    column: Optional[str] = None
    tolerance: Optional[float] = None
    requires: Requires = field(default_factory=Requires)
    signal_unit: str = ""
    line: Optional[int] = None

    @property
    def system(self) -> str:
        return self.systems[0]

    def bound_text(self) -> str:
        unit = self.unit()
        u = f" {unit}" if unit else ""
        if self.kind == "order":
            return f"{self.metric} increasing along {' < '.join(self.systems)}"
        if self.kind == "tracking":
            return f"<= {self.tolerance:.6g}{u}"
        if self.equals is not None:
            return f"== {str(self.equals).lower()}"
        parts = []
        if self.min is not None:
            parts.append(f">= {self.min:.6g}{u}")
        if self.max is not None:
            parts.append(f"<= {self.max:.6g}{u}")
        if self.abs_max is not None:
            parts.append(f"|.| <= {self.abs_max:.6g}{u}")
        return ", ".join(parts)

    def unit(self) -> str:
        if self.metric is not None:
            return METRICS[self.metric][0]
        return self.signal_unit

    def signals(self) -> List[str]:
        return [self.signal] if self.signal else []


@dataclass
class Spec:
    """A whole spec file: where it is, the FMU folder, its systems and assertions."""

    path: Path
    fmu_dir: Path
    systems: Dict[str, SystemSpec]
    assertions: List[Assertion]
    #: what the validator warns of (a stop time that cuts a window or the quiet tail)
    warnings: List[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.path.stem
