"""tests/support/docstrings.py, the numpydoc check: what it counts as a miss, on a package written
here (a folder under a temporary root)."""

import textwrap

import pytest

from tests.support import docstrings

GOOD = '''
    def add(a: int, b: int = 0) -> int:
        """The sum.

        Parameters
        ----------
        a, b : int
            The terms.

        Returns
        -------
        int
            a + b.
        """
        return a + b


    def hello() -> None:
        """Print nothing."""


    class Box:
        """A box.

        Parameters
        ----------
        size : int
            Its size.
        """

        def __init__(self, size: int):
            self.size = size

        @property
        def area(self) -> int:
            """Its area."""
            return self.size ** 2

        def grow(self) -> None:
            """Make it bigger."""
            self.size += 1
'''

BAD = '''
    def no_doc(a):
        return a


    def two_line_summary(a: int) -> int:
        """The sum
        of nothing.

        Parameters
        ----------
        a : int
            A term.

        Returns
        -------
        int
            a.
        """
        return a


    def no_parameters(a: int) -> None:
        """Takes a."""


    def no_returns() -> int:
        """Gives one."""
        return 1


    def unannotated_returns():
        """Gives one."""
        return 1


    def short_underline(a: int) -> None:
        """Takes a.

        Parameters
        ---
        a : int
            A term.
        """


    def generator():
        """Counts."""
        yield 1


    class Box:
        """A box without its parameters."""

        def __init__(self, size: int):
            self.size = size

        def grow(self, by: int) -> None:
            """Make it bigger."""
'''


@pytest.fixture
def tree(tmp_path, monkeypatch):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "good.py").write_text(textwrap.dedent(GOOD))
    (tmp_path / "pkg" / "bad.py").write_text(textwrap.dedent(BAD))
    monkeypatch.setattr(docstrings, "ROOT", tmp_path)
    monkeypatch.setattr(docstrings, "TOP", ("pkg",))
    return tmp_path


def _misses(tree, module, names):
    """The check of ``pkg`` exporting ``names`` from ``pkg.<module>``."""
    (tree / "pkg" / "__init__.py").write_text(f"from pkg.{module} import {', '.join(names)}\n__all__ = {names!r}\n")
    return docstrings.misses_of("pkg")


def test_complete_numpydoc_passes(tree):
    checked, misses = _misses(tree, "good", ["add", "hello", "Box"])
    assert checked == 5 and misses == []  # add, hello, Box, Box.area, Box.grow


@pytest.mark.parametrize("name, what", [
    ("no_doc", ["no docstring"]),
    ("two_line_summary", ["the summary is not one line followed by a blank line"]),
    ("no_parameters", ["no Parameters section (underlined with ----------)"]),
    ("no_returns", ["no Returns section (underlined with -------)"]),
    ("unannotated_returns", ["no Returns section (underlined with -------)"]),
    ("short_underline", ["no Parameters section (underlined with ----------)"]),
    ("generator", ["no Yields section (underlined with ------)"]),
])
def test_each_miss_is_named_with_its_file_and_line(tree, name, what):
    checked, misses = _misses(tree, "bad", [name])
    assert checked == 1 and [m.what for m in misses] == what
    assert all(str(m).startswith("pkg/bad.py:") and f" pkg.bad.{name}: " in str(m) for m in misses)


def test_a_class_needs_its_parameters_and_its_methods_theirs(tree):
    checked, misses = _misses(tree, "bad", ["Box"])
    assert checked == 2
    assert [(m.name, m.what) for m in misses] == [
        ("pkg.bad.Box", "no Parameters section (underlined with ----------)"),
        ("pkg.bad.Box.grow", "no Parameters section (underlined with ----------)")]


def test_without_all_the_public_imports_are_the_api(tree):
    (tree / "pkg" / "__init__.py").write_text("from pkg.good import add, hello\nfrom pkg.bad import no_doc as _hidden\n")
    assert docstrings.exports("pkg") == ["add", "hello"]
    assert docstrings.misses_of("pkg") == (2, [])
