"""The layout of model/: every import at module top level (but named third-party ones a function needs rarely),
and the imports among its modules point one way.

A cycle held open by an import inside a function (as clearance <-> exact and params <-> relief once
were) hides the order of the modules; this reads the sources with ``ast`` and refuses both.
"""

from __future__ import annotations

import ast
from pathlib import Path

MODEL = Path(__file__).resolve().parents[2] / "model"


def _modules() -> dict[str, ast.Module]:
    return {p.stem: ast.parse(p.read_text(), filename=str(p)) for p in sorted(MODEL.glob("*.py"))}


def _own_imports(tree: ast.Module) -> set[str]:
    """The model modules a module imports (``from . import mesh``, ``from .params import Gear``)."""
    names = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            names.update([node.module] if node.module else [a.name for a in node.names])
    return names


#: Third-party packages a model function may import where it needs them, not with its module: scipy costs
#: 0.3-0.6 s to import, which every process that evaluates a clearance would pay for a fallback it rarely takes
#: (model/exact.py's root finder).  Nothing of ours may be imported lazily.
LAZY_THIRD_PARTY = ("scipy",)


def _lazy_allowed(node) -> bool:
    if isinstance(node, ast.ImportFrom):
        names = [] if node.level else [node.module or ""]
    else:
        names = [a.name for a in node.names]
    return bool(names) and all(n.split(".")[0] in LAZY_THIRD_PARTY for n in names)


def test_every_import_is_at_module_top_level():
    nested = []
    for name, tree in _modules().items():
        top = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in top and not _lazy_allowed(node):
                nested.append(f"model/{name}.py:{node.lineno}")
    assert nested == []


def test_a_lazy_import_of_ours_is_refused():
    """The allowance above covers the named third-party packages only: a nested import of a model module or of
    numpy is still caught."""
    tree = ast.parse("def f():\n    from . import exact\n    import numpy\n    from scipy.optimize import brentq\n")
    nested = [node for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom))]
    assert [_lazy_allowed(node) for node in nested] == [False, False, True]


def test_model_imports_nothing_of_ours_outside_model():
    outside = []
    for name, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.level > 1 or (node.module or "").startswith("topomod")):
                outside.append(f"model/{name}.py:{node.lineno}")
    assert outside == []


def test_the_imports_among_model_modules_have_no_cycle():
    graph = {name: _own_imports(tree) for name, tree in _modules().items()}
    done, path = set(), []

    def visit(name):
        if name in path:
            raise AssertionError("import cycle: " + " -> ".join(path[path.index(name):] + [name]))
        if name in done:
            return
        path.append(name)
        for dep in sorted(graph.get(name, ())):
            visit(dep)
        path.pop()
        done.add(name)

    for name in graph:
        visit(name)
