"""pythonfmu 0.7.0's API on pythonfmu3's ``Fmi3Slave``: what lets the same ``fmu_*.py`` classes
build as FMI 3.0 co-simulation FMUs (docs/fmus.md, "FMI 3.0").

The FMI 3.0 build packs this folder as the ``_pythonfmu`` of the FMU's package, where
:mod:`pza_fmu_src.slave` imports pythonfmu from; pythonfmu3's runtime is packed beside it as
``_pythonfmu3``.  The FMI 2.0 build does not pack this folder.  What differs:

* the variable classes: ``Real`` is pythonfmu3's ``Float64``, ``Integer`` its ``Int32``;
  the causalities, variabilities, initials and statuses have the same member names;
* pythonfmu3's native layer calls ``get_float64``/``set_float64``/``get_int32``/``set_int32``
  where pythonfmu calls ``get_real``/``set_real``/``get_integer``/``set_integer``:
  :class:`Fmi2Slave` forwards them, so that a subclass's own ``get_real`` (its checks) is used;
* the rest (the FMI 3.0 life cycle, the modelDescription) is in :mod:`.model`.

Only the standard library and pythonfmu3 are imported here: the module is packed into each FMU.
"""
try:  # a built FMU packs pythonfmu3's runtime beside this package
    from .._pythonfmu3 import (Boolean, DefaultExperiment, Float64, Fmi3Causality, Fmi3Slave,
                               Fmi3SlaveBase, Fmi3Variability, Int32)
except ImportError:  # the build: the installed pythonfmu3, which its builder checks against
    from pythonfmu3 import (Boolean, DefaultExperiment, Float64, Fmi3Causality, Fmi3Slave,
                            Fmi3SlaveBase, Fmi3Variability, Int32)

__all__ = ["Boolean", "DefaultExperiment", "Fmi2Causality", "Fmi2Slave", "Fmi2Variability",
           "Integer", "Real"]

Real = Float64
Integer = Int32
Fmi2Causality = Fmi3Causality
Fmi2Variability = Fmi3Variability


class Fmi2Slave(Fmi3Slave):
    """pythonfmu's ``Fmi2Slave`` as far as :class:`pza_fmu_src.slave.PzaSlave` uses it."""

    # pythonfmu3's native layer -> the FMI 2.0 names (which a subclass may override)
    def get_float64(self, vrs):
        return self.get_real(vrs)

    def set_float64(self, vrs, values):
        return self.set_real(vrs, values)

    def get_int32(self, vrs):
        return self.get_integer(vrs)

    def set_int32(self, vrs, values):
        return self.set_integer(vrs, values)

    # the FMI 2.0 names -> pythonfmu3's own implementation
    def get_real(self, vrs):
        return Fmi3SlaveBase.get_float64(self, vrs)

    def set_real(self, vrs, values):
        return Fmi3SlaveBase.set_float64(self, vrs, values)

    def get_integer(self, vrs):
        return Fmi3SlaveBase.get_int32(self, vrs)

    def set_integer(self, vrs, values):
        return Fmi3SlaveBase.set_int32(self, vrs, values)
