"""The co-simulation master, one module per role (as libcosim keeps them apart).

* :mod:`~orchestration.engine.master.factory` -- where the slaves come from (:class:`FMUFactory`; the
  tests pass factories of mock slaves the same way);
* :mod:`~orchestration.engine.master.execution` -- :class:`Execution` owns the instances of a
  :class:`~orchestration.engine.system.System`, initializes them, transfers values along the
  connections (precompiled :class:`TransferPlan`) and frees them on every path;
* :mod:`~orchestration.engine.master.algorithms` -- how an execution advances: :class:`GaussSeidel`
  (default), :class:`Jacobi`, :class:`JacobiSingleTransfer`, :class:`RefinedStep`,
  :class:`VariableStep`, one module
  each, registered in :data:`ALGORITHMS`; an algorithm's ``step`` returns the step it took;
* :mod:`~orchestration.engine.master.coupling` -- how the inputs are held over a step
  (:class:`ZeroOrderHold`, :class:`Extrapolation`, :class:`FirstOrderHold`), a strategy any
  sweep algorithm takes;
* :mod:`~orchestration.engine.master.events` -- source edges, delays and breakpoints, with the
  catalogue's roles injected (:data:`ROLES`);
* :mod:`~orchestration.engine.master.observers` -- :class:`ArrayRecorder`, :class:`CSVRecorder`,
  :class:`Guard`;
* :mod:`~orchestration.engine.master.result` -- :class:`Result`, :func:`read_csv`;
* :mod:`~orchestration.engine.master.simulation` -- :func:`simulate` puts the pieces together, with the
  provenance of the run; :func:`check_system`.

The communication points are ``t_n = start + n*h`` (never accumulated).
"""
from orchestration.engine.master.algorithms import (ALGORITHMS, Algorithm, GaussSeidel, Jacobi,
                                             JacobiSingleTransfer, RefinedStep, SweepAlgorithm,
                                             VariableStep,
                                             algorithm_summaries, make_algorithm, register)
from orchestration.engine.master.algorithms.base import algorithm_spec
from orchestration.engine.master.coupling import (COUPLINGS, EXTRAPOLATIONS, Coupling, Extrapolation,
                                           FirstOrderHold, InputExtrapolator, InputRates, Sweep,
                                           ZeroOrderHold, extrapolation_degree, is_jump,
                                           lagrange_weights, make_coupling)
from orchestration.engine.master.events import (ROLES, EventRoles, breakpoints, event_delays,
                                         exact_delay_order, source_edges)
from orchestration.engine.master.execution import Execution, TransferPlan
from orchestration.engine.master.factory import (DEFAULT_FMU_DIR, FMUFactory, SharedFMUFactory,
                                          shared_factory)
from orchestration.engine.master.observers import (ArrayRecorder, CSVRecorder, Guard, Observer,
                                            Unstable)
from orchestration.engine.master.result import Result, read_csv
from orchestration.engine.master.simulation import check_system, package_versions, simulate

__all__ = [
    "simulate", "check_system", "Result", "Execution", "Algorithm", "GaussSeidel", "Jacobi",
    "VariableStep", "InputExtrapolator", "InputRates", "ALGORITHMS",
    "FMUFactory", "Observer", "ArrayRecorder", "CSVRecorder", "Guard", "Unstable",
    "DEFAULT_FMU_DIR", "package_versions", "read_csv",
    # also part of the API
    "JacobiSingleTransfer", "RefinedStep", "SweepAlgorithm", "algorithm_summaries", "algorithm_spec",
    "make_algorithm",
    "register", "COUPLINGS", "EXTRAPOLATIONS", "Coupling", "Extrapolation", "FirstOrderHold",
    "Sweep", "ZeroOrderHold", "extrapolation_degree", "is_jump", "lagrange_weights",
    "make_coupling", "ROLES", "EventRoles", "breakpoints", "event_delays",
    "exact_delay_order", "source_edges", "TransferPlan", "SharedFMUFactory", "shared_factory",
]
