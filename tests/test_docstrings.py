"""numpydoc docstrings on the public API of each package (tests/support/docstrings.py): every name a
package's ``__init__`` exports and their public methods, a summary line, and ``Parameters`` and
``Returns`` sections where they take or return something. A miss is reported as ``file:line name:
what``, with the count of the package's callables that miss."""

import pytest

from tests.support.docstrings import api_of, misses_of, packages


@pytest.mark.parametrize("package", packages())
def test_the_public_api_has_numpydoc_docstrings(package):
    checked, misses = misses_of(package)
    callables = len({(m.path, m.line) for m in misses})
    if misses:
        pytest.fail(f"{package}: {callables} of {checked} exported callables miss numpydoc ({len(misses)} misses):\n"
                    + "\n".join(map(str, misses)), pytrace=False)


def test_the_check_sees_the_api_of_the_packages_done_here():
    """The packages whose API this check was written with: they export what it walks (a package that
    exported nothing would pass it vacuously)."""
    for package in ("hil", "hil.cli", "hil.xcp"):
        assert len(api_of(package)) >= 1, package
    assert {"hil.files", "hil.mdf", "hil.fileset"} <= {m for m, _ in api_of("hil")}
