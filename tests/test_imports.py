"""No ctkrs module imports another in a circle.

The import graph is read from the source with ``ast``: every ``import`` and
``from ... import`` of a ctkrs module counts, at module level or inside a
function alike (a lazy import only hides a cycle until the day someone moves
it). Imports under ``if TYPE_CHECKING:`` never run; they are left out (the
model's type in an annotation is no dependency). ``from . import x`` counts as importing
``ctkrs.x`` when ``x`` is a module, and importing ``ctkrs.a.b`` counts as
importing its packages too (Python runs ``ctkrs.a/__init__`` first). The check
does not count a module's own packages (they are initialised before its body
runs). It is shown to fail on a cycle, so it cannot pass vacuously.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

import ctkrs

PKG = Path(ctkrs.__file__).resolve().parent


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(current: str, is_package: bool, level: int, module: str | None) -> str:
    """The absolute name of ``from <level dots><module> import ...`` written in ``current``."""
    if level == 0:
        return module or ""
    base = current.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _runtime_nodes(tree: ast.AST):
    """Every node, except the body of ``if TYPE_CHECKING:`` (its ``else`` does run)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            todo.extend(node.orelse)
            continue
        todo.extend(ast.iter_child_nodes(node))


def import_graph(sources: dict[str, tuple[str, bool]], top: str = "ctkrs") -> dict[str, set[str]]:
    """{module: ctkrs modules it imports} from {module: (source, is_package)}."""
    known = set(sources)

    def with_parents(name: str) -> set[str]:
        parts = name.split(".")
        return {".".join(parts[:k]) for k in range(1, len(parts) + 1)} & known

    graph: dict[str, set[str]] = {}
    for name, (source, is_package) in sources.items():
        deps: set[str] = set()
        for node in _runtime_nodes(ast.parse(source)):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] == top:
                        deps |= with_parents(alias.name)
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(name, is_package, node.level, node.module)
                if target.split(".")[0] != top:
                    continue
                deps |= with_parents(target)
                for alias in node.names:  # from . import x: the submodule x
                    if f"{target}.{alias.name}" in known:
                        deps.add(f"{target}.{alias.name}")
        # A module's own packages (and itself) are initialised before its body runs: no edge.
        graph[name] = deps - with_parents(name)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle as [a, b, ..., a], or None (depth-first search, three colours)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def _package_sources() -> dict[str, tuple[str, bool]]:
    return {
        _module_name(p, PKG): (p.read_text(encoding="utf-8"), p.name == "__init__.py")
        for p in sorted(PKG.rglob("*.py"))
    }


def test_the_package_has_modules_and_edges():
    graph = import_graph(_package_sources())
    assert {"ctkrs", "ctkrs.identify", "ctkrs.model", "ctkrs.metrics", "ctkrs.cli"} <= set(graph)
    assert "ctkrs.metrics" in graph["ctkrs.identify"]
    # function-level imports count: model.py imports transfer only inside rational_model
    assert "ctkrs.transfer" in graph["ctkrs.model"]


def test_no_import_cycles():
    graph = import_graph(_package_sources())
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle or [])


def test_a_cycle_is_found():
    """The checker on the real sources plus one back edge, at function level, from a leaf module."""
    sources = _package_sources()
    src, is_pkg = sources["ctkrs.metrics"]
    sources["ctkrs.metrics"] = (src + "\n\ndef _back():\n    from .identify import identify\n", is_pkg)
    cycle = find_cycle(import_graph(sources))
    assert cycle is not None and cycle[0] == cycle[-1] and "ctkrs.metrics" in cycle
    # a TYPE_CHECKING import is no edge, a function-level one is
    toy_tc = {
        "ctkrs": ("", True),
        "ctkrs.a": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .b import B\n", False),
        "ctkrs.b": ("def f():\n    from . import a\n", False),
    }
    assert import_graph(toy_tc) == {"ctkrs": set(), "ctkrs.a": set(), "ctkrs.b": {"ctkrs.a"}}
    # and the resolution of relative imports inside a subpackage
    toy = {
        "ctkrs": ("", True),
        "ctkrs.a": ("from .cli import main\n", False),
        "ctkrs.cli": ("", True),
        "ctkrs.cli.run": ("def f():\n    from ..a import x\n", False),
    }
    g = import_graph(toy)
    assert g["ctkrs.cli.run"] == {"ctkrs.a"}
    assert g["ctkrs.a"] == {"ctkrs.cli"}  # the package, not its submodule; ctkrs itself is no edge
    assert find_cycle(g) is None
    toy["ctkrs.cli"] = ("from .run import f\n", True)
    assert find_cycle(import_graph(toy)) == ["ctkrs.a", "ctkrs.cli", "ctkrs.cli.run", "ctkrs.a"]


def test_without_the_optional_extras(monkeypatch):
    """Issue 17 feature 5: without matplotlib and slycot (a headless worker's numpy + scipy + control),
    identify, predict and frequency_response work; a plot raises MissingDependencyError naming
    ctkrs[plot], balanced reduction one naming ctkrs[reduce], and the demo exits 2 before any work."""
    import control  # noqa: F401  (python-control itself requires matplotlib: imported while it is there)
    import numpy as np

    import ctkrs
    from ctkrs import cli

    for name in [m for m in sys.modules if m.split(".")[0] in ("matplotlib", "slycot")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now raises ImportError
    monkeypatch.setitem(sys.modules, "slycot", None)
    t = np.linspace(0.0, 8.0, 200)
    y = np.where(t > 0.5, 1.0 - np.exp(-(t - 0.5)), 0.0) + 0.01 * np.random.default_rng(0).standard_normal(t.size)
    m = ctkrs.identify(t, y, ctkrs.Step(0.5), noise="white")
    assert m.predict([5.0])[0] == pytest.approx(1.0 - np.exp(-4.5), abs=0.03)
    assert abs(m.frequency_response([0.0])[0] - m.dc_gain) < 1e-9
    with pytest.raises(ctkrs.MissingDependencyError, match=r'a figure needs matplotlib, which is not installed: '
                       r'pip install "ctkrs\[plot\]"'):
        m.plot()
    with pytest.raises(ImportError, match=r"ctkrs\[plot\]"):  # also an ImportError
        m.residuals().plot()
    with pytest.raises(ctkrs.MissingDependencyError, match=r'balanced reduction .* needs slycot.*"ctkrs\[reduce\]"'):
        m.transfer_function(reduce=2)
    assert cli.main(["demo", "--out", "unused"]) == 2
