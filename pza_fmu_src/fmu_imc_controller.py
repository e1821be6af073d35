"""FMU ``IMCController``: classical internal model control of Fig. 1 (eq. 1-2).

    G_INV = model^-1 G_f,  G_f = 1/(alpha s + 1)^n,  model = k/(tau_prod s^2 + tau_sum s + 1)
    u = G_INV (r - (y - y_model)),  y_model = model(u)

Inverse controller and internal model are one state space (inputs r, y; outputs u, y_model),
discretized exactly for any communication step.  ``u`` depends directly on ``r`` and ``y``;
``y_model`` only on the state.  ``filter_order`` n defaults to 2, the model's relative degree
and the smallest order that makes G_INV proper; a smaller order is rejected (no extra filter is
added behind the user's back).  With a matched plant the loop is y/r = G_f.
"""
from .core.controllers import IMCCore
from .plant_model import model_parameters
from .slave import PzaSlave, Var, with_rates


class IMCController(PzaSlave):
    description = ("Classical IMC (Fig. 1): G_INV = model^-1/(alpha s+1)^n with the internal "
                   "model in parallel, one exact state space; filter_order n = 2 by default "
                   "(the smallest that makes G_INV proper)")
    variables = with_rates((
        Var.input("r", 0.0, "m", "set point r"),
        Var.input("y", 0.0, "m", "measured output y"),
        Var.output("u", "V", "control voltage u = G_INV (r - y + y_model)", depends=("r", "y"),
                   getter="output_u"),
        Var.output("y_model", "m", "output of the internal model driven by u",
                   getter="output_y_model"),
        *model_parameters(internal_model=True),
        Var.parameter("filter_order", 2, None, "order n of the IMC filter 1/(alpha s+1)^n; >= the "
                      "model's relative degree (2), so that G_INV is proper; <= 10 (a higher order is "
                      "ill-conditioned, and its realization's size would be unbounded)",
                      type="Integer", min=1, max=10),
    ), "r", "y")

    core_parameters = ("k", "tau_prod", "tau_sum", "alpha", "filter_order")

    def make_core(self) -> IMCCore:
        return IMCCore(self.k, self.tau_prod, self.tau_sum, self.alpha, self.filter_order)

    def output_u(self) -> float:
        return self._core.output(self.now("r"), self.now("y"))[0]

    def output_y_model(self) -> float:
        return self._core.output(self.now("r"), self.now("y"))[1]

    def step(self, t: float, h: float) -> None:
        self._core.step(self.now("r"), self.now("y"), h, self.r_rate, self.y_rate)
