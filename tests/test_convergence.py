"""Convergence of the co-simulation to the monolithic reference, and the better masters.

The reference (:mod:`orchestration.references`) is an independent linear model of the same
diagram, integrated exactly; the plant's hysteresis is off so that both integrate the same
equations.  Errors are the largest |output.y - reference| over the communication points.
Nothing here measures time.
"""
from __future__ import annotations

import numpy as np
import pytest

from orchestration import references as R
from orchestration.bench import observed_order
from orchestration.master import VariableStep, simulate
from orchestration.scenarios import UNIT, get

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


@pytest.mark.parametrize("extrapolation", ["linear", "quadratic"])
def test_extrapolation_reduces_the_error_at_large_steps(fmu_dir, loop, extrapolation):
    """Not second order over these steps (see docs/performance.md: a floor G*tau_sum*|u'|
    that no held input can remove), but a smaller error where the hold dominates."""
    system, ref = loop
    h = STEPS[0]
    zoh = _error(simulate(system, STOP, h, fmu_dir=fmu_dir, on_message=None), ref)
    ext = _error(simulate(system, STOP, h, fmu_dir=fmu_dir, on_message=None,
                          extrapolation=extrapolation), ref)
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
                              on_message=None, extrapolation="linear", input_rates=True), ref)
              for h in STEPS]
    assert observed_order(STEPS, errors) >= 1.8, errors
    assert errors[-1] < 1e-4 * UNIT


def test_input_rates_keep_the_recorded_values_consistent(fmu_dir, loop):
    system, _ = loop
    system = system.__class__.from_dict({**system.to_dict(), "record": [
        "controller.u", "plant.u", "output.y", "controller.y", "plant.u_rate"]})
    res = simulate(system, 21.0, 0.02, fmu_dir=fmu_dir, on_message=None, extrapolation="linear",
                   input_rates=True)
    assert np.array_equal(res["controller.u"], res["plant.u"])
    assert np.array_equal(res["output.y"], res["controller.y"])
    assert np.any(res["plant.u_rate"] != 0.0)
    details = res.provenance["algorithm_details"]["extrapolation"]
    assert "controller.u -> plant.u" in details["rated"]
    assert "plant.x -> output.u1" not in details["rated"]  # a Sum has no rate inputs


def test_input_rates_need_an_extrapolation(fmu_dir, loop):
    with pytest.raises(ValueError, match="input_rates"):
        simulate(loop[0], 1.0, 0.1, fmu_dir=fmu_dir, input_rates=True)


def test_extrapolation_keeps_the_recorded_values_consistent(fmu_dir, loop):
    """At every communication point the inputs hold the outputs they are connected to."""
    system, _ = loop
    system = system.__class__.from_dict({**system.to_dict(), "record": [
        "controller.u", "plant.u", "output.y", "controller.y"]})
    res = simulate(system, 21.0, 0.02, fmu_dir=fmu_dir, on_message=None, extrapolation="linear")
    assert np.array_equal(res["controller.u"], res["plant.u"])
    assert np.array_equal(res["output.y"], res["controller.y"])


def test_unknown_extrapolation_is_an_error(fmu_dir, loop):
    with pytest.raises(ValueError, match="cubic"):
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
        fixed = _error(simulate(system, STOP, h, fmu_dir=fmu_dir, on_message=None), ref)
        if fixed <= err:
            break
    else:
        pytest.fail("no fixed step down to 0.5 ms is as accurate")
    assert algo.stats["sweeps"] < round(STOP / h), (algo.stats, h)
