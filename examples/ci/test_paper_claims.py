"""The paper's claims as pytest tests, with the pza-cosim pytest plugin.

``pip install pza-cosim`` registers the plugin with pytest (entry point ``pytest11``); then

    pytest examples/ci/test_paper_claims.py --junitxml=reports/pytest.xml

builds the FMUs once for the session (or uses ``--pza-fmu-dir DIR``), runs each system once,
and on a failure writes a plot beside the report (reports/pza-plots/).  Bounds are the paper's
numbers (section 5) or analytic results, never this project's own output.
"""
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
STEP = 0.01  # s: the closed loops' communication step (docs/performance.md)


def test_fig11_ranking(pza_run, pza_check):
    """Section 5.1: M-IMC settles before IMC, IMC before PID (28 < 31 < 36 s)."""
    runs = [pza_run("fig11", name, step=STEP) for name in ("MIMC", "IMC", "PID")]
    pza_check.order(runs, "settling_time")


def test_fig11_mimc_tracks_the_analytic_response(pza_run, pza_check):
    """y = S d with S = alpha s/(alpha s + 1) (make_expected.py), within 0.01 um."""
    run = pza_run("fig11", "MIMC", step=STEP)
    pza_check.tracks(run, HERE / "fig11_mimc_expected.csv", tolerance=1e-8,
                     requires={"max_step": 0.01})
    pza_check.signal(run, "plant.x", abs_max=1.02e-6)  # the actuator cancels d, no more


def test_fig14_smith_predictor_is_stable(pza_run, pza_check):
    """Section 5.4: with a 5 s delay the Smith-predictor M-IMC stays stable."""
    run = pza_run("fig14", "SP-MIMC", step=STEP)
    pza_check.metric(run, "stable", equals=True)
    pza_check.metric(run, "settling_time", max=36.5)


@pytest.mark.parametrize("run, low, high", [("IMC", 74.0, 76.0), ("SP-MIMC", 69.0, 70.0)])
def test_fig17_settling_band(pza_run, pza_check, run, low, high):
    """Section 5.7: IMC settles at 75 s, SP-M-IMC at 69.5 s after the pulse at 60 s."""
    pza_check.metric(pza_run("fig17", run, step=STEP), "settling_time", min=low, max=high,
                     requires={"max_step": 0.01})


def test_fig11_mimc_with_a_stiffer_identified_plant(pza_run, pza_check):
    """A plant swapped in (here K 5 % higher, as an identification might give): the M-IMC,
    still designed for the nominal plant, must keep the paper's 28 s (+0.5 s rounding)."""
    run = pza_run("fig11", "MIMC", step=STEP, set={"plant.K": 119206.85 * 1.05})
    pza_check.metric(run, "settling_time", max=28.5)
