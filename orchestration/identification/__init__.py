"""Identification of the PiezoActuator parameters from records (the paper's section 4)."""
