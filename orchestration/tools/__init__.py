"""What users run on top of the engine and the paper: the runner, reproduce, reports, sweeps,
benchmarks, `check` and its pytest plugin."""
