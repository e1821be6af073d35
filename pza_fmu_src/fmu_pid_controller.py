"""FMU ``PIDController``: conventional PID with filtered derivative, limits and anti-windup.

    u = sat( Kp e + Ki/s e + Kd s/(Tf s + 1) e ),   e = r - y

Exact for any communication step (the inputs are held over the step; the core is the exact
zero-order-hold discretization).  ``u`` depends directly on ``r`` and ``y``.  Anti-windup by
conditional integration (see :class:`pza_fmu_src.core.controllers.PIDCore`).  The paper does
not give the conventional PID's tuning: the gains default to 0 (no control action) and the
scenarios set them.
"""
from .core.controllers import NO_LIMIT, PIDCore
from .slave import PzaSlave, Var, with_rates


class PIDController(PzaSlave):
    description = ("PID controller u = Kp e + Ki/s e + Kd s/(Tf s+1) e, e = r - y, output limits "
                   "u_min/u_max with conditional-integration anti-windup; exact for any step")
    variables = with_rates((
        Var.input("r", 0.0, "m", "set point r"),
        Var.input("y", 0.0, "m", "measured output y"),
        Var.output("u", "V", "control voltage u (limited to [u_min, u_max])",
                   depends=("r", "y"), getter="output_u"),
        Var.parameter("Kp", 0.0, "V/m", "proportional gain (the paper leaves the PID tuning "
                      "open: 0 by default, set by the scenario)"),
        Var.parameter("Ki", 0.0, "V/(m.s)", "integral gain (0 by default)"),
        Var.parameter("Kd", 0.0, "V.s/m", "derivative gain (0 by default)"),
        Var.parameter("Tf", 1e-4, "s", "time constant of the derivative filter Kd s/(Tf s+1); "
                      "must be > 0 when Kd != 0", min=0.0),
        Var.parameter("u_min", -NO_LIMIT, "V", "lower output limit (-1e30: none)"),
        Var.parameter("u_max", NO_LIMIT, "V", "upper output limit (+1e30: none)"),
    ), "r", "y")

    core_parameters = ("Kp", "Ki", "Kd", "Tf", "u_min", "u_max")

    def make_core(self) -> PIDCore:
        return PIDCore(self.Kp, self.Ki, self.Kd, self.Tf, self.u_min, self.u_max)

    def output_u(self) -> float:
        return self._core.output(self.now("r"), self.now("y"))

    def step(self, t: float, h: float) -> None:
        self._core.step(self.now("r"), self.now("y"), h, self.r_rate, self.y_rate)
