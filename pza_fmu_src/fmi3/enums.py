"""pythonfmu 0.7.0's ``enums`` names on pythonfmu3's (the same members and values)."""
try:
    from .._pythonfmu3.enums import Fmi3Causality, Fmi3Initial, Fmi3Status, Fmi3Variability
except ImportError:
    from pythonfmu3.enums import Fmi3Causality, Fmi3Initial, Fmi3Status, Fmi3Variability

__all__ = ["Fmi2Causality", "Fmi2Initial", "Fmi2Status", "Fmi2Variability"]

Fmi2Causality = Fmi3Causality
Fmi2Initial = Fmi3Initial
Fmi2Status = Fmi3Status
Fmi2Variability = Fmi3Variability
