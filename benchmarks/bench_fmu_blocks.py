"""Cost of one communication step of the small blocks, through fmpy and of their bare cores.

The benchmark itself is :mod:`orchestration.tools.benchmarks.fmu_blocks` (installed with the package,
so that ``pza-cosim bench`` runs it from any install); this script runs it.
"""
import sys

from orchestration.tools.benchmarks.fmu_blocks import __doc__ as _doc
from orchestration.tools.benchmarks.fmu_blocks import main, run

if __name__ == "__main__":
    sys.exit(main(_doc.splitlines()[0], run, "block"))
