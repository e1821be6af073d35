"""The algorithm interface and the registry of algorithms."""
from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from typing import Any, Dict, List, Optional, Type, Union

from orchestration.engine.master.coupling import (Coupling, Sweep, coupling_argument,
                                                  make_coupling)
from orchestration.engine.master.execution import Execution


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
    with a :class:`~orchestration.engine.master.coupling.Coupling` of the inputs.

    Parameters
    ----------
    coupling : Coupling, str or None
        How the inputs are held over a step (see :func:`~orchestration.engine.master.coupling.make_coupling`);
        default the zero-order hold.
    extrapolation, input_rates
        Deprecated (a :class:`DeprecationWarning`): the older spelling of ``coupling``
        (``extrapolation="linear", input_rates=True`` is ``coupling="linear+rates"``).
    """

    def __init__(self, coupling: Union[None, str, Coupling] = None, *,
                 extrapolation: Optional[str] = None, input_rates: bool = False):
        self.coupling = make_coupling(coupling_argument(
            coupling, extrapolation, input_rates, where=type(self).__name__))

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


def _value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return float(text)
    except ValueError:
        return text


def parse_options(spec: str, what: str) -> Dict[str, Any]:
    """``"key=value,key=value"`` as a dict (numbers as float, true/false as bool)."""
    out: Dict[str, Any] = {}
    for item in spec.split(","):
        key, eq, value = item.partition("=")
        key, value = key.strip().replace("-", "_"), value.strip()
        if not eq or not key or not value:
            raise ValueError(f"{what}: option {item.strip()!r} is not key=value")
        if key in out:
            raise ValueError(f"{what}: option {key!r} given twice")
        out[key] = _value(value)
    return out


def algorithm_spec(name: str, **options: Any) -> str:
    """The spec string of :func:`make_algorithm` for ``name`` with ``options`` (None left out)."""
    items = [f"{k}={v!r}" if isinstance(v, float) else f"{k}={v}"
             for k, v in options.items() if v is not None and v is not False]
    return name + (":" + ",".join(items) if items else "")


def make_algorithm(algorithm: Union[str, Algorithm], **options: Any) -> Algorithm:
    """An algorithm from its name in :data:`ALGORITHMS` (with ``options``), or as given.

    Parameters
    ----------
    algorithm : str or Algorithm
        A name (``"gauss-seidel"``, ``"jacobi"``, ...; ``_`` for ``-`` and case do not matter),
        optionally with options as ``NAME:key=value,key=value`` (a spec that a command line,
        a worker process or an SSP annotation can carry: ``"variable-step:tolerance=1e-4"``,
        ``"gauss-seidel:coupling=linear+rates,order=feedthrough"``), or an instance, returned
        as it is.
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
    key, _, spec = str(algorithm).partition(":")
    key = key.strip().lower().replace("_", "-")
    key = _ALIASES.get(key, key)
    if spec.strip():
        parsed = parse_options(spec, f"algorithm {algorithm!r}")
        clash = sorted(set(parsed) & set(options))
        if clash:
            raise ValueError(f"algorithm {algorithm!r}: {', '.join(clash)} given twice")
        options = {**parsed, **options}
    try:
        cls = ALGORITHMS[key]
    except KeyError:
        raise ValueError(f"unknown algorithm {algorithm!r}; known: {', '.join(ALGORITHMS)}"
                         ) from None
    known = algorithm_options(cls)
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(f"algorithm {key!r} takes no option {', '.join(map(repr, unknown))} "
                         f"(its options: {', '.join(known) or 'none'})")
    return cls(**options)


def algorithm_options(cls: Type[Algorithm]) -> List[str]:
    """The keyword options of an algorithm class."""
    params = inspect.signature(cls.__init__).parameters.values()
    return [p.name for p in params if p.name != "self"
            and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
