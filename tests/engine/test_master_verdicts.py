"""Stability verdicts that hold at default settings (issue 15, item 3).

The reference is analytic: the delay-free M-IMC loop ``e^{-s theta} / (alpha s)`` (alpha = 2 s)
has its rightmost roots at ``W(-theta/alpha) / theta`` (Lambert W), stable for
``theta < pi alpha / 2 = 3.14 s``.  A sweep's verdict comes from the rate of the tail's
envelope (metrics.is_stable), which must be the real part of that root.
"""
from __future__ import annotations

import math

import pytest
from scipy.special import lambertw

from orchestration.tools.sweep import SweepSpec, run_point

ALPHA = 2.0


def rightmost_root(theta: float) -> complex:
    return complex(lambertw(-theta / ALPHA, 0)) / theta


@pytest.mark.parametrize("sid", ["fig15", "fig17"])
@pytest.mark.parametrize("theta", [3.0, 3.25])
def test_one_grid_step_either_side_of_the_delay_margin(fmu_dir, sid, theta):
    spec = SweepSpec(sid, "MIMC", {"controller.design_delay": 0.0}, step=0.01,
                     fmu_dir=str(fmu_dir))
    row = run_point(spec, {"delay.delay": theta})
    assert row["verdict"] == "ok", row["error"]
    assert row["stable"] is (theta < math.pi * ALPHA / 2), row["why"]
    rate = float(row["why"].split("rate ")[1].split("/s")[0])
    assert rate == pytest.approx(rightmost_root(theta).real, abs=1e-3)


def test_on_the_margin_the_run_is_extended_and_then_undecided(fmu_dir):
    spec = SweepSpec("fig15", "MIMC", {"controller.design_delay": 0.0}, step=0.01,
                     fmu_dir=str(fmu_dir))
    row = run_point(spec, {"delay.delay": math.pi * ALPHA / 2})
    assert row["stable"] is None, row["why"]
    assert row["why"].startswith("undecided: tail rate")
    assert row["why"].endswith("(run extended to 100 s)")  # the 20 s tail doubled twice
