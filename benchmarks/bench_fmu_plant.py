"""Cost of one PiezoActuator doStep through fmpy and of the bare core, against the budgets.

The benchmark itself is :mod:`orchestration.tools.benchmarks.fmu_plant` (installed with the
package, so that ``pza-cosim bench`` runs it from any install); this script runs it.
"""
from orchestration.tools.benchmarks.fmu_plant import main

if __name__ == "__main__":
    main()
