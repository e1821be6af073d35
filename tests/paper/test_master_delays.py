"""No fixed-step algorithm of the master shortens a delay (issue 15, item 1).

References: the analytic delayed sine ``A sin(2 pi f (t - d))`` (a TransportDelay interpolates
its input linearly between samples: error at most ``A (2 pi f h)^2 / 8``), and the monolithic
references of :mod:`orchestration.paper.references` (exact delays) for the paper's delayed loops.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from orchestration.engine.master import GaussSeidel, simulate
from orchestration.engine.system import Component, Connection, System
from orchestration.paper.scenarios.hysteresis import STACKS

A, F, D, H = 1.0, 0.5, 0.3, 0.01


def delayed_sine():
    return System("delayed_sine", [
        Component("source", "SignalSource", {"waveform": 4, "amplitude": A, "frequency": F,
                                             "start_time": 0.0}),
        Component("delay", "TransportDelay", {"delay": D}),
        Component("out", "Sum", {"k1": 1.0, "k2": 0.0, "k3": 0.0})],
        [Connection("source.y", "delay.u"), Connection("delay.y", "out.u1")],
        record=["out.y"])


def _error(res):
    t = res.time
    exact = np.where(t >= D, A * np.sin(2 * math.pi * F * (t - D)), 0.0)
    return float(np.max(np.abs(res["out.y"] - exact)))


INTERPOLATION = A * (2 * math.pi * F * H) ** 2 / 8  # the linear interpolation's own error


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_default_algorithms_delay_exactly(fmu_dir, algorithm):
    res = simulate(delayed_sine(), 3.0, H, fmu_dir=fmu_dir, algorithm=algorithm,
                   on_message=None)
    assert _error(res) <= 1.01 * INTERPOLATION


def test_the_feedthrough_order_is_one_step_short(fmu_dir):
    """The check discriminates: delayed after its feeder, the delay commits the value at
    ``t + h`` as the sample at ``t`` -- an error of about ``2 pi f A h``, far above the bound."""
    res = simulate(delayed_sine(), 3.0, H, fmu_dir=fmu_dir,
                   algorithm=GaussSeidel(order="feedthrough"), on_message=None)
    assert _error(res) > 0.8 * 2 * math.pi * F * A * H > 10 * INTERPOLATION


# the paper's delayed loops at 10 ms, against their references: the settling time within
# max(1 % of the time after the event, 0.05 s) and the largest difference within the 2 % band
DELAYED = [pytest.param("fig14", "SP-MIMC", marks=pytest.mark.xfail(
               strict=True, reason="issue 24: around the set point (not y(40-)) Gauss-Seidel "
               "at 10 ms settles 0.131 s after the reference (32.954 vs 32.823 s), just above "
               "the 1 % (0.128 s) tolerance; it was 0.11 s with the old centre")),
           ("fig15", "SP-MIMC"), ("fig17", "IMC")]


@pytest.mark.parametrize("sid,run", DELAYED, ids=["fig14/SP-MIMC", "fig15/SP-MIMC",
                                                  "fig17/IMC"])
def test_delayed_loops_at_10_ms_agree_with_their_references(fmu_dir, sid, run):
    from orchestration.tools.runner import run as run_scenario
    from orchestration.paper.scenarios import UNIT, get

    scn = get(sid)
    info = run_scenario(scn, run, None, step=0.01, fmu_dir=fmu_dir,
                        overrides={"plant.hysteresis": False})
    ref = info.reference_metrics
    assert ref["max_abs_diff"] <= 0.02 * UNIT, ref["max_abs_diff_units"]
    st, st_ref = info.metrics["settling_time"], ref["settling_time"]
    event = scn.window(scn.primary).start
    assert st is not None and st_ref is not None
    assert abs(st - st_ref) <= max(0.01 * (st_ref - event), 0.05), (st, st_ref)


# the main job (reproduce: 10 ms, its algorithm) on the runs whose derivative kicks a held
# 10 ms step cannot carry (issue 15, item 2); scenario settings (hysteresis on)
@pytest.mark.parametrize("sid,run", [("fig15", "MIMC"), ("fig16", "MIMC")])
def test_the_main_job_agrees_with_the_references_where_kicks_are_replayed(fmu_dir, sid, run):
    from orchestration.tools.reproduce import REPRODUCE_ALGORITHM, reproduce_step
    from orchestration.tools.runner import agrees_with_reference
    from orchestration.tools.runner import run as run_scenario
    from orchestration.paper.scenarios import get

    scn = get(sid)
    h = reproduce_step(scn, None, run)
    assert h >= 0.01  # the main job's own step, not a finer one
    info = run_scenario(scn, run, None, step=h, algorithm=REPRODUCE_ALGORITHM, fmu_dir=fmu_dir)
    assert agrees_with_reference(scn, info) is True, info.reference_metrics["max_abs_diff_units"]
    if sid == "fig15":  # the check discriminates: held inputs are 6.6 bands off there
        held = run_scenario(scn, run, None, step=h, algorithm="gauss-seidel", fmu_dir=fmu_dir)
        assert agrees_with_reference(scn, held) is False


def _main_job_runs():
    from orchestration.tools.reproduce import REPRODUCE_STEPS
    from orchestration.paper.scenarios import get

    # fig16 MIMC-Tf1ms: its settling time is decided by a 6 ms echo of the derivative kick
    # 1.2 times the band high, which the main job's step does not resolve (co-sim 5.66 s,
    # reference 8.01 s, max |co-sim - ref| a third of the band); the report flags it, and
    # tests/paper/test_readings_text.py pins both numbers against python-control
    # the stack copies (fig11-bouc-wen, ...) have no linear reference (their controllers are
    # limited, their plant hysteretic): tests/paper/test_hysteresis_scenarios.py checks them
    # against the same loop with hysteresis off
    stack = tuple(f"-{label}" for label in STACKS)
    return [(sid, run) for sid in REPRODUCE_STEPS if sid != "fig12"  # noise: no band
            and not sid.endswith(stack)
            for run in get(sid).run_names if (sid, run) != ("fig16", "MIMC-Tf1ms")]


# issue 15, item 2: every closed-loop run with the main job's own settings (reproduce's step
# of its scenario, its algorithm, hysteresis on as in the scenarios) within the 2 % band of
# its reference, its settling time within max(1 % of the time after the event, 0.05 s)
@pytest.mark.parametrize("sid,run", _main_job_runs())
def test_every_closed_loop_run_of_the_main_job_agrees_with_its_reference(fmu_dir, sid, run):
    from orchestration.tools.reproduce import REPRODUCE_ALGORITHM, reproduce_step
    from orchestration.tools.runner import agrees_with_reference
    from orchestration.tools.runner import run as run_scenario
    from orchestration.paper.scenarios import get

    scn = get(sid)
    info = run_scenario(scn, run, None, step=reproduce_step(scn, None, run),
                        algorithm=REPRODUCE_ALGORITHM, fmu_dir=fmu_dir)
    m, ref = info.metrics, info.reference_metrics
    assert agrees_with_reference(scn, info) is True, (
        ref["max_abs_diff_units"], m["settling_time"], ref.get("settling_time"))
