"""Imports one way: every import of the tree's packages (top-level and function-local, also under
``TYPE_CHECKING``) against the layer order written in hil/README.md ("Layers"), and no cycle between
the packages; a failure names the file and line of each offending import."""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "hil" / "README.md"
PACKAGES = ("plant", "controllers", "candb", "codegen", "hil")


def layer_order(text: str) -> list[str]:
    """The order of the "Layers" section: its ``a < b < c`` line, bottom first."""
    section = text.split("## Layers", 1)
    if len(section) < 2:
        raise AssertionError("hil/README.md has no '## Layers' section")
    body = section[1].split("\n## ", 1)[0]
    lines = [ln.strip() for ln in body.splitlines() if re.fullmatch(r"[\w.]+( < [\w.]+)+", ln.strip())]
    if len(lines) != 1:
        raise AssertionError(f"the Layers section needs exactly one 'a < b < ...' line, found {len(lines)}")
    return lines[0].split(" < ")


def unit_of(module: str, order: list[str]) -> str | None:
    """The layer ``module`` belongs to (the longest prefix in ``order``), or None outside the tree."""
    best = None
    for u in order:
        if (module == u or module.startswith(u + ".")) and (best is None or len(u) > len(best)):
            best = u
    return best


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported(node: ast.AST, module: str, is_package: bool) -> list[str]:
    """The modules an import statement names (``from a import b`` names ``a.b`` too: b may be a module)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if not isinstance(node, ast.ImportFrom):
        return []
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[:len(base) - node.level + 1]
        head = ".".join(base + ([node.module] if node.module else []))
    else:
        head = node.module or ""
    return [head] + [f"{head}.{a.name}" for a in node.names]


def imports(order: list[str]):
    """(importing layer, imported layer, "file:line") for every import between two layers."""
    for pkg in PACKAGES:
        if not (ROOT / pkg).is_dir():
            continue
        for path in sorted((ROOT / pkg).rglob("*.py")):
            mod = module_name(path)
            src = unit_of(mod, order)
            tree = ast.parse(path.read_text(), str(path))
            if src is None:  # the bare package (hil/__init__.py) is in no layer: it must import nothing of the tree
                src = mod
                order = order + [mod]
            for node in ast.walk(tree):
                targets = {unit_of(m, order) for m in imported(node, mod, path.name == "__init__.py")}
                # "from hil.loop import x" names hil.loop and hil.loop.x: the deeper one is the layer
                targets.discard(None)
                if len(targets) > 1 and src in targets:
                    targets.discard(src)
                for dst in targets:
                    if dst != src:
                        yield src, dst, f"{path.relative_to(ROOT)}:{node.lineno}"


def graph_and_violations(order: list[str]) -> tuple[dict[str, set[str]], list[str]]:
    rank = {u: i for i, u in enumerate(order)}
    graph: dict[str, set[str]] = defaultdict(set)
    bad = []
    for src, dst, where in imports(order):
        graph[src].add(dst)
        if rank[dst] > rank.get(src, -1):
            bad.append(f"{where}: {src} imports {dst}, which is above it (hil/README.md, Layers)")
    return graph, bad


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a path (first node repeated at the end), or None."""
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


def test_every_import_follows_the_layer_order():
    order = layer_order(README.read_text())
    _, bad = graph_and_violations(order)
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_no_cycle_between_packages():
    graph, _ = graph_and_violations(layer_order(README.read_text()))
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_order_names_every_subpackage_of_hil():
    order = layer_order(README.read_text())
    subs = {f"hil.{p.name}" for p in (ROOT / "hil").iterdir() if (p / "__init__.py").is_file()}
    subs |= {f"hil.{p.stem}" for p in (ROOT / "hil").glob("*.py") if p.stem != "__init__"}
    assert subs <= set(order), f"not in the layer order: {sorted(subs - set(order))}"


# ------------------------------------------------------------------- the check has teeth --
def test_an_upward_import_is_named_with_its_file_and_line(tmp_path, monkeypatch):
    """A planted loop -> study import is caught, with its place; and the cycle it makes is found."""
    order = layer_order(README.read_text())
    mod = ROOT / "hil" / "loop" / "_planted_upward.py"
    monkeypatch.setattr(Path, "read_text", _planted(mod, "x = 1\n\ndef f():\n    from hil.study.runs import simulate\n"))
    monkeypatch.setattr(Path, "rglob", _with(mod))
    graph, bad = graph_and_violations(order)
    assert bad == ["hil/loop/_planted_upward.py:4: hil.loop imports hil.study, which is above it (hil/README.md, Layers)"]
    cycle = find_cycle(graph)
    assert cycle is not None and cycle[0] == cycle[-1] and {"hil.loop", "hil.study"} <= set(cycle)


def test_the_order_is_read_from_the_readme():
    assert layer_order("x\n## Layers\n\ntext\n\n```\na < b.c < d\n```\n## Next\ne < f\n") == ["a", "b.c", "d"]
    with pytest.raises(AssertionError, match="no '## Layers'"):
        layer_order("# nothing\n")


def test_relative_and_from_imports_name_their_module():
    tree = ast.parse("from . import firing\nfrom ..canbus import dbc\nfrom hil.loop import record\n")
    got = [imported(n, "hil.loop.direct", False) for n in tree.body]
    assert got == [["hil.loop", "hil.loop.firing"], ["hil.canbus", "hil.canbus.dbc"], ["hil.loop", "hil.loop.record"]]


def _planted(path: Path, text: str):
    real = Path.read_text

    def read_text(self, *a, **k):
        return text if self == path else real(self, *a, **k)
    return read_text


def _with(path: Path):
    real = Path.rglob

    def rglob(self, pattern):
        found = list(real(self, pattern))
        if self == path.parents[1] / "hil" or self == ROOT / "hil":
            found.append(path)
        return iter(found)
    return rglob
