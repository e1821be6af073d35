"""The ``compensation`` scenario (issue 23 item 6): the compensator carrying the identified
steady Dahl law on the Bouc-Wen stack, open loop, M-IMC and PID.

Part of it is run (4 of its 20 periods): the cut of the open-loop hysteresis error, the M-IMC's
and the PID's lowered, every voltage within 0-100 V, the checks labelled.  The open-loop errors
are also computed independently of the co-simulation: the PiezoActuator and compensator cores
driven in a plain loop with exact ramps between the samples."""
import numpy as np
import pytest

from orchestration.paper.presets import load
from orchestration.paper.scenarios import compensation as comp
from orchestration.paper.scenarios import get
from orchestration.tools import runner
from pza_fmu_src.core.compensator import DahlCompensator
from pza_fmu_src.core.plant import PiezoPlant

PERIODS = 4
STOP = PERIODS / comp.FREQUENCY
MAIN = ("open-loop", "open-loop+comp", "MIMC", "MIMC+comp", "PID", "PID+comp")


@pytest.fixture(scope="module")
def metrics(fmu_dir):
    scn = get("compensation")
    names = MAIN + ("check-matched-open-loop", "check-mismatch-10%-open-loop",
                    "check-mismatch-30%-open-loop")
    return {n: runner.run(scn, n, None, stop=STOP, fmu_dir=fmu_dir,
                          with_reference=False).metrics for n in names}


def test_runs_and_checks_are_labelled():
    scn = get("compensation")
    assert set(MAIN) <= set(scn.run_names)
    checks = [n for n in scn.run_names if n not in MAIN]
    assert checks and all(n.startswith("check-") for n in checks)
    assert {"check-matched-open-loop", "check-matched-MIMC", "check-matched-PID"} <= set(checks)
    assert scn.stop_time * comp.FREQUENCY >= 20  # at least 20 periods
    assert scn.in_reproduce
    # the compensator of the result is the identified law 1, of the matched checks law 2
    p = comp.compensator_parameters()
    assert p["hysteresis_law"] == 1 and (p["u_min"], p["u_max"]) == (0.0, 100.0)
    assert comp.compensator_parameters("matched")["hysteresis_law"] == 2
    assert load(comp.STACK)["hysteresis_law"] == 2


def test_compensator_cuts_the_open_loop_error_at_least_fourfold(metrics):
    e = {n: m["hysteresis_error_rms"] for n, m in metrics.items()}
    assert e["open-loop"] > 1e-6  # a micrometre of a 30 um stroke
    assert e["open-loop"] / e["open-loop+comp"] >= 4.0
    assert e["MIMC+comp"] < e["MIMC"] and e["PID+comp"] < e["PID"]
    # the matched check does better than the identified model: its residual is the coupling's
    assert e["check-matched-open-loop"] < e["open-loop+comp"]
    # the checks: a scaled model cancels less, the more it is off
    assert e["check-matched-open-loop"] < e["check-mismatch-10%-open-loop"] \
        < e["check-mismatch-30%-open-loop"] < e["open-loop"]
    for n, m in metrics.items():
        assert m["within_voltage_range"] is True, n
        assert 0.0 <= m["plant_u_min_V"] and m["plant_u_max_V"] <= 100.0, n
        assert m["check"] is n.startswith("check-")


def _core_open_loop(compensator, h=0.05):
    """Hysteresis error RMS [m] of the open loop after the first period, cores only, exact
    ramps between samples."""
    t = np.arange(int(round(STOP / h)) + 1) * h
    u = comp.U_MID - comp.U_AMP * np.cos(2 * np.pi * comp.FREQUENCY * t)
    xs = {}
    for hyst in (True, False):
        plant = PiezoPlant(hysteresis=hyst, **load(comp.STACK))
        c = DahlCompensator(**compensator) if (compensator and hyst) else None
        uc = c.output(u[0]) if c else u[0]
        x = [plant.x]
        for k in range(len(t) - 1):
            if c:
                c.step(u[k], h, (u[k + 1] - u[k]) / h)
            nxt = c.output(u[k + 1]) if c else u[k + 1]
            plant.step(uc, h, (nxt - uc) / h)
            x.append(plant.x)
            uc = nxt
        xs[hyst] = np.array(x)
    e = (xs[True] - xs[False])[t >= 1.0 / comp.FREQUENCY]
    return float(np.sqrt(np.mean(e ** 2)))


def test_open_loop_errors_agree_with_the_cores_alone(metrics):
    """The co-simulation's quadratic extrapolation against exact ramps, after the first period
    (in it, the compensator's jump from u = 8 V at rest, a kink the extrapolation rings on, is
    the co-simulation's): the uncompensated error to 1 %, the compensated one (a difference of
    two close motions) to 20 %."""
    key = "hysteresis_error_rms_after_first_period"
    assert metrics["open-loop"][key] == pytest.approx(_core_open_loop(None), rel=0.01)
    assert metrics["open-loop+comp"][key] == pytest.approx(
        _core_open_loop(comp.compensator_parameters()), rel=0.2)


def test_report_says_the_cuts_and_the_distance_to_matched(metrics):
    m = dict(metrics)
    m["check-matched-MIMC"] = m["MIMC+comp"]  # as if (the explain only reads the numbers)
    text = "\n".join(get("compensation").explain(m, {}))
    c = comp.cuts(m)
    assert f"cut {c['open-loop']['cut']:.3g}x" in text
    assert "matched check" in text and "within the stack's 0-100 V" in text
    assert c["open-loop"]["from_matched"] > 1.0
    summary = get("compensation").summary({}, m["check-matched-open-loop"], {})
    assert "(check)" in summary[1]


def test_pid_runs_keep_the_linear_coupling_at_their_own_step():
    """A quadratic extrapolation makes the PID loops unstable (docs/performance.md): they have
    their own coupling and step, which the algorithm the runner builds carries."""
    scn = get("compensation")
    assert runner.scenario_algorithm(scn, "refined-step", run="PID") == \
        "refined-step:coupling=linear+rates"
    assert runner.scenario_algorithm(scn, "gauss-seidel", run="open-loop+comp") == \
        "gauss-seidel:coupling=quadratic+rates"
    assert runner.scenario_algorithm(scn, "gauss-seidel:coupling=zoh", run="PID") == \
        "gauss-seidel:coupling=zoh"  # a coupling chosen is kept
    for name in scn.run_names:
        pid = name.endswith("PID") or name.startswith("PID")
        assert scn.step_of(name) == (comp.PID_STEP if pid else comp.STEP), name
        assert scn.coupling_of(name) == ("linear+rates" if pid else "quadratic+rates"), name
