"""FMU ``SmithPredictorMIMC``: Smith predictor with M-IMC primary controller (Fig. 6c, eq. 20-21).

    y_pred = y + yhat(t) - yhat(t - model_delay),   u = C_M-IMC (r - y_pred),   yhat = model(u)

C_M-IMC is the delay-free modified IMC (eq. 8 gains, derivative filter Tf).  The internal model
is driven by u as the plant receives it (held over each communication step); its delayed copy
is integrated exactly across the shifted breakpoints from a bounded buffer of past (t, u), so
the model delay is exact for any step, fixed or variable (``delay_model`` = 0, the default), or
the model delay is its Pade approximation of order ``delay_model`` = N (N = 1: the paper's
eq. 12), the whole controller then one exact linear system.  ``u`` depends directly on ``r`` and
``y``, ``y_pred`` on ``y``.  model_delay = 0 is the plain M-IMC.
"""
from .core.controllers import MAX_PADE_ORDER, NO_LIMIT, SmithPredictorCore
from .plant_model import CoreGains, model_parameters
from .slave import PzaSlave, Var, with_rates


class SmithPredictorMIMC(CoreGains, PzaSlave):
    description = ("Smith predictor with delay-free M-IMC primary controller (Fig. 6c, eq. 20-21);"
                   " model delay exact (delay_model = 0) or its Pade approximation of order "
                   "delay_model (1: eq. 12); derivative filter Tf (default 1e-4 s)")
    variables = with_rates((
        Var.input("r", 0.0, "m", "set point r"),
        Var.input("y", 0.0, "m", "measured (delayed) plant output y"),
        Var.output("u", "V", "control voltage u = C_M-IMC (r - y_pred)", depends=("r", "y"),
                   getter="output_u"),
        Var.output("y_pred", "m", "predictor feedback y + yhat(t) - yhat(t - model_delay)",
                   depends=("y",), getter="output_y_pred"),
        *model_parameters(internal_model=True),
        Var.parameter("model_delay", 0.0, "s", "delay the predictor assumes (a mismatch with the "
                      "plant's delay is a scenario)", min=0.0),
        Var.parameter("delay_model", 0, None, "how the predictor represents model_delay: 0 the "
                      f"exact delay (a buffer of past u), N = 1..{MAX_PADE_ORDER} its Pade "
                      "approximation of order N (1: first-order Pade of eq. 12, "
                      "(1 - model_delay s/2)/(1 + model_delay s/2))", type="Integer", min=0,
                      max=MAX_PADE_ORDER),
        Var.parameter("Tf", 1e-4, "s", "derivative filter time constant of the M-IMC: "
                      "Kd s/(Tf s+1) (default 1e-4 s, well below alpha)", min=0.0),
        Var.parameter("u_min", -NO_LIMIT, "V", "lower output limit (-1e30: none); with a limit "
                      "the output is clamped and the controller does not wind up "
                      "(the models driven by the limited u, conditional integration in the M-IMC)"),
        Var.parameter("u_max", NO_LIMIT, "V", "upper output limit (+1e30: none)"),
        Var.calculated("Kp", "V/m", "proportional gain of the M-IMC, tau_sum/(k alpha)",
                       getter="calc_Kp"),
        Var.calculated("Ki", "V/(m.s)", "integral gain of the M-IMC, 1/(k alpha)",
                       getter="calc_Ki"),
        Var.calculated("Kd", "V.s/m", "derivative gain of the M-IMC, tau_prod/(k alpha)",
                       getter="calc_Kd"),
    ), "r", "y")

    core_parameters = ("k", "tau_prod", "tau_sum", "alpha", "model_delay", "Tf", "delay_model",
                       "u_min", "u_max")

    def make_core(self) -> SmithPredictorCore:
        return SmithPredictorCore(self.k, self.tau_prod, self.tau_sum, self.alpha,
                                  self.model_delay, self.Tf, delay_model=self.delay_model,
                                  u_min=self.u_min, u_max=self.u_max)

    def output_u(self) -> float:
        return self._core.output(self.now("r"), self.now("y"))[0]

    def output_y_pred(self) -> float:
        return self._core.output(self.now("r"), self.now("y"))[1]

    def step(self, t: float, h: float) -> None:
        self._core.step(self.now("r"), self.now("y"), h, t, self.r_rate, self.y_rate)
