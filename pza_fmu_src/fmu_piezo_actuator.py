"""FMU ``PiezoActuator``: the piezo actuator of eq. 22-25 (mass-spring-damper + Dahl hysteresis).

``M x'' + D x' + K x = T u - F_h``, Dahl state ``dp1/dx = p2``, ``dp2/dx = -a2 p1 - a1 sgn(dx) p2
+ u_p``, ``F_h = b1 p1 + b0 p2 sgn(dx)``; the voltage ``u`` is held over each communication step,
or ramps as ``u + u_rate (t - t_n)`` when the host sets ``u_rate`` (first-order hold, standing in
for fmi2SetRealInputDerivatives, which pythonfmu 0.7.0 does not implement).
The numerics (exact linear part, x-domain Dahl, adaptive internal sub-steps where the Dahl
force is weak; an error-controlled integrator with located velocity reversals and a stated
stick-slip model where it is strong or b0 != 0; correct at any communication step, a long step
ends once the actuator is at rest) are in :mod:`pza_fmu_src.core.plant` and
:mod:`pza_fmu_src.core.plant_strong`.  No output depends directly on ``u``.

``hysteresis_law`` selects the law: 0 eq. 22-25 as printed (default), 1 the steady Dahl form
(Bliman-Sorine space domain), 2 Bouc-Wen through ``F_h = K h`` with ``bw_d``, ``bw_alpha``,
``bw_beta``, ``bw_gamma`` (:mod:`pza_fmu_src.core.hysteresis_laws`, docs/hysteresis.md
sections 1-4).  These parameters come after ``u_rate``, so the value references of the others
do not move.
"""
from .core.paper import PLANT as P
from .core.plant import PiezoPlant
from .plant_model import BW_NAMES, law_parameters
from .slave import PzaSlave, Var, finite, nonnegative, positive, with_rates

_PLANT_PARAMETERS = ("M", "D", "K", "T", "a1", "a2", "b1", "b0", "u_p")


class PiezoActuator(PzaSlave):
    description = ("Piezo actuator M x'' + D x' + K x = T u - F_h with hysteresis F_h: Dahl as "
                   "printed in eq. 22-31 (default), a steady Dahl form or Bouc-Wen "
                   "(hysteresis_law); input held over each communication step, or ramping at "
                   "u_rate")
    variables = with_rates((
        Var.input("u", 0.0, "V", "input voltage (held over each communication step, or ramping "
                  "at u_rate)"),
        Var.output("x", "m", "displacement", getter="output_x"),
        Var.output("v", "m/s", "velocity dx/dt", getter="output_v"),
        Var.output("F_h", "N", "hysteresis force: b1 p1 + b0 p2 sgn(dx) (eq. 25), b1 p1 + b0 p2 "
                   "(steady Dahl) or K h (Bouc-Wen); 0 with hysteresis off",
                   getter="output_F_h"),
        Var.parameter("M", P["M"], "kg", "moving mass (eq. 22, 31)", min=0.0, checks=(positive,)),
        Var.parameter("D", P["D"], "N.s/m", "damping coefficient (eq. 22, 31)", min=0.0,
                      checks=(nonnegative,)),
        Var.parameter("K", P["K"], "N/m", "stiffness (eq. 22, 31)", min=0.0, checks=(positive,)),
        Var.parameter("T", P["T"], "N/V", "piezoelectric coefficient, force per volt (eq. 22, 31)",
                      checks=(finite,)),
        Var.parameter("a1", P["a1"], "1/m", "Dahl coefficient of p2 |dx| (eq. 25-27; >= 0)",
                      min=0.0, checks=(nonnegative,)),
        Var.parameter("a2", P["a2"], "1/m2", "Dahl coefficient of p1 dx (eq. 25, 26, 28; >= 0)",
                      min=0.0, checks=(nonnegative,)),
        Var.parameter("b1", P["b1"], "N/m2", "hysteresis force per unit p1 (eq. 25; paper: "
                      "G_dc * a2 = 0.281 * a2)", checks=(finite,)),
        Var.parameter("b0", P["b0"], "N/m", "hysteresis force per unit p2 sgn(dx) (eq. 25; "
                      "paper: initial slope S_0 = 0; >= 0)", min=0.0, checks=(nonnegative,)),
        Var.parameter("u_p", P["u_p"], "1", "Dahl input gain of dx (eq. 23, 25)", checks=(finite,)),
        Var.parameter("hysteresis", True, None, "Dahl hysteresis force on (false: F_h = 0, the "
                      "linear plant T/(M s^2 + D s + K) of eq. 31)", type="Boolean"),
        Var.parameter("x0", 0.0, "m", "initial displacement", checks=(finite,)),
        Var.parameter("v0", 0.0, "m/s", "initial velocity", checks=(finite,)),
    ), "u") + law_parameters("the stack")

    core_parameters = _PLANT_PARAMETERS + ("hysteresis", "x0", "v0", "hysteresis_law") + \
        BW_NAMES

    def make_core(self) -> PiezoPlant:
        params = {name: float(getattr(self, name)) for name in _PLANT_PARAMETERS + BW_NAMES}
        return PiezoPlant(hysteresis=bool(self.hysteresis), x0=float(self.x0),
                          v0=float(self.v0), hysteresis_law=int(self.hysteresis_law), **params)

    def output_x(self) -> float:
        return self._core.x

    def output_v(self) -> float:
        return self._core.v

    def output_F_h(self) -> float:
        return self._core.F_h

    def step(self, t: float, h: float) -> None:
        try:
            self._core.step(self.now("u"), h, self.u_rate)
        except ValueError as exc:  # a rule only the motion reveals (overflow, no rest)
            self.fail(f"{exc}; {self._values_text()}")
