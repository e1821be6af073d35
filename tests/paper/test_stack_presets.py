"""The stack presets of issue 23 item 3, measured on the PiezoActuator core (no FMI).

The loop is simulated with the core from rest, u = vpp/2 (1 - cos 2 pi f t) held as a ramp over
each step (first-order hold), and the opening is computed here directly: x falling minus x
rising at u = vpp/2 (mid stroke), each branch of the period interpolated with np.interp.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from orchestration.paper import presets
from pza_fmu_src.core.plant import PiezoPlant

N = 400  # steps per period


def simulate(name, f, vpp, periods):
    p = dict(presets.load(name))
    law = int(p.pop("hysteresis_law"))
    plant = PiezoPlant(hysteresis_law=law, **p)
    h = 1.0 / (f * N)
    k = np.arange(periods * N + 1)
    u = 0.5 * vpp * (1.0 - np.cos(2.0 * math.pi * k / N))
    x = [plant.x]
    for j in range(periods * N):
        plant.step(float(u[j]), h, (u[j + 1] - u[j]) / h)
        x.append(plant.x)
    return u, np.array(x)


def opening_at_mid(u, x, vpp):
    """One period from u = 0: rising first half, falling second half."""
    half = N // 2
    rise = np.interp(0.5 * vpp, u[:half + 1], x[:half + 1])
    fall = np.interp(0.5 * vpp, u[half:][::-1], x[half:][::-1])
    return (fall - rise) / np.ptp(x)


@pytest.fixture(scope="module", params=["realistic_actuator", "bouc_wen_stack"])
def slow(request):
    u, x = simulate(request.param, 0.1, 100.0, 30)
    return request.param, u, x


def test_stack_loop_opening_and_direction(slow):
    name, u, x = slow
    lu, lx = u[-N - 1:], x[-N - 1:]
    op = opening_at_mid(lu, lx, 100.0)
    assert 0.10 <= op <= 0.15, op  # counter-clockwise: x falling above x rising
    # counter-clockwise over the inner stroke, not only at mid
    half = N // 2
    grid = np.linspace(10.0, 90.0, 41)
    rise = np.interp(grid, lu[:half + 1], lx[:half + 1])
    fall = np.interp(grid, lu[half:][::-1], lx[half:][::-1])
    assert np.all(fall > rise)
    assert 25e-6 <= np.ptp(lx) <= 35e-6  # a 30 um stack


def test_stack_loop_closes(slow):
    name, u, x = slow
    ptp = np.ptp(x[-N - 1:])
    starts = x[N::N]  # x at u = 0 after each period
    assert np.max(np.abs(np.diff(starts))) < 1e-3 * ptp
    assert abs(starts[-1] - starts[0]) < 1e-3 * ptp * 30


def test_stack_rate_independent_and_small_signal(slow):
    name, u, x = slow
    op_slow = opening_at_mid(u[-N - 1:], x[-N - 1:], 100.0)
    u1, x1 = simulate(name, 1.0, 100.0, 4)
    op_fast = opening_at_mid(u1[-N - 1:], x1[-N - 1:], 100.0)
    assert abs(op_fast - op_slow) <= 0.2 * op_slow, (op_fast, op_slow)
    us, xs = simulate(name, 0.1, 10.0, 4)
    op_small = opening_at_mid(us[-N - 1:], xs[-N - 1:], 10.0)
    assert abs(op_small) < 0.5 * op_slow, (op_small, op_slow)


def test_voltage_range_of_the_presets():
    for name in ("realistic_actuator", "bouc_wen_stack"):
        assert presets.voltage_range(name) == (0.0, 100.0)
