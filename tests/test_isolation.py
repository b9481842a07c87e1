"""No test module depends on another's state: the order dependences random order found, each
reproduced by running the two modules in the order that broke (pytest-randomly off), in a
subprocess (a fresh process, as a session is)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _in_order(*node_ids: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", *node_ids],
                          cwd=ROOT, env=dict(os.environ), capture_output=True, text=True, timeout=900)


def test_a_campaign_run_in_this_process_leaves_no_calibration_to_the_next_module(pipeline):
    # seed 2718281: tests/hil/campaign/test_campaign.py ran before tests/firmware/test_gov.py; its in-process
    # campaign run (run_batch) wrote the variant's k_h into the firmware's working page and left it
    # there, and the C governor of test_gov (which no ECU power-up resets) ran on it: 0.34 .. 0.52 mg
    # off the float reference against 0.33 allowed
    p = _in_order("tests/hil/campaign/test_campaign.py::test_keep_traces_writes_one_trace_per_run_and_none_by_default",
                  "tests/firmware/test_gov.py::test_c_output_matches_the_float_reference_at_every_step[DOLMMPC-steady]")
    assert p.returncode == 0, p.stdout[-3000:]
