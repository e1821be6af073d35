"""What the per-FMU benchmark scripts share: timing, the fmpy loops, the report.

``bench_fmu`` measures one FMU through fmpy's raw ``FMU2Slave`` (fmpy + the FMU, not our
name-based layer) in two modes: ``doStep`` alone, and a master's exchange (set the inputs, get
the outputs, ``fmi2DoStep``).  Figures are the best of ``repeat`` runs of ``steps`` steps: the
minimum is the least disturbed by other processes.  Nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import tempfile
import time
from pathlib import Path
from typing import Callable, Dict, Mapping, Sequence

from orchestration.components.build import build_fmu
from orchestration.engine.fmu import FMUPackage
from orchestration.util.output import atomic_write_text

H = 1e-3
BUDGET_US = 20.0


def best(fn: Callable[[int], None], steps: int, repeat: int) -> float:
    """Best mean time per step [us] of ``fn(steps)`` over ``repeat`` runs."""
    t_best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(steps)
        t_best = min(t_best, (time.perf_counter() - t0) / steps)
    return t_best * 1e6


def bench_fmu(pkg: FMUPackage, params: dict, inputs: Sequence[str], outputs: Sequence[str],
              signals: Callable[[float], list], steps: int, repeat: int) -> Dict[str, float]:
    """``{"doStep": us, "exchange": us}`` of one FMU; ``signals(t)`` gives the input values."""
    result = {}
    for mode in ("doStep", "exchange"):
        inst = pkg.instantiate("bench")
        try:
            inst.initialize(parameters=params)
            slave = inst._slave  # the raw fmpy FMU2Slave: measure fmpy + the FMU, not our layer
            vr_in = [inst.vr(name)[1] for name in inputs]
            vr_out = [inst.vr(name)[1] for name in outputs]
            clock = [0]  # step counter across runs: time keeps increasing, t = n * h
            if vr_in:
                slave.setReal(vr_in, signals(0.0)[:len(vr_in)])

            if mode == "doStep":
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
                        if vr_in:
                            slave.setReal(vr_in, signals(t)[:len(vr_in)])
                        slave.getReal(vr_out)
                        slave.doStep(t, H)
                    clock[0] = n0 + n_steps

            run(2000)  # warm up, and fill delay buffers (1.5 s = 1500 steps)
            result[mode] = best(run, steps, repeat)
        finally:
            inst.close()
    return result


def run_cases(cases: Mapping[str, tuple], cores: Mapping[str, float],
              signals: Callable[[float], list], steps: int, repeat: int) -> dict:
    """Every case ``label: (model, parameters, inputs, outputs)`` through fmpy, next to the bare
    core's cost ``cores[label]``; FMUs are built afresh into a temporary folder."""
    results = {}
    with tempfile.TemporaryDirectory(prefix="pza_bench_") as tmp:
        packages: Dict[str, FMUPackage] = {}
        try:
            for label, (model, params, inputs, outputs) in cases.items():
                if model not in packages:
                    packages[model] = FMUPackage(build_fmu(model, Path(tmp)))
                fmu = bench_fmu(packages[model], params, inputs, outputs, signals, steps, repeat)
                results[label] = {"doStep_us": fmu["doStep"], "exchange_us": fmu["exchange"],
                                  "core_us": cores[label], "budget_us": BUDGET_US,
                                  "within_budget": fmu["doStep"] <= BUDGET_US}
        finally:
            for pkg in packages.values():
                pkg.cleanup()
    return {"h": H, "steps": steps, "repeat": repeat, "python": platform.python_version(),
            "machine": platform.machine(), "results": results}


def main(description: str, run: Callable[[int, int], dict], what: str, argv=None) -> int:
    """The command line of a benchmark script: run it, print the table, write JSON."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    report = run(args.steps, args.repeat)
    print(f"h = {report['h'] * 1e3:g} ms, best of {args.repeat} x {args.steps} steps, "
          f"Python {report['python']}")
    width = max([len(what)] + [len(label) for label in report["results"]]) + 1
    print(f"{what:{width}s} {'doStep':>9s} {'exchange':>9s} {'core':>9s}  budget {BUDGET_US:g} us")
    for label, r in report["results"].items():
        print(f"{label:{width}s} {r['doStep_us']:8.2f}u {r['exchange_us']:8.2f}u "
              f"{r['core_us']:8.2f}u  {'ok' if r['within_budget'] else 'OVER'}")
    if args.json:
        atomic_write_text(args.json, json.dumps(report, indent=2))
    return 0
