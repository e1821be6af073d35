"""Cost of one communication step of the controller FMUs, through fmpy and of their bare cores.

Measures, at h = 1 ms, for PIDController (with active limits), IMCController, MIMCController
(eq. 8 and eq. 19) and SmithPredictorMIMC (model delay 1.5 s, so a buffer of 1500 samples, and
a delay that is not a multiple of the step, so every step integrates across a breakpoint):

* ``doStep``: the mean wall time of ``fmi2DoStep`` alone, through fmpy;
* ``exchange``: one master cycle, set r and y + get the outputs + ``fmi2DoStep``;
* ``core``: the bare numerical core's work for one step (``output`` + ``step``), without FMI.

The budget is 20 us per ``doStep``.  Usage::

    python benchmarks/bench_fmu_controllers.py [--steps N] [--repeat R] [--json FILE]

The figures are the best of R runs of N steps (the minimum is the least disturbed by other
processes on the machine).  This is a script, not a test: nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from orchestration.build import build_fmu  # noqa: E402
from orchestration.fmu import FMUPackage  # noqa: E402
from pza_fmu_src.core.controllers import (IMCCore, MIMCCore, PIDCore,  # noqa: E402
                                          SmithPredictorCore)

H = 1e-3
BUDGET_US = 20.0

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


def _best(fn, steps: int, repeat: int) -> float:
    """Best mean time per step [us] of ``fn(steps)`` over ``repeat`` runs."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(steps)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best * 1e6


def _signals(t: float):
    return 1e-6 * math.sin(t), 1e-6 * math.cos(3.0 * t)


def bench_fmu(pkg: FMUPackage, params: dict, outputs, steps: int, repeat: int) -> dict:
    result = {}
    for mode in ("doStep", "exchange"):
        inst = pkg.instantiate("bench")
        try:
            inst.initialize(parameters=params)
            slave = inst._slave  # the raw fmpy FMU2Slave: measure fmpy + the FMU, not our layer
            vr_in = [inst.vr("r")[1], inst.vr("y")[1]]
            vr_out = [inst.vr(name)[1] for name in outputs]
            clock = [0]  # step counter across runs: time keeps increasing, t = n * h

            if mode == "doStep":
                slave.setReal(vr_in, list(_signals(0.0)))

                def run(n_steps):
                    n0 = clock[0]
                    for n in range(n0, n0 + n_steps):
                        slave.doStep(n * H, H)
                    clock[0] = n0 + n_steps
            else:
                def run(n_steps):
                    n0 = clock[0]
                    for n in range(n0, n0 + n_steps):
                        t = n * H
                        slave.setReal(vr_in, list(_signals(t)))
                        slave.getReal(vr_out)
                        slave.doStep(t, H)
                    clock[0] = n0 + n_steps

            run(2000)  # warm up, and fill the Smith predictor's buffer (1.5 s = 1500 steps)
            result[mode] = _best(run, steps, repeat)
        finally:
            inst.close()
    return result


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

    run(2000)
    return _best(run, steps, repeat)


def run(steps: int = 20000, repeat: int = 5) -> dict:
    with tempfile.TemporaryDirectory(prefix="pza_bench_") as tmp:
        results = {}
        packages = {}
        try:
            for label, (model, params, outputs, make) in CASES.items():
                if model not in packages:
                    packages[model] = FMUPackage(build_fmu(model, Path(tmp)))
                fmu = bench_fmu(packages[model], params, outputs, steps, repeat)
                results[label] = {"doStep_us": fmu["doStep"], "exchange_us": fmu["exchange"],
                                  "core_us": bench_core(make, steps, repeat),
                                  "budget_us": BUDGET_US,
                                  "within_budget": fmu["doStep"] <= BUDGET_US}
        finally:
            for pkg in packages.values():
                pkg.cleanup()
    return {"h": H, "steps": steps, "repeat": repeat, "python": platform.python_version(),
            "machine": platform.machine(), "results": results}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    report = run(args.steps, args.repeat)
    print(f"h = {report['h'] * 1e3:g} ms, best of {args.repeat} x {args.steps} steps, "
          f"Python {report['python']}")
    print(f"{'controller':34s} {'doStep':>9s} {'exchange':>9s} {'core':>9s}  budget {BUDGET_US:g} us")
    for label, r in report["results"].items():
        print(f"{label:34s} {r['doStep_us']:8.2f}u {r['exchange_us']:8.2f}u {r['core_us']:8.2f}u  "
              f"{'ok' if r['within_budget'] else 'OVER'}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
