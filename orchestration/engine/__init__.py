"""The co-simulation engine: the system description, the fmpy layer, the master and SSP.

It knows nothing of this project's FMUs or of the paper: a system is data, an FMU is any FMU."""
