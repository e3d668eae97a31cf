"""The package's layout rules (issue: one job per module): no module imports a private
name from a module outside its own subpackage, and module-level imports form no circle."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _modules() -> dict[str, Path]:
    out = {}
    for path in (SRC / "lstdmu").rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _package(name: str) -> str:
    path = MODULES[name]
    return name if path.name == "__init__.py" else name.rsplit(".", 1)[0]


def _resolve(module: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = _package(module).split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module: str, *, top_level: bool):
    tree = ast.parse(MODULES[module].read_text())
    nodes = tree.body if top_level else list(ast.walk(tree))
    for node in nodes:
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            yield node, _resolve(module, node)


def test_no_private_name_is_imported_across_subpackages():
    bad = []
    for module in MODULES:
        for node, target in _imports(module, top_level=False):
            if not target.startswith("lstdmu"):
                continue
            for alias in node.names:
                if alias.name.startswith("_") and _package(module) != _package(target):
                    bad.append(f"{module} imports {alias.name} from {target}")
    assert not bad, bad


def test_module_level_imports_form_no_circle():
    graph = {}
    for module in MODULES:
        deps = set()
        for node, target in _imports(module, top_level=True):
            for alias in node.names:
                full = f"{target}.{alias.name}"
                dep = full if full in MODULES else target
                if dep in MODULES and dep != module and not module.startswith(dep + "."):
                    deps.add(dep)
        graph[module] = deps

    cycle = find_cycle(graph)
    assert not cycle, " -> ".join(cycle)


def find_cycle(graph: dict[str, set[str]]) -> list[str]:
    """A circle of imports, or []; a package's ``__init__`` importing its own submodules is
    how packages are made and does not count."""
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> list[str]:
        state[m] = 1
        for d in sorted(x for x in graph.get(m, ()) if not x.startswith(m + ".")):
            if state.get(d) == 1:
                return stack[stack.index(d) :] + [d]
            if d not in state:
                found = visit(d, stack + [d])
                if found:
                    return found
        state[m] = 2
        return []

    for m in sorted(graph):
        if m not in state:
            found = visit(m, [m])
            if found:
                return found
    return []


def test_the_circle_finder_finds_circles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "p": {"p.x"}, "p.x": set()}) == []


# The layers, lowest first: a module imports (at module level or inside a function) only
# from its own unit or from a lower layer. The old top-level paths are deprecated aliases
# and ``lstdmu/__init__`` is the lazy facade of every layer; neither is checked.
LAYERS: tuple[tuple[str, ...], ...] = (
    (
        "lstdmu.errors",
        "lstdmu.data",
        "lstdmu.threads",
        "lstdmu.registry",
        "lstdmu._atomic",
        "lstdmu._json",
        "lstdmu._limits",
        "lstdmu._lazy",
        "lstdmu._lock",
        "lstdmu._moved",
        "lstdmu._params",
    ),
    ("lstdmu.io", "lstdmu.envs"),
    ("lstdmu.features",),
    ("lstdmu.policies",),
    ("lstdmu.td",),
    ("lstdmu.interaction",),
    ("lstdmu.irl",),
    ("lstdmu.experiments", "lstdmu.testing"),
    ("lstdmu.cli",),
)
FOUNDATION = LAYERS[0]


def _unit(module: str) -> tuple[int, str] | None:
    for level, units in enumerate(LAYERS):
        for unit in units:
            if module == unit or module.startswith(unit + "."):
                return level, (module if level == 0 else unit)
    return None


def _is_alias(module: str) -> bool:
    return "moved(__name__" in MODULES[module].read_text()


def test_every_module_has_a_layer():
    loose = [m for m in MODULES if m != "lstdmu" and not _is_alias(m) and _unit(m) is None]
    assert not loose, f"modules in no layer of LAYERS: {loose}"


def test_modules_import_only_their_own_unit_or_lower_layers():
    bad = []
    for module in MODULES:
        if module == "lstdmu" or _is_alias(module):
            continue
        level, unit = _unit(module)
        for node, target in _imports(module, top_level=False):
            if not target.startswith("lstdmu"):
                continue
            names = [f"{target}.{a.name}" for a in node.names]
            for full in names if target == "lstdmu" else [target]:
                found = _unit(full)
                if found is None:
                    bad.append(f"{module} imports {full} (an old path or no layer)")
                    continue
                t_level, t_unit = found
                if t_level > level or (t_level == level and level > 0 and t_unit != unit):
                    bad.append(f"{module} (layer {level}) imports {full} (layer {t_level})")
    assert not bad, "\n".join(bad)


def test_the_layer_check_sees_an_upward_import():
    assert _unit("lstdmu.td.lspi") == (4, "lstdmu.td")
    assert _unit("lstdmu.irl.bc")[0] > _unit("lstdmu.policies.serialize")[0]
    assert _unit("lstdmu.errors") == (0, "lstdmu.errors")
    assert _unit("lstdmu.nowhere") is None


ROOT = SRC.parent
OLD_PATHS = sorted(m for m in MODULES if _is_alias(m))


def test_the_aliases_are_the_moved_modules():
    import importlib
    import warnings

    assert OLD_PATHS, "no deprecated alias found"
    for old in OLD_PATHS:
        new = MODULES[old].read_text().split('moved(__name__, "')[1].split('"')[0]
        with warnings.catch_warnings(record=True):
            warnings.simplefilter("always")
            assert importlib.import_module(old) is importlib.import_module(new)


def test_nothing_of_ours_uses_an_old_path():
    import re

    pattern = re.compile(r"(?<![\w.])(" + "|".join(map(re.escape, OLD_PATHS)) + r")(?!\w)")
    bad = []
    for folder in ("src", "tests", "benchmarks", "examples", "docs"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix not in (".py", ".md") or "__pycache__" in path.parts:
                continue
            if path.name in ("changelog.md", "test_layout.py", "test_sweep.py"):
                continue  # the list of moved names; the aliases' own tests
            text = path.read_text()
            if path.suffix == ".py" and "moved(__name__" in text:
                continue
            for n, line in enumerate(text.splitlines(), 1):
                if pattern.search(line):
                    bad.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not bad, "\n".join(bad)
