"""Convergence of the co-simulation to the monolithic reference, and the better masters.

The reference (:mod:`orchestration.paper.references`) is an independent linear model of the same
diagram, integrated exactly; the plant's hysteresis is off so that both integrate the same
equations.  Errors are the largest |output.y - reference| over the communication points.
Nothing here measures time.
"""
from __future__ import annotations

import numpy as np
import pytest

from orchestration.paper import references as R
from orchestration.tools.bench import observed_order
from orchestration.engine.master import GaussSeidel, VariableStep, simulate
from orchestration.paper.scenarios import UNIT, get

OUTPUT = "output.y"
STOP = 25.0  # the fig11 pulse starts at 20 s: quiet, an edge, then 5 s of recovery
STEPS = (0.04, 0.02, 0.01)  # the pulse edge at 20 s is on every grid


@pytest.fixture(scope="module")
def loop():
    system = get("fig11").system("MIMC", {"plant.hysteresis": False})
    ref = R.reference(system, STOP, 5e-4, record=[OUTPUT])
    return system, ref


def _error(res, ref) -> float:
    assert res.ok, res.error
    return float(np.max(np.abs(np.interp(res.time, ref.time, ref[OUTPUT]) - res[OUTPUT])))


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_zero_order_hold_is_first_order(fmu_dir, loop, algorithm):
    system, ref = loop
    errors = [_error(simulate(system, STOP, h, fmu_dir=fmu_dir, algorithm=algorithm,
                              on_message=None), ref) for h in STEPS]
    assert observed_order(STEPS, errors) >= 0.9, errors
    assert errors[-1] < 0.01 * UNIT


@pytest.mark.parametrize("coupling", ["linear", "quadratic"])
def test_extrapolation_reduces_the_error_at_large_steps(fmu_dir, loop, coupling):
    """Not second order over these steps (see docs/performance.md: a floor G*tau_sum*|u'|
    that no held input can remove), but a smaller error where the hold dominates."""
    system, ref = loop
    h = STEPS[0]
    zoh = _error(simulate(system, STOP, h, fmu_dir=fmu_dir, on_message=None), ref)
    ext = _error(simulate(system, STOP, h, fmu_dir=fmu_dir, on_message=None,
                          coupling=coupling), ref)
    assert ext < 0.7 * zoh, (ext, zoh)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_input_rates_make_the_mimc_loop_second_order(fmu_dir, loop, algorithm):
    """First-order hold through the FMUs' rate inputs (linear extrapolation where a source has
    not stepped yet).  Over 0.04-0.01 s the observed order is about 2.1 (Gauss-Seidel) and 2.0
    (Jacobi); at 0.005 s the error of the point right after each pulse edge stops at about
    2e-5 um: the plant's response to the 0.1-ms derivative kick of the controller, which it has
    not forgotten one step later and which no polynomial input over the step can carry
    (docs/performance.md, section 3a)."""
    system, ref = loop
    errors = [_error(simulate(system, STOP, h, fmu_dir=fmu_dir, algorithm=algorithm,
                              on_message=None, coupling="linear+rates"), ref)
              for h in STEPS]
    assert observed_order(STEPS, errors) >= 1.8, errors
    assert errors[-1] < 1e-4 * UNIT


def test_input_rates_keep_the_recorded_values_consistent(fmu_dir, loop):
    system, _ = loop
    system = system.__class__.from_dict({**system.to_dict(), "record": [
        "controller.u", "plant.u", "output.y", "controller.y", "plant.u_rate"]})
    res = simulate(system, 21.0, 0.02, fmu_dir=fmu_dir, on_message=None,
                   coupling="linear+rates")
    assert np.array_equal(res["controller.u"], res["plant.u"])
    assert np.array_equal(res["output.y"], res["controller.y"])
    assert np.any(res["plant.u_rate"] != 0.0)
    details = res.provenance["algorithm_details"]["extrapolation"]
    assert "controller.u -> plant.u" in details["rated"]
    assert "plant.x -> output.u1" not in details["rated"]  # a Sum has no rate inputs


def test_input_rates_need_an_extrapolation(fmu_dir, loop):
    """The deprecated spelling: input_rates alone names no extrapolation."""
    with pytest.raises(ValueError, match="input_rates"):
        simulate(loop[0], 1.0, 0.1, fmu_dir=fmu_dir, input_rates=True)


def test_extrapolation_keeps_the_recorded_values_consistent(fmu_dir, loop):
    """At every communication point the inputs hold the outputs they are connected to."""
    system, _ = loop
    system = system.__class__.from_dict({**system.to_dict(), "record": [
        "controller.u", "plant.u", "output.y", "controller.y"]})
    res = simulate(system, 21.0, 0.02, fmu_dir=fmu_dir, on_message=None, coupling="linear")
    assert np.array_equal(res["controller.u"], res["plant.u"])
    assert np.array_equal(res["output.y"], res["controller.y"])


def test_unknown_extrapolation_is_an_error(fmu_dir, loop):
    with pytest.raises(ValueError, match="cubic"):
        simulate(loop[0], 1.0, 0.1, fmu_dir=fmu_dir, coupling="cubic")
    with pytest.raises(ValueError, match="cubic"):  # the deprecated spelling too
        simulate(loop[0], 1.0, 0.1, fmu_dir=fmu_dir, extrapolation="cubic")


def test_variable_step_meets_its_tolerance_with_fewer_steps(fmu_dir, loop):
    system, ref = loop
    algo = VariableStep(tolerance=1e-3)
    res = simulate(system, STOP, 0.1, fmu_dir=fmu_dir, algorithm=algo, on_message=None)
    err = _error(res, ref)
    assert err <= 1e-3 * UNIT  # relative to the 1 um pulse
    assert res.provenance["algorithm_details"]["stats"]["accepted"] == algo.stats["accepted"]
    # the coarsest fixed step that is at least as accurate
    for h in (0.005, 0.002, 0.001, 0.0005):
        fixed = _error(simulate(system, STOP, h, fmu_dir=fmu_dir, on_message=None,
                                algorithm=GaussSeidel(order="feedthrough")), ref)
        if fixed <= err:
            break
    else:
        pytest.fail("no fixed step down to 0.5 ms is as accurate")
    assert algo.stats["sweeps"] < round(STOP / h), (algo.stats, h)


# ---------------------------------------------------------------- variable step, delayed loop
DELAYED_STOP = 9.0  # fig17/IMC with the pulse moved to 5 s: step, its replay at 1.5 s, pulse,
#                     its replay at 6.5 s


@pytest.fixture(scope="module")
def delayed_loop():
    system = get("fig17").system("IMC", {"plant.hysteresis": False,
                                         "disturbance.start_time": 5.0})
    ref = R.reference(system, DELAYED_STOP, 5e-4, record=[OUTPUT])
    return system, ref


def test_breakpoints_are_the_edges_and_their_echoes_through_the_delays(fmu_dir, delayed_loop):
    from orchestration.engine.master import Execution, FMUFactory, breakpoints, exact_delay_order

    system, _ = delayed_loop
    with Execution(system, FMUFactory(fmu_dir), stop_time=DELAYED_STOP, on_message=None) as ex:
        bps = breakpoints(ex, DELAYED_STOP)
        order = exact_delay_order(ex)
    # the set-point step at 0 and the pulse at 5 s (its end at 65 s is after the stop), each
    # shifted by every multiple of the 1.5 s delay
    expected = sorted({round(e + 1.5 * k, 9) for e in (0.0, 5.0) for k in range(7)
                       if e + 1.5 * k <= DELAYED_STOP})
    assert np.allclose(bps, expected, rtol=0, atol=1e-9)
    # the delay steps before the plant that feeds it, the sources after every other instance
    assert order.index("delay") < order.index("plant") < order.index("controller")
    assert set(order[-2:]) == {"reference", "disturbance"}


def test_variable_step_meets_its_tolerance_on_a_delayed_loop_with_fewer_sweeps(
        fmu_dir, delayed_loop):
    """The delay replays 1.5 s later what the loop did; the sources' edges and their replays
    are breakpoints.  The tolerance is an error per um of response (``loop_scales``)."""
    from orchestration.tools.bench import loop_scales

    system, ref = delayed_loop
    tol = 1e-3
    algo = VariableStep(tolerance=tol, scales=loop_scales(system))
    res = simulate(system, DELAYED_STOP, 0.1, fmu_dir=fmu_dir, algorithm=algo, on_message=None)
    err = _error(res, ref)
    assert err <= tol * UNIT, (err, algo.stats)
    assert algo.stats["breakpoints"] == 10
    # the coarsest fixed step (Gauss-Seidel in the feedthrough order, the comparison of
    # docs/performance.md 3b) that is at least as accurate
    for h in (0.004, 0.002, 0.001, 0.0005):
        fixed = _error(simulate(system, DELAYED_STOP, h, fmu_dir=fmu_dir, on_message=None,
                                algorithm=GaussSeidel(order="feedthrough")), ref)
        if fixed <= err:
            break
    else:
        pytest.fail("no fixed step down to 0.5 ms is as accurate")
    assert algo.stats["sweeps"] < round(DELAYED_STOP / h), (algo.stats, h, fixed, err)


def test_variable_step_rejects_scales_of_unknown_outputs(fmu_dir, delayed_loop):
    from orchestration.engine.system import SystemDescriptionError

    with pytest.raises(SystemDescriptionError, match="plant.v"):
        simulate(delayed_loop[0], 0.2, 0.1, fmu_dir=fmu_dir, on_message=None,
                 algorithm=VariableStep(1e-3, scales={"plant.v": 1.0}))
    with pytest.raises(ValueError, match="scales"):
        VariableStep(1e-3, scales={"plant.x": 0.0})
