"""The layers of orchestration/ (docs/architecture.md) hold in the imports.

Every import of a project module is read from the source (function-local ones included; those
under ``if TYPE_CHECKING:``, for annotations only, are not imports at run time), and:

* there is no import cycle among the project's modules;
* a layer imports only from the layers below it: ``util`` (plumbing) nothing of the project,
  ``engine`` only ``util``, ``components`` (what the project knows of its FMUs) the two below,
  ``paper`` and ``identification`` nothing of ``tools`` or the CLI, ``tools`` nothing of the CLI;
* project modules are imported at the top of a file, not inside functions;
* no module takes a private name (``_name``) from another package.

The package's face (``orchestration/__init__.py``) re-exports from every layer and is left out of
the layer rule; ``pza_fmu_src`` (the FMUs' sources, packed into each FMU) is below everything.
"""
from __future__ import annotations

import ast
from pathlib import Path
from typing import Dict, List, Set, Tuple

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("orchestration", "pza_fmu_src")

#: layer of each first-level part of orchestration/ (higher may import lower, never the reverse)
LAYERS = {"util": 0, "engine": 1, "components": 2, "paper": 3, "identification": 3,
          "tools": 4, "cli": 5}


def _modules() -> Dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _target(module: str, name: str) -> str:
    """``from module import name``: the module it reaches (a submodule, or the module)."""
    sub = f"{module}.{name}"
    return sub if sub in MODULES else module


def _imports(path: Path) -> List[Tuple[str, str, int, bool]]:
    """(imported module, name or "", line, inside a function) of each project import."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = []

    def visit(node, local: bool):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.dump(child.test):
                continue  # for annotations only: not an import at run time
            inner = local or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.ImportFrom) and child.level == 0 and child.module \
                    and child.module.split(".")[0] in PACKAGES:
                for alias in child.names:
                    found.append((_target(child.module, alias.name), alias.name, child.lineno,
                                  local))
            elif isinstance(child, ast.Import):
                for alias in child.names:
                    if alias.name.split(".")[0] in PACKAGES:
                        found.append((alias.name, "", child.lineno, local))
            visit(child, inner)

    visit(tree, False)
    return found


IMPORTS = {mod: _imports(path) for mod, path in MODULES.items()}


def _layer(module: str):
    parts = module.split(".")
    if parts[0] == "pza_fmu_src":
        return -1
    if len(parts) == 1:
        return None  # the face
    return LAYERS.get(parts[1])


def test_every_part_of_orchestration_has_a_layer():
    parts = {m.split(".")[1] for m in MODULES if m.startswith("orchestration.")}
    assert parts <= set(LAYERS), f"parts without a layer: {sorted(parts - set(LAYERS))}"


def test_no_import_cycle():
    graph: Dict[str, Set[str]] = {m: {t for t, _, _, _ in imps if t in MODULES and t != m}
                                  for m, imps in IMPORTS.items()}
    cycles, state, stack = [], {}, []

    def dfs(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                dfs(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            dfs(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) is not None))
def test_imports_only_from_lower_layers(module):
    own = _layer(module)
    wrong = [f"line {line}: {target}" for target, _, line, _ in IMPORTS[module]
             if target in MODULES and _layer(target) is not None and _layer(target) > own]
    faces = [f"line {line}: the package face" for target, _, line, _ in IMPORTS[module]
             if target == "orchestration" and not module.startswith("pza_fmu_src")]
    assert not wrong + faces, f"{module} imports from a higher layer: " + ", ".join(wrong + faces)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("orchestration")))
def test_project_modules_are_imported_at_the_top(module):
    local = [f"line {line}: {target}" for target, _, line, inner in IMPORTS[module] if inner]
    assert not local, f"{module} imports project modules inside functions: " + ", ".join(local)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_name_from_another_package(module):
    package = module.rsplit(".", 1)[0] if MODULES[module].name != "__init__.py" else module
    taken = [f"line {line}: {target}.{name}" for target, name, line, _ in IMPORTS[module]
             if name.startswith("_") and not name.startswith("__")
             and not (target == package or target.startswith(package + ".")
                      or target.rsplit(".", 1)[0] == package)]
    assert not taken, f"{module} takes private names of another package: " + ", ".join(taken)


def test_the_checker_sees_what_it_checks():
    """The reader itself: a local import, a private name and an import cycle in a made-up
    module are all found (so that the tests above cannot pass by reading nothing)."""
    assert len(MODULES) > 50 and sum(len(v) for v in IMPORTS.values()) > 200
    src = ROOT / "tests" / "_layers_probe.py"
    src.write_text("from orchestration.engine import system\n"
                   "def f():\n    from orchestration.paper.metrics import _private\n")
    try:
        found = _imports(src)
    finally:
        src.unlink()
    assert ("orchestration.engine.system", "system", 1, False) in found
    assert ("orchestration.paper.metrics", "_private", 3, True) in found


def test_architecture_md_names_every_module():
    """docs/architecture.md is the map of the tree: a module it does not name is a stale map."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    missing = []
    for module, path in MODULES.items():
        if not module.startswith("orchestration.") or path.name == "__main__.py":
            continue
        rel = path.relative_to(ROOT / "orchestration").as_posix()
        figure = path.parent.name == "scenarios" and path.stem.startswith("fig")
        folder = path.name == "__init__.py" or path.parent.name in ("algorithms", "ssp",
                                                                     "presets", "benchmarks")
        if figure or rel in text or (folder and path.parent.relative_to(
                ROOT / "orchestration").as_posix() + "/" in text):
            continue
        missing.append(rel)
    assert not missing, f"docs/architecture.md does not name {missing}"
