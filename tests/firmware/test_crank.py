"""The crank/cam decoder (firmware/src/dg_crank.c) through the cffi host build.

Edges come from the generator of the 60-2 wheel and the one-edge cam in tests/support/wheel.py
(checked against plant.sensors.CrankWheel below); every test asserts the decoder's events and
state against the true tooth, revolution and angle of each edge.
"""

from __future__ import annotations

import random
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plant.sensors import CrankWheel
from tests.support.wheel import (CAL, CAM_DEG10, CTRL_ANGLES_DEG10, EDGES_PER_REV, FIRST_DEG10, MISSING,
                                 PITCH_DEG10, SENSORS, TEETH, WRAP, Edge, edges, remove, wheel_angles)

STATE_FIELDS = ("tooth", "synced", "phase_known", "rev", "have_ctrl", "h_us", "angle_deg10",
                "teeth_since_cam", "status", "rejected", "sync_losses", "edges", "last_t_us")


# --- driving the decoder -------------------------------------------------------------------------

def new_decoder(ffi, lib, **cal_changes):
    cal = ffi.new("dg_crank_cal_t *", {**CAL, **cal_changes})
    c = ffi.new("dg_crank_t *")
    lib.dg_crank_init(c, cal)
    return c


def snapshot(lib, c) -> dict:
    """The decoder's state, its settled fields brought up to date first (dg_crank_settle)."""
    lib.dg_crank_settle(c)
    return {f: int(getattr(c, f)) for f in STATE_FIELDS}


def drive(ffi, lib, seq, c=None):
    """Feed the edges; returns (decoder, [(edge, events or None for cam, state after)])."""
    c = new_decoder(ffi, lib) if c is None else c
    log = []
    for e in seq:
        if e.kind == "tooth":
            ev = int(lib.dg_crank_tooth(c, e.t_us))
        else:
            lib.dg_crank_cam(c, e.t_us)
            ev = None
        log.append((e, ev, snapshot(lib, c)))
    return c, log


def controls(lib, log):
    """The CONTROL events: (true cycle angle deg10, true tooth, h_us)."""
    return [(e.angle_deg10, e.tooth, s["h_us"]) for e, ev, s in log
            if ev is not None and ev & lib.DG_CRANK_EV_CONTROL]


def expected_controls(seq, after: int = 0):
    """The control edges after index `after`, without the first (it only arms): [(angle, tooth)]."""
    pts = [e for e in seq[after:] if e.kind == "tooth" and e.angle_deg10 in CTRL_ANGLES_DEG10]
    return pts[1:]


def sync_index(lib, log):
    return next(i for i, (_, ev, _) in enumerate(log) if ev is not None and ev & lib.DG_CRANK_EV_SYNC)


def check_clean_run(ffi, lib, rpm, *, t0_us=0):
    """Case 1, as assertions; returns the log (also used by the sanitizer test)."""
    seq = edges(rpm=rpm, cycles=4, t0_us=t0_us)
    c, log = drive(ffi, lib, seq)
    i_sync = sync_index(lib, log)
    e_sync = log[i_sync][0]
    assert (e_sync.tooth, e_sync.rev) == (0, 0), "sync at the first gap"
    assert all(e.tooth != 0 for e, _, _ in log[:i_sync] if e.kind == "tooth")
    assert all(ev == lib.DG_CRANK_EV_TOOTH for e, ev, _ in log[:i_sync] if e.kind == "tooth")
    i_cam = next(i for i, (e, _, _) in enumerate(log) if e.kind == "cam")
    assert i_cam > i_sync
    for i, (e, ev, s) in enumerate(log):
        if i < i_sync:
            assert s["synced"] == 0
            continue
        assert s["synced"] == 1
        if e.kind == "tooth":
            assert s["tooth"] == e.tooth
            assert ev & lib.DG_CRANK_EV_TOOTH
            if i > i_cam:
                assert s["phase_known"] == 1 and s["rev"] == e.rev
                assert s["angle_deg10"] == e.angle_deg10
            else:
                assert s["phase_known"] == 0
                assert s["angle_deg10"] == (FIRST_DEG10 + PITCH_DEG10 * e.tooth) % 7200  # as if rev 0
    exp = expected_controls(seq, after=i_sync)
    got = controls(lib, log)
    assert [(a, k) for a, k, _ in got] == [(e.angle_deg10, e.tooth) for e in exp]
    assert {k for _, k, _ in got} == {17, 37, 57}
    h_true = 120.0 / (6.0 * rpm) * 1e6
    assert all(abs(h - h_true) <= 1.0 for _, _, h in got)
    assert c.status == 0 and c.rejected == 0 and c.sync_losses == 0
    return log


def check_spurious_edge(ffi, lib, frac=0.5):
    """Case 3: an extra edge `frac` of a pitch after tooth 20 of rev 0 in cycle 1."""
    rpm = 900.0
    seq = edges(rpm=rpm, cycles=3)
    _, ref = drive(ffi, lib, seq)
    i = next(n for n, e in enumerate(seq) if e.tooth == 20 and e.rev == 0 and e.abs_deg10 > 7200)
    t_extra = seq[i].t_us + round(frac * (seq[i + 1].t_true_us - seq[i].t_true_us))
    noisy = seq[:i + 1] + [Edge("tooth", t_extra % WRAP, -1)] + seq[i + 1:]
    c, log = drive(ffi, lib, noisy)
    e, ev, s = log[i + 1]
    assert ev == lib.DG_CRANK_EV_REJECTED
    assert s["rejected"] == 1 and s["tooth"] == 20 and s["last_t_us"] == seq[i].t_us
    assert c.status == lib.DG_FAULT_TOOTH_TIME
    assert c.sync_losses == 0 and c.rejected == 1
    assert controls(lib, log) == controls(lib, ref)
    assert [s["tooth"] for _, _, s in log[:i + 1] + log[i + 2:]] == [s["tooth"] for _, _, s in ref]
    return log


def check_wrap(ffi, lib):
    """Case 5: the same run with the timer starting at 0 and at 2^32 - 50 ms."""
    t0 = WRAP - 50_000
    seq_w = edges(rpm=600.0, cycles=3, t0_us=t0)
    seq_0 = edges(rpm=600.0, cycles=3, t0_us=0)
    assert seq_w[0].t_us > seq_w[-1].t_us, "the timer wraps during the run"
    _, log_w = drive(ffi, lib, seq_w)
    _, log_0 = drive(ffi, lib, seq_0)
    strip = [{k: v for k, v in s.items() if k != "last_t_us"} for _, _, s in log_0]
    assert [ev for _, ev, _ in log_w] == [ev for _, ev, _ in log_0]
    assert [{k: v for k, v in s.items() if k != "last_t_us"} for _, _, s in log_w] == strip
    assert controls(lib, log_w) == controls(lib, log_0)
    # the control interval that spans the wrap is measured right
    ctrl = [(e, s) for e, ev, s in log_w if ev is not None and ev & lib.DG_CRANK_EV_CONTROL]
    assert any(e.t_us < t0 for e, _ in ctrl)
    assert all(abs(s["h_us"] - 1e6 / 30.0) <= 1.0 for _, s in ctrl)
    return log_w


# --- the tests -------------------------------------------------------------------------------------

def test_generator_matches_plant_wheel():
    """The generator's teeth and cam are the plant's CrankWheel (angles and tooth ids)."""
    wheel = CrankWheel(SENSORS)
    gen = [(a / 10.0, k) for a, kind, k, _ in wheel_angles(2) if kind == "tooth" and 0 < a <= 7200]
    gen_plant = sorted(zip(wheel.tooth_deg + 0.0, wheel.tooth_id))
    got = sorted((a % 720.0, k) for a, k in gen)
    assert np.allclose([a for a, _ in got], [a for a, _ in gen_plant]) and [k for _, k in got] == [
        int(k) for _, k in gen_plant]
    assert SENSORS.cam_edge_deg == pytest.approx(CAM_DEG10 / 10.0)
    assert CAL["cam_tooth"] == 41
    # control points: cycle angles 60..660 deg are teeth 17, 37, 57 of each revolution
    ctrl = sorted((rev, k) for a, kind, k, rev in wheel_angles(1) if kind == "tooth"
                  and (a % 7200 - 600) % 1200 == 0)
    assert ctrl == [(0, 17), (0, 37), (0, 57), (1, 17), (1, 37), (1, 57)]


@pytest.mark.parametrize("rpm", [600.0, 1500.0])
def test_clean_edges(firmware, rpm):
    ffi, lib = firmware
    check_clean_run(ffi, lib, rpm)


def test_first_edge_and_age(firmware):
    ffi, lib = firmware
    c = new_decoder(ffi, lib)
    assert lib.dg_crank_age_us(c, 1234) == 0
    assert lib.dg_crank_tooth(c, 1000) == lib.DG_CRANK_EV_TOOTH
    assert c.have_edge == 1 and c.synced == 0 and c.edges == 1 and c.status == 0
    assert lib.dg_crank_age_us(c, 1500) == 500
    assert lib.dg_crank_age_us(c, 999) == WRAP - 1  # modulo 2^32


def test_ramping_speed(firmware):
    """Acceleration 600 -> 1500 r/min over 6 cycles: no faults, right teeth, h_us equals the
    measured time of the last 120 deg."""
    ffi, lib = firmware
    seq = edges(rpm=600.0, rpm_end=1500.0, cycles=6)
    c, log = drive(ffi, lib, seq)
    assert c.status == 0 and c.synced == 1 and c.phase_known == 1
    ctrl = [(i, s["h_us"]) for i, (e, ev, s) in enumerate(log) if ev is not None and ev & lib.DG_CRANK_EV_CONTROL]
    assert len(ctrl) == len(expected_controls(seq, after=sync_index(lib, log)))
    pts = [i for i, (e, _, _) in enumerate(log) if e.kind == "tooth" and e.angle_deg10 in CTRL_ANGLES_DEG10]
    for i, h in ctrl:
        j = pts[pts.index(i) - 1]
        assert h == seq[i].t_us - seq[j].t_us
        assert abs(h - (seq[i].t_true_us - seq[j].t_true_us)) <= 1.0


@pytest.mark.parametrize("jitter_us", [2.0, 20.0])
@pytest.mark.parametrize("rpm", [600.0, 1500.0])
def test_noisy_edges(firmware, rpm, jitter_us):
    ffi, lib = firmware
    seq = edges(rpm=rpm, cycles=6, jitter_us=jitter_us, seed=11)
    c, log = drive(ffi, lib, seq)
    assert c.synced == 1 and c.phase_known == 1
    assert c.sync_losses == 0 and c.rejected == 0 and c.status == 0
    i_sync = sync_index(lib, log)
    assert all(s["tooth"] == e.tooth for e, _, s in log[i_sync:] if e.kind == "tooth")
    got = controls(lib, log)
    assert [(a, k) for a, k, _ in got] == [(e.angle_deg10, e.tooth) for e in expected_controls(seq, i_sync)]
    h_true = 120.0 / (6.0 * rpm) * 1e6
    assert all(abs(h - h_true) <= 8.0 * jitter_us + 1.0 for _, _, h in got)


@pytest.mark.parametrize("frac", [0.1, 0.5, 0.7])
def test_spurious_edge_rejected(firmware, frac):
    ffi, lib = firmware
    check_spurious_edge(ffi, lib, frac)


@pytest.mark.parametrize("lost", [25, 37])
def test_one_missing_tooth(firmware, lost):
    """Tooth `lost` of rev 1, cycle 1 never comes: the count stays right. When the lost tooth is a
    control point, it is timed by interpolation across the skip and reported on the next edge
    (one tooth late), with h(k) still the true 120 deg time."""
    ffi, lib = firmware
    lost_abs = FIRST_DEG10 + lost * PITCH_DEG10 + 3600 + 7200  # rev 1 of cycle 1
    pos = remove(wheel_angles(4), lambda p: p[0] == lost_abs)
    seq = edges(rpm=1200.0, cycles=3, pos=pos)
    c, log = drive(ffi, lib, seq)
    assert c.status == lib.DG_FAULT_TOOTH_TIME
    assert c.sync_losses == 0 and c.rejected == 0 and c.synced == 1 and c.phase_known == 1
    i_sync = sync_index(lib, log)
    assert all(s["tooth"] == e.tooth and s["angle_deg10"] == e.angle_deg10
               for e, _, s in log[i_sync:] if e.kind == "tooth" and e.abs_deg10 > 7200)
    i_after = next(i for i, (e, _, _) in enumerate(log) if e.abs_deg10 == lost_abs + PITCH_DEG10)
    assert log[i_after][2]["status"] == lib.DG_FAULT_TOOTH_TIME and log[i_after - 1][2]["status"] == 0
    late = (FIRST_DEG10 + 38 * PITCH_DEG10 + 3600, 38)  # the lost control point, reported on tooth 38
    exp = [(e.abs_deg10, (e.angle_deg10, e.tooth)) for e in expected_controls(seq, i_sync)]
    if lost == 37:
        exp.append((lost_abs + PITCH_DEG10, late))
    exp = [v for _, v in sorted(exp)]
    got = controls(lib, log)
    assert [(a, k) for a, k, _ in got] == exp
    assert all(abs(h - 1e6 / 60.0) <= 1.0 for _, _, h in got)


def test_timer_wrap(firmware):
    ffi, lib = firmware
    check_wrap(ffi, lib)


@pytest.mark.parametrize("jump", [10, -10])
def test_gap_at_wrong_place(firmware, jump):
    """The wheel jumps by `jump` teeth after tooth 30 of rev 0 in cycle 1 (teeth skipped, or seen
    again), at an even pitch: the gap then comes at the wrong count (jump > 0) or is missing
    (jump < 0). One sync loss, then the decoder resynchronises on the next gap. The edge that fits no
    position is held for the next one to tell noise from the wheel (dg_crank_track.c, T9): the gap at
    count 47 is confirmed by tooth 1 after it (the resync is declared there); teeth where the gap is
    due are held up to two, the third drops the sync."""
    ffi, lib = firmware
    clean = wheel_angles(5)
    j = next(n for n, p in enumerate(clean) if p[1] == "tooth" and p[2] == 30 and p[3] == 0 and p[0] > 7200)
    if jump > 0:
        tail = clean[j + 1 + jump:]
    else:
        tail = clean[j + 1 + jump:]  # teeth 21..30 again, then the rest
    shift = -jump * PITCH_DEG10  # time angle = true angle + shift: an even pitch across the jump
    pos = clean[:j + 1] + [(a + shift, kind, k, rev, a) for a, kind, k, rev in tail]
    seq = edges(rpm=1000.0, cycles=4, pos=pos)
    c, log = drive(ffi, lib, seq)
    assert c.sync_losses == 1 and c.status & lib.DG_FAULT_SYNC_LOSS
    assert c.status & lib.DG_FAULT_CAM == 0
    i_loss = next(i for i, (_, _, s) in enumerate(log) if s["sync_losses"] == 1)
    e_loss, ev_loss, s_loss = log[i_loss]
    if jump > 0:  # the gap came at count 57 - 10 = 47: held, tooth 1 confirms it, resync on it
        assert e_loss.tooth == 1 and ev_loss & lib.DG_CRANK_EV_SYNC
        assert log[i_loss - 1][0].tooth == 0 and log[i_loss - 1][1] == lib.DG_CRANK_EV_REJECTED
        assert s_loss["synced"] == 1 and s_loss["tooth"] == 1 and s_loss["phase_known"] == 0
        i_resync = i_loss
    else:  # count 57 came 10 teeth early: 48 and 49 held where the gap was due, 50 drops the sync
        assert e_loss.tooth == 50 and s_loss["synced"] == 0 and s_loss["phase_known"] == 0
        assert [log[i_loss - k][1] for k in (1, 2)] == [lib.DG_CRANK_EV_REJECTED] * 2
        i_resync = next(i for i, (_, ev, _) in enumerate(log) if i > i_loss and ev & lib.DG_CRANK_EV_SYNC)
        assert log[i_resync][0].tooth == 0
    assert s_loss["have_ctrl"] == 0
    for e, ev, s in log[i_resync:]:
        assert s["synced"] == 1 and s["sync_losses"] == 1
        if e.kind == "tooth":
            assert s["tooth"] == e.tooth
    got = [(a, k) for a, k, _ in controls(lib, log[i_resync:])]
    assert got == [(e.angle_deg10, e.tooth) for e in expected_controls(seq, i_resync)]
    assert all(abs(h - 1e6 / 50.0) <= 1.0 for _, _, h in controls(lib, log[i_resync:]))
    # the phase comes back with the next cam edge, and the angles are right again
    i_cam = next(i for i, (e, _, _) in enumerate(log) if i > i_resync and e.kind == "cam")
    assert all(s["phase_known"] == 1 and s["angle_deg10"] == e.angle_deg10
               for e, _, s in log[i_cam + 1:] if e.kind == "tooth")


def test_cam_at_wrong_tooth(firmware):
    """The second cam edge comes at 650 deg (after tooth 35 of rev 1): CAM fault, the counted phase
    kept (it more likely follows teeth lost just before it than a wrong count of revolutions); the
    third one, at the right tooth, agrees with it."""
    ffi, lib = firmware
    pos = [(a if not (kind == "cam" and 7200 < a < 14400) else a - 370, kind, k, rev)
           for a, kind, k, rev in wheel_angles(4)]
    pos.sort()
    seq = edges(rpm=1200.0, cycles=3, pos=pos)
    c, log = drive(ffi, lib, seq)
    cams = [i for i, (e, _, _) in enumerate(log) if e.kind == "cam"]
    assert log[cams[0]][2]["phase_known"] == 1 and log[cams[0]][2]["status"] == 0
    s = log[cams[1]][2]
    assert s["status"] == lib.DG_FAULT_CAM and s["phase_known"] == 1 and s["rev"] == 1 and s["tooth"] == 35
    assert s["synced"] == 1
    # the kept phase is the true one: every angle after the wrong cam edge is right
    assert all(st["angle_deg10"] == e.angle_deg10 for e, _, st in log[cams[1]:] if e.kind == "tooth")
    assert log[cams[2]][2]["phase_known"] == 1 and c.phase_known == 1
    assert c.status == lib.DG_FAULT_CAM and c.sync_losses == 0
    # control timing needs crank sync only: no control point lost
    i_sync = sync_index(lib, log)
    assert len(controls(lib, log)) == len(expected_controls(seq, i_sync))


def test_cam_missing(firmware):
    """No cam edge for two cycles: CAM fault once 2 * 58 + 4 = 120 teeth pass, the phase is kept
    by counting (angles stay right)."""
    ffi, lib = firmware
    pos = remove(wheel_angles(5), lambda p: p[1] == "cam" and 7200 < p[0] < 3 * 7200)
    seq = edges(rpm=1500.0, cycles=4, pos=pos)
    c, log = drive(ffi, lib, seq)
    i_cam = next(i for i, (e, _, _) in enumerate(log) if e.kind == "cam")
    after = [(e, s) for e, _, s in log[i_cam + 1:]]
    first_fault = next(n for n, (_, s) in enumerate(after) if s["status"])
    assert after[first_fault][1]["teeth_since_cam"] == 2 * EDGES_PER_REV + 5
    assert after[first_fault][1]["status"] == lib.DG_FAULT_CAM
    assert all(s["phase_known"] == 1 and s["angle_deg10"] == e.angle_deg10 and s["rev"] == e.rev
               for e, s in after if e.kind == "tooth")
    assert c.status == lib.DG_FAULT_CAM and c.sync_losses == 0 and c.rejected == 0


def test_engine_stop_and_restart(firmware):
    """A 1 s pause (> max_period_us) after running: sync dropped (not a sync loss), TOOTH_TIME;
    the restart at cranking speed (150 r/min) resynchronises on its first gap."""
    ffi, lib = firmware
    run1 = edges(rpm=600.0, cycles=2)
    c, log1 = drive(ffi, lib, run1)
    assert c.synced == 1 and c.status == 0
    t_restart = run1[-1].t_us + 1_000_000
    run2 = edges(rpm=150.0, cycles=2, start_deg=200.0, t0_us=t_restart)
    c, log2 = drive(ffi, lib, run2, c)
    first = next(n for n, (e, _, _) in enumerate(log2) if e.kind == "tooth")
    e, ev, s = log2[first]
    assert ev == lib.DG_CRANK_EV_TOOTH and s["synced"] == 0 and s["phase_known"] == 0
    assert s["have_ctrl"] == 0 and s["sync_losses"] == 0 and s["status"] == lib.DG_FAULT_TOOTH_TIME
    i_sync = sync_index(lib, log2)
    assert log2[i_sync][0].tooth == 0
    assert all(s["status"] == lib.DG_FAULT_TOOTH_TIME and s["rejected"] == 0 for _, _, s in log2)
    assert all(s["tooth"] == e.tooth for e, _, s in log2[i_sync:] if e.kind == "tooth")
    got = controls(lib, log2)
    assert [(a, k) for a, k, _ in got] == [(e.angle_deg10, e.tooth) for e in expected_controls(run2, i_sync)]
    assert all(abs(h - 1e6 * 120.0 / 900.0) <= 1.0 for _, _, h in got)
    assert c.sync_losses == 0 and c.phase_known == 1


def test_run_down_below_cranking_speed(firmware):
    """The engine runs down smoothly from 150 to 40 r/min: once a tooth period (per pitch, the
    gap counts three) exceeds max_period_us the engine counts as stopped: sync dropped at that edge
    and not regained, TOOTH_TIME, no sync loss counted."""
    ffi, lib = firmware
    seq = edges(rpm=150.0, rpm_end=40.0, cycles=2)
    c, log = drive(ffi, lib, seq)
    teeth = [n for n, e in enumerate(seq) if e.kind == "tooth"]
    pitches = [(seq[b].abs_deg10 - seq[a].abs_deg10) // PITCH_DEG10 for a, b in zip(teeth, teeth[1:])]
    per_pitch = [(seq[b].t_us - seq[a].t_us) / n for (a, b), n in zip(zip(teeth, teeth[1:]), pitches)]
    i_stop = next(teeth[m + 1] for m, p in enumerate(per_pitch) if p > CAL["max_period_us"])
    i_sync = sync_index(lib, log)
    assert i_sync < i_stop
    assert all(s["synced"] == 1 and s["status"] == 0 for _, _, s in log[i_sync:i_stop])
    e, ev, s = log[i_stop]
    assert ev == lib.DG_CRANK_EV_TOOTH and s["status"] == lib.DG_FAULT_TOOTH_TIME
    assert all(s["synced"] == 0 for _, _, s in log[i_stop:])
    assert c.sync_losses == 0 and c.rejected == 0


@pytest.mark.parametrize("start_deg", [0.5, 57.0, 63.0, 70.0, 75.0, 400.0])
def test_start_anywhere_no_fault(firmware, start_deg):
    """Whatever tooth the run starts at (just before or after the gap too), no fault: a first
    period measured across the gap is only provisional."""
    ffi, lib = firmware
    seq = edges(rpm=800.0, cycles=2, start_deg=start_deg)
    c, log = drive(ffi, lib, seq)
    assert c.status == 0 and c.synced == 1 and c.rejected == 0
    i_sync = sync_index(lib, log)
    assert log[i_sync][0].tooth == 0


@pytest.mark.parametrize("bad", [{"teeth": 0}, {"teeth": 7}, {"missing": 0}, {"missing": 59},
                                 {"ctrl_interval_deg10": 0}, {"max_period_us": 0}, {"cam_tooth": 58},
                                 {"min_period_us": 30_000}, {"teeth": 400},
                                 {"max_period_us": 2**20 + 1, "min_period_us": 100}])
def test_bad_calibration(firmware, bad):
    ffi, lib = firmware
    c = new_decoder(ffi, lib, **bad)
    assert c.status == lib.DG_FAULT_BAD_INPUT
    for t in (0, 100, 700, 1400, 2100):
        assert lib.dg_crank_tooth(c, t) == 0
        lib.dg_crank_cam(c, t)
    assert c.synced == 0 and c.status == lib.DG_FAULT_BAD_INPUT


def test_the_short_path_leaves_the_settled_fields_to_dg_crank_settle(firmware):
    """Plain teeth on the short path take only their time and period; tooth, edges,
    teeth_since_cam and angle_deg10 follow on dg_crank_settle (or on any other edge), exact."""
    ffi, lib = firmware
    seq = [e for e in edges(rpm=1200.0, cycles=2) if e.kind == "tooth"]
    c = new_decoder(ffi, lib)
    i_gap = None
    for i, e in enumerate(seq):
        ev = lib.dg_crank_tooth(c, e.t_us)
        if ev & lib.DG_CRANK_EV_SYNC:
            i_gap = i
        if i_gap is not None and e.tooth == 10:  # inside the run from the gap to tooth 17
            break
    assert i_gap is not None and seq[i].tooth == 10
    assert (c.tooth, c.edges, c.teeth_since_cam) == (0, i_gap + 1, 1)  # as the gap left them
    assert c.last_t_us == seq[i].t_us  # the short path took the time
    lib.dg_crank_settle(c)
    assert (c.tooth, c.edges, c.teeth_since_cam) == (10, i + 1, 11)
    assert c.angle_deg10 == (FIRST_DEG10 + PITCH_DEG10 * 10) % 7200  # phase unknown: as if rev 0
    lib.dg_crank_settle(c)  # idempotent
    assert (c.tooth, c.edges, c.teeth_since_cam) == (10, i + 1, 11)
    lib.dg_crank_settle(ffi.NULL)


def test_null_pointers(firmware):
    ffi, lib = firmware
    c = ffi.new("dg_crank_t *")
    lib.dg_crank_init(c, ffi.NULL)
    assert c.status == lib.DG_FAULT_BAD_INPUT
    lib.dg_crank_init(ffi.NULL, ffi.NULL)
    assert lib.dg_crank_tooth(ffi.NULL, 5) == 0
    lib.dg_crank_cam(ffi.NULL, 5)
    assert lib.dg_crank_age_us(ffi.NULL, 5) == 0


def check_invariants(lib, c, prev):
    lib.dg_crank_settle(c)
    assert c.tooth < EDGES_PER_REV
    assert c.rev in (0, 1)
    for flag in ("have_edge", "synced", "phase_known", "have_ctrl"):
        assert getattr(c, flag) in (0, 1)
    assert c.phase_known <= c.synced and c.have_ctrl <= c.synced
    assert c.angle_deg10 < 7200
    assert c.status & ~(lib.DG_FAULT_SYNC_LOSS | lib.DG_FAULT_TOOTH_TIME | lib.DG_FAULT_CAM) == 0
    assert c.status & prev["status"] == prev["status"]  # sticky
    assert c.rejected >= prev["rejected"] and c.sync_losses >= prev["sync_losses"]
    if not c.synced:
        assert c.tooth in (0, 1)


_u32 = st.integers(min_value=0, max_value=WRAP - 1)
_events = st.lists(st.tuples(st.sampled_from(["tooth", "tooth", "tooth", "cam"]),
                             st.one_of(_u32, st.sampled_from([0, 1, WRAP - 1]))), max_size=120)
# nearly regular edges: periods around a tooth period with gaps, doubles, bounces and stops
_periods = st.lists(st.tuples(st.sampled_from(["tooth"] * 6 + ["cam"]),
                              st.one_of(st.integers(0, 3000), st.sampled_from([1000, 1000, 3000, 2000, 500]),
                                        st.integers(0, 100_000))), max_size=300)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(events=_events)
def test_property_arbitrary_timestamps(firmware, events):
    ffi, lib = firmware
    c = new_decoder(ffi, lib)
    prev = snapshot(lib, c)
    for kind, t in events:
        if kind == "tooth":
            ev = lib.dg_crank_tooth(c, t)
            assert ev in (lib.DG_CRANK_EV_REJECTED,) or ev & lib.DG_CRANK_EV_TOOTH
        else:
            lib.dg_crank_cam(c, t)
        check_invariants(lib, c, prev)
        prev = snapshot(lib, c)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(events=_periods, t0=_u32)
def test_property_near_regular_edges(firmware, events, t0):
    ffi, lib = firmware
    c = new_decoder(ffi, lib, min_period_us=0)
    prev = snapshot(lib, c)
    t = t0
    for kind, dt in events:
        t = (t + dt) % WRAP
        if kind == "tooth":
            ev = lib.dg_crank_tooth(c, t)
            if ev & lib.DG_CRANK_EV_CONTROL:
                assert c.h_us > 0
        else:
            lib.dg_crank_cam(c, t)
        check_invariants(lib, c, prev)
        prev = snapshot(lib, c)


# --- the sanitizer build -----------------------------------------------------------------------------

def _libasan() -> str:
    import os

    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        return ""
    out = subprocess.run([cc, "-print-file-name=libasan.so"], capture_output=True, text=True).stdout.strip()
    return out if os.path.isabs(out) else ""


def test_sanitize_build_cases_1_3_5():
    """Cases 1 (clean), 3 (spurious edge) and 5 (timer wrap) on the -fsanitize=address,undefined
    build, in a subprocess with libasan preloaded; any finding aborts it."""
    if not _libasan():
        pytest.skip("libasan not found (gcc -print-file-name=libasan.so gives no path): install libasan")
    import hil.host.build

    here = Path(__file__).resolve()
    code = textwrap.dedent(f"""
        import importlib.util, sys
        from hil.host.build import load
        m = load("sanitize")
        spec = importlib.util.spec_from_file_location("crank_cases", {str(here)!r})
        t = importlib.util.module_from_spec(spec)
        sys.modules["crank_cases"] = t
        spec.loader.exec_module(t)
        for rpm in (600.0, 1500.0):
            t.check_clean_run(m.ffi, m.lib, rpm)
        for frac in (0.1, 0.5, 0.7):
            t.check_spurious_edge(m.ffi, m.lib, frac)
        t.check_wrap(m.ffi, m.lib)
        print("sanitize ok")
    """)
    proc = subprocess.run([sys.executable, "-c", code], env=hil.host.build.sanitizer_env(),
                          cwd=str(hil.host.build.ROOT), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "sanitize ok" in proc.stdout


# --- the short paths against the full classification ----------------------------------------------

COMPARED = STATE_FIELDS + ("last_period_us", "have_edge", "have_ctrl", "last_ctrl_t_us")


@pytest.mark.parametrize("seed", range(6))
def test_the_short_paths_change_nothing_but_the_cost(firmware, seed):
    """The release decoder (short paths for plain teeth, control points, the expected gap and the
    search) against the same decoder built with every edge fully classified: the same events and,
    settled, the same state after every edge of long random runs (speed changes, jitter, lost,
    doubled and extra teeth, stops, lost frames told, cam edges; other wheels too)."""
    import random

    from hil.host.build import load

    ffi, lib = firmware
    ref = load("reference")
    rng = random.Random(seed)
    for trial in range(40):
        cal = dict(CAL)
        if trial % 3 == 2:
            teeth = rng.choice([12, 24, 36, 120, 360])
            cal.update(teeth=teeth, missing=rng.choice([1, 2, 3]), first_tooth_deg10=rng.randrange(7200),
                       ctrl_phase_deg10=rng.randrange(7200), ctrl_interval_deg10=rng.choice([600, 1200, 2400]))
            cal["cam_tooth"] = rng.randrange(teeth - cal["missing"])
        a, b = ffi.new("dg_crank_t *"), ref.ffi.new("dg_crank_t *")
        lib.dg_crank_init(a, ffi.new("dg_crank_cal_t *", cal))
        ref.lib.dg_crank_init(b, ref.ffi.new("dg_crank_cal_t *", cal))
        t, period, pos = rng.randrange(2**32), rng.choice([150, 400, 1500, 6000, 19_500, 21_000]), 0
        p_cam = rng.choice([0.02, 0.004, 0.0])  # rare or no cam edges: the watchdog's limit
        for _ in range(rng.randrange(100, 700)):
            r = rng.random()
            if r < p_cam:
                lib.dg_crank_cam(a, t)
                ref.lib.dg_crank_cam(b, t)
            elif r < p_cam + 0.01:
                n = rng.randrange(0, 4)
                lib.dg_crank_lost(a, n)
                ref.lib.dg_crank_lost(b, n)
            else:
                pos = (pos + 1) % cal["teeth"]
                mult = 1
                if pos >= cal["teeth"] - cal["missing"]:
                    mult, pos = cal["missing"] + 1, 0
                period = max(60, int(period * rng.uniform(0.98, 1.02)))
                dt = int(period * mult * rng.uniform(0.99, 1.01))
                r2 = rng.random()
                dt = rng.randrange(0, 3 * period) if r2 < 0.02 else (dt * 2 if r2 < 0.035 else dt)
                dt = rng.randrange(2**32) if r2 > 0.997 else dt
                t = (t + dt) % 2**32
                assert lib.dg_crank_tooth(a, t) == ref.lib.dg_crank_tooth(b, t)
            lib.dg_crank_settle(a)
            assert [int(getattr(a, f)) for f in COMPARED] == [int(getattr(b, f)) for f in COMPARED]


@pytest.mark.parametrize("phase, interval", [(605, 1200), (0, 7200), (55, 3600)])
def test_the_short_paths_on_a_wheel_with_long_stretches_without_a_control_point(firmware, phase, interval):
    """A 360-tooth wheel whose control points are more than 254 positions apart, or that has none
    (a phase between teeth): ctrl_dist counts only up to 254, and the short path must not invent a
    control point beyond that (a review found it did). Steady teeth and the gap, several cycles."""
    from hil.host.build import load

    ffi, lib = firmware
    ref = load("reference")
    cal = dict(CAL, teeth=360, missing=2, first_tooth_deg10=0, cam_tooth=100, ctrl_phase_deg10=phase,
               ctrl_interval_deg10=interval)
    a, b = ffi.new("dg_crank_t *"), ref.ffi.new("dg_crank_t *")
    lib.dg_crank_init(a, ffi.new("dg_crank_cal_t *", cal))
    ref.lib.dg_crank_init(b, ref.ffi.new("dg_crank_cal_t *", cal))
    t, events = 1000, 0
    for k in range(6 * 358):
        t += 3 * 200 if k % 358 == 0 else 200
        ev = lib.dg_crank_tooth(a, t)
        assert ev == ref.lib.dg_crank_tooth(b, t)
        events += bool(ev & lib.DG_CRANK_EV_CONTROL)
        lib.dg_crank_settle(a)
        assert [int(getattr(a, f)) for f in COMPARED] == [int(getattr(b, f)) for f in COMPARED]
    assert (events == 0) == (phase % 10 != 0)  # a phase between teeth: no control point at all


def test_the_short_paths_keep_the_limits_at_the_slowest_plausible_speed(firmware):
    """Synced, then teeth just inside max_period_us with the gap just beyond 3 x max_period_us (a
    stop, for the full classification), or teeth just beyond it: the short paths see what it sees."""
    from hil.host.build import load

    ffi, lib = firmware
    ref = load("reference")
    for tooth_us, gap_factor in ((19_950, 3.02), (19_950, 2.98), (20_010, 3.0), (60, 3.0)):
        a, b = ffi.new("dg_crank_t *"), ref.ffi.new("dg_crank_t *")
        lib.dg_crank_init(a, ffi.new("dg_crank_cal_t *", CAL))
        ref.lib.dg_crank_init(b, ref.ffi.new("dg_crank_cal_t *", CAL))
        t = 5
        for k in range(5 * (TEETH - MISSING)):
            pos = k % (TEETH - MISSING)
            per = 15_000 if k < 2 * (TEETH - MISSING) else tooth_us  # synced at 67 r/min first
            t += int(per * gap_factor) if pos == 0 else per
            assert lib.dg_crank_tooth(a, t) == ref.lib.dg_crank_tooth(b, t)
            lib.dg_crank_settle(a)
            assert [int(getattr(a, f)) for f in COMPARED] == [int(getattr(b, f)) for f in COMPARED]
