"""The paper's block diagrams as :class:`~orchestration.engine.system.System` descriptions.

Every diagram is made only of catalogue FMUs; the master does no arithmetic (every connection
is an identity).  Instance names are the same in every diagram (docs/architecture.md):

``reference``   SignalSource of the set point r
``disturbance`` SignalSource of the output disturbance d
``controller``  PIDController, IMCController, MIMCController or SmithPredictorMIMC
``plant``       PiezoActuator (u [V] -> x [m])
``delay``       TransportDelay between the plant and the measurement (where there is one)
``output``      Sum forming the measured output y = plant output (delayed) + d (Fig. 10a)

Connections of a closed loop::

    reference.y  -> controller.r        controller.u -> plant.u
    output.y     -> controller.y        plant.x      -> delay.u      (or -> output.u1)
    disturbance.y -> output.u2          delay.y      -> output.u1

The controller decides which figure the diagram is:

=============  ===================  ===============================================
``kind``       FMU                  paper
=============  ===================  ===============================================
``"IMC"``      IMCController        Fig. 1, classical IMC (inverse + internal model)
``"MIMC"``     MIMCController       Fig. 2-4 (eq. 6/8); Fig. 5 / eq. 19 with ``design_delay``
``"SP-MIMC"``  SmithPredictorMIMC   Fig. 6c (eq. 20-21), M-IMC primary controller
``"PID"``      PIDController        the conventional PID of section 5
=============  ===================  ===============================================
"""
from __future__ import annotations

from typing import Dict, Mapping, Optional

from orchestration.components import catalogue
from orchestration.engine.system import Component, Connection, System
from pza_fmu_src.core import paper

__all__ = ["CONTROLLERS", "closed_loop", "open_loop", "constant", "step", "pulse", "noise",
           "signal"]

#: controller kind -> catalogue model (from :mod:`orchestration.components.catalogue`)
CONTROLLERS: Dict[str, str] = catalogue.controllers()

_PLANT, _DELAY, _SOURCE, _SUM = (catalogue.model_for_role(r)
                                 for r in ("plant", "delay", "source", "sum"))


# ---------------------------------------------------------------------- SignalSource parameters
def constant(value: float = 0.0) -> Dict[str, float]:
    """SignalSource parameters of a constant ``value`` (waveform 0).

    Parameters
    ----------
    value : float
        The level (unit as connected).

    Returns
    -------
    dict
        The parameter set of a ``SignalSource`` component.
    """
    return {"waveform": 0, "amplitude": float(value), "offset": 0.0}


def step(amplitude: float, start_time: float = 0.0) -> Dict[str, float]:
    """SignalSource parameters of a step from 0 to ``amplitude`` at ``start_time`` [s].

    Returns
    -------
    dict
        The parameter set of a ``SignalSource`` component (waveform 1).
    """
    return {"waveform": 1, "amplitude": float(amplitude), "offset": 0.0,
            "start_time": float(start_time)}


def pulse(amplitude: float, start_time: float, width: float) -> Dict[str, float]:
    """SignalSource parameters of a pulse: ``amplitude`` on ``[start_time, start_time + width)``.

    Returns
    -------
    dict
        The parameter set of a ``SignalSource`` component (waveform 2).
    """
    return {"waveform": 2, "amplitude": float(amplitude), "offset": 0.0,
            "start_time": float(start_time), "width": float(width)}


def noise(noise_power: float, sample_time: float = paper.NOISE_SAMPLE_TIME,
          seed: int = paper.NOISE_SEED,
          start_time: float = 0.0) -> Dict[str, float]:
    """SignalSource parameters of band-limited white noise (Simulink's block, section 5.2).

    Parameters
    ----------
    noise_power : float
        Height of the power spectral density (unit as connected, squared, times s).
    sample_time : float
        Each sample is held this long [s] (the paper's 0.1 s).
    seed : int
        The same seed gives the same noise.
    start_time : float
        Zero before [s].

    Returns
    -------
    dict
        The parameter set of a ``SignalSource`` component (waveform 3).
    """
    return {"waveform": 3, "noise_power": float(noise_power), "sample_time": float(sample_time),
            "seed": int(seed), "start_time": float(start_time), "offset": 0.0}


def signal(**parameters) -> Dict[str, float]:
    """Any SignalSource parameter set (waveform 0..4 and its parameters, as keywords).

    Returns
    -------
    dict
        The parameter set of a ``SignalSource`` component.
    """
    return dict(parameters)


# ---------------------------------------------------------------------- diagrams
def closed_loop(kind: str, *, name: Optional[str] = None,
                controller: Optional[Mapping[str, object]] = None,
                plant: Optional[Mapping[str, object]] = None,
                delay: Optional[float] = None,
                reference: Optional[Mapping[str, object]] = None,
                disturbance: Optional[Mapping[str, object]] = None,
                description: str = "") -> System:
    """One closed loop of the paper (Fig. 1-6 with the disturbance of Fig. 10a).

    Parameters
    ----------
    kind : str
        The controller's catalogue kind (:data:`CONTROLLERS`: ``"PID"``, ``"IMC"``, ``"MIMC"``,
        ``"SP-MIMC"``).
    name : str, optional
        The system's name (default: ``kind``).
    controller, plant : mapping, optional
        Parameters of the ``controller`` and ``plant`` instances.
    delay : float, optional
        The transport delay [s] between the plant and the measurement (Fig. 5); None: no
        ``delay`` instance.
    reference, disturbance : mapping, optional
        SignalSource parameter sets of r and d (:func:`step`, :func:`pulse`, :func:`noise`;
        default 0).
    description : str
        The system's description (default: one made from the kind and the delay).

    Returns
    -------
    System
        Recording the sources, ``controller.u``, ``plant.x``, the delayed output, the
        controller's extra outputs (its catalogue record) and ``output.y``.

    Raises
    ------
    ValueError
        For an unknown ``kind`` (the message lists the known ones).
    """
    try:
        model = CONTROLLERS[kind]
    except KeyError:
        raise ValueError(f"unknown controller kind {kind!r}; known: {', '.join(CONTROLLERS)}") \
            from None
    comps = [
        Component("reference", _SOURCE, dict(reference or constant(0.0))),
        Component("disturbance", _SOURCE, dict(disturbance or constant(0.0))),
        Component("controller", model, dict(controller or {})),
        Component("plant", _PLANT, dict(plant or {})),
    ]
    cons = [
        Connection("reference.y", "controller.r"),
        Connection("output.y", "controller.y"),
        Connection("controller.u", "plant.u"),
        Connection("disturbance.y", "output.u2"),
    ]
    record = ["reference.y", "disturbance.y", "controller.u", "plant.x"]
    if delay is not None:
        comps.append(Component("delay", _DELAY, {"delay": float(delay)}))
        cons += [Connection("plant.x", "delay.u"), Connection("delay.y", "output.u1")]
        record.append("delay.y")
    else:
        cons.append(Connection("plant.x", "output.u1"))
    comps.append(Component("output", _SUM, {"k1": 1.0, "k2": 1.0, "k3": 0.0}))
    record += catalogue.controller_extra_outputs(model) + ["output.y"]
    where = f" with a {delay:g} s measurement delay" if delay else ""
    return System(name or kind, comps, cons, record=record,
                  description=description or f"{kind} loop ({model}){where}; "
                  "y = plant output + d (Fig. 10a)")


def open_loop(u: Mapping[str, object], *, plant: Optional[Mapping[str, object]] = None,
              name: str = "open-loop", description: str = "") -> System:
    """The plant driven by the voltage ``u``, Fig. 7.

    Parameters
    ----------
    u : mapping
        The SignalSource parameter set of the voltage [V].
    plant : mapping, optional
        Parameters of the ``plant`` instance.
    name, description : str
        The system's name and description.

    Returns
    -------
    System
        ``reference`` (the voltage) -> ``plant`` -> ``output`` (a Sum passing x on, y = x, so
        that every scenario plots ``output.y``).
    """
    comps = [Component("reference", _SOURCE, dict(u)),
             Component("plant", _PLANT, dict(plant or {})),
             Component("output", _SUM, {"k1": 1.0, "k2": 0.0, "k3": 0.0})]
    cons = [Connection("reference.y", "plant.u"), Connection("plant.x", "output.u1")]
    return System(name, comps, cons, record=["reference.y", "plant.x", "plant.v", "plant.F_h",
                                             "output.y"],
                  description=description or "open-loop plant driven by a voltage (Fig. 7)")


# ---------------------------------------------------------------------- hysteresis compensation
def with_compensator(system: System, parameters: Optional[Mapping[str, object]] = None,
                     name: str = "compensator") -> System:
    """``system`` with a HysteresisCompensator between whatever drives ``plant.u`` and the
    plant: ``X -> plant.u`` becomes ``X -> compensator.u``, ``compensator.u_c -> plant.u``.

    ``parameters``: the compensator's (its Dahl and linear model; the plant's, for a matched
    model).  The compensator's ``u_c``, ``x_model`` and ``F_h_model`` are recorded."""

    comps = list(system.components) + [Component(name, catalogue.model_for_role("compensator"),
                                                 dict(parameters or {}))]
    cons = []
    found = False
    for c in system.connections:
        if c.dst == "plant.u":
            cons.append(Connection(c.src, f"{name}.u", c.gain, c.offset))
            cons.append(Connection(f"{name}.u_c", "plant.u"))
            found = True
        else:
            cons.append(c)
    if not found:
        raise ValueError(f"system {system.name!r}: nothing drives plant.u, no place for a "
                         "compensator")
    record = list(system.record) + [f"{name}.u_c", f"{name}.x_model", f"{name}.F_h_model"]
    if "plant.F_h" not in record:
        record.append("plant.F_h")
    return System(system.name, comps, cons, record=record,
                  description=system.description + "; HysteresisCompensator before the plant")
