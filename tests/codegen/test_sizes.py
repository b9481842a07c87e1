"""The sizes issue 23 holds codegen and the design's parameters to: no module over 500 lines, no
function over 100, and the two it split (build_context, the A2L check's _compare) at most 80."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MODULES = sorted((ROOT / "codegen").glob("*.py")) + [ROOT / "controllers" / "config.py",
                                                      ROOT / "controllers" / "design_file.py"]


def _functions(path: Path) -> dict[str, int]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {n.name: n.end_lineno - n.lineno + 1 for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_over_500_lines_and_no_function_over_100(path):
    assert path.read_text(encoding="utf-8").count("\n") <= 500
    assert {n: k for n, k in _functions(path).items() if k > 100} == {}


@pytest.mark.parametrize("module, name", [("generate.py", "build_context"), ("a2l_check.py", "_compare"),
                                          ("a2l.py", "a2l_context")])
def test_the_split_functions_are_at_most_80_lines(module, name):
    assert _functions(ROOT / "codegen" / module)[name] <= 80
