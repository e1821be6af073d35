"""FMU ``HysteresisCompensator``: inverse Dahl feedforward (beyond the paper).

``u_c = u + F_h_model / T``: the voltage ``u`` a linear design asks for, plus the Dahl force
(eq. 25) that the compensator's own model of the actuator predicts along the path of its linear
model (eq. 31) driven by ``u``.  Placed between a controller (or an open-loop command) and the
PiezoActuator, it makes the hysteretic actuator follow the linear one; its Dahl parameters may
differ from the plant's (model mismatch).  ``u_c`` depends directly on ``u``; ``x_model`` and
``F_h_model`` are functions of the state only.  The numerics are in
:mod:`pza_fmu_src.core.compensator`.

``hysteresis_law`` selects the model of the actuator's hysteresis as in PiezoActuator: 0 eq. 25
as printed (default), 1 the steady Dahl form, 2 Bouc-Wen (``u_c`` then solves
``T u_c - K h(u_c) = T u``).  ``u_min``/``u_max`` clip ``u_c`` to the stack's voltage range
(default: none).
"""
from .core.compensator import DahlCompensator
from .core.controllers import NO_LIMIT
from .core.plant import PAPER_PARAMETERS as P
from .plant_model import BW_NAMES, law_parameters
from .slave import PzaSlave, Var, finite, nonnegative, positive, with_rates

_PARAMETERS = ("M", "D", "K", "T", "a1", "a2", "b1", "b0", "u_p")
_NONZERO = (lambda v: v != 0.0, "must be nonzero (u_c = u + F_h/T divides by it)")


class HysteresisCompensator(PzaSlave):
    description = ("Inverse Dahl feedforward u_c = u + F_h/T, F_h the Dahl force (eq. 25) along "
                   "the path of the linear actuator model T/(M s^2 + D s + K) driven by u")
    variables = with_rates((
        Var.input("u", 0.0, "V", "voltage asked for by a linear design (held over each "
                  "communication step, or ramping at u_rate)"),
        Var.output("u_c", "V", "compensated voltage to apply to the actuator, u + F_h_model/T "
                   "within [u_min, u_max]",
                   depends=("u",), getter="output_u_c"),
        Var.output("x_model", "m", "displacement of the linear actuator model driven by u "
                   "(where the actuator should be)", getter="output_x_model"),
        Var.output("F_h_model", "N", "hysteresis force of the model: the Dahl force along "
                   "x_model (b1 p1 + b0 p2 sgn(dx), or b1 p1 + b0 p2 in the steady form), or K h "
                   "of Bouc-Wen along u_c", getter="output_F_h_model"),
        Var.parameter("M", P["M"], "kg", "moving mass of the linear model (eq. 31)", min=0.0,
                      checks=(positive,)),
        Var.parameter("D", P["D"], "N.s/m", "damping of the linear model (eq. 31)", min=0.0,
                      checks=(nonnegative,)),
        Var.parameter("K", P["K"], "N/m", "stiffness of the linear model (eq. 31)", min=0.0,
                      checks=(positive,)),
        Var.parameter("T", P["T"], "N/V", "force per volt of the linear model (eq. 31); "
                      "nonzero", checks=(finite, _NONZERO)),
        Var.parameter("a1", P["a1"], "1/m", "Dahl model coefficient of p2 |dx| (eq. 25; >= 0)",
                      min=0.0, checks=(nonnegative,)),
        Var.parameter("a2", P["a2"], "1/m2", "Dahl model coefficient of p1 dx (eq. 25; >= 0)",
                      min=0.0, checks=(nonnegative,)),
        Var.parameter("b1", P["b1"], "N/m2", "Dahl model force per unit p1 (eq. 25)",
                      checks=(finite,)),
        Var.parameter("b0", P["b0"], "N/m", "Dahl model force per unit p2 sgn(dx) (eq. 25; "
                      ">= 0)", min=0.0, checks=(nonnegative,)),
        Var.parameter("u_p", P["u_p"], "1", "Dahl model input gain of dx (eq. 23, 25)",
                      checks=(finite,)),
        Var.parameter("u_min", -NO_LIMIT, "V", "lower limit of u_c: the stack's lowest voltage "
                      "(-1e30: none)", checks=(finite,)),
        Var.parameter("u_max", NO_LIMIT, "V", "upper limit of u_c: the stack's highest voltage "
                      "(+1e30: none; >= u_min)", checks=(finite,)),
    ), "u") + law_parameters("the actuator model")

    core_parameters = _PARAMETERS + ("hysteresis_law", "u_min", "u_max") + BW_NAMES

    def make_core(self) -> DahlCompensator:
        return DahlCompensator(hysteresis_law=int(self.hysteresis_law),
                               u_min=float(self.u_min), u_max=float(self.u_max),
                               **{name: float(getattr(self, name))
                                  for name in _PARAMETERS + BW_NAMES})

    def output_u_c(self) -> float:
        return self._core.output(self.now("u"))

    def output_x_model(self) -> float:
        return self._core.x_model

    def output_F_h_model(self) -> float:
        return self._core.F_h

    def step(self, t: float, h: float) -> None:
        try:
            self._core.step(self.now("u"), h, self.u_rate)
        except ValueError as exc:  # a motion the Dahl model cannot follow (overflow)
            self.fail(f"{exc}; {self._values_text()}")
