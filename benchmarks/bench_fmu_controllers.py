"""Cost of one communication step of the controller FMUs, through fmpy and of their bare cores.

The benchmark itself is :mod:`orchestration.tools.benchmarks.fmu_controllers` (installed with the package,
so that ``pza-cosim bench`` runs it from any install); this script runs it.
"""
import sys

from orchestration.tools.benchmarks.fmu_controllers import __doc__ as _doc
from orchestration.tools.benchmarks.fmu_controllers import main, run

if __name__ == "__main__":
    sys.exit(main(_doc.splitlines()[0], run, "controller"))
