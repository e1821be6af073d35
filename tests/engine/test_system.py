"""System descriptions: every check of System.check, the derived order and levels, --set."""
from __future__ import annotations


import pytest
from fmpy import read_model_description

from cosim_mocks import make_md
from orchestration.engine.system import (Component, Connection, System, SystemDescriptionError,
                                  output_dependencies)

# ---------------------------------------------------------------- hand-made descriptions
PLANT = make_md("Plant", inputs={"u": (0.0, "V")}, outputs={"x": ((), "m"), "v": ((), "m/s")},
                parameters={"M": (0.1828, "kg"), "hysteresis": (True, None)},
                types={"hysteresis": "Boolean"})
CTRL = make_md("Ctrl", inputs={"r": (0.0, "m"), "y": (0.0, "m")}, outputs={"u": (("r", "y"), "V")},
               parameters={"Kp": (1.0, None)})
FILTER = make_md("Filter", inputs={"u": (0.0, None)}, outputs={"y": (("u",), None)})
STATEFUL = make_md("Stateful", inputs={"u": (0.0, None)}, outputs={"y": ((), None)})
UNDECLARED = make_md("Undeclared", inputs={"a": (0.0, None), "b": (0.0, None)},
                     outputs={"y": (None, None)})
COUNTER = make_md("Counter", inputs={"n_in": (0, None)}, outputs={"n": ((), None)},
                  types={"n_in": "Integer", "n": "Integer"})
MDS = {md.modelName: md for md in (PLANT, CTRL, FILTER, STATEFUL, UNDECLARED, COUNTER)}


def loop(extra_components=(), extra_connections=()):
    """The paper's basic loop: plant -> controller -> plant, with a set point source missing."""
    return System("loop", [Component("controller", "Ctrl"), Component("plant", "Plant"),
                           *extra_components],
                  [Connection("plant.x", "controller.y"), Connection("controller.u", "plant.u"),
                   *extra_connections])


def expect_error(system, *fragments):
    with pytest.raises(SystemDescriptionError) as info:
        system.check(MDS)
    for fragment in fragments:
        assert fragment in str(info.value), str(info.value)
    return str(info.value)


# ---------------------------------------------------------------- valid diagrams
def test_valid_loop_warns_only_for_the_unconnected_input():
    warnings = loop().check(MDS)
    assert len(warnings) == 1
    assert "controller.r" in warnings[0] and "not connected" in warnings[0]
    assert "0.0" in warnings[0] and "m" in warnings[0]  # its start value, with the unit


def test_warning_names_a_value_set_by_the_system():
    system = loop()
    system.components[0].parameters["r"] = 1e-6
    (warning,) = system.check(MDS)
    assert "controller.r" in warning and "1e-06" in warning


def test_missing_unit_is_compatible():
    system = loop([Component("f", "Filter")], [Connection("f.y", "controller.r")])
    assert [w for w in system.check(MDS) if "controller.r" in w] == []


def test_connection_gain_and_offset_are_kept_and_default_to_identity():
    con = Connection("a.y", "b.u")
    assert (con.gain, con.offset) == (1.0, 0.0) and con.is_identity
    assert not Connection("a.y", "b.u", gain=-1.0).is_identity


# ---------------------------------------------------------------- errors
def test_unknown_instance():
    expect_error(loop(extra_connections=[Connection("nowhere.y", "controller.r")]),
                 "unknown instance 'nowhere'", "nowhere.y")


def test_unknown_variable():
    expect_error(loop(extra_connections=[Connection("plant.z", "controller.r")]),
                 "plant.z", "no variable 'z'", "Plant")


def test_malformed_name():
    expect_error(loop(extra_connections=[Connection("plantx", "controller.r")]),
                 "'plantx'", "instance.variable")


def test_duplicate_instance_names():
    expect_error(loop([Component("plant", "Plant")]), "duplicate instance name 'plant'")


def test_input_connected_twice():
    expect_error(loop([Component("f", "Filter")], [Connection("f.y", "controller.y")]),
                 "controller.y", "already connected", "plant.x")


def test_connection_from_a_non_output():
    expect_error(loop(extra_connections=[Connection("plant.u", "controller.r")]),
                 "plant.u", "input, not an output")


def test_connection_to_a_non_input():
    expect_error(loop(extra_connections=[Connection("controller.u", "plant.M")]),
                 "plant.M", "parameter, not an input")


def test_type_mismatch():
    expect_error(loop([Component("n", "Counter")], [Connection("n.n", "controller.r")]),
                 "type mismatch", "Integer", "Real")


def test_gain_on_a_non_real_connection():
    system = System("c", [Component("a", "Counter"), Component("b", "Counter")],
                    [Connection("a.n", "b.n_in", gain=2.0)])
    expect_error(system, "gain or offset", "Integer")


def test_unit_mismatch():
    expect_error(loop(extra_connections=[Connection("plant.v", "controller.r")]),
                 "unit mismatch", "[m/s]", "[m]")


def test_parameter_checks():
    system = loop()
    system.components[1].parameters["Q"] = 1.0
    expect_error(system, "plant.Q", "no variable 'Q'")
    system = loop()
    system.components[1].parameters["M"] = "heavy"
    expect_error(system, "plant.M", "Real")
    system = loop()
    system.components[1].parameters["hysteresis"] = 0.5
    expect_error(system, "plant.hysteresis", "Boolean")
    system = loop()
    system.components[1].parameters["x"] = 0.0
    expect_error(system, "plant.x", "not a settable parameter")


def test_recorded_variables_are_checked():
    system = loop()
    system.record = ["plant.x", "plant.nothing"]
    expect_error(system, "plant.nothing")
    system.record = ["plant.x", "plant.x"]
    expect_error(system, "recorded twice")


def test_missing_model_description():
    system = System("s", [Component("p", "NoSuchModel")], [])
    expect_error(system, "no model description", "NoSuchModel")


# ---------------------------------------------------------------- algebraic loops
def test_algebraic_loop_is_named_as_a_cycle():
    system = System("alg", [Component("f", "Filter"), Component("g", "Filter")],
                    [Connection("f.y", "g.u"), Connection("g.y", "f.u")])
    message = expect_error(system, "algebraic loop")
    cycle = message.split(": ")[-1].split(" -> ")
    assert cycle[0] == cycle[-1]
    assert set(cycle) == {"f.y", "g.u", "g.y", "f.u"}
    # consecutive entries are a connection or a feedthrough of the same instance
    links = {("f.y", "g.u"), ("g.u", "g.y"), ("g.y", "f.u"), ("f.u", "f.y")}
    assert all((a, b) in links for a, b in zip(cycle, cycle[1:]))


def test_self_loop_through_feedthrough():
    expect_error(System("self", [Component("f", "Filter")], [Connection("f.y", "f.u")]),
                 "algebraic loop", "f.y -> f.u -> f.y")


def test_loop_broken_by_a_state():
    system = System("ok", [Component("f", "Filter"), Component("s", "Stateful")],
                    [Connection("f.y", "s.u"), Connection("s.y", "f.u")])
    assert system.check(MDS) == []


def test_undeclared_dependencies_mean_every_input():
    assert output_dependencies(UNDECLARED) == {"y": ["a", "b"]}
    system = System("u", [Component("q", "Undeclared"), Component("f", "Filter")],
                    [Connection("q.y", "f.u"), Connection("f.y", "q.b")])
    expect_error(system, "algebraic loop", "q.b")


def test_loop_through_an_unconnected_feedthrough_is_not_algebraic():
    # s.y does not depend on s.u; the only feedthrough output (f.y) leads back through s: no loop
    system = System("ok", [Component("f", "Filter"), Component("s", "Stateful"),
                           Component("g", "Filter")],
                    [Connection("s.y", "f.u"), Connection("f.y", "g.u"), Connection("g.y", "s.u")])
    assert system.check(MDS) == []


# ---------------------------------------------------------------- order and levels
def test_gauss_seidel_order_puts_the_plant_first():
    graph = loop().analyse(MDS)  # the controller is declared first
    assert graph.order == ["plant", "controller"]


def test_gauss_seidel_order_follows_a_feedthrough_chain():
    system = System("chain", [Component("c", "Filter"), Component("b", "Filter"),
                              Component("a", "Stateful")],
                    [Connection("a.y", "b.u"), Connection("b.y", "c.u")])
    assert system.analyse(MDS).order == ["a", "b", "c"]


def test_propagation_levels_follow_the_dependencies():
    system = System("chain", [Component("c", "Filter"), Component("b", "Filter"),
                              Component("a", "Stateful")],
                    [Connection("b.y", "c.u"), Connection("a.y", "b.u")])
    graph = system.analyse(MDS)
    # a.y -> b.u first (a.y depends on nothing), then b.y -> c.u
    assert graph.levels == [[1], [0]]


def test_default_record_is_every_output():
    system = loop()
    assert system.recorded(system.analyse(MDS)) == ["controller.u", "plant.x", "plant.v"]


# ---------------------------------------------------------------- with_parameters
def test_with_parameters_returns_a_new_system():
    system = loop()
    new = system.with_parameters({"plant.M": 0.2, "controller.Kp": 3.0})
    assert new.component("plant").parameters == {"M": 0.2}
    assert new.component("controller").parameters == {"Kp": 3.0}
    assert system.component("plant").parameters == {}  # the original is unchanged
    assert new.check(MDS)


def test_with_parameters_unknown_instance():
    with pytest.raises(SystemDescriptionError, match="no instance 'plnat'.*plant"):
        loop().with_parameters({"plnat.M": 0.2})
    with pytest.raises(SystemDescriptionError, match="instance.variable"):
        loop().with_parameters({"M": 0.2})


def test_round_trip_through_a_dict():
    system = loop()
    system.connections[0].gain = -1.0
    assert System.from_dict(system.to_dict()) == system


# ---------------------------------------------------------------- the real Sum FMU
@pytest.fixture(scope="module")
def sum_md(fmu_dir):
    """The Sum of the session's build (conftest.py: every FMU is built once per session)."""
    return read_model_description(str(fmu_dir / "Sum.fmu"))


def test_sum_fmu_description(sum_md):
    assert output_dependencies(sum_md) == {"y": ["u1", "u2", "u3"]}
    chain = System("sums", [Component("s2", "Sum"), Component("s1", "Sum", {"k1": 2.0})],
                   [Connection("s1.y", "s2.u1")])
    warnings = chain.check({"Sum": sum_md})
    assert sorted(w.split()[1] for w in warnings) == ["s1.u1", "s1.u2", "s1.u3", "s2.u2", "s2.u3"]
    assert chain.analyse({"Sum": sum_md}).order == ["s1", "s2"]
    ring = System("ring", [Component("s1", "Sum"), Component("s2", "Sum")],
                  [Connection("s1.y", "s2.u1"), Connection("s2.y", "s1.u3")])
    with pytest.raises(SystemDescriptionError, match=r"algebraic loop.*s1\.y -> s2\.u1"):
        ring.check({"Sum": sum_md})
    bad = System("bad", [Component("s1", "Sum", {"k4": 1.0})], [])
    with pytest.raises(SystemDescriptionError, match="no variable 'k4'"):
        bad.check({"Sum": sum_md})


def test_setting_a_connected_input_is_an_error_naming_its_source():
    """A value --set on an input that a connection feeds would be overwritten at every
    communication point: refused, naming the input, the value and the connection."""
    from orchestration.paper.scenarios import get
    from orchestration.engine.system import SystemDescriptionError

    scn = get("fig11")
    with pytest.raises(SystemDescriptionError) as info:
        scn.system("MIMC", {"plant.u": 5.0})
    text = str(info.value)
    assert "plant.u = 5.0" in text and "controller.u" in text
    # a parameter, or an input no connection feeds, is set as before
    s = scn.system("MIMC", {"plant.hysteresis": False, "output.u3": 0.5})
    assert s.component("output").parameters["u3"] == 0.5
