"""The master's package structure: the step protocol, couplings as strategies, injected
event roles, the registry.  Mock slaves; the expected values are closed-form recurrences."""
from __future__ import annotations

import math
import re

import pytest

from cosim_mocks import MockFactory
from orchestration.engine.master import (ALGORITHMS, COUPLINGS, ROLES, Algorithm, EventRoles,
                                  Execution, GaussSeidel, Jacobi, algorithm_summaries,
                                  breakpoints, exact_delay_order, is_jump, make_algorithm,
                                  make_coupling, simulate)
from orchestration.engine.system import Component, Connection, System


def decay_loop(k=2.0, x0=1.0):
    """x' = u, u = -k x."""
    return System("decay", [Component("controller", "Gain", {"k": -k}),
                            Component("plant", "Integrator", {"x0": x0})],
                  [Connection("plant.x", "controller.u"), Connection("controller.y", "plant.u")])


class Substeps(Algorithm):
    """Jacobi in substeps of at most ``h_sub``: it takes less than it is asked for."""

    name = "substeps"
    summary = "test"

    def __init__(self, h_sub):
        self.h_sub = h_sub

    def prepare(self, execution):
        self.inner = Jacobi()
        self.inner.prepare(execution)

    def step(self, t, h):
        return self.inner.step(t, min(h, self.h_sub))


def test_an_algorithm_chooses_its_steps_and_simulate_samples_the_output_points():
    k, h, n = 2.0, 0.1, 20
    factory = MockFactory()
    res = simulate(decay_loop(k), n * h, h, algorithm=Substeps(h / 2), factory=factory)
    # Jacobi with propagation is explicit Euler over each substep: x <- x (1 - k h/2)
    expected = [(1 - k * h / 2) ** (2 * i) for i in range(n + 1)]
    assert res.time.tolist() == [i * h for i in range(n + 1)]
    assert res["plant.x"].tolist() == pytest.approx(expected, rel=1e-12)
    plant = [s for s in factory.made if s.name == "plant"][0]
    assert len(plant.steps) == 2 * n
    assert all(dt == pytest.approx(h / 2, rel=1e-12) for _, dt in plant.steps)


class Stalls(Substeps):
    def step(self, t, h):
        return 0.0


def test_an_algorithm_that_takes_no_step_is_an_error():
    res = simulate(decay_loop(), 1.0, 0.1, algorithm=Stalls(0.1), factory=MockFactory())
    assert res.verdict == "error" and res.partial
    assert "'substeps' took a step of 0.0 s at t = 0.0 s" in res.error


def test_an_algorithm_object_keeps_its_own_coupling():
    with pytest.raises(ValueError, match="give it its coupling"):
        simulate(decay_loop(), 1.0, 0.1, algorithm=GaussSeidel(), factory=MockFactory(),
                 coupling="linear")
    with pytest.raises(ValueError, match="'jacobi-single-transfer' does not extrapolate"):
        simulate(decay_loop(), 1.0, 0.1, algorithm="jacobi-single-transfer",
                 factory=MockFactory(), coupling="linear")
    with pytest.raises(ValueError, match="coupling.* given twice"):
        simulate(decay_loop(), 1.0, 0.1, algorithm="jacobi:coupling=zoh",
                 factory=MockFactory(), coupling="linear")


def test_couplings_by_name_and_their_errors():
    assert set(COUPLINGS) == {"zoh", "linear", "quadratic", "linear+rates", "quadratic+rates"}
    assert make_coupling("linear+rates").degree == 1
    assert make_coupling().name == make_coupling("zoh").name == "zoh"
    with pytest.raises(ValueError, match="cubic"):
        make_coupling("cubic")
    with pytest.raises(ValueError, match="input_rates"):
        make_coupling(input_rates=True)
    with pytest.raises(ValueError, match="not both"):
        make_coupling("linear", extrapolation="linear")


#: the deprecated keywords and the one name each spells (written out here, not derived)
OLD_SPELLINGS = [({"extrapolation": "linear"}, "linear"),
                 ({"extrapolation": "quadratic"}, "quadratic"),
                 ({"extrapolation": "linear", "input_rates": True}, "linear+rates"),
                 ({"extrapolation": "quadratic", "input_rates": True}, "quadratic+rates"),
                 ({"extrapolation": "none"}, "zoh")]


@pytest.mark.parametrize("old,name", OLD_SPELLINGS, ids=[n for _, n in OLD_SPELLINGS])
def test_the_old_coupling_keywords_still_work_and_warn_with_the_new_name(old, name):
    """extrapolation=/input_rates= are a deprecated spelling of coupling= for a release: each
    warns naming coupling=<name> and gives the very coupling that name gives."""
    hint = re.escape(f"give coupling={name!r}")
    with pytest.warns(DeprecationWarning, match=hint):
        assert make_coupling(**old).name == name
    for cls in (GaussSeidel, Jacobi):
        with pytest.warns(DeprecationWarning, match=hint):
            assert cls(**old).coupling.name == name
    with pytest.warns(DeprecationWarning, match=hint):
        assert make_algorithm("jacobi", **old).coupling.name == name
    with pytest.warns(DeprecationWarning, match=f"simulate: .*{hint}"):
        before = simulate(decay_loop(), 1.0, 0.1, algorithm="jacobi", factory=MockFactory(),
                          **old)
    after = simulate(decay_loop(), 1.0, 0.1, algorithm="jacobi", factory=MockFactory(),
                     coupling=name)
    assert before.provenance["algorithm_details"]["coupling"] == name
    assert before.data.tobytes() == after.data.tobytes()
    with pytest.raises(ValueError, match="not both"):
        simulate(decay_loop(), 1.0, 0.1, factory=MockFactory(), coupling=name, **old)


def test_the_new_spelling_warns_nothing(recwarn):
    simulate(decay_loop(), 1.0, 0.1, algorithm="gauss-seidel:order=feedthrough",
             factory=MockFactory(), coupling="linear+rates")
    GaussSeidel(coupling="linear")
    assert not [w for w in recwarn if issubclass(w.category, DeprecationWarning)]


def test_the_registry_names_every_algorithm_with_one_line():
    summaries = algorithm_summaries()
    assert set(summaries) >= {"gauss-seidel", "jacobi", "jacobi-single-transfer",
                              "variable-step"}
    assert all(s and "\n" not in s for s in summaries.values())
    assert isinstance(make_algorithm("Gauss_Seidel"), ALGORITHMS["gauss-seidel"])
    with pytest.raises(ValueError, match="unknown algorithm 'rk4'; known: gauss-seidel"):
        make_algorithm("rk4")
    with pytest.raises(ValueError, match="order 'sideways'"):
        GaussSeidel(order="sideways")


def test_the_jump_test():
    assert not is_jump(0.0, 1.0, 2.0)        # a straight line
    assert not is_jump(0.0, 1.0, 5.0)        # 4x the last difference: still a trend
    assert is_jump(0.0, 1.0, 5.1)
    assert is_jump(1.0, 1.0, 1.0 + 1e-9)     # a step out of a constant
    assert not is_jump(1.0, 1.0, 1.0)


def chain():
    """source (Constant) -> delay (Gain, standing in for a delay block) -> plant."""
    return System("chain", [Component("plant", "Integrator"),
                            Component("delay", "Gain", {"k": 0.5}),
                            Component("source", "Constant", {"c": 1.0})],
                  [Connection("source.y", "delay.u"), Connection("delay.y", "plant.u")])


def test_event_roles_are_injected_not_known_by_name():
    roles = EventRoles()
    roles.source("Constant", lambda value, start, stop: [value("c")])
    roles.delay("Gain", "k", samples_input=True)
    with Execution(chain(), MockFactory(), stop_time=3.0, on_message=None) as ex:
        # the edge at c = 1 s and its echoes every k = 0.5 s
        assert breakpoints(ex, 3.0, roles) == pytest.approx([1.0, 1.5, 2.0, 2.5, 3.0])
        # the mocks have no role in the project's table
        assert breakpoints(ex, 3.0) == []
        order = exact_delay_order(ex, roles)
        assert order.index("delay") < order.index("source")
        assert exact_delay_order(ex, EventRoles())[-1] == "source"


def test_the_projects_fmus_fill_the_roles():
    """The application (orchestration.components.event_roles), not the engine, names the FMUs."""
    assert ROLES.delays == {"TransportDelay": "delay", "SmithPredictorMIMC": "model_delay"}
    assert ROLES.samples_input("TransportDelay") and not ROLES.samples_input("SmithPredictorMIMC")
    assert set(ROLES.sources) == {"SignalSource"}
    edges = ROLES.sources["SignalSource"]
    params = {"waveform": 2, "start_time": 20.0, "width": 5.0}
    assert edges(params.__getitem__, 0.0, 60.0) == [20.0, 25.0]
    params = {"waveform": 3, "start_time": 0.0, "sample_time": 0.25}
    assert edges(params.__getitem__, 0.0, 1.0) == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert math.isclose(len(edges(params.__getitem__, 0.0, 1e9)), 100_000)


# ---------------------------------------------------------------- refused or stopped runs
def test_a_step_longer_than_the_run_is_an_error():
    with pytest.raises(ValueError, match=r"step = 2.0 s is longer than the run \(stop time 1.0 s "
                                         r"after a start at 0.0 s\)"):
        simulate(decay_loop(), 1.0, 2.0, factory=MockFactory())


def test_too_many_steps_are_refused_before_anything_is_loaded(tmp_path):
    from orchestration.engine.master.simulation import MAX_STEPS
    from orchestration.util import limits

    with pytest.raises(ValueError, match=r"stop time 1.0 s at step 1e-12 s is 1e\+12 steps, "
                                         r"more than the limit of 10000000"):
        simulate(decay_loop(), 1.0, 1e-12, fmu_dir=tmp_path / "none")  # no FMU there
    with pytest.raises(ValueError, match="limit"):
        simulate(decay_loop(), 1e300, 1e-300, fmu_dir=tmp_path / "none")
    assert MAX_STEPS is limits.MAX_STEPS == 10_000_000  # one limit, util.limits'


def test_a_recorded_nan_makes_the_run_an_error_naming_it():
    system = System("nan", [Component("plant", "Integrator", {"x0": 1.0}),
                            Component("source", "Constant", {"c": 0.0})],
                    [Connection("source.y", "plant.u")], record=["plant.x", "source.y"])
    factory = MockFactory()
    res = simulate(system, 1.0, 0.1, factory=factory)
    assert res.verdict == "ok"
    system.components[0].parameters["k"] = 1e3
    system.components[1].parameters["c"] = 1e308  # x overflows to inf at the first step
    res = simulate(system, 1.0, 0.1, factory=MockFactory())
    assert res.verdict == "error" and res.partial
    assert "recorded output plant.x = inf at t = 0.1 s" in res.error
    assert len(res.time) == 2  # the offending sample is kept


def test_variable_step_refuses_or_stops_on_a_tolerance_it_cannot_meet():
    from orchestration.engine.master import VariableStep

    with pytest.raises(ValueError, match="tolerance = 1e-300 cannot be met"):
        VariableStep(1e-300)
    algo = VariableStep(tolerance=1e-13, h_min=0.01, breakpoints=False)
    res = simulate(decay_loop(), 2.0, 0.1, algorithm=algo, factory=MockFactory())
    assert res.verdict == "error"
    assert "the tolerance 1e-13 cannot be met above the minimum step h_min = 0.01 s" in res.error
    # a tolerance the loop can meet at that minimum step runs to the end
    ok = simulate(decay_loop(), 2.0, 0.1, algorithm=VariableStep(tolerance=1e-2, h_min=0.01,
                                                                 breakpoints=False),
                  factory=MockFactory())
    assert ok.verdict == "ok"


def test_refined_step_takes_fine_substeps_only_after_the_breakpoints(monkeypatch):
    """A mock source registered with an edge at 0.5 s: substeps of h/4 over [0.5, 0.53)."""
    from orchestration.engine.master import RefinedStep

    monkeypatch.setitem(ROLES.sources, "Constant", lambda value, start, stop: [0.5])
    system = System("edge", [Component("plant", "Integrator"),
                             Component("source", "Constant", {"c": 1.0})],
                    [Connection("source.y", "plant.u")])
    factory = MockFactory()
    algo = RefinedStep(h_fine=0.0025, window=0.03, coupling="zoh")
    res = simulate(system, 1.0, 0.01, algorithm=algo, factory=factory)
    assert res.verdict == "ok"
    plant = [s for s in factory.made if s.name == "plant"][0]
    fine = [(t, h) for t, h in plant.steps if h < 0.01]
    assert len(fine) == 4 * 3 and all(h == 0.0025 for _, h in fine)
    assert fine[0][0] == pytest.approx(0.5) and fine[-1][0] == pytest.approx(0.5275)
    assert algo.stats == {"steps": 97, "substeps": 12, "breakpoints": 1}
    assert res["plant.x"][-1] == pytest.approx(1.0)  # x' = 1 for 1 s, whatever the steps
