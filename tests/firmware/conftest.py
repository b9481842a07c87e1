"""Fixtures shared by the firmware tests: the host build of the firmware and the design it was
generated from."""

import pytest


@pytest.fixture(scope="module")
def firmware(pipeline):
    """(ffi, lib) of the release build (the session's pipeline built it)."""
    from hil.host.build import load

    mod = load("release")
    return mod.ffi, mod.lib


@pytest.fixture(scope="module")
def design(pipeline):
    """The design the generated tables came from (the session's pipeline, tests/conftest.py)."""
    from controllers.design_file import load_design
    from hil.host.build import DESIGN

    return load_design(DESIGN)
