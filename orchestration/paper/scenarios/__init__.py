"""The experiments of the paper's section 5 as data: scenarios, runs, windows, paper numbers.

A :class:`Scenario` holds the runs of one figure (each run is a
:class:`~orchestration.engine.system.System` made by :mod:`orchestration.paper.diagrams`), its stop time and
default communication step, the event windows the metrics are measured in, the numbers the
paper quotes, and every choice the paper leaves open (:class:`Choice`), so that the report can
name them.  Nothing here is tuned to the paper's numbers: each choice is argued from the paper's
text or from a named design rule, and its consequence is reported whatever it is.

Beside its definition each scenario carries what the report says of it: ``explain`` (the
differences with the paper, from the run's metrics), ``analysis`` (the facts from the references
that the explanation quotes), ``summary`` (its cells of the summary table, when settling time and
overshoot are not the point) and ``extra_metrics``; :mod:`orchestration.tools.report` only lays them
out.  A scenario is one module of this package (``fig11.py``: a function ``scenario()``
returning its :class:`Scenario`, and ``SCENARIO``), listed once in :data:`SCENARIOS`; what the
scenarios share (the plant model, the choices, the loop helpers) is in ``common.py``.

Units: the paper plots normalized units (a unit set-point step, a unit disturbance).  Here one
paper unit is :data:`UNIT` = 1 um = 1e-6 m, within the actuator's 30 um travel (Table 1), and the
plots are in um.  The loops are linear but for the Dahl hysteresis, whose force is 8.2e-4 of
the spring force at fig7's 21 um and about 4e-5 at 1 um (the ratio grows as x, eq. 25): the
choice of unit does not change the normalized responses.
"""
from __future__ import annotations

from typing import Dict

from orchestration.paper.scenario import UNIT, Choice, Run, Scenario
from orchestration.paper.scenarios import (fig7, fig11, fig12, fig13, fig14, fig15, fig16, fig17,
                                           compensation, hysteresis, readings, sine)
from orchestration.paper.scenarios.common import *  # noqa: F401,F403
from orchestration.paper.scenarios.common import __all__ as _common

__all__ = ["Choice", "Run", "Scenario", "SCENARIOS", "get", *_common]

_PAPER = (fig7.SCENARIO, fig11.SCENARIO, fig12.SCENARIO, fig13.SCENARIO, fig14.SCENARIO,
          fig15.SCENARIO, fig16.SCENARIO, fig17.SCENARIO, sine.SCENARIO)
#: the hysteresis scenario and the realistic-actuator copies of fig11, fig13 and fig17, made from
#: the main runs only (a copy has no reading runs)
_hysteresis = hysteresis.scenarios({s.id: s for s in _PAPER})

#: every scenario by id: the paper's figures in order, each with its reading runs after its main
#: runs (readings.py), the sine tests, then the scenarios beyond the paper and the
#: realistic-actuator copies (hysteresis.py).  Each module makes its own scenarios; none
#: changes another's.
SCENARIOS: Dict[str, Scenario] = {s.id: s for s in (
    *readings.with_readings(_PAPER), *_hysteresis[:1], compensation.SCENARIO, *_hysteresis[1:])}


def get(scenario_id: str) -> Scenario:
    """The scenario ``scenario_id``.

    Parameters
    ----------
    scenario_id : str
        One of :data:`SCENARIOS` (``"fig7"``, ``"fig11"``, ...).

    Returns
    -------
    Scenario

    Raises
    ------
    KeyError
        For an unknown id (the message lists the scenarios).
    """
    try:
        return SCENARIOS[scenario_id]
    except KeyError:
        raise KeyError(f"unknown scenario {scenario_id!r}; the scenarios are "
                       f"{', '.join(SCENARIOS)}") from None


