r"""Monolithic references of the paper's loops, independent of the FMU cores.

A reference is computed from the *same system description* a co-simulation runs (a
:class:`~orchestration.engine.system.System`), but each catalogue model is replaced by its linear
equations written here from the paper (hysteresis off) and the whole diagram is simulated as
one linear system.  Nothing in this module imports :mod:`pza_fmu_src`; the only things it shares
with the FMUs are the published interface (model names, ports, parameter names and defaults of
the README and docs/fmus.md, the documented signal conventions).

Models (section 2-4 of the paper):

* ``PiezoActuator`` (eq. 22, hysteresis off): :math:`M\ddot x + D\dot x + K x = T u`;
* ``MIMCController`` (eq. 6/8 and eq. 19):
  :math:`u = (K_p + K_i/s + K_d s/(T_f s+1) + K_{dd} s^2/(T_f s+1)^2)(r-y)` with
  :math:`\alpha' = \alpha + \Delta T/2`, :math:`K_i = 1/(k\alpha')`,
  :math:`K_p = (\tau_s + \Delta T/2)/(k\alpha')`, :math:`K_d = (\tau_p + \tau_s\Delta T/2)/(k\alpha')`,
  :math:`K_{dd} = \tau_p \Delta T/2/(k\alpha')` (the numerator of eq. 19 expanded);
* ``IMCController`` (Fig. 1, eq. 1): :math:`u = Q(r - y + y_m)`, :math:`y_m = \tilde G_m u`,
  :math:`Q = \tilde G^{-1}/(\alpha s+1)^n` (n >= 2, proper); :math:`\tilde G_m` is the
  inverted model or its own (``own_model``), delayed by ``model_delay`` exactly or by
  ``control.pade`` of order ``delay_model``;
* ``SmithPredictorMIMC`` (Fig. 6c): :math:`u = C_{M-IMC}(r - y_p)`,
  :math:`y_p = y + \hat y(t) - \hat y(t-\theta_m)`, :math:`\hat y = \tilde G u`; the delayed
  model exact, or ``\tilde G`` times ``control.pade(theta_m, delay_model)``;
* ``PIDController``: :math:`u = (K_p + K_i/s + K_d s/(T_f s+1))(r-y)` (no limits);
* ``TransportDelay``: :math:`y(t) = u(t-\theta)`, ``y_start`` before; ``Sum``; ``SignalSource``.

Delays are exact: the diagram is cut at every delay (its input becomes an output ``z`` of the
delay-free rest, its output an input ``w``), the delay-free rest is discretized exactly on a fine
grid of step ``h`` (matrix exponential, inputs linear between grid points with their left and
right limits, so a step or pulse edge on the grid is exact), and ``w(t) = z(t - theta)`` is read
from the stored history of ``z`` (linear interpolation; exact when ``theta`` is a multiple of
``h``).  The only approximation is the linear interpolation of the delayed signal between grid
points, an error of order ``h^2`` times its second derivative; with ``h`` = 1 ms on loops whose
time constants are seconds the references are accurate to better than 1e-6 of the signal.  This
is preferred to a Pade approximation because several loops of the paper keep a high-frequency
loop gain of order one through the delay (M-IMC with a design delay: ``|L(j oo)| =
(dT/2)/(alpha + dT/2)``), where a rational approximation of ``e^{-theta s}`` is wrong at every
echo of the delay.  :func:`pade_delay_tf` (python-control's ``pade``) is kept for
cross-checks of the delay-free parts.
"""

from orchestration.paper.references.lti import Lti, connect
from orchestration.paper.references.margins import (delay_margin, loop_at_delay, mimc_unit_step,
                                                    pade_delay_tf)
from orchestration.paper.references.models import (DEFAULTS, MODELS, mimc_gains_paper,
                                                   pade_coefficients, plant_tf)
from orchestration.paper.references.signals import signal_value, signal_values
from orchestration.paper.references.solve import ReferenceResult, reference, system_lti

__all__ = [
    "DEFAULTS", "MODELS", "Lti", "ReferenceResult", "reference", "signal_value", "signal_values",
    "mimc_gains_paper", "plant_tf", "loop_at_delay", "delay_margin", "mimc_unit_step",
    "pade_delay_tf", "pade_coefficients", "system_lti", "connect",
]
