"""The FMU catalogue: one record per FMU, from which every table that knows an FMU derives.

A record says what the rest of the project needs to know of one FMU besides what its
modelDescription says: the script it is built from (:mod:`orchestration.components.build`), its role in the
paper's diagrams and the extra outputs recorded when it is the controller
(:mod:`orchestration.paper.diagrams`), the parameter that holds the delay its model assumes (the
sweeps' mismatch maps, :mod:`orchestration.tools.sweep`), what it means to the master's event logic
(:func:`register_event_roles`) and the function of :mod:`orchestration.paper.references` that is its linear
reference model.

Adding a controller FMU is one record here (see docs/architecture.md for the other files).

The module imports nothing of the engine, so that every layer may import it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Tuple
from pza_fmu_src.core.signals import Waveform

__all__ = ["Entry", "ENTRIES", "CATALOGUE", "get", "models", "scripts", "model_for_role",
           "controllers", "controller_extra_outputs", "model_delay_parameters",
           "register_event_roles", "signal_source_edges"]

#: the roles a catalogue FMU plays in the paper's diagrams (instance names in docs/architecture.md)
ROLES = ("plant", "delay", "controller", "source", "sum", "compensator")
#: what an FMU means to the master's event logic
EVENT_ROLES = (None, "source", "transport-delay", "replay")


@dataclass(frozen=True)
class Entry:
    """What the project knows of one FMU beyond its modelDescription.

    Parameters
    ----------
    model : str
        The FMU's modelName (also ``<model>.fmu``).
    script : str
        The file in ``pza_fmu_src`` that defines its ``Fmi2Slave`` subclass.
    role : str
        Its role in the paper's diagrams, one of :data:`ROLES`.
    kind : str, optional
        For a controller: the name a scenario gives its loop (``"MIMC"``, ``"SP-MIMC"``, ...).
    extra_outputs : tuple of str
        Outputs recorded besides the loop's signals when it is the ``controller``.
    model_delay : str, optional
        The parameter that holds the delay its model assumes (a controller designed for a
        delayed plant); None when its model has no delay.
    event : str, optional
        Its role in the master's event logic, one of :data:`EVENT_ROLES`: ``"source"`` (its
        output jumps or kinks at times its parameters give, :func:`signal_source_edges`),
        ``"transport-delay"`` (replays its input later by ``event_delay``), ``"replay"``
        (replays a signal of its own later by ``event_delay``).
    event_delay : str, optional
        The parameter of that replay's delay.
    reference : str
        The function of :mod:`orchestration.paper.references` that gives its linear model.
    """

    model: str
    script: str
    role: str
    reference: str
    kind: Optional[str] = None
    extra_outputs: Tuple[str, ...] = ()
    model_delay: Optional[str] = None
    event: Optional[str] = None
    event_delay: Optional[str] = None

    def __post_init__(self):
        if self.role not in ROLES:
            raise ValueError(f"catalogue entry {self.model}: role {self.role!r} is not one of "
                             f"{', '.join(ROLES)}")
        if self.event not in EVENT_ROLES:
            raise ValueError(f"catalogue entry {self.model}: event {self.event!r} is not one of "
                             f"{', '.join(map(str, EVENT_ROLES))}")
        if (self.event in ("transport-delay", "replay")) != (self.event_delay is not None):
            raise ValueError(f"catalogue entry {self.model}: event {self.event!r} and "
                             f"event_delay {self.event_delay!r} go together")
        if (self.role == "controller") != (self.kind is not None):
            raise ValueError(f"catalogue entry {self.model}: a controller, and only a "
                             f"controller, has a kind (role {self.role!r}, kind {self.kind!r})")


#: every FMU of the project, in the order of the README's table
ENTRIES: Tuple[Entry, ...] = (
    Entry("PiezoActuator", "fmu_piezo_actuator.py", "plant", "piezo_actuator"),
    Entry("TransportDelay", "fmu_transport_delay.py", "delay", "transport_delay",
          event="transport-delay", event_delay="delay"),
    Entry("PIDController", "fmu_pid_controller.py", "controller", "pid_controller", kind="PID"),
    Entry("IMCController", "fmu_imc_controller.py", "controller", "imc_controller", kind="IMC",
          extra_outputs=("y_model",)),
    Entry("MIMCController", "fmu_mimc_controller.py", "controller", "mimc_controller",
          kind="MIMC", model_delay="design_delay"),
    Entry("SmithPredictorMIMC", "fmu_smith_predictor_mimc.py", "controller",
          "smith_predictor_mimc", kind="SP-MIMC", extra_outputs=("y_pred",),
          model_delay="model_delay", event="replay", event_delay="model_delay"),
    Entry("SignalSource", "fmu_signal_source.py", "source", "signal_source", event="source"),
    Entry("Sum", "fmu_sum.py", "sum", "sum_block"),
    Entry("HysteresisCompensator", "fmu_hysteresis_compensator.py", "compensator",
          "hysteresis_compensator"),
)

#: modelName -> record
CATALOGUE: Dict[str, Entry] = {e.model: e for e in ENTRIES}


def get(model: str) -> Entry:
    """The record of one FMU.

    Parameters
    ----------
    model : str
        Its modelName.

    Returns
    -------
    Entry

    Raises
    ------
    KeyError
        When the catalogue has no such model (the message lists the models it has).
    """
    try:
        return CATALOGUE[model]
    except KeyError:
        raise KeyError(f"unknown FMU model {model!r}: the catalogue has "
                       f"{', '.join(CATALOGUE)}") from None


def models() -> List[str]:
    """Every modelName, in catalogue order.

    Returns
    -------
    list of str
    """
    return [e.model for e in ENTRIES]


def scripts() -> Dict[str, str]:
    """What :mod:`orchestration.components.build` builds.

    Returns
    -------
    dict
        modelName -> its script in ``pza_fmu_src``.
    """
    return {e.model: e.script for e in ENTRIES}


def model_for_role(role: str) -> str:
    """The one model that plays ``role`` in the diagrams.

    Parameters
    ----------
    role : str
        ``"plant"``, ``"delay"``, ``"source"`` or ``"sum"`` (several models are controllers:
        see :func:`controllers`).

    Returns
    -------
    str
        Its modelName.

    Raises
    ------
    KeyError
        When not exactly one model plays the role.
    """
    found = [e.model for e in ENTRIES if e.role == role]
    if len(found) != 1:
        raise KeyError(f"the catalogue has {len(found)} models of role {role!r} "
                       f"({', '.join(found) or 'none'}): ask by kind")
    return found[0]


def controllers() -> Dict[str, str]:
    """The controllers by the kind a scenario names them with.

    Returns
    -------
    dict
        Kind -> modelName (``{"PID": "PIDController", ...}``).
    """
    return {e.kind: e.model for e in ENTRIES if e.role == "controller"}


def controller_extra_outputs(model: str) -> List[str]:
    """What a loop records of its controller beyond ``controller.u``.

    Parameters
    ----------
    model : str
        The controller's modelName.

    Returns
    -------
    list of str
        ``controller.<output>`` names.
    """
    return [f"controller.{name}" for name in get(model).extra_outputs]


def model_delay_parameters() -> Dict[str, Optional[str]]:
    """Where each controller keeps the delay its model assumes (the sweeps' mismatch maps).

    Returns
    -------
    dict
        Controller kind -> ``controller.<parameter>``, or None when its model is delay free.
    """
    return {e.kind: (f"controller.{e.model_delay}" if e.model_delay else None)
            for e in ENTRIES if e.role == "controller"}


# ====================================================================== the master's event logic
#: the largest number of edges one source gives (a noise source has one per sample)
MAX_EDGES = 100_000


def signal_source_edges(parameter: Callable[[str], float], start: float,
                        stop: float) -> List[float]:
    """The times at which a SignalSource jumps or kinks (the edges of a ``"source"`` record).

    Parameters
    ----------
    parameter : callable
        ``parameter(name)`` gives the value of one of the source's parameters (``waveform``,
        ``start_time``, ``width``, ``sample_time``).
    start, stop : float
        The interval [s].

    Returns
    -------
    list of float
        Step and sine start, pulse start and end, every sample time of a noise source in
        ``[start, stop]`` (at most :data:`MAX_EDGES`); none for a constant.  Unsorted, and
        possibly outside the interval: the caller sorts and filters.
    """

    wave = int(parameter("waveform"))
    t0 = parameter("start_time")
    if wave in (Waveform.STEP, Waveform.SINE):
        return [t0]
    if wave == Waveform.PULSE:
        return [t0, t0 + parameter("width")]
    if wave == Waveform.NOISE:
        ts = parameter("sample_time")
        k0 = max(0, math.ceil((start - t0) / ts - 1e-9))
        n = int(math.floor((stop - t0) / ts + 1e-9)) - k0 + 1
        return [t0 + k * ts for k in range(k0, k0 + min(max(n, 0), MAX_EDGES))]
    return []


def register_event_roles(roles) -> None:
    """Tell the master's event logic what the records' ``event`` roles say.

    Parameters
    ----------
    roles : orchestration.engine.master.events.EventRoles
        Anything with ``source(model, edges)`` and ``delay(model, parameter, samples_input)``:
        a ``"source"`` record is registered with :func:`signal_source_edges`, a
        ``"transport-delay"`` one as a delay that samples its input, a ``"replay"`` one as a
        delay of its own signal, each by its ``event_delay`` parameter.
    """
    for e in ENTRIES:
        if e.event == "source":
            roles.source(e.model, signal_source_edges)
        elif e.event in ("transport-delay", "replay"):
            roles.delay(e.model, e.event_delay, samples_input=e.event == "transport-delay")
