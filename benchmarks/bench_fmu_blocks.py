"""Cost of one communication step of the small blocks, through fmpy and of their bare cores.

Measures, at h = 1 ms, for TransportDelay (delay 1.5 s, so a full buffer of 1500 samples),
SignalSource (pulse and band-limited white noise) and Sum:

* ``doStep``: the mean wall time of ``fmi2DoStep`` alone, through fmpy;
* ``exchange``: one master cycle, set the inputs + get the output + ``fmi2DoStep``;
* ``core``: the bare numerical core's work for one step (``step`` + ``output``), without FMI.

The budget is 20 us per ``doStep``.  Usage::

    python benchmarks/bench_fmu_blocks.py [--steps N] [--repeat R] [--json FILE]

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
from pza_fmu_src.core.delay import TransportDelayCore  # noqa: E402
from pza_fmu_src.core.signals import SignalSourceCore, Waveform  # noqa: E402

H = 1e-3
BUDGET_US = 20.0

CASES = {
    "TransportDelay (delay 1.5 s)": ("TransportDelay", dict(delay=1.5), {"u": "u"}),
    "SignalSource pulse": ("SignalSource", dict(waveform=2, start_time=0.5, width=1.0), {}),
    "SignalSource noise": ("SignalSource", dict(waveform=3, noise_power=0.1, sample_time=0.1), {}),
    "Sum": ("Sum", dict(k1=1.0, k2=-1.0), {"u1": "u", "u2": "u"}),
}


def _best(fn, steps: int, repeat: int) -> float:
    """Best mean time per step [us] of ``fn(steps)`` over ``repeat`` runs."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(steps)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best * 1e6


def bench_fmu(pkg: FMUPackage, params: dict, inputs: dict, steps: int, repeat: int) -> dict:
    result = {}
    for mode in ("doStep", "exchange"):
        inst = pkg.instantiate("bench")
        try:
            inst.initialize(parameters=params)
            slave = inst._slave  # the raw fmpy FMU2Slave: measure fmpy + the FMU, not our layer
            vr_in = [inst.vr(name)[1] for name in inputs]
            vr_y = [inst.vr("y")[1]]
            clock = [0]  # step counter across runs: time keeps increasing, t = n * h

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
                            u = math.sin(t)
                            slave.setReal(vr_in, [u] * len(vr_in))
                        slave.getReal(vr_y)
                        slave.doStep(t, H)
                    clock[0] = n0 + n_steps

            run(2000)  # warm up, and fill the delay buffer (1.5 s = 1500 steps)
            result[mode] = _best(run, steps, repeat)
        finally:
            inst.close()
    return result


def bench_cores(steps: int, repeat: int) -> dict:
    out = {}

    delay = TransportDelayCore(1.5)
    clock = [0]

    def run_delay(n_steps):
        n0 = clock[0]
        for n in range(n0, n0 + n_steps):
            t = n * H
            u = math.sin(t)
            delay.step(t, H, u)
            delay.output(t + H, u)
        clock[0] = n0 + n_steps

    run_delay(2000)
    out["TransportDelay (delay 1.5 s)"] = _best(run_delay, steps, repeat)

    for name, wf, kw in (("SignalSource pulse", Waveform.PULSE, dict(start_time=0.5, width=1.0)),
                         ("SignalSource noise", Waveform.NOISE, dict(noise_power=0.1))):
        src = SignalSourceCore(wf, **kw)

        def run_src(n_steps, src=src):
            for n in range(n_steps):
                src(n * H + H)

        out[name] = _best(run_src, steps, repeat)

    k1, k2, k3 = 1.0, -1.0, 0.0

    def run_sum(n_steps):
        for n in range(n_steps):
            u = n * H
            k1 * u + k2 * u + k3 * 0.0

    out["Sum"] = _best(run_sum, steps, repeat)
    return out


def run(steps: int = 20000, repeat: int = 5) -> dict:
    with tempfile.TemporaryDirectory(prefix="pza_bench_") as tmp:
        results = {}
        cores = bench_cores(steps, repeat)
        packages = {}
        try:
            for label, (model, params, inputs) in CASES.items():
                if model not in packages:
                    packages[model] = FMUPackage(build_fmu(model, Path(tmp)))
                fmu = bench_fmu(packages[model], params, dict.fromkeys(inputs), steps, repeat)
                results[label] = {"doStep_us": fmu["doStep"], "exchange_us": fmu["exchange"],
                                  "core_us": cores[label], "budget_us": BUDGET_US,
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
    print(f"{'block':32s} {'doStep':>9s} {'exchange':>9s} {'core':>9s}  budget {BUDGET_US:g} us")
    for label, r in report["results"].items():
        print(f"{label:32s} {r['doStep_us']:8.2f}u {r['exchange_us']:8.2f}u {r['core_us']:8.2f}u  "
              f"{'ok' if r['within_budget'] else 'OVER'}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
