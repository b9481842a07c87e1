"""candb sits below codegen and hil: it imports neither, codegen imports no hil, and the package ships its DBC."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _imports(folder: str) -> set[str]:
    names = set()
    for path in (ROOT / folder).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                names |= {f"{path.relative_to(ROOT)}: {a.name}" for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(f"{path.relative_to(ROOT)}: {node.module}")
    return names


def _top(entry: str) -> str:
    return entry.split(": ")[1].split(".")[0]


def test_candb_imports_nothing_above_it():
    project = {"plant", "controllers", "candb", "codegen", "hil", "campaigns", "tests"}
    above = sorted(e for e in _imports("candb") if _top(e) in project - {"candb"} and
                   not e.endswith(": controllers.registry"))
    assert above == []


def test_codegen_does_not_import_hil():
    assert sorted(e for e in _imports("codegen") if _top(e) == "hil") == []


def test_the_package_and_its_dbc_ship():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    assert "candb*" in project["packages"]["find"]["include"]
    assert "*.dbc" in project["package-data"]["candb"]
    assert (ROOT / "candb" / "engine.dbc").is_file() and not (ROOT / "hil" / "engine.dbc").exists()
