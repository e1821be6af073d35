"""Numerical cores of the pza-cosim FMUs (numpy/scipy only, no FMI)."""
