"""Reading a spec: validation of every key (file, line, key in each error), the FMU checks, the
JSON Schema."""
from __future__ import annotations

import csv
import math
import re
import sys
from pathlib import Path
from typing import Any, Dict, List, Mapping, Sequence, Tuple, Union

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # the same parser before it joined the standard library (a dependency on 3.10)
    import tomli as tomllib

from orchestration.components.params import ParamsError, as_overrides, read_params
from orchestration.tools.check.lines import KeyLines, SpecError, _Where
from orchestration.tools.check.model import (_DEFAULT_OUTPUT, _WINDOW_KINDS, METRICS, Assertion, Requires,
                                        Spec, SystemSpec, Window)
from orchestration.engine.master import ALGORITHMS
from orchestration.engine.master import FMUFactory
from orchestration.paper.scenarios import get
from orchestration.engine.system import SystemDescriptionError
from orchestration.engine.system import variable_unit
from orchestration.engine.master import DEFAULT_FMU_DIR
from orchestration.engine.ssp import load_ssp
from orchestration.util.limits import MAX_TEXT_BYTES, InputFileError, check_input_file, read_input

__all__ = ["load_spec", "spec_schema", "system_spec", "assertion"]


_TOP_KEYS = ("fmu_dir", "step", "stop", "algorithm", "system", "assert")
_SYSTEM_KEYS = ("name", "scenario", "run", "ssp", "set", "params", "step", "stop", "algorithm",
                "output", "windows", "primary", "quiet_from", "min_tail", "guard")
_WINDOW_KEYS = ("name", "start", "end", "kind", "size", "target", "tol", "converges_to")
_ASSERT_KEYS = ("name", "system", "order", "metric", "window", "signal", "min", "max",
                "abs_max", "equals", "expected", "column", "tolerance", "requires")
_REQUIRES_KEYS = ("max_step", "algorithm")


def spec_schema() -> Dict[str, Any]:
    """The spec format as a JSON Schema (draft 2020-12), for editors and other tools (TOML
    language servers take one).  :func:`load_spec` is the validator that counts: it checks
    what a schema cannot (the systems' FMUs, windows and signals, bounds against each other)."""

    num = {"type": "number"}
    pos = {"type": "number", "exclusiveMinimum": 0}
    algo = {"enum": list(ALGORITHMS)}
    value = {"type": ["number", "boolean", "string"]}
    window = {"type": "object", "additionalProperties": False,
              "required": ["name", "start", "end"],
              "properties": {"name": {"type": "string"}, "start": num, "end": num,
                             "kind": {"enum": list(_WINDOW_KINDS)}, "size": num,
                             "target": num, "tol": pos, "converges_to": num}}
    system = {"type": "object", "additionalProperties": False,
              "oneOf": [{"required": ["scenario"]}, {"required": ["ssp"]}],
              "properties": {
                  "name": {"type": "string"}, "scenario": {"type": "string"},
                  "run": {"type": "string"}, "ssp": {"type": "string"},
                  "set": {"type": "object", "additionalProperties": value,
                          "propertyNames": {"pattern": r"^[^.]+\.[^.].*$"}},
                  "params": {"type": "string"},
                  "step": pos, "stop": pos, "algorithm": algo,
                  "output": {"type": "string"}, "windows": {"type": "array", "items": window},
                  "primary": {"type": "string"}, "quiet_from": num, "min_tail": pos,
                  "guard": pos}}
    assertion = {"type": "object", "additionalProperties": False,
                 "oneOf": [{"required": ["system"]}, {"required": ["order"]}],
                 "properties": {
                     "name": {"type": "string"}, "system": {"type": "string"},
                     "order": {"type": "array", "items": {"type": "string"}, "minItems": 2},
                     "metric": {"enum": list(METRICS)},
                     "window": {"oneOf": [{"type": "string"},
                                          {"type": "array", "items": num, "minItems": 2,
                                           "maxItems": 2}]},
                     "signal": {"type": "string"}, "min": num, "max": num,
                     "abs_max": {"type": "number", "minimum": 0}, "equals": {"type": "boolean"},
                     "expected": {"type": "string"}, "column": {"type": "string"},
                     "tolerance": pos,
                     "requires": {"type": "object", "additionalProperties": False,
                                  "properties": {"max_step": pos, "algorithm": {
                                      "oneOf": [algo, {"type": "array", "items": algo}]}}}}}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "pza-cosim check spec", "description": "docs/check.md",
            "type": "object", "additionalProperties": False, "required": ["system", "assert"],
            "properties": {"fmu_dir": {"type": "string"}, "step": pos, "stop": pos,
                           "algorithm": algo,
                           "system": {"type": "array", "items": system, "minItems": 1},
                           "assert": {"type": "array", "items": assertion, "minItems": 1}}}


def _number(value, w: _Where, *path, positive: bool = False, allow_zero: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(float(value)):
        raise w.error(f"{value!r} is not a finite number", *path)
    value = float(value)
    if positive and (value < 0 or (value == 0 and not allow_zero)):
        raise w.error(f"{value!r} must be > 0", *path)
    return value


def _text(value, w: _Where, *path) -> str:
    if not isinstance(value, str) or not value.strip():
        raise w.error(f"{value!r} is not a non-empty string", *path)
    return value.strip()


def _unknown_keys(table: Mapping[str, Any], known: Sequence[str], w: _Where, *path) -> None:
    for key in table:
        if key not in known:
            raise w.error(f"unknown key {key!r} (known: {', '.join(known)})", *path, key)


def _table_list(data, key: str, w: _Where) -> List[Mapping[str, Any]]:
    items = data.get(key, [])
    if isinstance(items, Mapping):
        items = [items]
    if not isinstance(items, list) or not all(isinstance(i, Mapping) for i in items):
        raise w.error(f"must be an array of tables ([[{key}]])", key)
    return items


def _algorithm(value, w: _Where, *path) -> str:

    text = _text(value, w, *path).lower().replace("_", "-")
    if text not in ALGORITHMS:
        raise w.error(f"unknown algorithm {value!r} (known: {', '.join(ALGORITHMS)})", *path)
    return text


def _window(item, w: _Where, *path) -> Window:
    if not isinstance(item, Mapping):
        raise w.error(f"a window is a table {{name, start, end, kind, size, target, tol}}, "
                      f"not {item!r}", *path)
    _unknown_keys(item, _WINDOW_KEYS, w, *path)
    for key in ("name", "start", "end"):
        if key not in item:
            raise w.error(f"a window needs {key!r}", *path)
    start = _number(item["start"], w, *path, "start")
    end = _number(item["end"], w, *path, "end")
    if not end > start:
        raise w.error(f"window end {end!r} s must be after its start {start!r} s", *path, "end")
    kind = item.get("kind", "step")
    if kind not in _WINDOW_KINDS:
        raise w.error(f"unknown window kind {kind!r} (known: {', '.join(_WINDOW_KINDS)})",
                      *path, "kind")
    size = item.get("size")
    if size is not None:
        size = _number(size, w, *path, "size")
    if kind == "disturbance" and not size:
        raise w.error("a disturbance window needs its amplitude 'size' [m] (non-zero)", *path)
    tol = _number(item.get("tol", 0.02), w, *path, "tol", positive=True, allow_zero=False)
    conv = item.get("converges_to")
    if conv is not None:
        conv = _number(conv, w, *path, "converges_to")
    return Window(_text(item["name"], w, *path, "name"), start, end, kind, size,
                  _number(item.get("target", 0.0), w, *path, "target"), tol, conv)


def _system(item: Mapping[str, Any], i: int, top: Mapping[str, Any], base: Path,
            w: _Where, loaded: Dict[int, Any]) -> SystemSpec:
    p = ("system", i)
    _unknown_keys(item, _SYSTEM_KEYS, w, *p)
    has_scn, has_ssp = "scenario" in item, "ssp" in item
    if has_scn == has_ssp:
        raise w.error("a system is either a scenario run ('scenario', 'run') or an SSP file "
                      "('ssp'), exactly one of the two", *p)
    spec = SystemSpec(name="")
    spec.line = w.lines.line(p)
    for key in ("step", "stop"):
        value = item.get(key, top.get(key))
        if value is not None:
            where = p + (key,) if key in item else (key,)
            setattr(spec, key, _number(value, w, *where, positive=True, allow_zero=False))
    if "algorithm" in item or "algorithm" in top:
        where = p + ("algorithm",) if "algorithm" in item else ("algorithm",)
        spec.algorithm = _algorithm(item.get("algorithm", top.get("algorithm")), w, *where)
    spec.output = _text(item.get("output", _DEFAULT_OUTPUT), w, *p, "output")
    if "quiet_from" in item:
        spec.quiet_from = _number(item["quiet_from"], w, *p, "quiet_from")
    if "min_tail" in item:
        spec.min_tail = _number(item["min_tail"], w, *p, "min_tail", positive=True)
    if "guard" in item:
        spec.guard = _number(item["guard"], w, *p, "guard", positive=True, allow_zero=False)
    sets = item.get("set", {})
    if not isinstance(sets, Mapping):
        raise w.error("'set' is a table of \"instance.parameter\" = value", *p, "set")
    for name, value in sets.items():
        if "." not in name or name.startswith(".") or name.endswith("."):
            raise w.error(f"{name!r} is not of the form \"instance.parameter\"", *p, "set", name)
        if not isinstance(value, (bool, int, float, str)):
            raise w.error(f"{name} = {value!r}: a parameter value is a number, a boolean or "
                          "a string", *p, "set", name)
    spec.set = dict(sets)
    if "params" in item:
        # PARAMS.json of `pza-cosim identify` (an identified plant), as `run --params` reads it
        params = Path(_text(item["params"], w, *p, "params"))
        params = params if params.is_absolute() else base / params
        try:
            identified = as_overrides(read_params(params))
        except ParamsError as exc:
            raise w.error(str(exc), *p, "params") from None
        spec.params = tuple(k for k in identified if k not in sets)
        spec.set = {**identified, **sets}  # 'set' wins over 'params', as on the command line

    if has_scn:

        try:
            scn = get(_text(item["scenario"], w, *p, "scenario"))
        except KeyError as exc:
            raise w.error(exc.args[0], *p, "scenario") from None
        spec.scenario = scn.id
        run = item.get("run")
        if run is None:
            if len(scn.run_names) != 1:
                raise w.error(f"scenario {scn.id} has several runs; choose one with 'run' "
                              f"({', '.join(scn.run_names)})", *p)
            run = scn.run_names[0]
        try:
            scn.run(_text(run, w, *p, "run"))
        except KeyError as exc:
            raise w.error(exc.args[0], *p, "run") from None
        spec.run = run
        spec.step = spec.step if spec.step is not None else scn.step
        spec.stop = spec.stop if spec.stop is not None else scn.stop_time
        spec.windows = {ew.name: ew for ew in scn.windows_of(run)}
        spec.primary = scn.primary
        if "quiet_from" not in item:
            spec.quiet_from = scn.quiet_from
        if "min_tail" not in item:  # the scenario's own tail, from wherever it starts here
            spec.min_tail = max(0.0, scn.tail if scn.min_tail is not None
                                else scn.stop_time - spec.quiet_from)
        spec.growth_test = scn.growth_test
        if spec.guard is None:
            spec.guard = scn.guard_bound
        default_name = f"{scn.id}/{run}"
    else:
        if spec.set:
            key = "set" if "set" in item else "params"
            raise w.error(f"'{key}' applies to scenario systems; an SSP file carries its own "
                          "parameter values (edit its .ssv, or export another archive)",
                          *p, key)
        path = Path(_text(item["ssp"], w, *p, "ssp"))
        path = path if path.is_absolute() else base / path
        if not path.exists():
            raise w.error(f"SSP file {path} does not exist", *p, "ssp")

        try:
            system, _, exp = load_ssp(path)
        except SystemDescriptionError as exc:
            raise w.error(str(exc), *p, "ssp") from None
        loaded[i] = (system, exp.workdir)
        spec.ssp = str(path)
        spec.step = spec.step if spec.step is not None else exp.step
        spec.stop = spec.stop if spec.stop is not None else exp.stop_time
        if spec.step is None or spec.stop is None:
            raise w.error(f"{path} gives no {'step' if spec.step is None else 'stop time'}: "
                          "set it in the system", *p)
        if "algorithm" not in item and "algorithm" not in top and exp.algorithm:
            spec.algorithm = _algorithm(exp.algorithm, w, *p, "ssp")
        default_name = path.stem
    spec.name = _text(item.get("name", default_name), w, *p, "name")
    windows = item.get("windows", [])
    if not isinstance(windows, list):
        raise w.error("'windows' is an array of tables", *p, "windows")
    for k, win in enumerate(windows):
        win = _window(win, w, *p, "windows", k)
        spec.windows[win.name] = win
    if "primary" in item:
        primary = _text(item["primary"], w, *p, "primary")
        if primary not in spec.windows:
            raise w.error(f"no window {primary!r} (windows: {', '.join(spec.windows) or 'none'})",
                          *p, "primary")
        spec.primary = primary
    elif spec.primary is None and spec.windows:
        spec.primary = next(iter(spec.windows))
    return spec


def _cut_warnings(spec: Spec, w: _Where) -> List[str]:
    """What a system's stop time cuts: a window an assertion measures, or the quiet tail a
    ``stable`` assertion needs (that assertion is then undecided and fails)."""
    out = []
    for name, s in spec.systems.items():
        line = f"{spec.path}:{s.line}: " if s.line else f"{spec.path}: "
        asserted = [a for a in spec.assertions if name in a.systems]
        wins = {a.window or s.primary for a in asserted
                if a.kind in ("metric", "order") and a.metric != "stable"}
        for wn in sorted(x for x in wins if x in s.windows):
            win = s.windows[wn]
            if s.stop < win.end - 1e-9 * max(1.0, abs(win.end)):
                out.append(f"{line}system {name!r}: stop = {s.stop:g} s cuts the window "
                           f"{wn!r} [{win.start:g}, {win.end:g}) s: the run does not cover "
                           "it, so its assertions on it fail")
        for a in asserted:
            if a.kind == "signal" and a.span and s.stop < a.span[1] - 1e-9 * max(1.0, abs(
                    a.span[1])):
                out.append(f"{line}system {name!r}: stop = {s.stop:g} s ends before the end "
                           f"of the window [{a.span[0]:g}, {a.span[1]:g}] s of assertion "
                           f"{a.name!r}: it fails (the run does not cover its window)")
        if any(a.metric == "stable" for a in asserted) and s.growth_test:
            if s.stop <= s.quiet_from:
                out.append(f"{line}system {name!r}: stop = {s.stop:g} s ends before the quiet "
                           f"tail starts (quiet_from = {s.quiet_from:g} s): 'stable' is "
                           "undecided and its assertion fails")
            elif s.stop - s.quiet_from < s.min_tail * (1.0 - 1e-9):
                out.append(f"{line}system {name!r}: stop = {s.stop:g} s leaves a tail of "
                           f"{s.stop - s.quiet_from:g} s after quiet_from = {s.quiet_from:g} s, "
                           f"shorter than the {s.min_tail:g} s its rate needs (min_tail): "
                           f"'stable' is undecided and its assertion fails; stop = "
                           f"{s.quiet_from + s.min_tail:g} s decides it")
    return out


def _bounds(item: Mapping[str, Any], a: Assertion, w: _Where, p) -> None:
    for key in ("min", "max", "abs_max"):
        if key in item:
            setattr(a, key, _number(item[key], w, *p, key, positive=(key == "abs_max")))
    if "equals" in item:
        if not isinstance(item["equals"], bool):
            raise w.error(f"equals = {item['equals']!r}: only a boolean ('stable') can be "
                          "asserted equal; bound a number with min/max", *p, "equals")
        a.equals = item["equals"]
    if a.min is not None and a.max is not None and a.min > a.max:
        raise w.error(f"min = {a.min!r} is greater than max = {a.max!r}: no value can pass",
                      *p, "min")


def _read_expected(path: Path, column: str, w: _Where, *where) -> Tuple[np.ndarray, np.ndarray]:
    try:
        check_input_file(path)
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    except InputFileError as exc:
        raise w.error(str(exc), *where) from None
    except OSError as exc:
        raise w.error(f"cannot read {path}: {exc}", *where) from None
    if not rows or "time" not in rows[0]:
        raise w.error(f"{path}: the first row must name the columns, 'time' among them", *where)
    header = [h.strip() for h in rows[0]]
    if column not in header:
        raise w.error(f"{path} has no column {column!r} (its columns: {', '.join(header)})",
                      *where)
    it, ic = header.index("time"), header.index(column)
    t, v = [], []
    for n, row in enumerate(rows[1:], start=2):
        try:
            t.append(float(row[it]))
            v.append(float(row[ic]))
        except (ValueError, IndexError):
            raise w.error(f"{path}, row {n}: {row!r} is not a row of numbers", *where) from None
    t_arr, v_arr = np.asarray(t), np.asarray(v)
    if t_arr.size < 1 or not np.all(np.isfinite(t_arr)) or not np.all(np.isfinite(v_arr)) \
            or np.any(np.diff(t_arr) <= 0):
        raise w.error(f"{path}: needs finite values and strictly increasing times", *where)
    return t_arr, v_arr


def _assertion(item: Mapping[str, Any], i: int, systems: Mapping[str, SystemSpec], base: Path,
               w: _Where) -> Assertion:
    p = ("assert", i)
    _unknown_keys(item, _ASSERT_KEYS, w, *p)
    if ("system" in item) == ("order" in item):
        raise w.error("an assertion names its 'system', or the 'order' of several systems "
                      "(exactly one of the two)", *p)
    if "order" in item:
        order = item["order"]
        if not isinstance(order, list) or len(order) < 2 \
                or not all(isinstance(s, str) for s in order):
            raise w.error("'order' is a list of at least two system names", *p, "order")
        names, where = tuple(order), p + ("order",)
    else:
        names, where = (_text(item["system"], w, *p, "system"),), p + ("system",)
    for s in names:
        if s not in systems:
            raise w.error(f"no system {s!r} (systems: {', '.join(systems) or 'none'})", *where)
    has_metric, has_signal = "metric" in item, "signal" in item
    if has_metric == has_signal:
        raise w.error("an assertion bounds either a 'metric' or a 'signal', exactly one", *p)
    if "order" in item and not has_metric:
        raise w.error("an 'order' assertion compares a 'metric'", *p)
    a = Assertion(name="", kind="metric", systems=names, line=w.lines.line(p))
    if has_metric:
        a.metric = _text(item["metric"], w, *p, "metric")
        if a.metric not in METRICS:
            raise w.error(f"unknown metric {a.metric!r} (known: {', '.join(METRICS)})",
                          *p, "metric")
        a.kind = "order" if "order" in item else "metric"
        for key in ("signal", "expected", "column", "tolerance", "abs_max"):
            if key in item:
                raise w.error(f"{key!r} belongs to signal assertions, not to a metric", *p, key)
        if "window" in item:
            if a.metric == "stable":
                raise w.error("'stable' is a verdict on the whole run, not on a window",
                              *p, "window")
            a.window = _text(item["window"], w, *p, "window")
        for s in names:
            spec = systems[s]
            win = a.window or spec.primary
            if a.metric != "stable" and win is None:
                raise w.error(f"system {s!r} has no event window to measure {a.metric} in: "
                              "give it 'windows'", *p, "metric")
            if a.window is not None and a.window not in spec.windows:
                raise w.error(f"system {s!r} has no window {a.window!r} (its windows: "
                              f"{', '.join(spec.windows) or 'none'})", *p, "window")
        if a.kind == "order":
            if a.metric == "stable":
                raise w.error("'stable' is a verdict: it has no order", *p, "metric")
            for key in ("min", "max", "equals"):
                if key in item:
                    raise w.error(f"an 'order' assertion has no {key!r}: it compares the "
                                  "systems with each other", *p, key)
        else:
            _bounds(item, a, w, p)
            if a.metric == "stable":
                if a.equals is None or a.min is not None or a.max is not None:
                    raise w.error("'stable' is asserted with equals = true or false", *p,
                                  "metric")
            elif a.equals is not None:
                raise w.error(f"{a.metric} is a number: bound it with min/max, not equals",
                              *p, "equals")
            elif a.min is None and a.max is None:
                raise w.error(f"no bound: give min and/or max for {a.metric}", *p)
    else:
        a.signal = _text(item["signal"], w, *p, "signal")
        a.kind = "tracking" if "expected" in item else "signal"
        if "window" in item:
            span = item["window"]
            if not (isinstance(span, list) and len(span) == 2):
                raise w.error("a signal's 'window' is [start, end] in s", *p, "window")
            t0 = _number(span[0], w, *p, "window")
            t1 = _number(span[1], w, *p, "window")
            if not t1 > t0:
                raise w.error(f"window [{t0!r}, {t1!r}]: end must be after start", *p, "window")
            a.span = (t0, t1)
        if a.kind == "tracking":
            for key in ("min", "max", "abs_max", "equals"):
                if key in item:
                    raise w.error(f"a tracking assertion is bounded by 'tolerance', not {key!r}",
                                  *p, key)
            if "tolerance" not in item:
                raise w.error("a tracking assertion needs 'tolerance' (max |y - expected|)", *p)
            a.tolerance = _number(item["tolerance"], w, *p, "tolerance", positive=True,
                                  allow_zero=False)
            path = Path(_text(item["expected"], w, *p, "expected"))
            path = path if path.is_absolute() else base / path
            a.column = _text(item.get("column", a.signal), w, *p, "column")
            _read_expected(path, a.column, w, *p, "expected")
            a.expected = str(path)
        else:
            for key in ("column", "tolerance", "equals"):
                if key in item:
                    raise w.error(f"{key!r} does not apply to a signal bound (min, max, abs_max)",
                                  *p, key)
            _bounds(item, a, w, p)
            if a.min is None and a.max is None and a.abs_max is None:
                raise w.error("no bound: give min, max and/or abs_max for the signal", *p)
    if "requires" in item:
        req = item["requires"]
        if not isinstance(req, Mapping):
            raise w.error("'requires' is a table {max_step, algorithm}", *p, "requires")
        _unknown_keys(req, _REQUIRES_KEYS, w, *p, "requires")
        max_step = req.get("max_step")
        if max_step is not None:
            max_step = _number(max_step, w, *p, "requires", "max_step", positive=True,
                               allow_zero=False)
        algos = req.get("algorithm")
        if algos is not None:
            algos = [algos] if isinstance(algos, str) else algos
            if not isinstance(algos, list) or not algos:
                raise w.error("requires.algorithm is a name or a list of names", *p, "requires",
                              "algorithm")
            algos = tuple(_algorithm(x, w, *p, "requires", "algorithm") for x in algos)
        a.requires = Requires(max_step, algos)
        for s in names:
            spec = systems[s]
            if max_step is not None and spec.step is not None \
                    and spec.step > max_step * (1 + 1e-12):
                raise w.error(f"the bound is meant for a step <= {max_step:g} s, and system "
                              f"{s!r} runs at {spec.step:g} s: lower its step or the "
                              "bound's requirement", *p, "requires", "max_step")
            if algos is not None and spec.algorithm not in algos:
                raise w.error(f"the bound is meant for the algorithm(s) {', '.join(algos)}, "
                              f"and system {s!r} runs {spec.algorithm}", *p, "requires",
                              "algorithm")
    a.name = _text(item.get("name", _default_name(a)), w, *p, "name")
    return a


def _default_name(a: Assertion) -> str:
    if a.kind == "order":
        return f"{a.metric} order {' < '.join(a.systems)}"
    if a.kind == "metric":
        return f"{a.system}: {a.metric}" + (f" [{a.window}]" if a.window else "") \
            + f" {a.bound_text()}"
    span = f" in [{a.span[0]:g}, {a.span[1]:g}] s" if a.span else ""
    if a.kind == "tracking":
        return f"{a.system}: {a.signal} tracks {Path(a.expected or '').name}{span}"
    return f"{a.system}: {a.signal}{span} {a.bound_text()}"


class _Descriptions:
    """Model descriptions read from the FMU files (nothing extracted or instantiated)."""

    def __init__(self, fmu_dir: Union[str, Path], w: _Where):

        self.factory, self.w, self.cache = FMUFactory(fmu_dir), w, {}

    def __call__(self, system, s: SystemSpec) -> Dict[str, Any]:
        from fmpy import read_model_description

        out = {}
        for comp in system.components:
            path = self.factory.path(comp).resolve()
            if path not in self.cache:
                if not path.is_file():
                    raise SpecError(f"system {s.name!r}: no FMU {path} for instance "
                                    f"{comp.name!r} (build the FMUs with `pza-cosim build`, or "
                                    "give the FMU folder)", self.w.path, s.line)
                try:
                    self.cache[path] = read_model_description(str(path))
                except Exception as exc:  # noqa: BLE001 - fmpy raises several kinds
                    raise SpecError(f"system {s.name!r}: cannot read {path}: {exc}",
                                    self.w.path, s.line) from None
            out[comp.name] = self.cache[path]
        return out


def _check_system_fmus(i: int, s: SystemSpec, signals: Sequence[Tuple[str, Tuple[Any, ...]]],
                       w: _Where, loaded: Mapping[int, Any], describe: _Descriptions) -> None:
    """Unknown instances, parameters and variables of system #i, from its FMUs' model
    descriptions; fills ``s.recorded``."""

    p = ("system", i)
    if s.scenario:
        base_system = get(s.scenario).system(s.run)
        descriptions = describe(base_system, s)
        system = base_system
        try:
            system = base_system.with_parameters(s.set) if s.set else base_system
            graph = system.analyse(descriptions)
        except SystemDescriptionError as exc:
            # which entry of 'set' is it: try them one by one, for its line
            for key, value in s.set.items():
                try:
                    base_system.with_parameters({key: value}).analyse(descriptions)
                except SystemDescriptionError as one:
                    where = ("params",) if key in s.params else ("set", key)
                    raise w.error(str(one), *p, *where) from None
            raise w.error(str(exc), *p, "set") from None
    else:
        system = loaded[i][0]
        try:
            graph = system.analyse(describe(system, s))
        except SystemDescriptionError as exc:
            raise w.error(str(exc), *p, "ssp") from None

    s.recorded = tuple(system.recorded(graph))
    for signal, where in [(s.output, p + ("output",))] + list(signals):
        _check_signal(signal, s, graph, w, where)
    for name in s.recorded:
        s.units[name] = variable_unit(graph.variable(name)) or ""


def _check_against_fmus(spec: Spec, w: _Where, loaded: Mapping[int, Any]) -> None:
    describe = _Descriptions(spec.fmu_dir, w)
    used: Dict[str, List[Tuple[str, Tuple[Any, ...]]]] = {}
    for i, a in enumerate(spec.assertions):
        for name in a.systems:
            if a.signal:
                used.setdefault(name, []).append((a.signal, ("assert", i, "signal")))
    for i, (name, s) in enumerate(spec.systems.items()):
        _check_system_fmus(i, s, used.get(name, []), w, loaded, describe)
    for a in spec.assertions:
        if a.signal:
            a.signal_unit = spec.systems[a.system].units.get(a.signal, "")


def system_spec(item: Mapping[str, Any], fmu_dir: Union[str, Path],
                where: Union[str, Path] = "<system>", base: Union[str, Path, None] = None,
                signals: Sequence[str] = ()) -> SystemSpec:
    """One validated :class:`SystemSpec` from the keys of a ``[[system]]`` table (the pytest
    plugin's way in); ``signals`` must be recorded by it.  Raises :class:`SpecError`."""
    w = _Where(Path(where), KeyLines(""))
    loaded: Dict[int, Any] = {}
    try:
        s = _system(item, 0, {}, Path(base) if base is not None else Path.cwd(), w, loaded)
        _check_system_fmus(0, s, [(x, ("system", 0)) for x in signals], w, loaded,
                           _Descriptions(fmu_dir, w))
        return s
    finally:
        _cleanup(loaded)


def assertion(item: Mapping[str, Any], systems: Mapping[str, SystemSpec],
              where: Union[str, Path] = "<assertion>",
              base: Union[str, Path, None] = None) -> Assertion:
    """One validated :class:`Assertion` from the keys of an ``[[assert]]`` table, on
    ``systems`` (whose ``recorded`` must be known).  Raises :class:`SpecError`."""
    w = _Where(Path(where), KeyLines(""))
    a = _assertion(item, 0, systems, Path(base) if base is not None else Path.cwd(), w)
    if a.signal:
        for name in a.systems:
            if a.signal not in systems[name].recorded:
                raise w.error(f"{a.signal} is not recorded by system {name!r} (recorded: "
                              f"{', '.join(systems[name].recorded)})", "signal")
        a.signal_unit = systems[a.system].units.get(a.signal, "")
    return a


def _cleanup(loaded: Mapping[int, Any]) -> None:
    import shutil

    for _, workdir in loaded.values():
        if workdir is not None:
            shutil.rmtree(workdir, ignore_errors=True)


def _check_signal(signal: str, s: SystemSpec, graph, w: _Where, where) -> None:
    inst, _, var = signal.partition(".")
    if not var:
        raise w.error(f"{signal!r} is not of the form \"instance.variable\"", *where)
    if inst not in graph.variables:
        raise w.error(f"system {s.name!r} has no instance {inst!r} (its instances: "
                      f"{', '.join(graph.variables)})", *where)
    if var not in graph.variables[inst]:
        raise w.error(f"instance {inst!r} of system {s.name!r} has no variable {var!r}", *where)
    if signal not in s.recorded:
        raise w.error(f"{signal} is not recorded by system {s.name!r} (recorded: "
                      f"{', '.join(s.recorded)})", *where)


def load_spec(path: Union[str, Path], fmu_dir: Union[str, Path, None] = None,
              check_fmus: bool = True) -> Spec:
    """Read and validate a spec file.

    Parameters
    ----------
    path : the TOML spec.
    fmu_dir : where the FMUs are; default the spec's ``fmu_dir`` (relative to the spec), else
        the package's ``fmus/``.
    check_fmus : check instances, parameters and signals against the FMUs' model
        descriptions (no FMU is instantiated).

    Returns
    -------
    Spec

    Raises
    ------
    SpecError
        naming the file, the line and the key of the first problem.
    """
    path = Path(path)
    try:  # bounded, and a FIFO or a device refused before it is opened
        text = read_input(path, "", MAX_TEXT_BYTES).decode("utf-8")
    except InputFileError as exc:
        raise SpecError(f"cannot read the spec: {exc}", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read the spec: {exc}", path) from None
    try:
        data = tomllib.loads(text)
    except RecursionError:  # tomllib recurses per nesting level: bad input, not a bug
        raise SpecError("not valid TOML: its arrays or tables are nested too deeply", path) \
            from None
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise SpecError(f"not valid TOML: {exc}", path, int(m.group(1)) if m else None) from None
    w = _Where(path, KeyLines(text))
    _unknown_keys(data, _TOP_KEYS, w)
    base = path.resolve().parent
    if fmu_dir is None and "fmu_dir" in data:
        d = Path(_text(data["fmu_dir"], w, "fmu_dir"))
        fmu_dir = d if d.is_absolute() else base / d
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else Path(DEFAULT_FMU_DIR)
    for key in ("step", "stop"):
        if key in data:
            _number(data[key], w, key, positive=True, allow_zero=False)
    if "algorithm" in data:
        _algorithm(data["algorithm"], w, "algorithm")
    loaded: Dict[int, Any] = {}  # SSP systems read while checking: (system, extraction folder)
    try:
        systems: Dict[str, SystemSpec] = {}
        for i, item in enumerate(_table_list(data, "system", w)):
            s = _system(item, i, data, base, w, loaded)
            if s.name in systems:
                raise w.error(f"a second system named {s.name!r}: give one of them a 'name'",
                              "system", i, "name")
            systems[s.name] = s
        if not systems:
            raise SpecError("no [[system]]: nothing to run", path)
        assertions = []
        for i, item in enumerate(_table_list(data, "assert", w)):
            assertions.append(_assertion(item, i, systems, base, w))
        if not assertions:
            raise SpecError("no [[assert]]: a check that asserts nothing cannot fail", path)
        seen = set()
        for i, a in enumerate(assertions):
            if a.name in seen:
                raise w.error(f"a second assertion named {a.name!r}", "assert", i, "name")
            seen.add(a.name)
        spec = Spec(path, fmu_dir, systems, assertions)
        spec.warnings = _cut_warnings(spec, w)
        if check_fmus:
            _check_against_fmus(spec, w, loaded)
        return spec
    finally:
        _cleanup(loaded)
