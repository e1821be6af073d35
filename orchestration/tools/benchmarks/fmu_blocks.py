"""Cost of one communication step of the small blocks, through fmpy and of their bare cores.

Measures, at h = 1 ms, for TransportDelay (delay 1.5 s, so a full buffer of 1500 samples),
SignalSource (pulse and band-limited white noise) and Sum:

* ``doStep``: the mean wall time of ``fmi2DoStep`` alone, through fmpy;
* ``exchange``: one master cycle, set the inputs + get the output + ``fmi2DoStep``;
* ``core``: the bare numerical core's work for one step (``step`` + ``output``), without FMI.

The budget is 20 us per ``doStep``.  Usage::

    python benchmarks/bench_fmu_blocks.py  (or python -m orchestration.tools.benchmarks.fmu_blocks) [--steps N] [--repeat R] [--json FILE]

The figures are the best of R runs of N steps (the minimum is the least disturbed by other
processes on the machine).  This is a script, not a test: nothing here asserts a time.
"""
from __future__ import annotations

import math
import sys

from orchestration.tools.benchmarks.fmu_common import H, best, main, run_cases
from pza_fmu_src.core.delay import TransportDelayCore
from pza_fmu_src.core.signals import SignalSourceCore, Waveform

# label: (model, parameters, inputs); every block's output is y
CASES = {
    "TransportDelay (delay 1.5 s)": ("TransportDelay", dict(delay=1.5), ("u",)),
    "SignalSource pulse": ("SignalSource", dict(waveform=2, start_time=0.5, width=1.0), ()),
    "SignalSource noise": ("SignalSource", dict(waveform=3, noise_power=0.1, sample_time=0.1), ()),
    "Sum": ("Sum", dict(k1=1.0, k2=-1.0), ("u1", "u2")),
}


def _signals(t: float) -> list:
    u = math.sin(t)
    return [u, u]  # the first len(inputs) are used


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
    out["TransportDelay (delay 1.5 s)"] = best(run_delay, steps, repeat)

    for name, wf, kw in (("SignalSource pulse", Waveform.PULSE, dict(start_time=0.5, width=1.0)),
                         ("SignalSource noise", Waveform.NOISE, dict(noise_power=0.1))):
        src = SignalSourceCore(wf, **kw)

        def run_src(n_steps, src=src):
            for n in range(n_steps):
                src(n * H + H)

        out[name] = best(run_src, steps, repeat)

    k1, k2, k3 = 1.0, -1.0, 0.0

    def run_sum(n_steps):
        for n in range(n_steps):
            u = n * H
            k1 * u + k2 * u + k3 * 0.0

    out["Sum"] = best(run_sum, steps, repeat)
    return out


def run(steps: int = 20000, repeat: int = 5) -> dict:
    cases = {label: (model, params, inputs, ("y",))
             for label, (model, params, inputs) in CASES.items()}
    return run_cases(cases, bench_cores(steps, repeat), _signals, steps, repeat)


if __name__ == "__main__":
    sys.exit(main(__doc__.splitlines()[0], run, "block"))
