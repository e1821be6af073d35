"""The master's algorithms, one per module, registered in :data:`ALGORITHMS` by name."""
from orchestration.engine.master.algorithms.base import (ALGORITHMS, Algorithm, SweepAlgorithm,
                                                  algorithm_summaries, make_algorithm, register)
from orchestration.engine.master.algorithms.gauss_seidel import GaussSeidel
from orchestration.engine.master.algorithms.jacobi import Jacobi
from orchestration.engine.master.algorithms.jacobi_single_transfer import JacobiSingleTransfer
from orchestration.engine.master.algorithms.refined_step import RefinedStep
from orchestration.engine.master.algorithms.variable_step import VariableStep

__all__ = ["ALGORITHMS", "Algorithm", "SweepAlgorithm", "algorithm_summaries",
           "make_algorithm", "register", "GaussSeidel", "Jacobi", "JacobiSingleTransfer",
           "RefinedStep", "VariableStep"]
