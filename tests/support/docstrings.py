"""The numpydoc check of the public API, by reading the source (no import: a package that does not
import still gets its misses reported).

A package's public API is what its ``__init__.py`` exports: its ``__all__``, or the public names it
imports or defines when it has none; a package whose ``__init__`` exports nothing is described by
the modules :data:`MODULES` names for it (e.g. the top-level ``hil``: ``hil.files``, ``hil.mdf``,
whose API is each module's ``__all__``). Each exported function and class, and each public method
of an exported class (its own, not inherited), needs a numpydoc docstring (:func:`misses_of`):

* a summary line, then a blank line before anything else;
* ``Parameters`` underlined with ``----------`` when the callable takes arguments beyond
  ``self``/``cls`` (a class: its ``__init__``'s, or a dataclass's or named tuple's fields, which
  ``Attributes`` may describe instead);
* ``Returns`` underlined with ``-------`` (``Yields`` for a generator) when it is annotated to
  return something other than None, or returns a value without an annotation.

A property needs its summary only. ``python -m tests.support.docstrings`` prints the counts per
package and, with ``--all``, the same figures over every public definition of the tree.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TOP = ("plant", "controllers", "codegen", "candb", "hil")
# packages whose __init__ exports nothing, described by these modules' __all__ instead
MODULES = {
    "hil": ("hil.files", "hil.fileset", "hil.mdf"),
    "hil.xcp": ("hil.xcp.master", "hil.xcp.names", "hil.xcp.secret", "hil.xcp.seedkey", "hil.xcp.session"),
    "controllers": ("controllers.registry", "controllers.base", "controllers.pid", "controllers.mpc",
                    "controllers.observer", "controllers.identification", "controllers.config",
                    "controllers.design_file"),
}


@dataclass(frozen=True)
class Miss:
    """One public callable without a complete numpydoc docstring.

    Attributes
    ----------
    path : Path
        The file that defines it.
    line : int
        The line of its ``def`` or ``class``.
    name : str
        Its qualified name (``module.Class.method``).
    what : str
        What is missing.
    """

    path: Path
    line: int
    name: str
    what: str

    def __str__(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line} {self.name}: {self.what}"


def packages() -> list[str]:
    """The packages the check walks: those of :data:`TOP` in this tree and every subpackage of ``hil``.

    Returns
    -------
    list of str
        Dotted package names, in a stable order.
    """
    out = [p for p in TOP if (ROOT / p / "__init__.py").is_file()]
    out += sorted(f"hil.{d.name}" for d in (ROOT / "hil").iterdir() if (d / "__init__.py").is_file())
    return out


def _file_of(module: str) -> Path | None:
    base = ROOT.joinpath(*module.split("."))
    for path in (base / "__init__.py", base.with_suffix(".py")):
        if path.is_file():
            return path
    return None


def _parse(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), str(path))


def _lazy_exports(tree: ast.Module) -> dict[str, str]:
    """{name: submodule} of a package that imports its exports on first use: ``__all__ =
    sorted(_EXPORTS)`` with ``_EXPORTS`` a dict literal of name -> submodule (codegen's form)."""
    dicts = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name) \
                and isinstance(node.value, ast.Dict):
            try:
                dicts[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                continue
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name) \
                and node.targets[0].id == "__all__" and isinstance(node.value, ast.Call) \
                and len(node.value.args) == 1 and isinstance(node.value.args[0], ast.Name) \
                and node.value.args[0].id in dicts:
            return dict(dicts[node.value.args[0].id])
    return {}


def _all_of(tree: ast.Module) -> list[str] | None:
    names: list[str] | None = None
    lazy = _lazy_exports(tree)
    if lazy:
        return list(lazy)
    for node in tree.body:
        target = node.targets[0] if isinstance(node, ast.Assign) and len(node.targets) == 1 else \
            getattr(node, "target", None)
        if isinstance(target, ast.Name) and target.id == "__all__" and node.value is not None:
            value = ast.literal_eval(node.value)
            names = (names or []) + list(value) if isinstance(node, ast.AugAssign) else list(value)
    return names


def _absolute(module: str | None, level: int, package: str) -> str:
    if not level:
        return module or ""
    base = package.split(".")[: len(package.split(".")) - level + 1]
    return ".".join(base + ([module] if module else []))


def exports(module: str) -> list[str]:
    """The names module ``module`` exports: its ``__all__``, else its public imports and definitions.

    Parameters
    ----------
    module : str
        A dotted module or package name of this tree.

    Returns
    -------
    list of str
        The exported names (empty when the module exports nothing or is not in the tree).
    """
    path = _file_of(module)
    if path is None:
        return []
    tree = _parse(path)
    names = _all_of(tree)
    if names is not None:
        return names
    out = []
    for node in tree.body:
        if isinstance(node, ast.ImportFrom):
            out += [a.asname or a.name for a in node.names]
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.append(node.name)
    return [n for n in out if not n.startswith("_")]


def _definition(module: str, name: str, depth: int = 0):
    """(path, node, module) of the def or class ``name`` that ``module`` exports, following its
    imports; None for a constant, a module or a name defined outside the tree."""
    path = _file_of(module)
    if path is None or depth > 5:
        return None
    tree = _parse(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.name == name:
            return path, node, module
    for node in tree.body:
        if isinstance(node, ast.ImportFrom):
            for a in node.names:
                if (a.asname or a.name) == name:
                    source = _absolute(node.module, node.level, package)
                    if source.split(".")[0] not in TOP:
                        return None
                    return _definition(source, a.name, depth + 1)
    submodule = _lazy_exports(tree).get(name)
    if submodule is not None:
        return _definition(f"{package}.{submodule}", name, depth + 1)
    return None


def _sections(doc: str) -> set[str]:
    lines = [ln.strip() for ln in doc.splitlines()]
    return {a for a, b in zip(lines, lines[1:]) if a and b and set(b) == {"-"} and len(b) == len(a)}


def _arguments(fn: ast.FunctionDef | ast.AsyncFunctionDef, method: bool) -> list[str]:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    names += [x.arg for x in (a.vararg, a.kwarg) if x is not None]
    if method and names and names[0] in ("self", "cls") and not _decorated(fn, "staticmethod"):
        names = names[1:]
    return names


def _decorated(node, name: str) -> bool:
    for d in getattr(node, "decorator_list", []):
        d = d.func if isinstance(d, ast.Call) else d
        if (isinstance(d, ast.Name) and d.id == name) or (isinstance(d, ast.Attribute) and d.attr == name):
            return True
    return False


def _own_nodes(fn):
    """The nodes of ``fn``'s body, not of the functions and classes defined in it."""
    stack = list(fn.body)
    while stack:
        node = stack.pop()
        yield node
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            stack.extend(ast.iter_child_nodes(node))


def _returns_value(fn) -> tuple[bool, bool]:
    """(returns something other than None, is a generator)."""
    generator = any(isinstance(n, (ast.Yield, ast.YieldFrom)) for n in _own_nodes(fn))
    r = fn.returns
    if r is not None:
        none = isinstance(r, ast.Constant) and r.value is None or \
            isinstance(r, (ast.Name, ast.Attribute)) and (getattr(r, "id", None) or r.attr) in ("None", "NoReturn") or \
            isinstance(r, ast.Constant) and r.value in ("None", "NoReturn")
        return not none, generator
    valued = any(isinstance(n, ast.Return) and n.value is not None and
                 not (isinstance(n.value, ast.Constant) and n.value.value is None) for n in _own_nodes(fn))
    return valued or generator, generator


def _check_doc(doc: str | None, *, takes: bool, returns: bool, generator: bool,
               fields_ok: bool = False) -> list[str]:
    """What a docstring lacks (empty: complete)."""
    if not doc or not doc.strip():
        return ["no docstring"]
    lines = doc.strip("\n").splitlines()
    out = []
    if not lines[0].strip():
        out.append("no summary line")
    elif len(lines) > 1 and lines[1].strip():
        out.append("the summary is not one line followed by a blank line")
    sections = _sections(doc)
    if takes and "Parameters" not in sections and not (fields_ok and "Attributes" in sections):
        out.append("no Parameters section (underlined with ----------)")
    if returns and "Returns" not in sections and not (generator and "Yields" in sections):
        out.append("no Yields section (underlined with ------)" if generator else
                   "no Returns section (underlined with -------)")
    return out


def _check_function(path: Path, fn, qualname: str, *, method: bool) -> list[Miss]:
    if _decorated(fn, "property") or _decorated(fn, "cached_property"):
        doc = ast.get_docstring(fn)
        return [Miss(path, fn.lineno, qualname, "no docstring")] if not doc else []
    returns, generator = _returns_value(fn)
    what = _check_doc(ast.get_docstring(fn), takes=bool(_arguments(fn, method)), returns=returns, generator=generator)
    return [Miss(path, fn.lineno, qualname, w) for w in what]


def _fields(cls: ast.ClassDef) -> list[str]:
    return [n.target.id for n in cls.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)
            and not (isinstance(n.annotation, ast.Name) and n.annotation.id == "ClassVar")]


def _check_class(path: Path, cls: ast.ClassDef, qualname: str) -> list[Miss]:
    init = next((n for n in cls.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
                 and n.name == "__init__"), None)
    record = _decorated(cls, "dataclass") or any(isinstance(b, ast.Name) and b.id == "NamedTuple" for b in cls.bases)
    if init is not None:
        takes = bool(_arguments(init, True))
    else:
        takes = record and bool(_fields(cls))
    doc = ast.get_docstring(cls)
    if init is not None and takes and doc and "Parameters" not in _sections(doc):
        doc_init = ast.get_docstring(init)  # numpydoc lets __init__ document them
        if doc_init and "Parameters" in _sections(doc_init):
            takes = False
    out = [Miss(path, cls.lineno, qualname, w)
           for w in _check_doc(doc, takes=takes, returns=False, generator=False, fields_ok=record)]
    for node in cls.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_"):
            out += _check_function(path, node, f"{qualname}.{node.name}", method=True)
    return out


def api_of(package: str) -> list[tuple[str, str]]:
    """The (module, name) pairs that make up ``package``'s public API (see the module's docstring).

    Parameters
    ----------
    package : str
        A dotted package name of this tree.

    Returns
    -------
    list of tuple of (str, str)
        The module that exports each name, and the name.
    """
    names = exports(package)
    if names:
        return [(package, n) for n in names]
    return [(m, n) for m in MODULES.get(package, ()) for n in exports(m)]


def misses_of(package: str) -> tuple[int, list[Miss]]:
    """Every public callable of ``package``'s API whose docstring is not complete numpydoc.

    Parameters
    ----------
    package : str
        A dotted package name of this tree.

    Returns
    -------
    checked : int
        The callables checked (functions, classes, public methods).
    misses : list of Miss
        What each incomplete one lacks, one entry per lack.
    """
    checked, out, seen = 0, [], set()
    for module, name in api_of(package):
        found = _definition(module, name)
        if found is None:
            continue  # a constant, a module, or from outside the tree
        path, node, where = found
        if (path, node.lineno) in seen or not path.is_relative_to(ROOT.joinpath(*package.split("."))):
            continue  # once; a name from another package is that package's to document
        seen.add((path, node.lineno))
        qualname = f"{where}.{node.name}"
        if isinstance(node, ast.ClassDef):
            checked += 1 + sum(isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and not n.name.startswith("_")
                               for n in node.body)
            out += _check_class(path, node, qualname)
        else:
            checked += 1
            out += _check_function(path, node, qualname, method=False)
    return checked, sorted(out, key=lambda m: (str(m.path), m.line))


def tree_counts() -> tuple[int, int, int, int]:
    """Over every public definition of the tree's packages (module-level functions and classes not
    named ``_*``, and their public methods): how many there are, have a docstring, are numpydoc.

    Returns
    -------
    total, documented, sectioned, complete : int
        The definitions, those with a docstring, those whose docstring has a numpydoc section (a
        heading underlined with dashes), and those whose docstring passes :func:`misses_of`'s check.
    """
    total = documented = sectioned = complete = 0
    for top in TOP:
        for path in sorted((ROOT / top).rglob("*.py")) if (ROOT / top).is_dir() else ():
            for node in _parse(path).body:
                if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) or \
                        node.name.startswith("_"):
                    continue
                if isinstance(node, ast.ClassDef):
                    items = [(node, None)] + [(n, True) for n in node.body if isinstance(
                        n, (ast.FunctionDef, ast.AsyncFunctionDef)) and not n.name.startswith("_")]
                else:
                    items = [(node, False)]
                for item, method in items:
                    total += 1
                    documented += bool(ast.get_docstring(item))
                    sectioned += bool(_sections(ast.get_docstring(item) or ""))
                    if method is None:
                        bad = _check_class(path, item, item.name)
                        bad = [m for m in bad if m.name == item.name]
                    else:
                        bad = _check_function(path, item, item.name, method=method)
                    complete += not bad
    return total, documented, sectioned, complete


def _main(argv: list[str]) -> int:
    grand_checked = grand_missed = 0
    for package in packages():
        checked, misses = misses_of(package)
        callables = len({(m.path, m.line) for m in misses})
        grand_checked += checked
        grand_missed += callables
        note = "" if api_of(package) else "  (exports nothing)"
        print(f"{package:16s} {checked - callables:4d} of {checked:4d} exported callables numpydoc{note}")
        if "-v" in argv:
            for m in misses:
                print(f"    {m}")
    print(f"{'all':16s} {grand_checked - grand_missed:4d} of {grand_checked:4d}")
    if "--all" in argv:
        total, documented, sectioned, complete = tree_counts()
        print(f"every public definition of {', '.join(TOP)}: {total}; with a docstring {documented}; with a "
              f"numpydoc section {sectioned}; complete numpydoc {complete}")
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
