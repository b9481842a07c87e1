"""The closed loop's records pinned against a reference made from a commit known to be right
(:mod:`hil.study.fingerprint`, every case cut to 3 s simulated): the integer part exactly (row
counts, flags, counters, verdict and, where the firmware governs, its outputs) and every other float
column within :data:`~hil.study.fingerprint.RTOL` of its magnitude, so that the suite passes on any
x86-64 CPU (numpy's SIMD paths change the last bits of a float record) and still catches any
change of a number. The last test proves that claim on this machine: the same check in a
subprocess with numpy's SIMD paths switched off, the design identified there too.

After a change that is meant to move the records (e.g. the decoder or the verdict), rewrite the
reference from a built tree with one command:
``make build && .venv/bin/python -m hil.study.fingerprint --short --write tests/hil/loop/record_digests.json``."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hil.study.fingerprint import (CASES, RTOL, TRACE_KEY, case_key, case_record, compare, load_reference,
                                   numpy_simd, plant_trace_record, summarise)

REFERENCE_FILE = Path(__file__).with_name("record_digests.json")
REFERENCE = load_reference(REFERENCE_FILE)
REWRITE = "make build && .venv/bin/python -m hil.study.fingerprint --short --write tests/hil/loop/record_digests.json"


def _differences(key, rec):
    diffs = compare(summarise(rec), REFERENCE["cases"][key])
    return "\n".join([f"{key} differs from the reference (made with {REFERENCE['_made_with']}):", *diffs,
                      f"if the change is meant, rewrite it: {REWRITE}"]) if diffs else ""


def test_the_reference_is_made_with_short_cases_and_covers_every_case():
    assert REFERENCE["_short_s"] is not None
    assert set(REFERENCE["cases"]) == {case_key(*c) for c in CASES} | {TRACE_KEY}


@pytest.mark.parametrize("case", CASES, ids=[case_key(*c) for c in CASES])
def test_a_run_gives_the_pinned_record(case):
    msg = _differences(case_key(*case), case_record(*case, short=True))
    assert not msg, msg


def test_the_crank_angle_trace_is_the_pinned_one():
    msg = _differences(TRACE_KEY, plant_trace_record())
    assert not msg, msg


def _masked(text: str) -> str:
    # the generated files name the design's and the render context's digests: the rest must be equal
    return re.sub(r"\b[0-9a-f]{64}\b", "<sha256>", text)


def test_the_records_hold_with_numpy_simd_switched_off(pipeline, tmp_path):
    """In a subprocess with every SIMD path numpy dispatches to on this CPU switched off
    (NPY_DISABLE_CPU_FEATURES; on an AVX-512 CPU: AVX-512 and AVX2 off, the baseline left), as
    another CPU would run it: the design identified there differs in its last bits but generates
    the same C (so the firmware built here is the one it would build), and every record holds
    against the same reference with the same tolerance. In a session that has them off already,
    the subprocess has them on: the other side of the same claim."""
    found = numpy_simd()["found"]
    env = dict(os.environ)
    if found:
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(found)
    elif env.pop("NPY_DISABLE_CPU_FEATURES", ""):
        pass  # the child takes the paths this session's NPY_DISABLE_CPU_FEATURES switched off
    else:
        pytest.skip("numpy runs its baseline only on this CPU: no SIMD path to switch off")

    def run(*argv):
        p = subprocess.run([sys.executable, *argv], capture_output=True, text=True, env=env, timeout=600)
        assert p.returncode == 0, f"{' '.join(argv)} exited {p.returncode}:\n{p.stdout[-3000:]}{p.stderr[-3000:]}"
        return p.stdout

    design, generated = tmp_path / "design.json", tmp_path / "generated"
    run("-m", "hil.cli", "identify", "--out", str(design))
    run("-m", "hil.cli", "generate", "--design", str(design), "--out", str(generated))
    made = {p.name: _masked(p.read_text()) for p in generated.iterdir() if p.is_file()}
    here = {p.name: _masked(p.read_text()) for p in pipeline["generated"].iterdir() if p.is_file() and p.name in made}
    assert made.keys() == here.keys()
    assert [name for name in sorted(made) if made[name] != here[name]] == []

    out = run("-m", "hil.study.fingerprint", "--check", str(REFERENCE_FILE), "--design", str(design))
    in_use = re.search(r"numpy SIMD in use: ([^;]*);", out).group(1).split()
    if found:
        assert not set(in_use) & set(found), f"NPY_DISABLE_CPU_FEATURES={' '.join(found)} left {in_use} on"
    elif in_use[:1] == ["none"]:
        pytest.skip("numpy runs its baseline only on this CPU: no SIMD path to switch off")
    last = out.splitlines()[-1]
    assert last == "bit-identical" or last.startswith(f"within tolerance ({RTOL:g} of each column's magnitude"), out
