"""Loop metrics that do not count creep, and window metrics of the run that was made (issue 23
item 4).  References are analytic: an ellipse's opening and a ratchet's creep."""
from __future__ import annotations

import math

import numpy as np
import pytest

from orchestration.paper.metrics import loop_closure, loop_opening
from orchestration.paper.scenarios import get
from orchestration.tools.runner import measure

THETA = np.linspace(0.0, 2.0 * math.pi, 4001)
U = 50.0 * (1.0 - np.cos(THETA))


@pytest.mark.parametrize("phi", [0.02, 0.12, 0.3])
def test_opening_of_an_ellipse_is_sin_phi_counter_clockwise(phi):
    # x = A (1 - cos(theta - phi)): at u = 50 V x rises through A (1 - sin phi) and falls
    # through A (1 + sin phi); the largest opening of an ellipse at equal u is there: 2 A sin phi
    # over the peak to peak 2 A
    x = 15e-6 * (1.0 - np.cos(THETA - phi))
    assert loop_opening(U, x) == pytest.approx(math.sin(phi), rel=2e-3)
    assert loop_opening(U, x[::-1] * 0 + 15e-6 * (1.0 - np.cos(THETA + phi))) == \
        pytest.approx(-math.sin(phi), rel=2e-3)  # clockwise: negative
    assert abs(loop_closure(x)) < 1e-12


def test_a_ratchet_is_closure_not_opening():
    # no hysteresis, a creep c per period: x = d u + c theta / 2 pi
    d, c = 0.3e-6, 3.8e-6
    x = d * U + c * THETA / (2.0 * math.pi)
    ptp = np.ptp(x)
    assert loop_closure(x) == pytest.approx(c / ptp, rel=1e-12)
    # at equal u the branches differ by the creep between them, c (theta_d - theta_u)/2 pi,
    # largest (c - ...) near the start; inside the stroke (the inner 90 % of u) at most
    # c * (1 - theta(u = 5 V) / pi) of it
    th5 = math.acos(1.0 - 5.0 / 50.0)
    bound = c * (2.0 * math.pi - 2.0 * th5) / (2.0 * math.pi) / ptp
    assert 0.0 < loop_opening(U, x) <= bound * (1 + 1e-3)
    assert loop_opening(U, x) < loop_closure(x)  # the old width counted the whole gap


@pytest.mark.parametrize("sid", ["fig11", "compensation"])
def test_final_value_of_a_longer_run_is_its_end(sid):
    scn = get(sid)
    h = 0.02
    t = np.arange(0.0, 3.0 * scn.stop_time + h / 2, h)
    y = 1e-9 * t  # still moving at the end
    m = measure(scn, t, y)
    if len(scn.windows) == 1:  # the primary window is the last: final_value is the run's end
        assert m["final_value"] == pytest.approx(y[-1], rel=1e-12)
    last = max(m["windows"].values(), key=lambda w: w["window"][1])
    assert last["final_value"] == pytest.approx(y[-1], rel=1e-12)
    # at the scenario's own stop nothing changes: the last window ends where the run ends
    keep = t <= scn.stop_time + 1e-9
    m0 = measure(scn, t[keep], y[keep])
    last0 = max(m0["windows"].values(), key=lambda w: w["window"][1])
    assert last0["window"][1] == max(w.end for w in scn.windows)
