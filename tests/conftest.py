"""Shared fixtures. The pipeline runs explicitly, once per session, as the Makefile runs it:
identify → ``build/design/design.json`` (only when it is missing or older than what it is made
from: the engine and design files and the Python of plant/ and controllers/, as the Makefile's
rule), generate → ``build/generated/``, build → the host module (``build/ecu/release``). No
library call regenerates anything behind a test's back (issue 12: one writer per artifact).

It is the session fixture :func:`pipeline` (the paths it made), never a side effect of collecting:
``pytest --collect-only`` builds nothing, and no test module loads the firmware at import (a module
that wants the build as globals sets them in a module fixture that requests ``pipeline``). A
session whose tests include one outside :data:`NO_PIPELINE` runs it before its first test
(:func:`_pipeline_for_the_session`), so that a test calling the bench (which loads the build)
finds it made; ``pytest tests/plant`` runs none of it.

No test depends on another's state (``make test`` runs them in random order, pytest-randomly):
every module starts and ends on the firmware's released calibration (:func:`released_calibration`).
The session ends with one line naming the groups of tests that skipped and the command that
installs what they need, after pytest's own last line (``tests/support/tools.py``).
"""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# what the design file is made from (the Makefile's rule for it lists the same)
DESIGN_INPUTS = ("plant/engine.toml", "controllers/design.toml", "controllers/pid_gains.toml", "plant/*.py", "controllers/*.py")
# test folders that need none of it (nor do the tests in tests/ itself: the support code's, the docstrings')
NO_PIPELINE = ("plant", "hil/canbus")


def design_is_current(design: Path) -> bool:
    if not design.is_file():
        return False
    made = design.stat().st_mtime
    return all(p.stat().st_mtime <= made for pattern in DESIGN_INPUTS for p in ROOT.glob(pattern))


def _run(argv: list[str]) -> None:
    from hil.cli.app import main

    rc = main(argv)
    if rc != 0:
        pytest.exit(f"the test session's pipeline failed: dieselgov {' '.join(argv)} exited {rc}", returncode=1)


_made: dict[str, Path] = {}


def run_pipeline() -> dict[str, Path]:
    """identify (if needed) → generate → build, once a session; the paths of the design, the
    generated folder and the host module's folder."""
    if not _made:
        from hil.host.build import DESIGN, GENERATED, build

        if not design_is_current(DESIGN):
            _run(["identify", "--out", str(DESIGN)])  # about 20 s
        _run(["generate", "--design", str(DESIGN), "--out", str(GENERATED)])  # writes only what changed
        _made.update(design=DESIGN, generated=GENERATED, module=build("release"))
    return dict(_made)


def needs_pipeline(path: Path) -> bool:
    """Whether the test file ``path`` is in a folder whose tests need the pipeline's artifacts."""
    rel = Path(path).resolve().relative_to(ROOT / "tests")
    folder = rel.parent.as_posix()
    return folder != "." and not any(folder == f or folder.startswith(f + "/") for f in NO_PIPELINE)


@pytest.fixture(scope="session")
def pipeline() -> dict[str, Path]:
    """The pipeline's artifacts: identify (if needed), generate and build, once a session.

    Returns
    -------
    dict of str to Path
        ``design`` (the design file), ``generated`` (the generated folder) and ``module`` (the
        folder of the host build's module).
    """
    return run_pipeline()


@pytest.fixture(scope="session", autouse=True)
def _pipeline_for_the_session(request):
    """The pipeline before the first test, when a test of the session is outside NO_PIPELINE."""
    if any(needs_pipeline(item.path) for item in request.session.items):
        request.getfixturevalue("pipeline")


def _reset_calibration() -> None:
    """The released calibration into the working page of every firmware module this process
    loaded (what the ECU's power-up does: dg_cal_reset)."""
    import sys

    build = sys.modules.get("hil.host.build")
    if build is None:
        return
    for variant in build.VARIANTS:
        mod = sys.modules.get(build.module_name(variant))
        if mod is not None:
            mod.lib.dg_cal_reset()


@pytest.fixture(autouse=True, scope="module")
def released_calibration():
    """Every test module starts and ends on the firmware's released calibration, as after a power
    cycle: a module that writes the working page in this process (a campaign's direct runs, a
    calibration test) leaves nothing to the next one, whatever the order (pytest-randomly)."""
    _reset_calibration()
    yield
    _reset_calibration()


def pytest_unconfigure(config):
    # after pytest's own last line: the groups that skipped and what they need (tests/support/tools.py)
    tr = config.pluginmanager.get_plugin("terminalreporter")
    if tr is None or config.option.collectonly or not hasattr(tr, "stats"):
        return
    from tests.support.tools import _skip_of, summary_line

    tr.write_line(summary_line(_skip_of(r) for r in tr.stats.get("skipped", [])))
