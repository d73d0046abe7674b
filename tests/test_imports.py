"""The package's import graph: no cycle between modules, no import from a lower layer to a
higher one. Read from the source with ``ast``, imports inside functions (and under
``TYPE_CHECKING``) included: a lazy import still ties two modules together, and it is where
the old circles hid."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "pumactl"

LAYERS: list[tuple[str, tuple[str, ...]]] = [
    # (layer, module prefixes), lowest first. A module may import its own layer and lower
    # ones. "pumactl" alone is the package's __init__.
    ("foundations", ("pumactl", "pumactl._gl", "pumactl._validate", "pumactl.params",
                     "pumactl.io", "pumactl.provenance", "pumactl.sigterm", "pumactl.stats",
                     "pumactl.trajectory", "pumactl.metrics")),
    ("model", ("pumactl.dynamics", "pumactl.model", "pumactl.hardware", "pumactl.config",
               "pumactl.kinematics", "pumactl.references", "pumactl.moves",
               "pumactl.regressor")),
    ("controllers", ("pumactl.controllers",)),
    ("scenarios", ("pumactl.scenarios", "pumactl.params_file")),
    # drawing knows nothing of the closed loop: it draws the arrays and results it is given
    # (so a result may hand itself to plots)
    ("drawing", ("pumactl.frames", "pumactl.plots", "pumactl.render", "pumactl.replay",
                 "pumactl.report_html")),
    ("sim", ("pumactl.sim",)),
    ("experiments", ("pumactl.sweep", "pumactl.ipop", "pumactl.tune", "pumactl.study",
                     "pumactl.study_ray", "pumactl.reproduce",
                     "pumactl.matrix", "pumactl.perf", "pumactl.viewer",
                     "pumactl.gain_structure", "pumactl.constraints", "pumactl.draws",
                     "pumactl.damping",
                     "pumactl.leaderboard", "pumactl.tasks", "pumactl.step_check")),
    # the public import paths users know; nothing inside pumactl but the CLI imports them
    ("api", ("pumactl.simulate", "pumactl.batch", "pumactl.fuzzy")),
    ("cli", ("pumactl.cli", "pumactl.__main__")),
]


def modules() -> dict[str, Path]:
    """Dotted module name → file, for every module of the package (a compiled extension by
    its C source: a module that imports nothing of the package)."""
    out = {}
    for path in sorted([*PACKAGE.rglob("*.py"), *PACKAGE.rglob("*.c")]):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def imports(mods: dict[str, Path]) -> dict[str, dict[str, int]]:
    """Module → {imported package module: line of its first import}. ``from a import b``
    counts as an import of ``a.b`` when that is a module, else of ``a``; importing
    ``a.b.c`` is not counted as importing the packages ``a`` and ``a.b`` (Python runs
    their ``__init__`` on the way, but that is no dependency of the importer's)."""
    def known(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, dict[str, int]] = {}
    for mod, path in mods.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        edges: dict[str, int] = {}
        graph[mod] = edges
        if path.suffix != ".py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[:len(package.split(".")) - node.level + 1]
                    source = ".".join([*base, *([node.module] if node.module else [])])
                else:
                    source = node.module or ""
                targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in mods else source
                           for a in node.names]
            for t in targets:
                if t == "pumactl" or t.startswith("pumactl."):
                    target = known(t)
                    if target and target != mod:
                        edges.setdefault(target, node.lineno)
    return graph


def layer_of(mod: str) -> int:
    best, found = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (mod == p or (p != "pumactl" and mod.startswith(p + "."))) and len(p) > best:
                best, found = len(p), i
    if found is None:
        raise KeyError(mod)
    return found


def where(mods: dict[str, Path], mod: str, line: int) -> str:
    path = mods[mod]
    return f"{path.relative_to(PACKAGE.parent) if path.is_relative_to(PACKAGE) else path}:{line}"


MODS = modules()


@functools.cache
def graph() -> dict[str, dict[str, int]]:
    """The import graph, parsed once by the worker that runs these tests (not by every
    worker at collection: ~3 s)."""
    return imports(MODS)


def test_every_module_has_a_layer():
    missing = []
    for mod in MODS:
        try:
            layer_of(mod)
        except KeyError:
            missing.append(mod)
    assert not missing, (f"modules without a layer: {', '.join(missing)}; add each to LAYERS "
                         "in tests/test_imports.py")


def test_no_import_goes_from_a_lower_layer_to_a_higher_one():
    bad = []
    for mod, edges in graph().items():
        for target, line in edges.items():
            if layer_of(target) > layer_of(mod):
                bad.append(f"{where(MODS, mod, line)}: {mod} (layer "
                           f"{LAYERS[layer_of(mod)][0]}) imports {target} (layer "
                           f"{LAYERS[layer_of(target)][0]}, higher)")
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One cycle (a list of modules, the first repeated at the end) per strongly
    connected component of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    out = []
    for comp in comps:  # the shortest way round from the component's first module
        start = min(comp)
        parent: dict[str, str] = {}  # breadth first: module -> the module it was reached from
        frontier = [start]
        while start not in parent:
            reached = []
            for v in frontier:
                for w in sorted(graph[v]):
                    if w in comp and w not in parent:
                        parent[w] = v
                        reached.append(w)
            frontier = reached
        path = [start]
        while True:
            path.append(parent[path[-1]])
            if path[-1] == start:
                break
        out.append(path[::-1])
    return out


def test_no_import_cycle():
    found = cycles(graph())
    lines = []
    for cyc in found:
        lines.append(" -> ".join(cyc) + "\n    " + "\n    ".join(
            f"{where(MODS, a, graph()[a][b])}: {a} imports {b}"
            for a, b in zip(cyc, cyc[1:], strict=False)))
    assert not found, "import cycles:\n" + "\n".join(lines)


def test_the_checks_see_a_cycle_and_a_layer_break():
    """The checks themselves: a made-up graph with a circle through a lazy import."""
    assert cycles({"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}, "d": {"a": 4}}) == [
        ["a", "b", "c", "a"]]
    assert cycles({"a": {"b": 1}, "b": {}}) == []
    assert layer_of("pumactl.sim.serial") > layer_of("pumactl.controllers.ctc")
    assert layer_of("pumactl.sweep.batched") > layer_of("pumactl.sim.lockstep")
    assert layer_of("pumactl") == 0 and layer_of("pumactl.cli") == len(LAYERS) - 1


@pytest.mark.parametrize("source, expected", [
    ("def f():\n    from pumactl.sweep import runs\n", {"pumactl.sweep.runs": 2}),
    ("from pumactl import params\n", {"pumactl.params": 1}),
    ("import pumactl.sweep.runs as r\n", {"pumactl.sweep.runs": 1}),
    ("from pumactl.sweep import RunSpec\n", {"pumactl.sweep": 1}),
    ("from . import params\n", {"pumactl.params": 1}),
    ("import numpy\n", {}),
])
def test_imports_inside_functions_and_from_packages_are_read(tmp_path, source, expected):
    probe = tmp_path / "probe.py"
    probe.write_text(source)
    mods = {"pumactl": tmp_path / "__init__.py", "pumactl.probe": probe,
            "pumactl.params": tmp_path / "params.py",
            "pumactl.sweep": tmp_path / "sweep" / "__init__.py",
            "pumactl.sweep.runs": tmp_path / "sweep" / "runs.py"}
    for path in mods.values():
        path.parent.mkdir(exist_ok=True)
        if not path.exists():
            path.write_text("")
    assert imports(mods)["pumactl.probe"] == expected


def private_uses(mods: dict[str, Path]) -> list[str]:
    """Uses of another module's ``_name`` (``from m import _x`` or ``m._x``): a leading
    underscore means "this file only". A private *module* (``_validate``, ``_gl``,
    ``fuzzy._features``) may be imported anywhere inside its parent package."""
    bad = []
    for mod, path in mods.items():
        if path.suffix != ".py":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        aliases: dict[str, str] = {}  # local name -> the package module it names
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("pumactl"):
                for a in node.names:
                    full = f"{node.module}.{a.name}"
                    if full in mods:
                        aliases[a.asname or a.name] = full
                        inside = mod == node.module or mod.startswith(node.module + ".")
                        if a.name.startswith("_") and not a.name.startswith("__") and not inside:
                            bad.append(f"{where(mods, mod, node.lineno)}: {mod} imports the "
                                       f"private module {full} from outside its package")
                    elif a.name.startswith("_") and not a.name.startswith("__"):
                        bad.append(f"{where(mods, mod, node.lineno)}: {mod} imports "
                                   f"{node.module}.{a.name}, private to its file")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.asname and a.name in mods:
                        aliases[a.asname] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                bad.append(f"{where(mods, mod, node.lineno)}: {mod} uses "
                           f"{aliases[node.value.id]}.{node.attr}, private to its file")
    return bad


def test_no_module_uses_another_modules_private_names():
    bad = private_uses(MODS)
    assert not bad, ("a leading underscore means \"this file only\": make the name public "
                     "or keep its use at home\n" + "\n".join(bad))


def test_the_private_check_sees_both_spellings(tmp_path):
    (tmp_path / "a.py").write_text("_X = 1\n")
    (tmp_path / "b.py").write_text("from pumactl.a import _X\nfrom pumactl import a as m\n"
                                   "y = m._X\nfrom pumactl import _p\n")
    (tmp_path / "_p.py").write_text("")
    mods = {"pumactl.a": tmp_path / "a.py", "pumactl.b": tmp_path / "b.py",
            "pumactl._p": tmp_path / "_p.py"}
    found = private_uses(mods)
    assert len(found) == 2
    assert "imports pumactl.a._X" in found[0] and "uses pumactl.a._X" in found[1]
