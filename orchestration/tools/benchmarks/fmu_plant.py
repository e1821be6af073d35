"""Cost of one PiezoActuator doStep through fmpy and of the bare core, against the budgets.

Run: ``python benchmarks/bench_fmu_plant.py`` (or ``python -m orchestration.tools.benchmarks.fmu_plant``).  The input changes at every step (random
voltages up to 100 V), the plant's worst case: it never settles, so the internal sub-steps stay
at their finest.  Printed: microseconds per step (median of repeats) and the budget where one is
set (doStep at h = 1 ms: 100 us with hysteresis, 30 us without).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from orchestration.components.build import build_fmu
from orchestration.engine.fmu import FMUPackage
from pza_fmu_src.core.plant import PiezoPlant

BUDGET_US = {(1e-3, True): 100.0, (1e-3, False): 30.0}


def _inputs(n: int, seed: int = 0) -> list:
    return [float(u) for u in np.random.default_rng(seed).uniform(-100.0, 100.0, n)]


def bench_core(h: float, hysteresis: bool, n: int, repeats: int) -> float:
    us = _inputs(n)
    times = []
    for _ in range(repeats):
        plant = PiezoPlant(hysteresis=hysteresis)
        plant.step(1.0, h)  # build the cached maps outside the timing
        t0 = time.perf_counter()
        for u in us:
            plant.step(u, h)
        times.append((time.perf_counter() - t0) / n)
    return statistics.median(times) * 1e6


def bench_fmu(package: FMUPackage, h: float, hysteresis: bool, n: int, repeats: int) -> float:
    us = _inputs(n)
    times = []
    for r in range(repeats):
        inst = package.instantiate(f"plant{r}")
        try:
            inst.initialize(parameters={"hysteresis": hysteresis})
            vr = inst.vr("u")[1]
            slave = inst._slave  # the raw fmpy calls, as a master's inner loop makes them
            do_step, set_real = slave.doStep, slave.setReal
            set_real([vr], [1.0])
            do_step(0.0, h)
            t0 = time.perf_counter()
            t = h
            for k, u in enumerate(us):
                set_real([vr], [u])
                do_step(t, h)
                t = (k + 2) * h
            times.append((time.perf_counter() - t0) / n)
        finally:
            inst.close()
    return statistics.median(times) * 1e6


def bench_fmu_call_overhead(package: FMUPackage, n: int) -> float:
    """setReal + doStep of a plant with hysteresis off at a tiny step: mostly fmpy + pythonfmu."""
    return bench_fmu(package, 1e-6, False, n, 3)


def bench_fmu_exchange(package: FMUPackage, h: float, hysteresis: bool, n: int,
                       repeats: int) -> float:
    """One master cycle through fmpy: setReal(u) + getReal(x) + doStep [us]."""
    us = _inputs(n)
    times = []
    for r in range(repeats):
        inst = package.instantiate(f"plantx{r}")
        try:
            inst.initialize(parameters={"hysteresis": hysteresis})
            vr, vx = inst.vr("u")[1], inst.vr("x")[1]
            slave = inst._slave
            do_step, set_real, get_real = slave.doStep, slave.setReal, slave.getReal
            set_real([vr], [1.0])
            do_step(0.0, h)
            t0 = time.perf_counter()
            for k, u in enumerate(us):
                set_real([vr], [u])
                get_real([vx])
                do_step((k + 1) * h, h)
            times.append((time.perf_counter() - t0) / n)
        finally:
            inst.close()
    return statistics.median(times) * 1e6


def run(steps: int = 2000, repeat: int = 5) -> dict:
    """The figures at h = 1 ms, in the layout of the other benchmarks' ``run()``."""
    with tempfile.TemporaryDirectory() as tmp:
        package = FMUPackage(build_fmu("PiezoActuator", Path(tmp)))
        try:
            results = {}
            for hysteresis in (True, False):
                label = f"PiezoActuator (hysteresis {'on' if hysteresis else 'off'})"
                results[label] = {
                    "doStep_us": bench_fmu(package, 1e-3, hysteresis, steps, repeat),
                    "exchange_us": bench_fmu_exchange(package, 1e-3, hysteresis, steps, repeat),
                    "core_us": bench_core(1e-3, hysteresis, steps, repeat),
                    "budget_us": BUDGET_US[(1e-3, hysteresis)]}
        finally:
            package.cleanup()
    return {"h": 1e-3, "steps": steps, "repeat": repeat, "results": results,
            "note": "doStep_us is setReal(u) + doStep (the plant's input changes every step)"}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per measurement at h=1 ms")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        package = FMUPackage(build_fmu("PiezoActuator", Path(tmp)))
        try:
            print(f"{'':10s} {'h [s]':>7s} {'hysteresis':>10s} {'us/step':>9s} {'budget':>8s}")
            for h in (1e-3, 1e-2, 1e-1):
                n = max(100, int(args.steps * 1e-3 / h)) if h > 1e-3 else args.steps
                for hysteresis in (True, False):
                    for what in ("fmpy", "core"):
                        if what == "fmpy":
                            cost = bench_fmu(package, h, hysteresis, n, args.repeats)
                        else:
                            cost = bench_core(h, hysteresis, n, args.repeats)
                        budget = BUDGET_US.get((h, hysteresis)) if what == "fmpy" else None
                        mark = f"{budget:8.0f}" if budget else f"{'-':>8s}"
                        verdict = "" if not budget else ("  ok" if cost <= budget else "  OVER")
                        print(f"{what:10s} {h:7g} {str(hysteresis):>10s} {cost:9.1f} {mark}{verdict}")
            print(f"fmpy+pythonfmu+PzaSlave per call (h=1e-6, linear): "
                  f"{bench_fmu_call_overhead(package, args.steps):.1f} us")
        finally:
            package.cleanup()


if __name__ == "__main__":
    main()
