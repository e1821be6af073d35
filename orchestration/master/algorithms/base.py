"""The algorithm interface and the registry of algorithms."""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Callable, Dict, List, Optional, Sequence, Type, Union

from orchestration.master.coupling import Coupling, Sweep, ZeroOrderHold, make_coupling
from orchestration.master.execution import Execution


class Algorithm(ABC):
    """Advances an execution in time; it chooses its own steps.

    :meth:`prepare` is called once after initialization (precompute what the loop needs).
    :meth:`step` is asked to go from ``t`` to the next communication point ``t + h``, and
    returns the step it took (``h`` for a fixed-step algorithm; a variable-step one chooses
    its substeps within it).  It must leave the inputs and outputs consistent at the time it
    reached (usually by ending with a propagation).
    """

    #: the name in :data:`ALGORITHMS` and the provenance
    name: str = "?"
    #: one line for ``--help``
    summary: str = ""

    @abstractmethod
    def prepare(self, execution: Execution) -> None:
        """Bind to a prepared ``execution`` (instantiated and initialized)."""

    @abstractmethod
    def step(self, t: float, h: float) -> float:
        """Advance from ``t`` by at most ``h`` [s]; return the step taken [s]."""

    def describe(self) -> Dict[str, Any]:
        """What the provenance records of the algorithm."""
        return {"name": self.name}


class SweepAlgorithm(Algorithm):
    """An algorithm that steps every instance once per step in an order (a :class:`Sweep`),
    with a :class:`~orchestration.master.coupling.Coupling` of the inputs.

    Parameters
    ----------
    coupling : Coupling, str or None
        How the inputs are held over a step (see :func:`~orchestration.master.coupling.make_coupling`);
        default the zero-order hold.
    extrapolation, input_rates
        The same, by the older keywords (``extrapolation="linear", input_rates=True`` is
        ``coupling="linear+rates"``).
    """

    def __init__(self, coupling: Union[None, str, Coupling] = None, *,
                 extrapolation: Optional[str] = None, input_rates: bool = False):
        self.coupling = make_coupling(coupling, extrapolation=extrapolation,
                                      input_rates=input_rates)

    @abstractmethod
    def sweep(self, execution: Execution) -> Sweep:
        """The order of the instances and the connections passed on within a step."""

    def prepare(self, execution: Execution) -> None:
        self.execution = execution
        self._sweep = self.sweep(execution)
        self.order = self._sweep.order
        self._step = self.coupling.bind(self._sweep)

    def step(self, t: float, h: float) -> float:
        self._step(t, h)
        return h

    def _describe_coupling(self, target_values: str, target_rates: str,
                           backward: bool) -> Dict[str, Any]:
        out: Dict[str, Any] = {"coupling": self.coupling.name}
        ext = getattr(self.coupling, "extrapolator", None)
        if ext is not None:
            details = dict(ext.describe(), target=target_values)
            if backward:
                cons = self.execution.system.connections
                details["backward"] = [str(cons[i]) for i in self._sweep.backward]
            rates = getattr(self.coupling, "rates", None)
            if rates is not None:
                details.update(rates.describe(), target=target_rates)
            out["extrapolation"] = details
        return out


#: the algorithms by name (:func:`register`); each class has a one-line ``summary``
ALGORITHMS: Dict[str, Type[Algorithm]] = {}

_ALIASES = {"gaussseidel": "gauss-seidel", "gs": "gauss-seidel"}


def register(cls: Type[Algorithm]) -> Type[Algorithm]:
    """Class decorator: add ``cls`` to :data:`ALGORITHMS` under ``cls.name``."""
    if not cls.summary:
        raise ValueError(f"algorithm {cls.name!r} needs a one-line summary")
    ALGORITHMS[cls.name] = cls
    return cls


def algorithm_summaries() -> Dict[str, str]:
    """name -> one line, for ``--help``."""
    return {name: cls.summary for name, cls in ALGORITHMS.items()}


def make_algorithm(algorithm: Union[str, Algorithm], **options: Any) -> Algorithm:
    """An algorithm from its name in :data:`ALGORITHMS` (with ``options``), or as given.

    Parameters
    ----------
    algorithm : str or Algorithm
        A name (``"gauss-seidel"``, ``"jacobi"``, ...; ``_`` for ``-`` and case do not matter)
        or an instance, returned as it is.
    **options
        Keyword arguments of the algorithm's class (only with a name).

    Returns
    -------
    Algorithm

    Raises
    ------
    ValueError
        For an unknown name, or options the algorithm does not take.
    """
    if isinstance(algorithm, Algorithm):
        if options:
            raise ValueError(f"options {sorted(options)} are for an algorithm given by name; "
                             f"pass them to {type(algorithm).__name__}(...) instead")
        return algorithm
    key = str(algorithm).lower().replace("_", "-")
    key = _ALIASES.get(key, key)
    try:
        cls = ALGORITHMS[key]
    except KeyError:
        raise ValueError(f"unknown algorithm {algorithm!r}; known: {', '.join(ALGORITHMS)}"
                         ) from None
    try:
        return cls(**options)
    except TypeError as exc:
        raise ValueError(f"algorithm {key!r}: {exc}") from None
