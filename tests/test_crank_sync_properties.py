"""The crank decoder's search for the gap under lost and extra edges (firmware/src/dg_crank.c).

The decoder must not confirm a period reference that the wheel does not have (a multiple or a
fraction of the tooth period, after lost or extra edges), must not govern on one, must get to sync
in bounded time or say that it did not, and must recover by itself once the edges are clean.
The edges come from the generator and calibration of tests/test_firmware_crank.py (CAL: the
wheel of plant/engine.toml).
"""

from __future__ import annotations

import pytest

from test_firmware_crank import CAL, EDGES_PER_REV, controls, drive, edges, expected_controls

RPM_LOCK = 1200.0


@pytest.fixture(scope="module", params=["release", "reference"])
def build(request):
    from hil.ecu_build import load

    mod = load(request.param)
    return mod.ffi, mod.lib


def teeth_of(seq):
    return [e for e in seq if e.kind == "tooth"]


@pytest.mark.parametrize("lost", [(1, 3), (2, 4), (0, 2)])
def test_edges_lost_at_power_up_do_not_lock_the_decoder_on_a_multiple_of_the_period(build, lost):
    """The bench's stall (sil --loss 0.1 --seed 9): a fresh decoder at a constant 1200 r/min whose
    1st and 3rd edges after the first one are lost (lost=(1, 3): the second and fourth tooth edges)
    confirmed a reference of twice the tooth period, then rejected every other tooth for ever and
    never found the gap, without SYNC_LOSS. Now it synchronises at the right tooth within two
    revolutions, and every control event after that is a true control point with the true h(k)."""
    ffi, lib = build
    seq = edges(rpm=RPM_LOCK, cycles=4)
    real = teeth_of(seq)
    gone = {id(real[k]) for k in lost}
    seq = [e for e in seq if id(e) not in gone]
    c, log = drive(ffi, lib, seq)
    i_sync = next((i for i, (_, ev, _) in enumerate(log) if ev is not None and ev & lib.DG_CRANK_EV_SYNC), None)
    assert i_sync is not None, f"no sync in {len(log)} edges: reference {c.last_period_us} us, {c.rejected} rejected"
    e_sync = log[i_sync][0]
    assert e_sync.tooth == 0
    assert e_sync.abs_deg10 - real[0].abs_deg10 <= 2 * 3600
    assert all(s["synced"] == 1 and s["tooth"] == e.tooth for e, _, s in log[i_sync:] if e.kind == "tooth")
    got = controls(lib, log)
    assert [(a, k) for a, k, _ in got] == [(e.angle_deg10, e.tooth) for e in expected_controls(seq, i_sync)]
    assert len(got) >= 15
    h_true = 120.0 / (6.0 * RPM_LOCK) * 1e6
    assert all(abs(h - h_true) <= 1.0 for _, _, h in got)
    assert c.synced == 1 and c.phase_known == 1
    assert log[-1][2]["edges"] > 3 * EDGES_PER_REV
