"""The closed loop's records pinned bit for bit: a speed-up of the loop or of the engine model
must leave every number where it was (same seed, same record). The digests
(:mod:`hil.study.fingerprint`, every case cut to 3 s simulated) were made before the hot path was
made fast; on another platform (numpy, Python, CPU) than the one they were made with, the test is
skipped: rewrite them there, from a commit known to be right, with
``python -m hil.study.fingerprint --short --write tests/hil/loop/record_digests.json`` (then put the
``_made_with`` entry back)."""

import json
import platform
from pathlib import Path

import numpy as np
import pytest

from hil.study.fingerprint import CASES, case_key, plant_trace_digest, run_case

GOLDEN = json.loads((Path(__file__).with_name("record_digests.json")).read_text())
MADE_WITH = GOLDEN.pop("_made_with")
HERE = {"numpy": np.__version__, "python": platform.python_version(), "machine": platform.machine()}

pytestmark = pytest.mark.skipif(HERE != MADE_WITH, reason=f"digests made with {MADE_WITH}, this is {HERE}")


@pytest.mark.parametrize("case", CASES, ids=[case_key(*c) for c in CASES])
def test_a_run_gives_the_pinned_record(case):
    assert run_case(*case, short=True) == GOLDEN[case_key(*case)]


def test_the_crank_angle_trace_is_the_pinned_one():
    assert plant_trace_digest() == GOLDEN["plant:trace"]


def _numpy_simd():
    try:
        from numpy._core import _multiarray_umath as m
    except ImportError:  # numpy 1.x
        from numpy.core import _multiarray_umath as m
    return [f for f in m.__cpu_dispatch__ if m.__cpu_features__.get(f)]


def test_the_records_hold_with_numpy_simd_switched_off():
    """The same check in a subprocess with every SIMD path numpy dispatches to on this CPU
    switched off (NPY_DISABLE_CPU_FEATURES): another CPU takes other paths."""
    import os
    import subprocess
    import sys

    found = _numpy_simd()
    if not found:
        pytest.skip("numpy runs its baseline only on this CPU: no SIMD path to switch off")
    env = dict(os.environ, NPY_DISABLE_CPU_FEATURES=" ".join(found))
    ref = Path(__file__).with_name("record_digests.json")
    p = subprocess.run([sys.executable, "-m", "hil.study.fingerprint", "--short", "--check", str(ref)],
                       capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
