"""What a scenario is: a figure of the paper as data (:class:`Scenario`), its runs (:class:`Run`)
and the choices the paper leaves open (:class:`Choice`).

The paper's scenarios themselves are in :mod:`orchestration.paper.scenarios`; the runner
(:mod:`orchestration.tools.runner`) runs and measures them and the report (:mod:`orchestration.tools.report`)
lays them out, through the hooks a scenario carries (``explain``, ``analysis``, ``summary``,
``extra_metrics``, the plot's settings).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple, Union

import numpy as np

from orchestration.paper.metrics import EventWindow
from orchestration.engine.system import System

__all__ = ["UNIT", "Choice", "Run", "Scenario"]

#: one paper unit (set-point step, disturbance amplitude) in metres
UNIT = 1e-6


@dataclass(frozen=True)
class Choice:
    """A choice the paper leaves open: what we took (``value``) and why."""

    key: str
    value: str
    why: str


@dataclass(frozen=True)
class Run:
    """One run of a scenario: a name (as in the scenario table of the README), the function
    that makes its diagram, and its own stop time and step where they differ from the
    scenario's (the hysteresis loops: two periods of each frequency)."""

    name: str
    build: Callable[[], System]
    note: str = ""
    stop_time: Optional[float] = None  # [s], None: the scenario's
    step: Optional[float] = None       # [s], None: the scenario's
    #: window name -> the value [m] this run's output converges to there, where the run has
    #: no integral action and that is not the set point (the analytic steady state of its
    #: reference); the other windows keep the scenario's centre
    converges_to: Optional[Mapping[str, float]] = None
    #: the run's coupling where it differs from the scenario's (None: the scenario's): the
    #: compensation scenario's PID loops, which a quadratic extrapolation makes unstable
    coupling: Optional[str] = None


@dataclass
class Scenario:
    """One figure of the paper: its runs, how they are measured, what the paper says, the
    choices it leaves open, and how the report explains and shows them."""

    id: str
    title: str
    paper: str                      # section / figure
    stop_time: float
    step: float
    runs: List[Run]
    windows: List[EventWindow]
    primary: str                    # window whose metrics are the top-level ones
    paper_numbers: Dict[str, Dict[str, object]]
    paper_claim: str
    choices: List[Choice] = field(default_factory=list)
    guard_bound: float = 50 * UNIT  # |output.y| beyond this stops the run (unstable)
    quiet_from: float = 0.0         # start of the tail used by the growth test
    #: the shortest tail [s] whose rate the growth test trusts; None: the scenario's own
    #: (``stop_time - quiet_from``, the length chosen so that a slow oscillation shows)
    min_tail: Optional[float] = None
    growth_test: bool = True        # False for a stationary random disturbance (fig12)
    events: List[float] = field(default_factory=list)  # times marked on the plot
    #: ``explain(metrics, facts)``: the report's lines on the differences with the paper, from
    #: this run's metrics (run name -> metrics) and the facts of the analyses
    explain: Optional[Callable[[Mapping[str, Mapping[str, Any]], Mapping[str, Any]],
                               List[str]]] = None
    #: ``analysis()``: the facts from the references that ``explain`` quotes
    #: (``{"delay_margins": {...}, "alternatives": {...}, ...}``)
    analysis: Optional[Callable[[], Dict[str, Any]]] = None
    #: ``summary(paper_numbers, metrics, reference)``: the paper, co-simulation and reference
    #: cells of a run in the report's summary (default: settling time and overshoot)
    summary: Optional[Callable[[Mapping[str, Any], Mapping[str, Any], Mapping[str, Any]],
                               Tuple[str, str, str]]] = None
    #: ``extra_metrics(t, y)``: metrics of this scenario beyond the windows' (merged into
    #: :func:`orchestration.tools.runner.measure`'s)
    extra_metrics: Optional[Callable[[np.ndarray, np.ndarray], Dict[str, Any]]] = None
    plot: str = "output"            # "output": y against time; "loops": x against u
    time_unit: Tuple[float, str] = (1.0, "s")  # the plot's time axis: seconds per unit, name
    ylabel: str = "measured output y [um]"
    #: ``run_metrics(run, system, result, again)`` -> dict: metrics of a run that need the
    #: co-simulation result itself; ``again(overrides)`` co-simulates the same system with
    #: other parameters (issue 14: the run with hysteresis off)
    run_metrics: Optional[Callable] = None
    #: ``plot_fn(scenario, runs, out_dir)`` -> PNG path: a plot of the scenario's own
    plot_fn: Optional[Callable] = None
    #: part of ``reproduce``'s default set
    in_reproduce: bool = True
    #: ``reproduce``'s communication step [s] for this closed loop (a number, or per run with
    #: ``"*"`` for the others; None: the scenario's own step): the largest of 20, 12.5 and
    #: 10 ms at which every run agrees with its monolithic reference with a margin
    #: (docs/performance.md section 5b)
    reproduce_step: Union[None, float, Dict[str, float]] = None
    #: the plot adds a spectrum panel beside the time plot (fig12: the difference of a noise
    #: rejection is in the spectrum)
    spectrum_panel: bool = False
    #: the window whose final value is the paper's ``final_value`` (None: the run's end)
    final_value_window: Optional[str] = None
    #: the coupling of the runs when none is chosen (a name of
    #: :data:`orchestration.engine.master.COUPLINGS`; None: the algorithm's default, the zero-order
    #: hold): ``"linear+rates"`` for the open-loop sines, whose input the first-order hold
    #: follows to O(h^2) where the hold lags it by h/2
    coupling: Optional[str] = None

    def run(self, name: str) -> Run:
        for r in self.runs:
            if r.name == name:
                return r
        raise KeyError(f"scenario {self.id} has no run {name!r} "
                       f"(its runs: {', '.join(r.name for r in self.runs)})")

    @property
    def run_names(self) -> List[str]:
        return [r.name for r in self.runs]

    def stop_of(self, run: str) -> float:
        """The stop time of ``run`` [s]: its own, else the scenario's."""
        r = self.run(run)
        return float(self.stop_time if r.stop_time is None else r.stop_time)

    def coupling_of(self, run: Optional[str] = None) -> Optional[str]:
        """The coupling of ``run`` when none is chosen: its own, else the scenario's."""
        own = self.run(run).coupling if run is not None else None
        return self.coupling if own is None else own

    def step_of(self, run: str) -> float:
        """The communication step of ``run`` [s]: its own, else the scenario's."""
        r = self.run(run)
        return float(self.step if r.step is None else r.step)

    def system(self, run: str, overrides: Optional[Mapping[str, object]] = None) -> System:
        sys_ = self.run(run).build()
        sys_.name = f"{self.id}_{run}"
        if overrides:
            sys_ = sys_.with_parameters(overrides)
        return sys_

    @property
    def tail(self) -> float:
        """The shortest tail [s] whose growth rate decides stability (:attr:`min_tail`)."""
        return float(self.stop_time - self.quiet_from if self.min_tail is None
                     else self.min_tail)

    def windows_of(self, run: Optional[str] = None) -> List[EventWindow]:
        """The event windows as ``run`` is measured (its own :attr:`Run.converges_to`)."""
        conv = self.run(run).converges_to if run is not None else None
        if not conv:
            return list(self.windows)
        return [replace(w, converges_to=float(conv[w.name])) if w.name in conv else w
                for w in self.windows]

    def window(self, name: str) -> EventWindow:
        for w in self.windows:
            if w.name == name:
                return w
        raise KeyError(f"scenario {self.id} has no window {name!r} "
                       f"(its windows: {', '.join(w.name for w in self.windows)})")
