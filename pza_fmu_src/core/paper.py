"""The paper's constants, written once: every default of the FMUs, the scenarios and the
identification comes from here.

"Model-based control for second-order piezo actuator system with hysteresis in time-delay
environment": eq. 31 (the identified linear plant), eq. 26-28 (the Dahl hysteresis), eq. 9/10
(the second-order model the controllers carry) and section 5 (the IMC filter time constant, the
noise block).  SI units; the names are the equations'.

The monolithic references (``orchestration/paper/references/``) do *not* import this module: they
keep their own numbers, typed again from the paper, and a test compares them with the built
FMUs' start values.

Only the standard library is imported here: the module is packed into each FMU (in ``core/``).
"""
from __future__ import annotations

__all__ = ["M", "D", "K", "T", "A1", "A2", "G_DC", "B1", "B0", "U_P", "PLANT", "K_MODEL",
           "TAU_PROD", "TAU_SUM", "ALPHA", "NOISE_SAMPLE_TIME", "NOISE_SEED", "STEP_VOLTAGE",
           "SINE_TESTS"]

# ---------------------------------------------------------------------- eq. 31: the linear plant
#: moving mass [kg]
M = 0.1828
#: damping coefficient [N.s/m]
D = 190.154
#: stiffness [N/m]
K = 119206.85
#: piezoelectric coefficient, force per volt [N/V]
T = 0.0336

# ---------------------------------------------------------------------- eq. 26-28: Dahl hysteresis
#: Dahl coefficient of p2 |dx| [1/m] (eq. 27)
A1 = 115.732
#: Dahl coefficient of p1 dx [1/m^2] (eq. 28, with pi = 3.14 as the paper computes it)
A2 = 1098859.58
#: static gain of the measured step, 21.1 um / 75 V, in um/V: the paper's b1 = G_dc a2
G_DC = 0.281
#: hysteresis force per unit p1 [N/m^2] (eq. 28)
B1 = G_DC * A2
#: hysteresis force per unit p2 sgn(dx) [N/m] (initial slope S_0 = 0)
B0 = 0.0
#: Dahl input gain of dx [1] (eq. 23, 25)
U_P = 30.0

#: the PiezoActuator's parameters by their FMU names (eq. 31 and eq. 26-28)
PLANT = {"M": M, "D": D, "K": K, "T": T, "a1": A1, "a2": A2, "b1": B1, "b0": B0, "u_p": U_P}

# ---------------------------------------------------------------------- eq. 9/10: the model
#: plant model gain k [m/V] (eq. 9)
K_MODEL = 2.8186e-7
#: tau1 tau2 of the plant model [s^2] (eq. 9/10; tau1, tau2 are complex, their product real)
TAU_PROD = 1.5334e-6
#: tau1 + tau2 of the plant model [s] (eq. 9/10)
TAU_SUM = 1.5951e-3
#: IMC filter time constant alpha [s] (section 5)
ALPHA = 2.0

# ---------------------------------------------------------------------- section 4: the experiments
#: the open-loop step of Fig. 7 [V]
STEP_VOLTAGE = 75.0
#: the sinusoidal identification tests: (frequency [Hz], peak to peak [V])
SINE_TESTS = ((1.0, 10.0), (1.0, 50.0), (10.0, 10.0), (10.0, 50.0))

# ---------------------------------------------------------------------- section 5.2: the noise
#: sample time of the band-limited white noise [s]
NOISE_SAMPLE_TIME = 0.1
#: seed of the noise (Simulink's Band-Limited White Noise block default)
NOISE_SEED = 23341
