"""The contract every registered algorithm keeps, on the mock slaves (libcosim's way).

Parametrized over the master's registry itself (``ALGORITHMS``), so that an algorithm added to
the registry is held to the contract without editing this file. References: the time grid
``start + n h``, and ``x = x0 exp(-k t)`` of the closed loop x' = u, u = -k x.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim_mocks import MockFactory
from orchestration.engine.fmu import FMUError
from orchestration.engine.master import ALGORITHMS, simulate
from orchestration.engine.system import Component, Connection, System

NAMES = sorted(ALGORITHMS)


def decay_loop(k: float = 2.0, x0: float = 1.0) -> System:
    return System("decay", [Component("controller", "Gain", {"k": -k}),
                            Component("plant", "Integrator", {"x0": x0})],
                  [Connection("plant.x", "controller.u"), Connection("controller.y", "plant.u")])


def run(system, stop, step, algorithm, **kw):
    factory = MockFactory()
    return simulate(system, stop, step, factory=factory, algorithm=algorithm, **kw), factory


def test_the_contract_covers_the_whole_registry():
    assert len(NAMES) >= 5 and {"gauss-seidel", "jacobi", "variable-step"} <= set(NAMES)


@pytest.mark.parametrize("algorithm", NAMES)
def test_output_points_are_start_plus_n_h(algorithm):
    start, h, n = 0.1, 0.1, 50
    result, _ = run(decay_loop(), start + n * h, h, algorithm, start_time=start)
    assert result.verdict == "ok", result.error
    assert result.time.tolist() == [start + i * h for i in range(n + 1)]


@pytest.mark.parametrize("algorithm", NAMES)
def test_every_instance_is_stepped_without_gaps_to_the_stop_time(algorithm):
    start, stop = 0.0, 2.0
    result, factory = run(decay_loop(), stop, 0.1, algorithm)
    assert result.verdict == "ok", result.error
    for slave in factory.made:
        t = start
        for t_step, h in slave.steps:  # each step starts where the last (kept) one ended
            assert h > 0 and t_step <= t + 1e-12
            t = t_step + h
        assert t == pytest.approx(stop, abs=1e-12), (slave, t)


@pytest.mark.parametrize("algorithm", NAMES)
def test_the_decay_loop_converges_to_the_exponential(algorithm):
    k, stop = 2.0, 2.0
    errors = []
    for h in (0.02, 0.005):
        result, _ = run(decay_loop(k=k), stop, h, algorithm)
        assert result.verdict == "ok", result.error
        errors.append(float(np.max(np.abs(result.get("plant.x") - np.exp(-k * result.time)))))
    assert errors[1] < 0.02 and errors[1] < errors[0], errors
    if not algorithm.startswith("variable"):  # the adaptive one has its own tolerance
        assert math.log2(errors[0] / errors[1]) / 2 >= 0.9, errors  # at least first order


@pytest.mark.parametrize("algorithm", NAMES)
def test_an_fmu_error_gives_a_partial_result_and_frees_every_instance(algorithm):
    system = decay_loop()
    system.components.append(Component("faulty", "Faulty", {"fail_at": 0.5, "mode": 0}))
    system.connections.append(Connection("plant.x", "faulty.u"))
    result, factory = run(system, 1.0, 0.1, algorithm)
    assert result.partial and result.verdict == "error"
    assert "faulty" in result.error and isinstance(result.exception, FMUError)
    assert result.time[-1] <= 0.5 + 1e-12
    assert all(s.terminated and s.freed for s in factory.made) and factory.closed
