"""``pza-cosim check SPEC.toml``: co-simulation tests with a verdict, for CI pipelines.

A spec (TOML) lists *systems* (a scenario run with ``set`` overrides, or an SSP archive) and
*assertions* on them: metrics of the measured output in an event window (settling time,
overshoot, IAE, RMS, final value, stability, max |y - r|, max |y - y_ref| against the
monolithic reference), bounds on a recorded signal over a time window, tracking of a CSV of
expected values, and orderings of a metric across systems.  :func:`load_spec` reads and
validates a spec (every error names the file, line and key, before anything runs);
:func:`run_check` runs the systems (local worker processes or a Dask scheduler) and evaluates
the assertions; :func:`write_junit` writes the JUnit XML a CI server shows.

The spec format is the typed model below (:class:`Spec`, :class:`SystemSpec`,
:class:`Assertion`, :class:`Window`); docs/check.md describes every key.  Co-simulation
tolerances: an assertion may state the step and algorithm it was written for
(``requires``), and a failing assertion is evaluated again on the system's monolithic
reference (:mod:`orchestration.references`), so that the verdict says whether the loop itself
misses the bound (a regression) or only its co-simulation does (a coupling error).
"""
from __future__ import annotations

import csv
import dataclasses
import math
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = ["SpecError", "Window", "Requires", "SystemSpec", "Assertion", "Spec", "METRICS",
           "load_spec", "spec_schema", "system_spec", "assertion", "RunData", "Outcome", "run_system", "reference_run", "evaluate",
           "run_check", "CheckReport", "write_junit", "format_outcome", "plot_outcome"]

#: the metrics an assertion can bound: name -> (unit, what)
METRICS: Dict[str, Tuple[str, str]] = {
    "settling_time": ("s", "absolute time after which the output stays in the window's band "
                           "(2 % of the event size) around its final value"),
    "overshoot": ("%", "largest excursion beyond the final value, percent of the event size"),
    "iae": ("m s", "integral of |y - r| over the window, r the window's set point"),
    "rms": ("m", "root mean square of y - r over the window"),
    "final_value": ("m", "the output at the end of the window"),
    "max_error": ("m", "max |y - r| over the window, r the window's set point"),
    "max_reference_diff": ("m", "max |y - y_ref| over the window, y_ref the monolithic "
                                "reference of the same diagram"),
    "stable": ("", "the run's stability verdict (guard, finite output, non-growing tail)"),
}

_WINDOW_KINDS = ("step", "disturbance", "noise")
_DEFAULT_OUTPUT = "output.y"


# ====================================================================== errors and lines
class SpecError(ValueError):
    """A spec that cannot be run: ``path``, ``line`` and ``key`` name where."""

    def __init__(self, message: str, path: Union[str, Path, None] = None,
                 line: Optional[int] = None, key: Optional[str] = None):
        self.message, self.path, self.line, self.key = message, path, line, key
        where = f"{path}" if path is not None else "spec"
        if line is not None:
            where += f":{line}"
        super().__init__(f"{where}: {('key ' + repr(key) + ': ') if key else ''}{message}")


_BARE = r"[A-Za-z0-9_-]+"
_QKEY = r'"(?:[^"\\]|\\.)*"|\'[^\']*\''
_KEY = rf"(?:{_BARE}|{_QKEY})"
_DOTTED = rf"{_KEY}(?:\s*\.\s*{_KEY})*"
_HEADER = re.compile(rf"^\s*(\[\[|\[)\s*({_DOTTED})\s*\]")
_ASSIGN = re.compile(rf"^\s*({_DOTTED})\s*=")
_PART = re.compile(_KEY)


def _key_parts(dotted: str) -> List[str]:
    parts = []
    for m in _PART.finditer(dotted):
        p = m.group(0)
        if p[0] in "\"'":
            p = p[1:-1]
        parts.append(p)
    return parts


class KeyLines:
    """Line numbers of the keys and tables of a TOML text.

    Hand-written because :mod:`tomllib` keeps no positions and ``tomlkit`` (which keeps the
    text) gives no line numbers either; this scanner knows table headers, arrays of tables,
    dotted keys and multi-line values, which is what a spec uses.  A key inside an inline
    table or a multi-line array is given the line of the key that holds it.
    """

    def __init__(self, text: str):
        self.lines: Dict[Tuple[Any, ...], int] = {}
        counts: Dict[Tuple[str, ...], int] = {}
        current: Tuple[Any, ...] = ()
        depth = 0
        ml: Optional[str] = None  # the delimiter of an open multi-line string
        for n, raw in enumerate(text.splitlines(), start=1):
            line = raw
            if ml is not None:
                if ml in line:
                    line = line.split(ml, 1)[1]
                    ml = None
                else:
                    continue
            if depth == 0:
                h = _HEADER.match(line)
                a = None if h else _ASSIGN.match(line)
                if h:
                    parts = _key_parts(h.group(2))
                    path = self._resolve(parts, counts)
                    if h.group(1) == "[[":
                        key = tuple(parts)
                        counts[key] = counts.get(key, 0) + 1
                        path = path + (counts[key] - 1,)
                    current = path
                    self.lines.setdefault(path, n)
                    line = line[h.end():]
                elif a:
                    self.lines.setdefault(current + tuple(_key_parts(a.group(1))), n)
                    line = line[a.end():]
            depth, ml = self._scan(line, depth)

    @staticmethod
    def _resolve(parts: Sequence[str], counts: Mapping[Tuple[str, ...], int]) -> Tuple[Any, ...]:
        """``[system.set]`` after ``[[system]]`` -> ``("system", <last index>, "set")``."""
        path: List[Any] = []
        for i, p in enumerate(parts):
            path.append(p)
            prefix = tuple(parts[:i + 1])
            if i < len(parts) - 1 and prefix in counts:
                path.append(counts[prefix] - 1)
        return tuple(path)

    @staticmethod
    def _scan(text: str, depth: int) -> Tuple[int, Optional[str]]:
        """Bracket depth after ``text`` (strings and comments skipped), and an open
        multi-line string delimiter."""
        i = 0
        while i < len(text):
            c = text[i]
            if c == "#":
                break
            if text.startswith('"""', i) or text.startswith("'''", i):
                delim = text[i:i + 3]
                j = text.find(delim, i + 3)
                if j < 0:
                    return depth, delim
                i = j + 3
                continue
            if c in "\"'":
                j = i + 1
                while j < len(text) and text[j] != c:
                    j += 2 if (c == '"' and text[j] == "\\") else 1
                i = j + 1
                continue
            if c in "[{":
                depth += 1
            elif c in "]}":
                depth = max(0, depth - 1)
            i += 1
        return depth, None

    def line(self, path: Sequence[Any]) -> Optional[int]:
        """The line of ``path`` (e.g. ``("assert", 2, "max")``), else of its nearest parent."""
        path = tuple(path)
        while path:
            if path in self.lines:
                return self.lines[path]
            path = path[:-1]
        return None


class _Where:
    """Makes :class:`SpecError` for one spec file."""

    def __init__(self, path: Path, lines: KeyLines):
        self.path, self.lines = path, lines

    def error(self, message: str, *path: Any) -> SpecError:
        key = next((p for p in reversed(path) if isinstance(p, str)), None)
        if len(path) == 2 and isinstance(path[1], int):
            key = None  # the table itself ([[assert]] #2), not one of its keys
        table = ""
        if len(path) >= 2 and isinstance(path[1], int):
            table = f"[[{path[0]}]] #{path[1] + 1}: "
        return SpecError(table + message, self.path, self.lines.line(path), key)


# ====================================================================== the typed model
@dataclass(frozen=True)
class Window:
    """An event window ``[start, end)`` as :class:`orchestration.metrics.EventWindow` has it
    (``kind`` step / disturbance / noise, ``size`` the disturbance amplitude [m], ``target``
    the set point [m], ``tol`` the settling band as a fraction of the event size)."""

    name: str
    start: float
    end: float
    kind: str = "step"
    size: Optional[float] = None
    target: float = 0.0
    tol: float = 0.02

    def event_window(self):
        from orchestration.metrics import EventWindow

        return EventWindow(self.name, self.start, self.end, self.kind, self.size, self.target,
                           self.tol)


@dataclass(frozen=True)
class Requires:
    """What an assertion's bound was written for: the largest communication step [s] and the
    master algorithms at which it is expected to hold."""

    max_step: Optional[float] = None
    algorithms: Optional[Tuple[str, ...]] = None


@dataclass
class SystemSpec:
    """One system of a spec: a scenario run (``scenario``, ``run``, ``set``) or an SSP file
    (``ssp``).  ``step``, ``stop`` and ``algorithm`` default to the spec's, then to the
    scenario's (or the SSP file's experiment).  ``output`` is the signal the metrics measure;
    ``windows`` the event windows (a scenario's own, plus or replaced by these by name);
    ``primary`` the default window; ``quiet_from`` the start of the growth test's tail."""

    name: str
    scenario: Optional[str] = None
    run: Optional[str] = None
    ssp: Optional[str] = None
    set: Dict[str, Any] = field(default_factory=dict)
    step: Optional[float] = None
    stop: Optional[float] = None
    algorithm: str = "gauss-seidel"
    output: str = _DEFAULT_OUTPUT
    windows: Dict[str, Window] = field(default_factory=dict)
    primary: Optional[str] = None
    quiet_from: float = 0.0
    growth_test: bool = True
    guard: Optional[float] = None
    recorded: Tuple[str, ...] = ()
    units: Dict[str, str] = field(default_factory=dict)
    line: Optional[int] = None


@dataclass
class Assertion:
    """One assertion.  ``kind``: ``"metric"`` (``metric`` in ``window`` of ``system``, bounded
    by ``min``/``max``/``equals``), ``"signal"`` (``signal`` over the time span ``span``
    bounded by ``min``/``max``/``abs_max``), ``"tracking"`` (max |signal - expected| at the
    times of the CSV ``expected`` within ``tolerance``) or ``"order"`` (``metric`` strictly
    increasing along ``systems``)."""

    name: str
    kind: str
    systems: Tuple[str, ...]
    metric: Optional[str] = None
    window: Optional[str] = None
    signal: Optional[str] = None
    span: Optional[Tuple[float, float]] = None
    min: Optional[float] = None
    max: Optional[float] = None
    abs_max: Optional[float] = None
    equals: Optional[bool] = None
    expected: Optional[str] = None
    column: Optional[str] = None
    tolerance: Optional[float] = None
    requires: Requires = field(default_factory=Requires)
    signal_unit: str = ""
    line: Optional[int] = None

    @property
    def system(self) -> str:
        return self.systems[0]

    def bound_text(self) -> str:
        unit = self.unit()
        u = f" {unit}" if unit else ""
        if self.kind == "order":
            return f"{self.metric} increasing along {' < '.join(self.systems)}"
        if self.kind == "tracking":
            return f"<= {self.tolerance:.6g}{u}"
        if self.equals is not None:
            return f"== {str(self.equals).lower()}"
        parts = []
        if self.min is not None:
            parts.append(f">= {self.min:.6g}{u}")
        if self.max is not None:
            parts.append(f"<= {self.max:.6g}{u}")
        if self.abs_max is not None:
            parts.append(f"|.| <= {self.abs_max:.6g}{u}")
        return ", ".join(parts)

    def unit(self) -> str:
        if self.metric is not None:
            return METRICS[self.metric][0]
        return self.signal_unit

    def signals(self) -> List[str]:
        return [self.signal] if self.signal else []


@dataclass
class Spec:
    """A whole spec file: where it is, the FMU folder, its systems and assertions."""

    path: Path
    fmu_dir: Path
    systems: Dict[str, SystemSpec]
    assertions: List[Assertion]

    @property
    def name(self) -> str:
        return self.path.stem


# ====================================================================== reading a spec
_TOP_KEYS = ("fmu_dir", "step", "stop", "algorithm", "system", "assert")
_SYSTEM_KEYS = ("name", "scenario", "run", "ssp", "set", "step", "stop", "algorithm", "output",
                "windows", "primary", "quiet_from", "guard")
_WINDOW_KEYS = ("name", "start", "end", "kind", "size", "target", "tol")
_ASSERT_KEYS = ("name", "system", "order", "metric", "window", "signal", "min", "max",
                "abs_max", "equals", "expected", "column", "tolerance", "requires")
_REQUIRES_KEYS = ("max_step", "algorithm")


def spec_schema() -> Dict[str, Any]:
    """The spec format as a JSON Schema (draft 2020-12), for editors and other tools (TOML
    language servers take one).  :func:`load_spec` is the validator that counts: it checks
    what a schema cannot (the systems' FMUs, windows and signals, bounds against each other)."""
    from orchestration.master import ALGORITHMS

    num = {"type": "number"}
    pos = {"type": "number", "exclusiveMinimum": 0}
    algo = {"enum": list(ALGORITHMS)}
    value = {"type": ["number", "boolean", "string"]}
    window = {"type": "object", "additionalProperties": False,
              "required": ["name", "start", "end"],
              "properties": {"name": {"type": "string"}, "start": num, "end": num,
                             "kind": {"enum": list(_WINDOW_KINDS)}, "size": num,
                             "target": num, "tol": pos}}
    system = {"type": "object", "additionalProperties": False,
              "oneOf": [{"required": ["scenario"]}, {"required": ["ssp"]}],
              "properties": {
                  "name": {"type": "string"}, "scenario": {"type": "string"},
                  "run": {"type": "string"}, "ssp": {"type": "string"},
                  "set": {"type": "object", "additionalProperties": value,
                          "propertyNames": {"pattern": r"^[^.]+\.[^.].*$"}},
                  "step": pos, "stop": pos, "algorithm": algo,
                  "output": {"type": "string"}, "windows": {"type": "array", "items": window},
                  "primary": {"type": "string"}, "quiet_from": num, "guard": pos}}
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
    from orchestration.master import ALGORITHMS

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
    return Window(_text(item["name"], w, *path, "name"), start, end, kind, size,
                  _number(item.get("target", 0.0), w, *path, "target"), tol)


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

    if has_scn:
        from orchestration.scenarios import get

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
        spec.windows = {ew.name: Window(ew.name, ew.start, ew.end, ew.kind, ew.size, ew.target,
                                        ew.tol) for ew in scn.windows}
        spec.primary = scn.primary
        if "quiet_from" not in item:
            spec.quiet_from = scn.quiet_from
        spec.growth_test = scn.growth_test
        if spec.guard is None:
            spec.guard = scn.guard_bound
        default_name = f"{scn.id}/{run}"
    else:
        if spec.set:
            raise w.error("'set' applies to scenario systems; an SSP file carries its own "
                          "parameter values (edit its .ssv, or export another archive)",
                          *p, "set")
        path = Path(_text(item["ssp"], w, *p, "ssp"))
        path = path if path.is_absolute() else base / path
        if not path.exists():
            raise w.error(f"SSP file {path} does not exist", *p, "ssp")
        from orchestration.ssp import load_ssp
        from orchestration.system import SystemDescriptionError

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
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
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
        from orchestration.master import FMUFactory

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
    from orchestration.scenarios import get
    from orchestration.system import SystemDescriptionError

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
                    raise w.error(str(one), *p, "set", key) from None
            raise w.error(str(exc), *p, "set") from None
    else:
        system = loaded[i][0]
        try:
            graph = system.analyse(describe(system, s))
        except SystemDescriptionError as exc:
            raise w.error(str(exc), *p, "ssp") from None
    from orchestration.system import variable_unit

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
    import tomllib

    from orchestration.master import DEFAULT_FMU_DIR

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read the spec: {exc}", path) from None
    try:
        data = tomllib.loads(text)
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
        if check_fmus:
            _check_against_fmus(spec, w, loaded)
        return spec
    finally:
        _cleanup(loaded)


# ====================================================================== running
@dataclass
class RunData:
    """What one run gave, reduced to what the assertions need (picklable, for workers)."""

    system: str
    source: str                      # "co-simulation" or "reference"
    verdict: str                     # "ok", "unstable" or "error"
    time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    signals: Dict[str, np.ndarray] = field(default_factory=dict)
    error: Optional[str] = None
    step: Optional[float] = None
    algorithm: Optional[str] = None
    wall_time_s: float = 0.0
    provenance: Dict[str, Any] = field(default_factory=dict)

    def get(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"{self.system}: {name!r} was not kept (kept: "
                           f"{', '.join(self.signals)})") from None


def _cosimulate(s: SystemSpec, fmu_dir: Union[str, Path], out_dir: Path, factory=None):
    """Run one system; ``(verdict, error, structured array, provenance)``.

    The one place that makes a run (``report.run_scenario`` for a scenario, ``ssp.run_ssp``
    for an SSP file): when the runs move to another module, only this function changes.
    """
    from orchestration.master import read_csv

    if s.ssp:
        from orchestration.ssp import run_ssp

        guard = {s.output: s.guard} if s.guard else None
        res = run_ssp(s.ssp, out=out_dir, step=s.step, stop_time=s.stop, algorithm=s.algorithm,
                      guard=guard, on_message=None)
        data = res.data if res.data is not None else read_csv(res.csv_path)
        return res.verdict, res.error, data, res.provenance
    from orchestration import report

    try:
        out = report.run_scenario(s.scenario, s.run, out_dir, step=s.step, stop=s.stop,
                                  overrides=s.set or None, algorithm=s.algorithm,
                                  fmu_dir=fmu_dir, with_reference=False, factory=factory)
    except RuntimeError as exc:  # run_scenario's "the run ended in an FMU error"
        return "error", str(exc), None, {}
    return out["metrics"]["verdict"], None, read_csv(out["csv"]), out["provenance"]


def run_system(s: SystemSpec, fmu_dir: Union[str, Path], signals: Sequence[str],
               shared: bool = True) -> RunData:
    """Co-simulate one system and keep ``signals``; never raises (an error is the verdict)."""
    import logging

    t0 = time.perf_counter()
    data = RunData(s.name, "co-simulation", "error", step=s.step, algorithm=s.algorithm)
    master_log = logging.getLogger("orchestration.master")
    level = master_log.level
    master_log.setLevel(logging.CRITICAL)  # the verdict carries the error text
    try:
        from orchestration.master import shared_factory

        factory = shared_factory(fmu_dir) if (shared and s.scenario) else None
        with tempfile.TemporaryDirectory(prefix="pza_check_") as tmp:
            verdict, error, arr, prov = _cosimulate(s, fmu_dir, Path(tmp), factory)
            data.verdict, data.error = verdict, error
            if arr is not None:
                data.time = np.array(arr["time"], float)
                for name in signals:
                    if name in arr.dtype.names:
                        data.signals[name] = np.array(arr[name], float)
            data.provenance = {k: prov.get(k) for k in ("system", "algorithm", "step",
                                                         "stop_time", "verdict", "end_time",
                                                         "versions") if k in prov}
            data.provenance["components"] = {
                k: {kk: v.get(kk) for kk in ("model", "guid") if kk in v}
                for k, v in (prov.get("components") or {}).items()}
    except Exception as exc:  # noqa: BLE001 - a failed run is a verdict, not the end of the check
        data.verdict, data.error = "error", f"{type(exc).__name__}: {exc}"
    finally:
        master_log.setLevel(level)
    data.wall_time_s = time.perf_counter() - t0
    return data


def _reference_step(s: SystemSpec) -> float:
    """1 ms, or the run's step when finer (the reference is exact on its grid; 1 ms resolves
    every loop of the catalogue, as ``reproduce`` uses it)."""
    return min(1e-3, float(s.step)) if s.step else 1e-3


def reference_run(s: SystemSpec, signals: Sequence[str]) -> RunData:
    """The monolithic reference of one system (:func:`orchestration.references.reference`:
    linear, hysteresis off, exact delays); never raises."""
    t0 = time.perf_counter()
    h = _reference_step(s)
    data = RunData(s.name, "reference", "error", step=h, algorithm="monolithic")
    workdir = None
    try:
        from orchestration import references as R

        if s.scenario:
            from orchestration.scenarios import get

            system = get(s.scenario).system(s.run, s.set or None)
        else:
            from orchestration.ssp import load_ssp

            system, _, exp = load_ssp(s.ssp)
            workdir = exp.workdir
        stop = float(s.stop)
        ref = R.reference(system, stop, h, record=list(signals))
        data.time = np.asarray(ref.time, float)
        for name in signals:
            if name in ref.values:
                data.signals[name] = np.asarray(ref.values[name], float)
        y = data.signals.get(s.output)
        data.verdict = "ok" if y is None or np.all(np.isfinite(y)) else "unstable"
    except Exception as exc:  # noqa: BLE001 - a diagram the reference cannot do
        data.verdict, data.error = "error", f"no monolithic reference: {type(exc).__name__}: {exc}"
    finally:
        if workdir is not None:
            import shutil

            shutil.rmtree(workdir, ignore_errors=True)
    data.wall_time_s = time.perf_counter() - t0
    return data


def _task(args) -> RunData:
    kind, s, fmu_dir, signals = args
    if kind == "reference":
        return reference_run(s, signals)
    return run_system(s, fmu_dir, signals)


class _Executor:
    """Runs tasks here (``workers <= 1``), on local worker processes, or on a Dask
    scheduler; results come back in the order of the tasks."""

    def __init__(self, workers: int, scheduler: Optional[str] = None):
        self.workers, self.scheduler = workers, scheduler
        self.pool = self.client = None
        if scheduler:
            from distributed import Client

            self.client = Client(scheduler)
            self.description = f"dask scheduler {scheduler}"
        elif workers > 1:
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(max_workers=workers)
            self.description = f"{workers} local worker processes"
        else:
            self.description = "in this process"

    def map(self, tasks: Sequence[Tuple[Any, ...]]) -> List[RunData]:
        if not tasks:
            return []
        if self.client is not None:
            futures = [self.client.submit(_task, t, pure=False) for t in tasks]
            out = []
            for t, fut in zip(tasks, futures):
                try:
                    out.append(fut.result())
                except Exception as exc:  # noqa: BLE001 - a lost worker, a pickling problem
                    out.append(RunData(t[1].name, t[0], "error",
                                       error=f"{type(exc).__name__}: {exc}"))
            return out
        if self.pool is not None:
            futures = [self.pool.submit(_task, t) for t in tasks]
            out = []
            for t, fut in zip(tasks, futures):
                try:
                    out.append(fut.result())
                except Exception as exc:  # noqa: BLE001 - a worker that died
                    out.append(RunData(t[1].name, t[0], "error",
                                       error=f"{type(exc).__name__}: {exc}"))
            return out
        return [_task(t) for t in tasks]

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()
        if self.client is not None:
            self.client.close()


# ====================================================================== evaluating
@dataclass
class Outcome:
    """The verdict of one assertion: ``status`` ``"pass"``, ``"fail"`` or ``"error"``;
    ``measured`` the value(s) measured on the co-simulation; ``reference`` the same
    assertion on the monolithic reference (``(status, measured)``, on failure)."""

    assertion: Assertion
    status: str
    measured: Any = None
    detail: str = ""
    reference: Optional[Tuple[str, Any]] = None
    reference_note: str = ""
    plot: Optional[Path] = None

    @property
    def passed(self) -> bool:
        return self.status == "pass"

    def diagnosis(self) -> str:
        """Coupling error or regression, from the reference verdict."""
        if self.status != "fail" or self.reference is None:
            return self.reference_note
        status, value = self.reference
        a = self.assertion
        shown = _show(value, a)
        if status == "pass":
            return (f"holds on the monolithic reference ({shown}): a co-simulation (coupling) "
                    f"error; try a smaller step or another algorithm")
        if status == "fail":
            return (f"fails on the monolithic reference too ({shown}): the loop itself misses "
                    f"the bound (a regression or a wrong bound), not the coupling")
        return self.reference_note or "no monolithic reference"


def _show(value, a: Assertion) -> str:
    unit = a.unit()
    u = f" {unit}" if unit else ""
    if value is None:
        return "not settled" if a.metric == "settling_time" else "none"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return ", ".join(_show(v, a) for v in value)
    if isinstance(value, dict):
        return ", ".join(f"{k} {_show(v, a)}" for k, v in value.items())
    return f"{float(value):.6g}{u}"


def _window_of(s: SystemSpec, a: Assertion) -> Window:
    return s.windows[a.window or s.primary]


def _mask(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    eps = 1e-9 * max(1.0, abs(t1))
    return (t >= t0 - eps) & (t < t1 - eps)


def _metric(s: SystemSpec, run: RunData, metric: str, window: Optional[Window],
            reference: Optional[RunData]) -> Any:
    """One metric of one run (None: not defined here, e.g. not settled)."""
    from orchestration import metrics as M

    t, y = run.time, run.get(s.output)
    if metric == "stable":
        if run.verdict == "unstable":
            return False
        targets = [w.target for w in s.windows.values()]
        scale = max([abs(w.size) for w in s.windows.values() if w.size] + [1e-6])
        stab = M.is_stable(t, y, verdict=run.verdict, t_from=s.quiet_from,
                           target=targets[-1] if targets else 0.0, scale=scale,
                           growth_test=s.growth_test)
        return bool(stab["stable"])
    assert window is not None
    if metric == "max_reference_diff":
        if reference is None or reference.verdict == "error":
            raise RuntimeError(reference.error if reference is not None
                               else "no monolithic reference")
        m = _mask(t, window.start, window.end)
        if not np.any(m):
            return None
        yr = np.interp(t[m], reference.time, reference.get(s.output))
        return float(np.max(np.abs(y[m] - yr)))
    if metric == "max_error":
        m = _mask(t, window.start, window.end)
        return float(np.max(np.abs(y[m] - window.target))) if np.any(m) else None
    wm = M.window_metrics(t, y, window.event_window())
    if metric == "rms":
        return M.rms(t, y, window.start, window.end, window.target)
    value = wm.get(metric)
    if run.verdict == "unstable" and metric in ("settling_time", "overshoot"):
        return None
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else value


def _within(value, a: Assertion) -> bool:
    if value is None:
        return False
    if a.equals is not None:
        return bool(value) == a.equals
    if isinstance(value, bool):
        value = float(value)
    ok = True
    if a.min is not None:
        ok &= value >= a.min
    if a.max is not None:
        ok &= value <= a.max
    return bool(ok)


def _measure(a: Assertion, systems: Mapping[str, SystemSpec], runs: Mapping[str, RunData],
             refs: Mapping[str, RunData]) -> Tuple[bool, Any]:
    """``(holds, measured)`` of ``a`` on ``runs`` (co-simulations or references)."""
    if a.kind in ("metric", "order"):
        values = []
        for name in a.systems:
            s = systems[name]
            win = None if a.metric == "stable" else _window_of(s, a)
            values.append(_metric(s, runs[name], a.metric, win, refs.get(name)))
        if a.kind == "metric":
            return _within(values[0], a), values[0]
        ok = all(v is not None for v in values) and all(
            float(x) < float(y) for x, y in zip(values, values[1:]))
        return ok, dict(zip(a.systems, values))
    s, run = systems[a.system], runs[a.system]
    t, y = run.time, run.get(a.signal)
    if a.kind == "signal":
        m = _mask(t, *a.span) if a.span else np.ones(t.shape, bool)
        if a.span and a.span[1] >= t[-1]:
            m |= np.isclose(t, t[-1])  # the window's end at the stop time includes it
        if not np.any(m):
            raise RuntimeError(f"no sample of {a.signal} in the window {list(a.span or [])}")
        yw = y[m]
        if not np.all(np.isfinite(yw)):
            return False, None
        lo, hi = float(np.min(yw)), float(np.max(yw))
        ok = True
        shown: Dict[str, float] = {}
        if a.min is not None:
            ok &= lo >= a.min
            shown["min"] = lo
        if a.max is not None:
            ok &= hi <= a.max
            shown["max"] = hi
        if a.abs_max is not None:
            am = float(np.max(np.abs(yw)))
            ok &= am <= a.abs_max
            shown["max |.|"] = am
        return bool(ok), shown
    # tracking
    te, ve = _read_expected_plain(a)
    m = _mask(te, *a.span) if a.span else np.ones(te.shape, bool)
    m &= (te >= t[0] - 1e-9) & (te <= t[-1] + 1e-9)
    if not np.any(m):
        raise RuntimeError(f"no expected time of {Path(a.expected).name} lies within the run")
    err = np.abs(np.interp(te[m], t, y) - ve[m])
    worst = float(np.max(err)) if np.all(np.isfinite(err)) else math.inf
    return worst <= a.tolerance, worst


def _read_expected_plain(a: Assertion) -> Tuple[np.ndarray, np.ndarray]:
    w = _Where(Path(a.expected), KeyLines(""))
    return _read_expected(Path(a.expected), a.column, w)


def evaluate(a: Assertion, systems: Mapping[str, SystemSpec], runs: Mapping[str, RunData],
             refs: Mapping[str, RunData]) -> Outcome:
    """The outcome of one assertion on the co-simulations ``runs`` (``refs``: the monolithic
    references known so far, keyed by system name)."""
    bad = [runs[n] for n in a.systems if runs[n].verdict == "error"]
    if bad:
        return Outcome(a, "error", detail="; ".join(f"run {r.system} failed: {r.error}"
                                                    for r in bad))
    try:
        ok, value = _measure(a, systems, runs, refs)
    except Exception as exc:  # noqa: BLE001 - reported as the assertion's error
        return Outcome(a, "error", detail=f"{type(exc).__name__}: {exc}")
    return Outcome(a, "pass" if ok else "fail", value)


def _against_reference(o: Outcome, systems, refs: Mapping[str, RunData]) -> None:
    a = o.assertion
    missing = [refs[n] for n in a.systems if refs[n].verdict == "error"]
    if missing:
        o.reference_note = "; ".join(r.error or "no reference" for r in missing)
        return
    if a.metric == "max_reference_diff":
        o.reference_note = "measured against the reference itself"
        return
    try:
        ok, value = _measure(a, systems, refs, refs)
    except Exception as exc:  # noqa: BLE001
        o.reference_note = f"on the monolithic reference: {type(exc).__name__}: {exc}"
        return
    o.reference = ("pass" if ok else "fail", value)


def format_outcome(o: Outcome) -> str:
    """One line: verdict, name, measured value, bound (and the diagnosis of a failure)."""
    a = o.assertion
    tag = {"pass": "PASS ", "fail": "FAIL ", "error": "ERROR"}[o.status]
    if o.status == "error":
        return f"{tag} {a.name}: {o.detail}"
    line = f"{tag} {a.name}: measured {_show(o.measured, a)}; bound {a.bound_text()}"
    if o.status == "fail":
        diag = o.diagnosis()
        if diag:
            line += f"; {diag}"
        if o.plot:
            line += f" (plot {o.plot})"
    return line


# ====================================================================== plots
def plot_outcome(o: Outcome, systems: Mapping[str, SystemSpec], runs: Mapping[str, RunData],
                 refs: Mapping[str, RunData], path: Union[str, Path]) -> Path:
    """A PNG of the signal(s) an assertion is about: co-simulation, monolithic reference,
    expected values, bounds and window."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = o.assertion
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=100)
    for name in a.systems:
        s = systems[name]
        signal = a.signal or s.output
        for data, style in ((runs.get(name), "-"), (refs.get(name), "--")):
            if data is not None and signal in data.signals:
                ax.plot(data.time, data.signals[signal], style, lw=1.2,
                        label=f"{name} {signal} ({data.source})")
        if a.kind in ("metric", "order") and a.metric != "stable":
            win = _window_of(s, a)
            ax.axvspan(win.start, win.end, color="0.9", zorder=0)
    if a.kind == "tracking":
        te, ve = _read_expected_plain(a)
        ax.plot(te, ve, ":", color="k", lw=1.2, label=f"expected ({Path(a.expected).name})")
    if a.kind == "signal":
        for b in (a.min, a.max, a.abs_max, -a.abs_max if a.abs_max else None):
            if b is not None:
                ax.axhline(b, color="r", lw=0.8)
        if a.span:
            ax.axvspan(*a.span, color="0.9", zorder=0)
    ax.set_xlabel("time [s]")
    ax.set_title(f"{o.status.upper()}: {a.name}\nmeasured {_show(o.measured, a)}; bound "
                 f"{a.bound_text()}", fontsize=9)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    tmp = path.with_name(path.name + ".part")
    fig.savefig(tmp, format="png")
    plt.close(fig)
    os.replace(tmp, path)
    return path


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "assertion"


# ====================================================================== the check
@dataclass
class CheckReport:
    """Everything a check found: the outcomes in spec order, the runs, the wall time."""

    spec: Spec
    outcomes: List[Outcome]
    runs: Dict[str, RunData]
    references: Dict[str, RunData]
    wall_time_s: float
    executor: str

    @property
    def failed(self) -> List[Outcome]:
        return [o for o in self.outcomes if o.status == "fail"]

    @property
    def errors(self) -> List[Outcome]:
        return [o for o in self.outcomes if o.status == "error"]

    @property
    def run_errors(self) -> List[RunData]:
        return [r for r in self.runs.values() if r.verdict == "error"]

    @property
    def ok(self) -> bool:
        return not self.failed and not self.errors and not self.run_errors

    def summary(self) -> str:
        n = len(self.outcomes)
        n_pass = sum(o.passed for o in self.outcomes)
        return (f"{self.spec.path}: {n_pass}/{n} assertion(s) passed, {len(self.failed)} "
                f"failed, {len(self.errors)} error(s); {len(self.runs)} run(s) "
                f"({len(self.run_errors)} failed) {self.executor} in {self.wall_time_s:.1f} s")


def _needed_signals(spec: Spec) -> Dict[str, List[str]]:
    need = {name: [s.output] for name, s in spec.systems.items()}
    for a in spec.assertions:
        for name in a.systems:
            for sig in a.signals():
                if sig not in need[name]:
                    need[name].append(sig)
    return need


def run_check(spec: Spec, *, workers: Optional[int] = None, scheduler: Optional[str] = None,
              plots: Union[str, Path, None] = None, with_reference: bool = True) -> CheckReport:
    """Run every system of ``spec`` and evaluate every assertion.

    Parameters
    ----------
    workers : local worker processes (default: one per core, at most one per system);
        ``0`` or ``1`` runs in this process.
    scheduler : address of a Dask scheduler (its workers need pza-cosim and the FMUs at the
        spec's FMU folder); replaces the local processes.
    plots : folder for a PNG of every failed assertion.
    with_reference : evaluate failed assertions on the monolithic reference too.
    """
    t0 = time.perf_counter()
    if workers is None:
        workers = min(os.cpu_count() or 1, len(spec.systems))
    need = _needed_signals(spec)
    fmu_dir = str(Path(spec.fmu_dir).resolve())
    ex = _Executor(workers, scheduler)
    try:
        names = list(spec.systems)
        ref_first = [n for n in names if any(a.metric == "max_reference_diff" and n in a.systems
                                             for a in spec.assertions)] if with_reference else []
        tasks = [("co-simulation", spec.systems[n], fmu_dir, need[n]) for n in names]
        tasks += [("reference", spec.systems[n], fmu_dir, need[n]) for n in ref_first]
        done = ex.map(tasks)
        runs = {d.system: d for d in done[:len(names)]}
        refs = {d.system: d for d in done[len(names):]}
        outcomes = [evaluate(a, spec.systems, runs, refs) for a in spec.assertions]
        if with_reference:
            # a failure is judged on the monolithic reference: coupling error or regression
            more = sorted({n for o in outcomes if o.status == "fail"
                           for n in o.assertion.systems if n not in refs})
            for d in ex.map([("reference", spec.systems[n], fmu_dir, need[n]) for n in more]):
                refs[d.system] = d
            for o in outcomes:
                if o.status == "fail":
                    _against_reference(o, spec.systems, refs)
    finally:
        ex.close()
    if plots is not None:
        for k, o in enumerate(outcomes):
            if o.status == "fail":
                try:
                    o.plot = plot_outcome(o, spec.systems, runs, refs,
                                          Path(plots) / f"{k + 1:02d}_{_safe(o.assertion.name)}.png")
                except Exception as exc:  # noqa: BLE001 - a plot never hides the verdict
                    o.detail += f" (no plot: {exc})"
    return CheckReport(spec, outcomes, runs, refs, time.perf_counter() - t0, ex.description)


# ====================================================================== JUnit XML
def write_junit(report: CheckReport, path: Union[str, Path]) -> Path:
    """JUnit XML (one ``testsuite`` per spec, one ``testcase`` per assertion, one per failed
    run), written under a temporary name and renamed."""
    import xml.etree.ElementTree as ET

    path = Path(path)
    spec = report.spec
    suite = ET.Element("testsuite", name=f"pza-cosim check {spec.name}",
                       tests=str(len(report.outcomes) + len(report.run_errors)),
                       failures=str(len(report.failed)),
                       errors=str(len(report.errors) + len(report.run_errors)),
                       skipped="0", time=f"{report.wall_time_s:.3f}",
                       timestamp=time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()))
    props = ET.SubElement(suite, "properties")
    ET.SubElement(props, "property", name="spec", value=str(spec.path))
    ET.SubElement(props, "property", name="executor", value=report.executor)
    for run in report.run_errors:
        case = ET.SubElement(suite, "testcase", classname=f"{spec.name}.{run.system}",
                             name=f"{run.system}: run", time=f"{run.wall_time_s:.3f}")
        el = ET.SubElement(case, "error", message=f"run failed: {run.error}"[:1000])
        el.text = run.error
    for o in report.outcomes:
        a = o.assertion
        wall = sum(report.runs[n].wall_time_s for n in a.systems if n in report.runs)
        case = ET.SubElement(suite, "testcase", classname=f"{spec.name}.{a.systems[0]}",
                             name=a.name, time=f"{wall:.3f}")
        if a.line is not None:
            case.set("file", str(spec.path))
            case.set("line", str(a.line))
        line = format_outcome(o)
        if o.status == "fail":
            el = ET.SubElement(case, "failure", message=line[:1000], type="AssertionError")
            el.text = line + "\n" + _run_details(report, a)
        elif o.status == "error":
            el = ET.SubElement(case, "error", message=line[:1000])
            el.text = o.detail
        out = ET.SubElement(case, "system-out")
        out.text = line + "\n" + _run_details(report, a)
    tree = ET.ElementTree(ET.Element("testsuites"))
    tree.getroot().append(suite)
    ET.indent(tree)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    tree.write(tmp, encoding="utf-8", xml_declaration=True)
    os.replace(tmp, path)
    return path


def _run_details(report: CheckReport, a: Assertion) -> str:
    lines = []
    for n in a.systems:
        r = report.runs.get(n)
        if r is None:
            continue
        s = report.spec.systems[n]
        what = f"{s.scenario}/{s.run}" if s.scenario else s.ssp
        lines.append(f"{n}: {what}, step {r.step:g} s, {r.algorithm}, verdict {r.verdict}, "
                     f"{r.wall_time_s:.2f} s" + (f", set {s.set}" if s.set else ""))
    return "\n".join(lines)


# ====================================================================== command line
def add_command(sub) -> None:
    """Register ``pza-cosim check`` on an argparse subparsers object."""
    p = sub.add_parser("check", help="co-simulation tests from a spec (TOML): one line per "
                                     "assertion, JUnit XML, non-zero exit on any failure")
    p.add_argument("spec", nargs="?", help="the spec file (docs/check.md)")
    p.add_argument("--schema", action="store_true",
                   help="print the spec format as a JSON Schema and exit")
    p.add_argument("--junit", metavar="FILE", help="write JUnit XML here")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core, "
                                               "at most one per system; 0: this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a Dask scheduler (tcp://host:port) instead of local processes; its "
                        "workers need pza-cosim installed and the FMUs at the FMU folder")
    p.add_argument("--fmu-dir", help="where the FMUs are (default: the spec's fmu_dir, else "
                                     "the package's fmus/)")
    p.add_argument("--plots", metavar="DIR", help="a PNG of every failed assertion here")
    p.add_argument("--no-reference", action="store_true",
                   help="do not judge failures on the monolithic reference")
    p.set_defaults(func=command)


def command(args) -> int:
    """``check``: 0 when every assertion passed, 1 on a failure or a failed run, 2 on a bad
    spec (nothing is run then)."""
    if args.schema:
        import json

        print(json.dumps(spec_schema(), indent=2))
        return 0
    if args.spec is None:
        print("pza-cosim check: give a SPEC.toml (or --schema)", file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.spec, fmu_dir=args.fmu_dir)
    except SpecError as exc:
        print(f"pza-cosim check: {exc}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 0:
        print(f"pza-cosim check: --workers {args.workers} must be >= 0", file=sys.stderr)
        return 2
    report = run_check(spec, workers=args.workers, scheduler=args.scheduler, plots=args.plots,
                       with_reference=not args.no_reference)
    for run in report.run_errors:
        print(f"ERROR {run.system}: run failed: {run.error}")
    for o in report.outcomes:
        print(format_outcome(o))
    print(report.summary())
    if args.junit:
        print(f"JUnit XML -> {write_junit(report, args.junit)}")
    return 0 if report.ok else 1
