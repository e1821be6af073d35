"""FMU ``TransportDelay``: exact transport delay y(t) = u(t - delay), y_start before t0 + delay.

The input is seen as samples at the communication points, linear in between; the output is the
linear interpolation of the stored samples at ``t - delay`` (see :mod:`pza_fmu_src.core.delay`).
The sample at a step's start is committed on ``doStep``; the output at the current communication
point also uses the current input, so ``y`` depends directly on ``u`` (needed when the delay is
shorter than the step, and for ``delay`` = 0).  The buffer is part of the FMU state.
"""
from .core.delay import TransportDelayCore
from .slave import PzaSlave, Var


class TransportDelay(PzaSlave):
    description = ("Exact transport delay y(t) = u(t - delay) of an input that is linear between "
                   "communication points (any delay >= 0, any step); y = y_start before t0 + delay")
    variables = (
        Var.input("u", 0.0, description="input signal (unit as connected)"),
        Var.parameter("delay", 0.0, "s", "transport delay (>= 0; may be shorter than the step)",
                      min=0.0),
        Var.parameter("y_start", 0.0, description="output before the delay has elapsed, "
                      "t < t0 + delay (unit as connected)"),
        Var.output("y", description="u(t - delay), linearly interpolated between input samples "
                   "(unit as connected)", depends=("u",), getter="output_y"),
    )

    core_parameters = ("delay", "y_start")

    def make_core(self) -> TransportDelayCore:
        return TransportDelayCore(self.delay, self.y_start)

    def step(self, t: float, h: float) -> None:
        self._core.step(t, h, self.u)

    def output_y(self) -> float:
        return self._core.output(self.time, self.u)
