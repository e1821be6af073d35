"""The event roles of this project's FMUs, registered with the master (whose engine names no
FMU): derived from the catalogue's records (:func:`orchestration.components.catalogue.register_event_roles`:
the SignalSource's edges, the TransportDelay and the SmithPredictorMIMC that replay a signal
later).

Imported by :mod:`orchestration` itself, so every use of the master sees them.
"""
from __future__ import annotations

from orchestration.components import catalogue
from orchestration.engine.master.events import ROLES

catalogue.register_event_roles(ROLES)
