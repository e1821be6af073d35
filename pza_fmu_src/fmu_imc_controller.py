"""FMU ``IMCController``: classical internal model control of Fig. 1 (eq. 1-2).

    G_INV = model^-1 G_f,  G_f = 1/(alpha s + 1)^n,  model = k/(tau_prod s^2 + tau_sum s + 1)
    u = G_INV (r - (y - y_model)),  y_model = model(u)

Inverse controller and internal model are one state space (inputs r, y; outputs u, y_model),
discretized exactly for any communication step.  ``u`` depends directly on ``r`` and ``y``;
``y_model`` only on the state.  ``filter_order`` n defaults to 2, the model's relative degree
and the smallest order that makes G_INV proper; a smaller order is rejected (no extra filter is
added behind the user's back).  With a matched plant the loop is y/r = G_f.

The internal model is the inverted one unless ``own_model`` is true: then it is
k_model/(tau_prod_model s^2 + tau_sum_model s + 1) while G_INV keeps k, tau_prod, tau_sum.
``model_delay`` > 0 delays the internal model, exactly (``delay_model`` = 0: a buffer of past u,
exact for any step) or by its Pade approximation of order ``delay_model`` (1: eq. 12).
"""
from .core.controllers import MAX_PADE_ORDER, NO_LIMIT, IMCCore
from .plant_model import NONZERO, model_parameters
from .slave import PzaSlave, Var, positive, with_rates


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
        Var.parameter("own_model", False, None, "false: the internal model is the inverted one "
                      "(k, tau_prod, tau_sum); true: it is k_model/(tau_prod_model s^2 + "
                      "tau_sum_model s + 1) while G_INV keeps k, tau_prod, tau_sum (a model that "
                      "differs from the inverse)", type="Boolean"),
        Var.parameter("k_model", 2.8186e-7, "m/V", "gain of the internal model when own_model",
                      checks=(NONZERO,)),
        Var.parameter("tau_prod_model", 1.5334e-6, "s2", "tau1*tau2 of the internal model when "
                      "own_model", min=0.0),
        Var.parameter("tau_sum_model", 1.5951e-3, "s", "tau1+tau2 of the internal model when "
                      "own_model; > 0 (the internal model must be stable)", min=0.0,
                      checks=(positive,)),
        Var.parameter("model_delay", 0.0, "s", "delay of the internal model, y_model = "
                      "G_model e^(-model_delay s) u (0: no delay, as in Fig. 1)", min=0.0),
        Var.parameter("u_min", -NO_LIMIT, "V", "lower output limit (-1e30: none); with a limit "
                      "the output is clamped and the controller does not wind up "
                      "(IMC: the internal model driven by the limited u, inputs held over a step)"),
        Var.parameter("u_max", NO_LIMIT, "V", "upper output limit (+1e30: none)"),
        Var.parameter("delay_model", 0, None, "how model_delay is represented: 0 the exact "
                      f"delay (a buffer of past u), N = 1..{MAX_PADE_ORDER} its Pade "
                      "approximation of order N (1: first-order Pade of eq. 12)",
                      type="Integer", min=0, max=MAX_PADE_ORDER),
    ), "r", "y")

    core_parameters = ("k", "tau_prod", "tau_sum", "alpha", "filter_order", "own_model",
                       "k_model", "tau_prod_model", "tau_sum_model", "model_delay",
                       "delay_model", "u_min", "u_max")

    def make_core(self) -> IMCCore:
        model = ((self.k_model, self.tau_prod_model, self.tau_sum_model) if self.own_model
                 else None)
        return IMCCore(self.k, self.tau_prod, self.tau_sum, self.alpha, self.filter_order,
                       model=model, model_delay=self.model_delay, delay_model=self.delay_model,
                       start_time=self.time, u_min=self.u_min, u_max=self.u_max)

    def output_u(self) -> float:
        return self._core.output(self.now("r"), self.now("y"))[0]

    def output_y_model(self) -> float:
        return self._core.output(self.now("r"), self.now("y"))[1]

    def step(self, t: float, h: float) -> None:
        self._core.step(self.now("r"), self.now("y"), h, self.r_rate, self.y_rate, t)
