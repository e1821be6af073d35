"""System descriptions: the block diagrams of the paper as data.

A :class:`System` is a list of :class:`Component` (an FMU instance: its name, the catalogue
model, parameter values) and a list of :class:`Connection` (``"instance.variable"`` to
``"instance.variable"``, with an optional SSP-style linear transformation ``dst = gain*src +
offset``).  Nothing here touches an FMU binary: :meth:`System.check` and :meth:`System.analyse`
work on the FMUs' model descriptions (fmpy ``ModelDescription`` objects, or anything with the
same attributes) and find every mistake a diagram can have before a run starts.

The analysis also yields what a master needs to run the diagram:

* the direct-feedthrough graph of the variables (``src -> dst`` along every connection and
  ``input -> output`` inside an FMU when the output depends directly on the input, as its
  ``ModelStructure/Outputs`` declares; an output without declared dependencies depends on every
  input, as FMI 2.0 prescribes).  A cycle in it is an algebraic loop that no order can break;
* the Gauss-Seidel order of the instances: a topological order of the instance graph with an
  edge ``A -> B`` when ``A`` feeds an input of ``B`` that some output of ``B`` depends on
  directly (``B`` needs ``A``'s new value to be consistent; an input with no feedthrough, like a
  plant's ``u``, can use the previous value, so a plant goes before its controller);
* the propagation levels: the connections grouped so that level ``k`` reads only outputs whose
  inputs were all set at levels ``< k``.  Transferring level by level makes every input and
  every output consistent at one communication point.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

__all__ = [
    "Component", "Connection", "System", "SystemDescriptionError",
    "SystemGraph", "split_name", "csv_unsafe", "variable_unit", "output_dependencies",
]

ParameterValue = Union[float, int, bool, str]


class SystemDescriptionError(ValueError):
    """A system description that cannot be simulated; the message names the culprit."""


def csv_unsafe(name: str) -> str:
    """What in ``name`` cannot stand in an unquoted CSV header field (a comma, a double
    quote, a line end or another control character), described; ``""`` when nothing."""
    for ch in name:
        if ch == ",":
            return "a comma"
        if ch == '"':
            return "a double quote"
        if ch in "\r\n":
            return "a line end"
        if ord(ch) < 32 or ord(ch) == 127:
            return f"the control character {ch!r}"
    return ""


def split_name(qualified: str, what: str = "variable") -> Tuple[str, str]:
    """``"plant.x"`` -> ``("plant", "x")``; the instance name is everything before the first dot."""
    if not isinstance(qualified, str) or "." not in qualified:
        raise SystemDescriptionError(
            f"{what} {qualified!r} is not of the form 'instance.variable'")
    instance, _, variable = qualified.partition(".")
    if not instance or not variable:
        raise SystemDescriptionError(
            f"{what} {qualified!r} is not of the form 'instance.variable'")
    return instance, variable


@dataclass
class Component:
    """One FMU instance of a diagram.

    ``model`` is the FMU's ``modelName`` in the catalogue (:data:`orchestration.components.catalogue.CATALOGUE`);
    the FMU file is ``fmu`` when given, else ``<fmu_dir>/<model>.fmu``.  ``parameters`` maps
    variable names to the values set before initialization.
    """

    name: str
    model: str
    parameters: Dict[str, ParameterValue] = field(default_factory=dict)
    fmu: Optional[str] = None


@dataclass
class Connection:
    """``dst = gain * src + offset`` from an output to an input (SSP linear transformation)."""

    src: str
    dst: str
    gain: float = 1.0
    offset: float = 0.0

    @property
    def is_identity(self) -> bool:
        return self.gain == 1.0 and self.offset == 0.0

    # the endpoints parsed once, where they are first needed (a bad one is a
    # SystemDescriptionError naming it, as split_name says)
    @cached_property
    def src_port(self) -> Tuple[str, str]:
        """``(instance, variable)`` of :attr:`src`."""
        return split_name(self.src)

    @cached_property
    def dst_port(self) -> Tuple[str, str]:
        """``(instance, variable)`` of :attr:`dst`."""
        return split_name(self.dst)

    def __str__(self) -> str:
        text = f"{self.src} -> {self.dst}"
        if not self.is_identity:
            text += f" (gain {self.gain!r}, offset {self.offset!r})"
        return text


def variable_unit(variable) -> Optional[str]:
    """The unit of a model variable: its own, else its declared type's."""
    unit = getattr(variable, "unit", None)
    if not unit:
        declared = getattr(variable, "declaredType", None)
        unit = getattr(declared, "unit", None) if declared is not None else None
    return unit or None


def output_dependencies(model_description) -> Dict[str, Optional[List[str]]]:
    """Output name -> names of the inputs it depends on directly.

    From ``ModelStructure/Outputs``; an output listed without ``dependencies`` or not listed at
    all depends on every input (FMI 2.0, section 2.2.8): the conservative reading.
    """
    variables = list(model_description.modelVariables)
    inputs = [v.name for v in variables if v.causality == "input"]
    declared: Dict[str, Optional[List[str]]] = {}
    for unknown in getattr(model_description, "outputs", None) or []:
        var = unknown.variable
        deps = unknown.dependencies
        if deps is None:
            declared[var.name] = list(inputs)
        else:
            declared[var.name] = [d.name for d in deps if d.causality == "input"]
    result: Dict[str, Optional[List[str]]] = {}
    for v in variables:
        if v.causality == "output":
            result[v.name] = declared.get(v.name, list(inputs))
    return result


@dataclass
class SystemGraph:
    """What :meth:`System.analyse` finds: the graph a master runs the diagram with."""

    #: instance -> model description used
    descriptions: Dict[str, Any]
    #: instance -> {variable name -> model variable}
    variables: Dict[str, Dict[str, Any]]
    #: instance -> {output -> [inputs it depends on directly]}
    dependencies: Dict[str, Dict[str, List[str]]]
    #: Gauss-Seidel order of the instance names
    order: List[str]
    #: connections grouped by propagation level (indices into ``System.connections``)
    levels: List[List[int]]
    #: ``(instance, input)`` pairs without a connection
    unconnected: List[Tuple[str, str]]
    warnings: List[str]

    def variable(self, qualified: str):
        instance, name = split_name(qualified)
        return self.variables[instance][name]


@dataclass
class System:
    """A block diagram: components, connections, what to record.

    ``record`` lists ``"instance.variable"`` names to record; empty means every output of every
    instance (in component order, then the outputs' order in the model description).
    """

    name: str
    components: List[Component]
    connections: List[Connection]
    record: List[str] = field(default_factory=list)
    description: str = ""

    # ------------------------------------------------------------------ plain queries
    def component(self, name: str) -> Component:
        for comp in self.components:
            if comp.name == name:
                return comp
        raise SystemDescriptionError(
            f"system '{self.name}' has no instance '{name}' "
            f"(its instances: {', '.join(c.name for c in self.components) or 'none'})")

    @property
    def instance_names(self) -> List[str]:
        return [c.name for c in self.components]

    def with_parameters(self, values: Mapping[str, ParameterValue]) -> "System":
        """A copy with ``{"instance.param": value}`` set (the command line's ``--set``).

        An unknown instance is an error here, and so is an input that a connection feeds (the
        connection would overwrite the value at every communication point, initialization
        included: the value would be silently lost); an unknown parameter of a known instance
        is found by :meth:`check`, which knows the FMU's variables.
        """
        new = copy.deepcopy(self)
        fed = {c.dst: c.src for c in self.connections}
        for qualified, value in values.items():
            instance, param = split_name(qualified, "parameter")
            comp = new.component(instance)
            if f"{instance}.{param}" in fed:
                raise SystemDescriptionError(
                    f"system '{self.name}': {instance}.{param} = {value!r} cannot be set: it is "
                    f"an input connected from {fed[f'{instance}.{param}']}, which sets it at "
                    "every communication point; set a parameter (of the source, for instance)")
            comp.parameters[param] = value
        return new

    def to_dict(self) -> Dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "components": [{"name": c.name, "model": c.model, "parameters": dict(c.parameters),
                            **({"fmu": str(c.fmu)} if c.fmu else {})} for c in self.components],
            "connections": [{"src": c.src, "dst": c.dst, "gain": c.gain, "offset": c.offset}
                            for c in self.connections],
            "record": list(self.record),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "System":
        return cls(name=data["name"], description=data.get("description", ""),
                   components=[Component(c["name"], c["model"], dict(c.get("parameters", {})),
                                         c.get("fmu")) for c in data["components"]],
                   connections=[Connection(c["src"], c["dst"], c.get("gain", 1.0),
                                           c.get("offset", 0.0)) for c in data["connections"]],
                   record=list(data.get("record", [])))

    # ------------------------------------------------------------------ checks
    def check(self, model_descriptions: Mapping[str, Any]) -> List[str]:
        """Check the diagram against the FMUs' model descriptions.

        ``model_descriptions`` is keyed by model name (``Component.model``); an entry keyed by
        an instance name takes precedence (for an instance with its own FMU file).  Raises
        :class:`SystemDescriptionError` on the first problem; returns the warnings (one per
        unconnected input, naming the start value it keeps).
        """
        return self.analyse(model_descriptions).warnings

    def analyse(self, model_descriptions: Mapping[str, Any]) -> SystemGraph:
        """:meth:`check` and the graph a master needs (order, propagation levels)."""
        where = f"system '{self.name}'"
        # -- instances
        seen = set()
        for comp in self.components:
            if not isinstance(comp.name, str) or not comp.name or "." in comp.name:
                raise SystemDescriptionError(
                    f"{where}: instance name {comp.name!r} is invalid (non-empty, no '.')")
            bad = csv_unsafe(comp.name)
            if bad:  # it names the result's CSV columns: a comma or a line end corrupts them
                raise SystemDescriptionError(
                    f"{where}: instance name {comp.name!r} is invalid: it holds {bad}, which "
                    "would corrupt the header of the result's CSV")
            if comp.name in seen:
                raise SystemDescriptionError(f"{where}: duplicate instance name '{comp.name}'")
            seen.add(comp.name)
        descriptions: Dict[str, Any] = {}
        variables: Dict[str, Dict[str, Any]] = {}
        dependencies: Dict[str, Dict[str, List[str]]] = {}
        for comp in self.components:
            md = model_descriptions.get(comp.name) or model_descriptions.get(comp.model)
            if md is None:
                raise SystemDescriptionError(
                    f"{where}: no model description for instance '{comp.name}' "
                    f"(model '{comp.model}'); known models: "
                    f"{', '.join(sorted(model_descriptions)) or 'none'}")
            descriptions[comp.name] = md
            variables[comp.name] = {v.name: v for v in md.modelVariables}
            dependencies[comp.name] = output_dependencies(md)

        def lookup(qualified: str, role: str):
            instance, name = split_name(qualified, role)
            if instance not in variables:
                raise SystemDescriptionError(
                    f"{where}: {role} {qualified!r}: unknown instance '{instance}' "
                    f"(instances: {', '.join(variables)})")
            try:
                return instance, name, variables[instance][name]
            except KeyError:
                model = getattr(descriptions[instance], "modelName", "?")
                raise SystemDescriptionError(
                    f"{where}: {role} {qualified!r}: instance '{instance}' (model {model}) has "
                    f"no variable '{name}' (it has {', '.join(variables[instance])})") from None

        # -- parameters
        for comp in self.components:
            for pname, value in comp.parameters.items():
                _, _, var = lookup(f"{comp.name}.{pname}", "parameter")
                if var.causality not in ("parameter", "input") or var.variability == "constant":
                    raise SystemDescriptionError(
                        f"{where}: parameter {comp.name}.{pname} = {value!r}: variable '{pname}' "
                        f"of model {comp.model} is a {var.variability} {var.causality}, "
                        "not a settable parameter")
                check_value_type(f"{where}: parameter {comp.name}.{pname}", var, value)

        # -- connections
        connected: Dict[Tuple[str, str], int] = {}
        for i, con in enumerate(self.connections):
            s_inst, s_name, s_var = lookup(con.src, "connection source")
            d_inst, d_name, d_var = lookup(con.dst, "connection destination")
            text = f"{where}: connection {con}"
            if s_var.causality != "output":
                raise SystemDescriptionError(
                    f"{text}: the source {con.src} is a {s_var.causality}, not an output")
            if d_var.causality != "input":
                raise SystemDescriptionError(
                    f"{text}: the destination {con.dst} is a {d_var.causality}, not an input")
            if (d_inst, d_name) in connected:
                other = self.connections[connected[(d_inst, d_name)]]
                raise SystemDescriptionError(
                    f"{text}: input {con.dst} is already connected from {other.src}")
            connected[(d_inst, d_name)] = i
            if s_var.type != d_var.type:
                raise SystemDescriptionError(
                    f"{text}: type mismatch, {con.src} is {s_var.type} and {con.dst} is {d_var.type}")
            if not con.is_identity:
                if s_var.type != "Real":
                    raise SystemDescriptionError(
                        f"{text}: a gain or offset needs Real variables, not {s_var.type}")
                if not (math.isfinite(con.gain) and math.isfinite(con.offset)):
                    raise SystemDescriptionError(f"{text}: gain and offset must be finite")
            s_unit, d_unit = variable_unit(s_var), variable_unit(d_var)
            if s_unit and d_unit and s_unit != d_unit:
                raise SystemDescriptionError(
                    f"{text}: unit mismatch, {con.src} is in [{s_unit}] and {con.dst} in [{d_unit}]")

        # -- record
        seen_rec = set()
        for qualified in self.record:
            lookup(qualified, "recorded variable")
            if qualified in seen_rec:
                raise SystemDescriptionError(f"{where}: {qualified} is recorded twice")
            seen_rec.add(qualified)

        # -- algebraic loops: the variable graph through direct dependencies
        succ: Dict[str, List[str]] = {}
        for con in self.connections:
            succ.setdefault(con.src, []).append(con.dst)
        for inst, deps in dependencies.items():
            for out, ins in deps.items():
                for inp in ins:
                    succ.setdefault(f"{inst}.{inp}", []).append(f"{inst}.{out}")
        cycle = _find_cycle(succ)
        if cycle is not None:
            raise SystemDescriptionError(
                f"{where}: algebraic loop that no order can break (every link is a connection "
                f"or a direct feedthrough): {' -> '.join(cycle)}")

        # -- propagation levels: level of a connection = 1 + max level of the connections into
        #    the inputs its source output depends on
        into = {self.connections[i].dst: i for i in connected.values()}
        level_of: Dict[int, int] = {}

        def level(i: int) -> int:
            if i in level_of:
                return level_of[i]
            s_inst, s_name = split_name(self.connections[i].src)
            lv = 0
            for inp in dependencies[s_inst].get(s_name, []):
                j = into.get(f"{s_inst}.{inp}")
                if j is not None:
                    lv = max(lv, level(j) + 1)
            level_of[i] = lv
            return lv

        for i in range(len(self.connections)):
            level(i)  # terminates: there is no cycle
        levels: List[List[int]] = [[] for _ in range(max(level_of.values(), default=-1) + 1)]
        for i in range(len(self.connections)):
            levels[level_of[i]].append(i)

        # -- Gauss-Seidel order
        order = _gauss_seidel_order(self, dependencies)

        # -- warnings
        warnings: List[str] = []
        unconnected: List[Tuple[str, str]] = []
        for comp in self.components:
            for var in descriptions[comp.name].modelVariables:
                if var.causality == "input" and (comp.name, var.name) not in connected:
                    unconnected.append((comp.name, var.name))
                    if _is_rate_input(var.name, descriptions[comp.name]):
                        # X_rate at its start value 0 is the FMI 2.0 hold: no warning (the
                        # rate inputs are listed in docs/fmus.md and docs/fmu-variables.md)
                        continue
                    unit = variable_unit(var)
                    if var.name in comp.parameters:
                        how, start = "value set by the system", repr(comp.parameters[var.name])
                    elif var.start is not None:
                        how, start = "start value", str(var.start)
                    else:
                        how, start = "default value", "(no start value declared)"
                    warnings.append(
                        f"input {comp.name}.{var.name} is not connected; it keeps its {how} "
                        f"{start}" + (f" {unit}" if unit and var.start is not None else ""))
        return SystemGraph(descriptions, variables,
                           {k: {o: list(i) for o, i in v.items()} for k, v in dependencies.items()},
                           order, levels, unconnected, warnings)

    def recorded(self, graph: SystemGraph) -> List[str]:
        """The ``"instance.variable"`` names to record: ``record``, or every output."""
        if self.record:
            return list(self.record)
        return [f"{comp.name}.{v.name}" for comp in self.components
                for v in graph.descriptions[comp.name].modelVariables if v.causality == "output"]


# ---------------------------------------------------------------------- helpers
def run_times(step, stop_time, start_time, error=ValueError):
    """``(step, stop_time, start_time)`` as floats, checked: a finite step > 0 and a finite stop
    after a finite start; else ``error`` naming the value."""
    step, stop_time, start_time = float(step), float(stop_time), float(start_time)
    if not (math.isfinite(step) and step > 0):
        raise error(f"step = {step!r} s must be > 0 and finite")
    if not (math.isfinite(stop_time) and math.isfinite(start_time) and stop_time > start_time):
        raise error(f"stop time {stop_time!r} s must be finite and after the start time "
                    f"{start_time!r} s")
    return step, stop_time, start_time


def check_value_type(text: str, var, value) -> None:
    typ = var.type
    if typ == "Real":
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok and not math.isfinite(float(value)):
            raise SystemDescriptionError(f"{text} = {value!r} must be finite")
    elif typ in ("Integer", "Enumeration"):
        ok = isinstance(value, int) and not isinstance(value, bool)
        if ok and not -2**31 <= value <= 2**31 - 1:  # fmi2Integer is 32 bits: never wrapped
            raise SystemDescriptionError(f"{text} = {value!r} does not fit an FMI Integer "
                                         f"(32 bits: {-2**31} .. {2**31 - 1})")
    elif typ == "Boolean":
        ok = isinstance(value, (bool, int)) and value in (0, 1, True, False)
    else:
        ok = isinstance(value, str)
    if not ok:
        raise SystemDescriptionError(
            f"{text} = {value!r}: the variable is {typ}, the value is {type(value).__name__}")


def _find_cycle(succ: Mapping[str, Sequence[str]]) -> Optional[List[str]]:
    """A cycle of the directed graph ``succ`` as ``[a, b, ..., a]``, or None (iterative DFS)."""
    WHITE, GREY, BLACK = 0, 1, 2
    colour: Dict[str, int] = {}
    for root in list(succ):
        if colour.get(root, WHITE) != WHITE:
            continue
        stack: List[Tuple[str, int]] = [(root, 0)]
        path: List[str] = [root]
        colour[root] = GREY
        while stack:
            node, k = stack[-1]
            nexts = succ.get(node, ())
            if k < len(nexts):
                stack[-1] = (node, k + 1)
                nxt = nexts[k]
                c = colour.get(nxt, WHITE)
                if c == GREY:
                    return path[path.index(nxt):] + [nxt]
                if c == WHITE:
                    colour[nxt] = GREY
                    stack.append((nxt, 0))
                    path.append(nxt)
            else:
                colour[node] = BLACK
                stack.pop()
                path.pop()
    return None


def _is_rate_input(name: str, description) -> bool:
    """``X_rate`` beside a Real input ``X``: the first-order-hold slope of the pza-cosim FMUs."""
    if not name.endswith("_rate"):
        return False
    base = name[:-len("_rate")]
    return any(v.name == base and v.causality == "input" for v in description.modelVariables)


def _gauss_seidel_order(system: System, dependencies: Mapping[str, Mapping[str, List[str]]]
                        ) -> List[str]:
    """Topological order of the instances; edge A -> B when A feeds a feedthrough input of B.

    Instances in one strongly connected component (possible without an algebraic loop when the
    feedthrough outputs are not the ones connected onwards) keep their declaration order.  Ties
    are broken by declaration order too, so the order is deterministic.
    """
    names = [c.name for c in system.components]
    feedthrough_inputs = {inst: {i for ins in deps.values() for i in ins}
                          for inst, deps in dependencies.items()}
    succ: Dict[str, set] = {n: set() for n in names}
    for con in system.connections:
        s_inst, _ = con.src_port
        d_inst, d_name = con.dst_port
        if s_inst != d_inst and d_name in feedthrough_inputs[d_inst]:
            succ[s_inst].add(d_inst)
    # Tarjan's SCC, then Kahn on the condensation with declaration-order ties
    index: Dict[str, int] = {}
    low: Dict[str, int] = {}
    on_stack: set = set()
    stack: List[str] = []
    comp_of: Dict[str, int] = {}
    sccs: List[List[str]] = []
    counter = [0]

    def strongconnect(v: str) -> None:
        work = [(v, iter(sorted(succ[v], key=names.index)))]
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        while work:
            node, it = work[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(succ[w], key=names.index))))
                    advanced = True
                    break
                if w in on_stack:
                    low[node] = min(low[node], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                members = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp_of[w] = len(sccs)
                    members.append(w)
                    if w == node:
                        break
                sccs.append(sorted(members, key=names.index))

    for n in names:
        if n not in index:
            strongconnect(n)
    csucc: Dict[int, set] = {i: set() for i in range(len(sccs))}
    indeg = {i: 0 for i in range(len(sccs))}
    for a in names:
        for b in succ[a]:
            ca, cb = comp_of[a], comp_of[b]
            if ca != cb and cb not in csucc[ca]:
                csucc[ca].add(cb)
                indeg[cb] += 1
    first = {i: min(names.index(m) for m in members) for i, members in enumerate(sccs)}
    ready = sorted((i for i, d in indeg.items() if d == 0), key=first.get)
    order: List[str] = []
    while ready:
        i = ready.pop(0)
        order.extend(sccs[i])
        for j in csucc[i]:
            indeg[j] -= 1
            if indeg[j] == 0:
                ready.append(j)
        ready.sort(key=first.get)
    return order
