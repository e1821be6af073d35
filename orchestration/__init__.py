"""pza-cosim: the orchestration of the piezo-actuator co-simulation."""
# the event roles of the project's FMUs, for the master (which names no FMU)
from orchestration import event_roles as _event_roles  # noqa: F401,E402
