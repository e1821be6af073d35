"""Python sources of the pza-cosim FMUs and the plain numerical cores they call.

Each ``fmu_*.py`` file holds one pythonfmu ``Fmi2Slave`` subclass (one FMU); ``core/`` holds the
numerics, importable and testable without FMI.  This package must stay import-light: it is
packed into every FMU.
"""
