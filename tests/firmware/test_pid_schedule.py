"""PID-GS in the firmware (DG_GOV_PID_GS, dg_law_pid.c): the schedule codegen renders from the design's
pid_schedule, held to the float ScheduledPidController. A build generated from a scheduled design
runs in its own process (pid_schedule_runner.py: one host build per process, in its own folder)."""

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from codegen.generate import generate
from controllers.design import PidGains
from controllers.pid import simc_gains
from hil.host.ecu import CGovernor

RUNNER = Path(__file__).with_name("pid_schedule_runner.py")
ROOT = Path(__file__).resolve().parents[2]


def scheduled(design, ti_s=None):
    """The design with a schedule: the SIMC gains of each reference speed's model (K_p from 0.72 to
    2.39 mg per r/min, T_i from 0.6 to 0.24 s), or with one T_i for all (K_i then linear in r)."""
    gains = tuple(simc_gains(m) for m in design.linear)
    if ti_s is not None:
        gains = tuple(replace(g, ti_s=ti_s) for g in gains)
    return replace(design, pid_schedule=gains)


def run_scheduled(tmp_path, design, scenarios):
    path = tmp_path / "design.json"
    path.write_text(design.to_json())
    gen = tmp_path / "generated"
    from hil.cli.app import main

    assert main(["generate", "--design", str(path), "--out", str(gen)]) == 0
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, str(RUNNER), str(tmp_path / "ecu"), str(gen), str(path), ",".join(scenarios)],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_scheduled_firmware_follows_the_float_scheduled_pid(tmp_path, design):
    res = run_scheduled(tmp_path, scheduled(design), ["steady", "load_step"])
    for name, r in res.items():
        # fed the float run's inputs, the firmware's fuel is the float's within the fixed-point error
        assert r["replay_steps"] > 100 and r["replay_max"] < 1e-5 * r["u_max"], (name, r)
        assert r["arith"] == 0
        # closed loop, the firmware called directly (run_direct) beside the float loop: the plain
        # PID's own figure (0.76, 1.0 r/min) is the loops' difference, not the schedule's
        assert r["dn"] <= 1 and r["speed_rms"] < 2.0, (name, r)


def test_between_the_speeds_ki_is_interpolated_linearly(tmp_path, design):
    # one T_i: K_i = K_p / T_i is linear in r, the firmware's rule and the float's agree on a ramp
    r = run_scheduled(tmp_path, scheduled(design, ti_s=0.4), ["accel_decel"])["accel_decel"]
    assert r["replay_max"] < 1e-5 * r["u_max"], r


def bare(design):
    return replace(design, pid_tuned=None, pid_schedule=None, pid_tuning=None)


def test_without_a_schedule_pid_gs_is_the_plain_pid_bit_for_bit(tmp_path, design):
    # the session's design has the packaged schedule: a build of the design without one, in its own process
    assert run_scheduled(tmp_path, bare(design), ["plain"]) == {"differ": 0}


def test_codegen_renders_the_schedule_only_when_present(design):
    plain = generate(bare(design))
    assert "dg_pid_sched" not in plain["dg_tables.c"] and "DG_F_KPS" not in plain["dg_formats.h"]
    files = generate(scheduled(design))
    ctx = json.loads(files["dg_context.json"])
    rows = ctx["pid_schedule"]["rows"]
    assert [r["speed_rpm"] for r in rows] == list(design.params.speeds_rpm)
    assert rows[-1]["kp_slope"] == rows[-1]["ki_slope"] == 0
    fx, fkp, fkps = ctx["formats"]["X"]["frac"], ctx["formats"]["KP"]["frac"], ctx["formats"]["KPS"]["frac"]
    for a, b in zip(rows, rows[1:]):  # a segment's slope reaches the next speed's gain within an LSB
        end = a["kp"] + ((a["kp_slope"] * (b["speed_x"] - a["speed_x"])) >> (fkps + fx - fkp))
        assert abs(end - b["kp"]) <= 1
        assert abs(a["kp_slope"]) < 2**30 and abs(a["ki_slope"]) < 2**30
    assert "DG_PID_SCHED_N 4U" in files["dg_tables.h"] and "#define DG_F_KIS" in files["dg_formats.h"]


def test_codegen_refuses_a_derivative_in_the_schedule(design):
    from controllers.config import DesignError

    d = scheduled(design)
    d = replace(d, pid_schedule=d.pid_schedule[:2] + (PidGains(1.0, 0.3, 0.01, 0.02),) + d.pid_schedule[3:])
    with pytest.raises(DesignError, match=r"pid_schedule\[2\]\.td_s = 0.01: the firmware's gain-scheduled"):
        generate(d)
