"""Declarations shared by the model-based controllers (IMC, M-IMC, Smith predictor M-IMC), and
the hysteresis law's parameters shared by the PiezoActuator and the HysteresisCompensator.

Each of them carries the same second-order plant model (paper eq. 9/10: gain ``k``, product and
sum of the time constants) and the IMC filter time constant ``alpha``; the M-IMC forms expose
the PID-form gains their core computed as calculatedParameters.  Declared once here; packed
into each FMU by the build with the plumbing.
"""
from __future__ import annotations

from typing import Tuple

from .core.hysteresis_laws import BW_PARAMETERS as BW, LAW_DESCRIPTION
from .core.paper import ALPHA, K_MODEL, TAU_PROD, TAU_SUM
from .slave import Var, finite, nonnegative, positive

__all__ = ["NONZERO", "model_parameters", "CoreGains", "BW_NAMES", "law_parameters"]

#: the model is inverted: its gain may not be 0
NONZERO = (lambda v: v != 0.0, "must be nonzero (the model is inverted)")


def model_parameters(internal_model: bool) -> Tuple[Var, ...]:
    """``k``, ``tau_prod``, ``tau_sum``, ``alpha`` with the paper's values; with
    ``internal_model`` the model is also simulated (IMC, Smith predictor), so it must be stable:
    ``tau_sum`` > 0."""
    text = "tau1+tau2 of the plant model (eq. 9/10)"
    if internal_model:
        tau_sum = Var.parameter("tau_sum", TAU_SUM, "s",
                                text + "; > 0 (the internal model must be stable)", min=0.0,
                                checks=(positive,))
    else:
        tau_sum = Var.parameter("tau_sum", TAU_SUM, "s", text, min=0.0)
    return (
        Var.parameter("k", K_MODEL, "m/V", "plant model gain k (eq. 9)", checks=(NONZERO,)),
        Var.parameter("tau_prod", TAU_PROD, "s2", "tau1*tau2 of the plant model (eq. 9/10)",
                      min=0.0),
        tau_sum,
        Var.parameter("alpha", ALPHA, "s", "IMC filter time constant alpha (paper: 2 s)", min=0.0,
                      checks=(positive,)),
    )


class CoreGains:
    """Getters of the calculatedParameters ``Kp``, ``Ki``, ``Kd``, ``Kdd``: the gains the
    slave's core computed (``self._core.gains``)."""

    def calc_Kp(self) -> float:
        return self._core.gains["Kp"]

    def calc_Ki(self) -> float:
        return self._core.gains["Ki"]

    def calc_Kd(self) -> float:
        return self._core.gains["Kd"]

    def calc_Kdd(self) -> float:
        return self._core.gains["Kdd"]


#: the Bouc-Wen law's parameters (hysteresis_law = 2), in the order they are declared
BW_NAMES = ("bw_d", "bw_alpha", "bw_beta", "bw_gamma")


def law_parameters(what: str) -> Tuple[Var, ...]:
    """``hysteresis_law`` and the Bouc-Wen parameters (shared with HysteresisCompensator)."""
    return (
        Var.parameter("hysteresis_law", 0, None, LAW_DESCRIPTION, type="Integer", min=0,
                      max=2),
        Var.parameter("bw_d", BW["bw_d"], "m/V", f"Bouc-Wen piezoelectric coefficient d of "
                      f"{what} (x = d u - h at rest when T = K d; default the paper's T/K; > 0)",
                      min=0.0, checks=(positive,)),
        Var.parameter("bw_alpha", BW["bw_alpha"], "1", "Bouc-Wen alpha: dh/du = alpha d at h = 0 "
                      "(>= 0)", min=0.0, checks=(nonnegative,)),
        Var.parameter("bw_beta", BW["bw_beta"], "1/V", "Bouc-Wen beta, of |du/dt| h (>= 0)",
                      min=0.0, checks=(nonnegative,)),
        Var.parameter("bw_gamma", BW["bw_gamma"], "1/V", "Bouc-Wen gamma, of du/dt |h| "
                      "(|bw_gamma| <= bw_beta)", checks=(finite,)),
    )
