"""Plumbing with no domain knowledge: atomic output files, limits, archives, interrupts, threads."""
