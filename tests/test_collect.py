"""Collecting the tests builds nothing: the pipeline (identify, generate, the host build) is the session
fixture ``pipeline`` (tests/conftest.py), run before the first test that needs it, never while pytest
imports the test modules (issue 23: a test module that loaded the firmware at import, and a collection
hook that ran the whole pipeline, made ``pytest --collect-only`` build)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# pytest --collect-only in a fresh process, with every way into the pipeline replaced by one that
# records its call: the CLI (identify, generate), the host build and its loading, the test-only module
WATCHED = r"""
import sys
import pytest
import hil.cli.app, hil.host.build, tests.support.c_helpers

calls = []
def watch(owner, name):
    def called(*args, **kwargs):
        calls.append(f"{owner.__name__}.{name}{args!r}")
        raise RuntimeError(f"{name} called while collecting")
    setattr(owner, name, called)

for owner, name in ((hil.cli.app, "main"), (hil.host.build, "build"), (hil.host.build, "load"),
                    (tests.support.c_helpers, "load_test_only")):
    watch(owner, name)
rc = pytest.main(["--collect-only", "-q", "-p", "no:randomly", "-p", "no:cacheprovider", "tests"])
print("CALLS", calls)
sys.exit(rc)
"""


def test_collecting_the_tests_calls_no_stage_of_the_pipeline():
    proc = subprocess.run([sys.executable, "-c", WATCHED], cwd=ROOT, capture_output=True, text=True, timeout=600)
    calls = next((line for line in proc.stdout.splitlines() if line.startswith("CALLS ")), "no CALLS line")
    tail = "\n".join(proc.stdout.splitlines()[-15:]) + proc.stderr[-2000:]
    assert calls == "CALLS []", f"{calls}\n{tail}"
    assert proc.returncode == 0 and " tests collected" in proc.stdout, tail
