"""FMU ``MIMCController``: modified IMC in PID form (paper eq. 6/8 and eq. 19).

    C(s) = (0.5 dT s + 1)(tau_prod s^2 + tau_sum s + 1) / (k (alpha + 0.5 dT) s)
         = Kp + Ki/s + Kd s + Kdd s^2,     dT = design_delay (first-order Pade, eq. 12)

realized proper as ``Kp + Ki/s + Kd s/(Tf s+1) + Kdd s^2/(Tf s+1)^2`` acting on e = r - y
(``design_delay`` = 0: eq. 8, Kdd = 0).  The gains are calculatedParameters.  Exact for any
communication step; ``u`` depends directly on ``r`` and ``y``.
"""
from .core.controllers import NO_LIMIT, MIMCCore
from .plant_model import CoreGains, model_parameters
from .slave import PzaSlave, Var, with_rates


class MIMCController(CoreGains, PzaSlave):
    description = ("Modified IMC (M-IMC) controller in PID form, eq. 6/8 (design_delay = 0) or "
                   "eq. 19 with first-order Pade (design_delay > 0); derivative filter Tf "
                   "(default 1e-4 s << alpha, so the matched loop stays ~ 1/(alpha s)); exact "
                   "for any step")
    variables = with_rates((
        Var.input("r", 0.0, "m", "set point r"),
        Var.input("y", 0.0, "m", "measured output y"),
        Var.output("u", "V", "control voltage u = C(s) (r - y)", depends=("r", "y"),
                   getter="output_u"),
        *model_parameters(internal_model=False),
        Var.parameter("design_delay", 0.0, "s", "delay dT the design assumes (eq. 12-19); 0: "
                      "delay-free design eq. 8", min=0.0),
        Var.parameter("Tf", 1e-4, "s", "derivative filter time constant: Kd s/(Tf s+1), "
                      "Kdd s^2/(Tf s+1)^2 (default 1e-4 s, well below alpha; with "
                      "design_delay > 0 the high-frequency gain Kdd/Tf^2 is held over each "
                      "communication step: use Tf >= ~1e-2 s when the step is >= 1 ms)",
                      min=0.0),
        Var.parameter("u_min", -NO_LIMIT, "V", "lower output limit (-1e30: none); with a limit "
                      "the output is clamped and the controller does not wind up "
                      "(conditional integration, as the PID)"),
        Var.parameter("u_max", NO_LIMIT, "V", "upper output limit (+1e30: none)"),
        Var.calculated("Kp", "V/m", "proportional gain (tau_sum + dT/2)/(k (alpha + dT/2))",
                       getter="calc_Kp"),
        Var.calculated("Ki", "V/(m.s)", "integral gain 1/(k (alpha + dT/2))", getter="calc_Ki"),
        Var.calculated("Kd", "V.s/m", "derivative gain (tau_prod + tau_sum dT/2)/"
                       "(k (alpha + dT/2))", getter="calc_Kd"),
        Var.calculated("Kdd", "V.s2/m", "second-derivative gain tau_prod dT/2/(k (alpha + dT/2))"
                       " (0 when design_delay = 0)", getter="calc_Kdd"),
    ), "r", "y")

    core_parameters = ("k", "tau_prod", "tau_sum", "alpha", "design_delay", "Tf", "u_min",
                       "u_max")

    def make_core(self) -> MIMCCore:
        return MIMCCore(self.k, self.tau_prod, self.tau_sum, self.alpha, self.design_delay,
                        self.Tf, self.u_min, self.u_max)

    def output_u(self) -> float:
        return self._core.output(self.now("r"), self.now("y"))

    def step(self, t: float, h: float) -> None:
        self._core.step(self.now("r"), self.now("y"), h, self.r_rate, self.y_rate)
