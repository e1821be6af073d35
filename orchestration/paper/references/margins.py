"""Analyses of the linear loops: the loop at a delay, delay and phase margins, closed forms."""
from __future__ import annotations

import math
from typing import Dict, Optional

import numpy as np

from orchestration.paper.references.solve import system_lti

def loop_at_delay(system, delay_instance: str = "delay"):
    """Frequency response helper: the loop cut at a TransportDelay.

    Returns ``(P, theta)`` where ``P(omega)`` is the complex gain from the delay's output ``w``
    to its input ``z`` with every source at zero, so that the loop gain is
    ``L(j omega) = -P(j omega) e^{-j omega theta}`` (negative-feedback convention).
    Only the named delay may be present (no other delay in the loop).
    """
    lti = system_lti(system)
    w = f"{delay_instance}.w"
    z = f"{delay_instance}.z"
    if len(lti.delays) != 1:
        raise ValueError("loop_at_delay needs exactly one delay in the diagram")
    j = lti.inputs.index(w)
    i = lti.outputs.index(z)
    theta = lti.delays[0][2]
    A, b, c, d = lti.A, lti.B[:, j], lti.C[i], lti.D[i, j]
    I = np.eye(lti.nx)

    def P(omega):
        # one batched solve of (j omega_k I - A) x_k = b for every frequency at once
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        M = 1j * omega[:, None, None] * I - A
        x = np.linalg.solve(M, np.broadcast_to(b.astype(complex), (omega.size, b.size))[..., None])
        return x[..., 0] @ c + d

    return P, theta


def delay_margin(system, delay_instance: str = "delay",
                 omegas: Optional[np.ndarray] = None) -> Dict[str, float]:
    """Gain crossover, phase margin [deg] and the largest delay the loop tolerates [s].

    Computed on the exact delay (``e^{-j omega theta}``), not on a Pade approximation:
    the delay margin is ``min over crossovers of (phase margin at theta=0)/omega_c``.
    """
    P, theta = loop_at_delay(system, delay_instance)
    if omegas is None:
        omegas = np.logspace(-4, 5, 20000)
    L0 = -P(omegas)
    mag = np.abs(L0)
    out = {"delay": theta, "crossover": math.nan, "phase_margin_deg": math.nan,
           "critical_delay": math.inf}
    idx = np.where(np.diff(np.sign(mag - 1.0)) != 0)[0]
    best = math.inf
    for i in idx:
        # refine by linear interpolation in log(omega)
        f = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        wc = math.exp(math.log(omegas[i]) + f * (math.log(omegas[i + 1]) - math.log(omegas[i])))
        ph0 = float(np.angle(-P(wc)[0]))  # phase of L at theta = 0, in (-pi, pi]
        pm0 = math.pi + ph0  # phase margin with no delay
        pm0 = pm0 % (2 * math.pi)
        crit = pm0 / wc
        if crit < best:
            best = crit
            pm = pm0 - wc * theta
            out.update(crossover=wc, phase_margin_deg=math.degrees(
                (pm + math.pi) % (2 * math.pi) - math.pi), critical_delay=crit)
    return out


def mimc_unit_step(t, alpha: float = 2.0, delay: float = 0.0) -> np.ndarray:
    """Analytic unit-step response of the ideal M-IMC loop, ``1 - exp(-(t-delay)/alpha)``."""
    t = np.asarray(t, float)
    return np.where(t >= delay, 1.0 - np.exp(-(t - delay) / alpha), 0.0)


def pade_delay_tf(theta: float, order: int = 10):
    """``e^{-theta s}`` as python-control's Pade approximation (for cross-checks)."""
    import control

    num, den = control.pade(theta, order)
    return control.tf(num, den)
