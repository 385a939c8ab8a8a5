"""The stage layout of ``ukgen/`` (docs/architecture.md): imports go downward only, and there are no cycles.

The imports are read with ``ast`` from the source, every ``import`` / ``from ... import`` statement
counted, also those inside functions (a lazy import is still a dependency) and under
``TYPE_CHECKING`` (excluded only when it is the typing-only block at the top of ``ukgen/__init__``).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from conftest import ROOT

PKG = ROOT / "ukgen"

#: The stages, lowest first. A module may import from its own stage and from the stages before it.
STAGES = ["core", "spec", "symbolic", "synthesis", "codegen", "sim", "embedded", "analysis", "system", "cli"]
#: Top-level modules that are not stages: the package itself (re-exports, lazily) and ``python -m ukgen``.
TOP = {"ukgen": len(STAGES), "ukgen.__main__": len(STAGES)}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The ukgen modules ``name`` imports (a ``from pkg import sub`` of a submodule counts as ``pkg.sub``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for target in targets:
            if target == "ukgen" or target.startswith("ukgen."):
                while target not in known and "." in target:  # ukgen.x.y.Name -> the module ukgen.x.y
                    target = target.rpartition(".")[0]
                if target in known and target != name:
                    out.add(target)
    return out


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    graph = {name: _imports(name, path, known) for name, path in mods.items()}
    # ``ukgen/__init__`` imports its lazy names only under TYPE_CHECKING; at run time it takes core only.
    graph["ukgen"] = {m for m in graph["ukgen"] if m.startswith("ukgen.core")}
    return graph


def _rank(module: str) -> int:
    if module in TOP:
        return TOP[module]
    stage = module.split(".")[1]
    assert stage in STAGES, f"{module}: not in a known stage {STAGES} (add the stage to docs/architecture.md and here)"
    return STAGES.index(stage)


def test_every_module_is_in_a_stage():
    for name in _modules():
        _rank(name)


def test_stages_import_only_downward():
    bad = [f"{a} (stage {STAGES[_rank(a)] if _rank(a) < len(STAGES) else 'top'}) imports {b} "
           f"(stage {STAGES[_rank(b)] if _rank(b) < len(STAGES) else 'top'})"
           for a, deps in _graph().items() for b in deps if _rank(b) > _rank(a)]
    assert not bad, "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component with more than one module (Tarjan), or a self-loop."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    assert _cycles(_graph()) == []


def test_the_checker_finds_a_cycle_and_an_upward_import(tmp_path):
    """The checks themselves can fail: a two-module cycle and an import from a higher stage are found."""
    graph = {"ukgen.spec.a": {"ukgen.spec.b"}, "ukgen.spec.b": {"ukgen.spec.a"}, "ukgen.core.c": set()}
    assert _cycles(graph) == [["ukgen.spec.a", "ukgen.spec.b"]]
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from ukgen.sim.plant import Plant\n    from ukgen.spec import loader\n")
    deps = _imports("ukgen.core.m", src, {"ukgen.sim.plant", "ukgen.spec", "ukgen.spec.loader", "ukgen.core.m"})
    assert deps == {"ukgen.sim.plant", "ukgen.spec", "ukgen.spec.loader"}
    assert _rank("ukgen.sim.plant") > _rank("ukgen.core.m")


@pytest.mark.parametrize("stage", [s for s in STAGES if s != "system"])
def test_each_stage_is_a_package_with_a_docstring(stage):
    init = PKG / stage / "__init__.py"
    assert init.exists(), f"ukgen/{stage}/ is not a package"
    assert ast.get_docstring(ast.parse(init.read_text())), f"ukgen/{stage}/__init__.py: say what the stage owns"


def test_architecture_doc_names_every_stage():
    text = (ROOT / "docs" / "architecture.md").read_text()
    for stage in STAGES:
        where = "ukgen/system.py" if stage == "system" else f"ukgen/{stage}/"
        assert where in text, f"docs/architecture.md does not describe {where}"


def test_every_package_is_installed():
    """pyproject's explicit package list names every package under ukgen/ (a wheel would miss it otherwise)."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {_module_name(p) for p in PKG.rglob("__init__.py")}
    assert found - listed == set()
