"""Cost of one communication step of the controller FMUs, through fmpy and of their bare cores.

Measures, at h = 1 ms, for PIDController (with active limits), IMCController, MIMCController
(eq. 8 and eq. 19) and SmithPredictorMIMC (model delay 1.5 s, so a buffer of 1500 samples, and
a delay that is not a multiple of the step, so every step integrates across a breakpoint):

* ``doStep``: the mean wall time of ``fmi2DoStep`` alone, through fmpy;
* ``exchange``: one master cycle, set r and y + get the outputs + ``fmi2DoStep``;
* ``core``: the bare numerical core's work for one step (``output`` + ``step``), without FMI.

The budget is 20 us per ``doStep``.  Usage::

    python benchmarks/bench_fmu_controllers.py  (or python -m orchestration.tools.benchmarks.fmu_controllers) [--steps N] [--repeat R] [--json FILE]

The figures are the best of R runs of N steps (the minimum is the least disturbed by other
processes on the machine).  This is a script, not a test: nothing here asserts a time.
"""
from __future__ import annotations

import math
import sys

from orchestration.tools.benchmarks.fmu_common import H, best, main, run_cases
from pza_fmu_src.core.controllers import IMCCore, MIMCCore, PIDCore, SmithPredictorCore

# label: (model, parameters, outputs, core factory)
CASES = {
    "PIDController (limited)": (
        "PIDController", dict(Kp=2e5, Ki=3e6, Kd=40.0, Tf=2e-3, u_min=-1.0, u_max=1.0), ("u",),
        lambda: PIDCore(2e5, 3e6, 40.0, 2e-3, -1.0, 1.0)),
    "IMCController (n = 2)": ("IMCController", {}, ("u", "y_model"), lambda: IMCCore()),
    "MIMCController (eq. 8)": ("MIMCController", {}, ("u",), lambda: MIMCCore()),
    "MIMCController (eq. 19, dT 2 s)": ("MIMCController", dict(design_delay=2.0), ("u",),
                                        lambda: MIMCCore(design_delay=2.0)),
    "SmithPredictorMIMC (1.5005 s)": ("SmithPredictorMIMC", dict(model_delay=1.5005),
                                      ("u", "y_pred"),
                                      lambda: SmithPredictorCore(model_delay=1.5005)),
}


def _signals(t: float) -> list:
    return [1e-6 * math.sin(t), 1e-6 * math.cos(3.0 * t)]  # r, y


def bench_core(make, steps: int, repeat: int) -> float:
    core = make()
    smith = isinstance(core, SmithPredictorCore)
    clock = [0]

    def run(n_steps):
        n0 = clock[0]
        for n in range(n0, n0 + n_steps):
            t = n * H
            r, y = _signals(t)
            core.output(r, y)
            if smith:
                core.step(r, y, H, t)
            else:
                core.step(r, y, H)
        clock[0] = n0 + n_steps

    run(2000)  # the Smith predictor's buffer full
    return best(run, steps, repeat)


def run(steps: int = 20000, repeat: int = 5) -> dict:
    cores = {label: bench_core(make, steps, repeat) for label, (*_, make) in CASES.items()}
    cases = {label: (model, params, ("r", "y"), outputs)
             for label, (model, params, outputs, _) in CASES.items()}
    return run_cases(cases, cores, _signals, steps, repeat)


if __name__ == "__main__":
    sys.exit(main(__doc__.splitlines()[0], run, "controller"))
