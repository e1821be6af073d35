"""The catalogue and the paper's constants: the records agree with the built FMUs, the tables
derived from them are what the rest of the project uses, and the references' own numbers
(typed from the paper, independently of pza_fmu_src) are the FMUs' start values."""
from __future__ import annotations

from types import SimpleNamespace

import pytest
from fmpy import read_model_description

from orchestration.components import build, catalogue

from orchestration.paper import diagrams, references

from orchestration.tools import sweep
from orchestration.engine.system import Component, System
from pza_fmu_src.core import paper

MODELS = catalogue.models()


def _variables(fmu_dir, model):
    md = read_model_description(str(fmu_dir / f"{model}.fmu"))
    return {v.name: v for v in md.modelVariables}


def _start(var):
    if var.type == "Boolean":
        return {"true": True, "false": False}[var.start]
    if var.type in ("Integer", "Enumeration"):
        return int(var.start)
    return float(var.start)


# ====================================================================== the references' numbers
@pytest.mark.parametrize("model", MODELS)
def test_reference_defaults_are_the_built_fmus_start_values(fmu_dir, model):
    """references.DEFAULTS (typed from the paper) against the modelDescription of the FMU built
    from pza_fmu_src (whose numbers come from pza_fmu_src/core/paper.py)."""
    variables = _variables(fmu_dir, model)
    defaults = references.DEFAULTS[model]
    unknown = sorted(set(defaults) - set(variables))
    assert not unknown, f"{model}: the references know parameters the FMU lacks: {unknown}"
    for name, value in defaults.items():
        var = variables[name]
        assert var.causality == "parameter", (model, name, var.causality)
        assert _start(var) == pytest.approx(value, rel=1e-12, abs=0.0), (model, name)


def test_piezo_actuator_start_values_are_the_papers(fmu_dir):
    """Eq. 31 and eq. 26-28, typed here from the paper."""
    start = {n: _start(v) for n, v in _variables(fmu_dir, "PiezoActuator").items()
             if v.causality == "parameter"}
    expected = {"M": 0.1828, "D": 190.154, "K": 119206.85, "T": 0.0336, "a1": 115.732,
                "a2": 1098859.58, "b1": 0.281 * 1098859.58, "b0": 0.0, "u_p": 30.0}
    for name, value in expected.items():
        assert start[name] == pytest.approx(value, rel=1e-12, abs=0.0), name
    assert start["hysteresis"] is True


def test_the_model_of_eq_9_is_the_plant_of_eq_31():
    """k = T/K, tau_prod = M/K, tau_sum = D/K to the four digits the paper prints."""
    assert paper.K_MODEL == pytest.approx(paper.T / paper.K, rel=2e-4)
    assert paper.TAU_PROD == pytest.approx(paper.M / paper.K, rel=2e-4)
    assert paper.TAU_SUM == pytest.approx(paper.D / paper.K, rel=2e-4)
    # the M-IMC gains of eq. 8 quoted in the project's catalogue: Kp=2829.6, Ki=1.774e6, Kd=2.720
    g = references.mimc_gains_paper(paper.K_MODEL, paper.TAU_PROD, paper.TAU_SUM, paper.ALPHA)
    assert g["Kp"] == pytest.approx(2829.6, rel=1e-4)
    assert g["Ki"] == pytest.approx(1.774e6, rel=1e-3)
    assert g["Kd"] == pytest.approx(2.720, rel=1e-3)


# ====================================================================== the records
@pytest.mark.parametrize("model", MODELS)
def test_record_agrees_with_the_built_fmu(fmu_dir, model):
    entry = catalogue.get(model)
    variables = _variables(fmu_dir, model)
    assert (build.SRC / entry.script).is_file()
    for name in entry.extra_outputs:
        assert variables[name].causality == "output", (model, name)
    for name in filter(None, (entry.model_delay, entry.event_delay)):
        var = variables[name]
        assert var.causality == "parameter" and var.unit == "s", (model, name)
    if entry.role == "controller":
        assert {"r", "y"} <= {n for n, v in variables.items() if v.causality == "input"}
        assert variables["u"].causality == "output"
    if entry.event == "source":
        assert {"waveform", "start_time", "width", "sample_time"} <= set(variables)
    assert references.MODELS[entry.model][0].__name__ == entry.reference, entry.reference


def test_unknown_model_and_bad_records_are_named():
    with pytest.raises(KeyError, match="'Nope'.*PiezoActuator"):
        catalogue.get("Nope")
    with pytest.raises(ValueError, match="X: role 'actuator'"):
        catalogue.Entry("X", "fmu_x.py", "actuator", "x")
    with pytest.raises(ValueError, match="X: a controller, and only a controller, has a kind"):
        catalogue.Entry("X", "fmu_x.py", "controller", "x")
    with pytest.raises(ValueError, match="X: event 'replay' and event_delay None"):
        catalogue.Entry("X", "fmu_x.py", "delay", "x", event="replay")


def test_the_derived_tables():
    assert build.SCRIPTS == {e.model: e.script for e in catalogue.ENTRIES}
    assert diagrams.CONTROLLERS == {"PID": "PIDController", "IMC": "IMCController",
                                    "MIMC": "MIMCController", "SP-MIMC": "SmithPredictorMIMC"}
    assert sweep.MODEL_DELAY_PARAMETER == {"PID": None, "IMC": None,
                                           "MIMC": "controller.design_delay",
                                           "SP-MIMC": "controller.model_delay"}
    record = diagrams.closed_loop("SP-MIMC").record
    assert "controller.y_pred" in record and "controller.y_model" not in record
    assert "controller.y_model" in diagrams.closed_loop("IMC").record


# ====================================================================== the event roles
def _execution(components, start=0.0):
    """What the master's event functions read of an execution (its system, start time and the
    start values of the variables)."""
    system = System("events", components, [])
    return SimpleNamespace(system=system, start_time=start,
                           graph=SimpleNamespace(variables={c.name: {} for c in components}))


SOURCES = [
    Component("c", "SignalSource", {"waveform": 0, "start_time": 1.0}),
    Component("s", "SignalSource", {"waveform": 1, "start_time": 2.5}),
    Component("p", "SignalSource", {"waveform": 2, "start_time": 3.0, "width": 4.0}),
    Component("n", "SignalSource", {"waveform": 3, "start_time": 0.05, "sample_time": 0.1}),
    Component("w", "SignalSource", {"waveform": 4, "start_time": 0.7}),
]


def test_signal_source_edges_from_the_documented_waveforms():
    edges = lambda comp, stop: catalogue.signal_source_edges(  # noqa: E731
        comp.parameters.get, 0.0, stop)
    c, s, p, n, w = SOURCES
    assert edges(c, 10.0) == []
    assert edges(s, 10.0) == [2.5]
    assert edges(p, 10.0) == [3.0, 7.0]
    assert edges(n, 0.5) == pytest.approx([0.05 + 0.1 * k for k in range(5)])
    assert edges(w, 10.0) == [0.7]


def test_the_master_gets_its_event_roles_from_the_records():
    """orchestration.components.event_roles registers the records' roles with the engine, which names no
    FMU: its breakpoints follow the SignalSources, its delays the TransportDelay and the Smith
    predictor, not the M-IMC's design delay (the delay its *design* assumes replays nothing)."""
    from orchestration.engine.master import events

    assert events.ROLES.delays == {"TransportDelay": "delay", "SmithPredictorMIMC": "model_delay"}
    assert events.ROLES.sampling == {"TransportDelay"}
    assert set(events.ROLES.sources) == {"SignalSource"}
    fresh = events.EventRoles()
    catalogue.register_event_roles(fresh)
    assert (fresh.sources, fresh.delays, fresh.sampling) == \
        (events.ROLES.sources, events.ROLES.delays, events.ROLES.sampling)
    stop = 10.0
    expected = sorted(e for c in SOURCES for e in
                      catalogue.signal_source_edges(c.parameters.get, 0.0, stop) if e <= stop)
    assert events.source_edges(_execution(SOURCES), stop) == pytest.approx(expected)
    delays = [Component("d", "TransportDelay", {"delay": 1.5}),
              Component("sp", "SmithPredictorMIMC", {"model_delay": 2.0}),
              Component("m", "MIMCController", {"design_delay": 3.0})]
    assert events.event_delays(_execution(delays)) == [1.5, 2.0]


# ====================================================================== knowledge in one place
#: the modules of orchestration/ that may name a catalogue model in their code: the catalogue,
#: the references (their own defaults and models), the benchmark's trivial-FMU baseline and the
#: per-FMU benchmarks (each measures named FMUs)
MAY_NAME_MODELS = {"catalogue.py", "models.py", "bench.py", "fmu_blocks.py",
                   "fmu_controllers.py", "fmu_plant.py"}


def _model_names_in_code(path):
    """The string constants of ``path`` that are catalogue model names (docstrings aside)."""
    import ast

    tree = ast.parse(path.read_text(encoding="utf-8"))
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) \
                and node.body and isinstance(node.body[0], ast.Expr) \
                and isinstance(node.body[0].value, ast.Constant):
            docstrings.add(id(node.body[0].value))
    return sorted({node.value for node in ast.walk(tree)
                   if isinstance(node, ast.Constant) and id(node) not in docstrings
                   and node.value in catalogue.CATALOGUE})


def test_only_the_catalogue_and_the_references_know_the_fmus_by_name():
    """What makes adding a controller FMU four files (docs/architecture.md)."""
    folder = build.SRC.parent / "orchestration"
    found = {str(path.relative_to(folder)): _model_names_in_code(path)
             for path in sorted(folder.rglob("*.py")) if path.name not in MAY_NAME_MODELS}
    assert {name: models for name, models in found.items() if models} == {}
    assert _model_names_in_code(folder / "components" / "catalogue.py") == sorted(catalogue.CATALOGUE)

