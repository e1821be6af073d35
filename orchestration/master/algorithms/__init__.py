"""The master's algorithms, one per module, registered in :data:`ALGORITHMS` by name."""
from orchestration.master.algorithms.base import (ALGORITHMS, Algorithm, SweepAlgorithm,
                                                  algorithm_summaries, make_algorithm, register)
from orchestration.master.algorithms.gauss_seidel import GaussSeidel
from orchestration.master.algorithms.jacobi import Jacobi
from orchestration.master.algorithms.jacobi_single_transfer import JacobiSingleTransfer
from orchestration.master.algorithms.refined_step import RefinedStep
from orchestration.master.algorithms.variable_step import VariableStep

__all__ = ["ALGORITHMS", "Algorithm", "SweepAlgorithm", "algorithm_summaries",
           "make_algorithm", "register", "GaussSeidel", "Jacobi", "JacobiSingleTransfer",
           "RefinedStep", "VariableStep"]
