"""SIGTERM (``kill``, a CI job cancelled) stops a command as Ctrl-C does: exit 130, one line on
stderr, and nothing half-written left behind (issue 22: `dieselgov sil` killed mid-run left its
hidden ``.<out>.new-...`` folder)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


def start(argv: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("DIESELGOV_TRACEBACK", None)
    return subprocess.Popen([sys.executable, "-m", "hil.cli", *argv], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for(pred, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while not pred():
        if proc.poll() is not None:
            pytest.fail(f"the command ended before the moment to stop it: {proc.communicate()}")
        if time.monotonic() - t0 > timeout_s:
            proc.kill()
            pytest.fail("the moment to stop the command never came")
        time.sleep(0.05)


def stopped(proc: subprocess.Popen, prog: str) -> None:
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == f"{prog}: interrupted" and "Traceback" not in err, err


def test_sigterm_during_sil_leaves_the_old_results_and_no_temporary_folder(tmp_path):
    out = tmp_path / "sil"
    out.mkdir()
    (out / "metrics.md").write_text("old metrics")
    proc = start(["sil", "--scenarios", "steady,load_step,periodic_load", "--controllers", "DOLMMPC", "--log", "blf",
                  "--out", str(out)], tmp_path)
    hidden = lambda: [p for p in tmp_path.iterdir() if p.name.startswith(".sil.new-")]  # noqa: E731
    wait_for(lambda: any(any(h.iterdir()) for h in hidden()), proc)  # mid-run: a trace in the new folder
    stopped(proc, "dieselgov sil")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sil"]
    assert sorted(p.name for p in out.iterdir()) == ["metrics.md"] and (out / "metrics.md").read_text() == "old metrics"
