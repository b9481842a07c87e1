"""The crank decoder's search for the gap under lost and extra edges (firmware/src/dg_crank.c).

The decoder must not confirm a period reference that the wheel does not have (a multiple or a
fraction of the tooth period, after lost or extra edges), must not govern on one, must get to sync
in bounded time or say that it did not, and must recover by itself once the edges are clean.
The edges come from the generator and calibration of tests/support/wheel.py (CAL: the wheel of
plant/engine.toml).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.firmware.test_crank import controls, expected_controls, snapshot
from tests.support.wheel import CAL, CTRL_ANGLES_DEG10, EDGES_PER_REV, WRAP, Edge, edges

RPM_LOCK = 1200.0


@pytest.fixture(scope="module", params=["release", "reference"])
def build(request):
    from hil.host.build import load

    mod = load(request.param)
    return mod.ffi, mod.lib


def teeth_of(seq):
    return [e for e in seq if e.kind == "tooth"]


def first_visible_gap(fed):
    """Index of the first tooth-0 edge a clean search can sync on: the 3rd edge or later (one edge,
    a provisional period, a confirming one), right after teeth 56 and 57 of the same revolution."""
    return next(g for g in range(3, len(fed)) if fed[g].tooth == 0 and fed[g - 1].tooth == EDGES_PER_REV - 1
                and fed[g - 2].tooth == EDGES_PER_REV - 2 and fed[g].abs_deg10 - fed[g - 2].abs_deg10 == 4 * 60)


@pytest.mark.parametrize("told", [False, True])
@pytest.mark.parametrize("lost", [(1, 3), (2, 4), (0, 2)])
def test_edges_lost_at_power_up_do_not_lock_the_decoder_on_a_multiple_of_the_period(build, lost, told):
    """The bench's stall (sil --loss 0.1 --seed 9): a fresh decoder at a constant 1200 r/min whose
    1st and 3rd edges after the first one are lost (lost=(1, 3): the second and fourth tooth edges)
    confirmed a reference of twice the tooth period, then rejected every other tooth for ever and
    never found the gap, without SYNC_LOSS (TOOTH_TIME only, from the rejected teeth). On the bench
    the losses are told (the frames' tooth count, dg_crank_lost) and the search did not use that;
    here both, silent and told. Now it synchronises at the right tooth within two revolutions, and
    every control event after that is a true control point with the true h(k)."""
    ffi, lib = build
    seq = edges(rpm=RPM_LOCK, cycles=4)
    gone = {id(e) for e in (teeth_of(seq)[k] for k in lost)}
    c = ffi.new("dg_crank_t *")
    lib.dg_crank_init(c, ffi.new("dg_crank_cal_t *", CAL))
    log, n_lost = [], 0
    for e in seq:
        if id(e) in gone:
            n_lost += 1
            continue
        if e.kind == "tooth":
            if told and n_lost:
                lib.dg_crank_lost(c, n_lost)  # before the next edge, as dg_comm does
            n_lost = 0
            ev = int(lib.dg_crank_tooth(c, e.t_us))
        else:
            lib.dg_crank_cam(c, e.t_us)
            ev = None
        log.append((e, ev, snapshot(lib, c)))
    seq = [e for e in seq if id(e) not in gone]
    i_sync = next((i for i, (_, ev, _) in enumerate(log) if ev is not None and ev & lib.DG_CRANK_EV_SYNC), None)
    assert i_sync is not None, f"no sync in {len(log)} edges: reference {c.last_period_us} us, {c.rejected} rejected"
    e_sync = log[i_sync][0]
    assert e_sync.tooth == 0
    assert e_sync.abs_deg10 - seq[0].abs_deg10 <= 2 * 3600
    assert all(s["synced"] == 1 and s["tooth"] == e.tooth for e, _, s in log[i_sync:] if e.kind == "tooth")
    got = controls(lib, log)
    assert [(a, k) for a, k, _ in got] == [(e.angle_deg10, e.tooth) for e in expected_controls(seq, i_sync)]
    assert len(got) >= 15
    h_true = 120.0 / (6.0 * RPM_LOCK) * 1e6
    assert all(abs(h - h_true) <= 1.0 for _, _, h in got)
    assert c.synced == 1 and c.phase_known == 1
    assert log[-1][2]["edges"] > 3 * EDGES_PER_REV


# --- power-up under faults, then clean edges: the properties --------------------------------------

SYNC_LIMIT = 2 * EDGES_PER_REV + 4  # the decoder's sync_limit for this wheel (dg_crank_init)
REV10 = 3600
# examples per build; DG_CRANK_EXAMPLES=3000 for a longer run
PROPERTY_EXAMPLES = int(os.environ.get("DG_CRANK_EXAMPLES", "300"))


@dataclass
class Fed:
    """One input to the decoder: a real edge (tooth or cam) or an extra tooth edge."""

    edge: Edge
    real: bool
    lost_before: int = 0  # real tooth edges lost since the last tooth edge fed
    lost_ctrl_before: bool = False  # one of them was a control point


def faulty_stream(seq, faults_from, faults_revs, lost, extra):
    """The edges of `seq` with faults in `faults_revs` revolutions' worth of real tooth edges from
    the `faults_from`-th on: lost[r] and extra[r] are the positions (0..EDGES_PER_REV-1, within
    revolution r of the faults) of the lost edges and of the real edges after which an extra edge
    comes (with the fraction of the way to the next real edge). Returns (fed, index of the first fed
    real tooth edge after the last fault, 0 without faults)."""
    out = []
    n_tooth = 0
    pending = 0
    pending_ctrl = False
    last_fault = -1
    teeth = [e for e in seq if e.kind == "tooth"]
    nxt = {id(a): b for a, b in zip(teeth, teeth[1:])}
    for e in seq:
        if e.kind != "tooth":
            out.append(Fed(e, True))
            continue
        r, k = divmod(n_tooth, EDGES_PER_REV)
        r -= faults_from
        n_tooth += 1
        if 0 <= r < faults_revs and k in lost[r]:
            pending += 1
            pending_ctrl = pending_ctrl or e.angle_deg10 in CTRL_ANGLES_DEG10
            last_fault = len(out)
            continue
        out.append(Fed(e, True, pending, pending_ctrl))
        pending, pending_ctrl = 0, False
        if 0 <= r < faults_revs and k in extra[r] and id(e) in nxt:
            b = nxt[id(e)]
            t = e.t_true_us + extra[r][k] * (b.t_true_us - e.t_true_us)
            t0 = (e.t_us - round(e.t_true_us)) % WRAP  # the run's timer offset (jitter aside)
            out.append(Fed(Edge("tooth", int(round(t0 + t)) % WRAP, -1), False))
            last_fault = len(out) - 1
    end = next((i for i in range(last_fault + 1, len(out)) if out[i].real and out[i].edge.kind == "tooth"), None)
    return out, (0 if last_fault < 0 else end)


def feed(ffi, lib, fed, *, told):
    """Drive a fresh decoder; `told`: lost edges are told with dg_crank_lost before the next edge (as
    the CAN frames' tooth count does), else they are silent. Returns [(events, state)] per fed edge."""
    c = ffi.new("dg_crank_t *")
    lib.dg_crank_init(c, ffi.new("dg_crank_cal_t *", CAL))
    log = []
    for f in fed:
        if f.edge.kind == "tooth":
            if told and f.lost_before:
                lib.dg_crank_lost(c, f.lost_before)
            ev = int(lib.dg_crank_tooth(c, f.edge.t_us))
        else:
            lib.dg_crank_cam(c, f.edge.t_us)
            ev = None
        lib.dg_crank_settle(c)
        log.append((ev, {k: int(getattr(c, k)) for k in ("synced", "tooth", "h_us", "sync_losses", "status")}))
    return log


def check_sync_properties(lib, fed, log, i_end, *, jitter_us):
    """The properties of the search (see test_power_up_under_faults_then_clean_edges)."""
    teeth = [i for i, f in enumerate(fed) if f.edge.kind == "tooth" and f.real]
    right = {i: log[i][1]["synced"] == 1 and log[i][1]["tooth"] == fed[i].edge.tooth for i in teeth}
    a_end = fed[i_end].edge.abs_deg10
    last_loss_count = log[-1][1]["sync_losses"]

    # 1. synchronised at the right tooth within two revolutions after the faults stop, and it stays so
    i_ok = next(i for i in reversed(teeth) if not right[i]) if not all(right.values()) else -1
    i_ok = next(i for i in teeth if i > i_ok)
    assert fed[i_ok].edge.abs_deg10 <= a_end + 2 * REV10, (
        f"right from {(fed[i_ok].edge.abs_deg10 - a_end) / 10:.0f} deg after the faults stopped")
    assert fed[teeth[-1]].edge.abs_deg10 - a_end >= 3 * REV10  # and it stayed right for a revolution

    # 2. a wrong tooth count (synced at a wrong tooth, or a sync declared with a count that is wrong) is
    #    followed by a SYNC_LOSS: within a revolution after the faults stop, before the end of the run
    #    during them. (A gap at a wrong count that the edge after it confirms is a resync declared on
    #    that edge, tooth 1, with the count right: dg_crank_track.c, T9.)
    for i in teeth:
        ev, s = log[i]
        declared = ev & lib.DG_CRANK_EV_SYNC and (fed[i].edge.tooth != 0 or s["tooth"] != 0)
        wrong = (s["synced"] == 1 and not right[i]) or (declared and s["tooth"] != fed[i].edge.tooth)
        if wrong:
            later = [j for j in range(i + 1, len(log)) if log[j][1]["sync_losses"] > s["sync_losses"]]
            assert later, f"synced at a wrong tooth at edge {i} and never a SYNC_LOSS after it"
            if i >= i_end:
                assert fed[later[0]].edge.abs_deg10 <= fed[i].edge.abs_deg10 + REV10 + 3 * 60
    assert last_loss_count == log[max(i_ok, i_end)][1]["sync_losses"]  # none once right after the faults

    # 3. control events: while the count is right, only at a true control point (or on the edge after
    #    a lost one, which is timed by interpolation); once right after the faults, at every control
    #    point, with h(k) the true time of the last 120 deg when that interval had no fault in it
    t_true = {fed[i].edge.abs_deg10: fed[i].edge.t_true_us for i in teeth}
    for i in teeth:
        ev, s = log[i]
        if ev & lib.DG_CRANK_EV_CONTROL and right[i]:
            e = fed[i].edge
            assert e.angle_deg10 in CTRL_ANGLES_DEG10 or fed[i].lost_ctrl_before, f"control event at {e.angle_deg10}"
            if i > i_ok and e.abs_deg10 - 1200 > a_end:  # the interval began after the faults
                h_true = e.t_true_us - t_true[e.abs_deg10 - 1200]
                assert abs(s["h_us"] - h_true) <= 8.0 * jitter_us + 1.0
    i_from = max(i_ok, i_end)
    ctrl_after = [i for i in teeth if i > i_from and fed[i].edge.angle_deg10 in CTRL_ANGLES_DEG10]
    got = [i for i in teeth if i > i_from and log[i][0] & lib.DG_CRANK_EV_CONTROL]
    assert got in (ctrl_after, ctrl_after[1:])  # the first one only arms after a (re)sync
    return i_ok


def _fault_sets(max_n):
    return st.lists(st.tuples(st.integers(0, EDGES_PER_REV - 1), st.floats(0.02, 0.98)), max_size=max_n)


@st.composite
def scenarios(draw):
    rpm = draw(st.floats(100.0, 1650.0))
    rpm_end = min(1650.0, max(100.0, rpm * draw(st.sampled_from([1.0, 1.0, 0.95, 1.05]))))
    start_deg = draw(st.integers(0, 7199)) / 10.0
    faults_from = draw(st.sampled_from([0, 0, 1, 2]))  # from power-up, or once running
    faults_revs = draw(st.integers(0, 3))
    lost, extra = [], []
    for _ in range(faults_revs):
        lost.append(set(k for k, _ in draw(_fault_sets(3))))
        extra.append(dict(draw(_fault_sets(3))))
    return dict(rpm=rpm, rpm_end=rpm_end, start_deg=start_deg, faults_from=faults_from, faults_revs=faults_revs,
                lost=lost, extra=extra,
                told=draw(st.booleans()), jitter_us=draw(st.sampled_from([0.0, 2.0])),
                t0=draw(st.integers(0, WRAP - 1)), seed=draw(st.integers(0, 2**16)))


def make_run(sc):
    revs = sc["faults_from"] + sc["faults_revs"] + 4  # two revolutions to recover, one to stay right, a margin
    seq = edges(rpm=sc["rpm"], rpm_end=sc["rpm_end"], cycles=revs // 2 + 2, start_deg=sc["start_deg"],
                t0_us=sc["t0"], jitter_us=sc["jitter_us"], seed=sc["seed"])
    return faulty_stream(seq, sc["faults_from"], sc["faults_revs"], sc["lost"], sc["extra"])


@settings(max_examples=PROPERTY_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sc=scenarios())
def test_power_up_under_faults_then_clean_edges(build, sc):
    """From power-up at any speed of the catalog's range (constant, or ramping by 5 %), timer offset
    and crank angle, with up to 3 lost and 3 extra edges (at any time between two real teeth) per
    revolution, lost ones silent or told (as the CAN tooth count tells them), in a window of 0..3
    revolutions from power-up or from the 2nd or 3rd revolution (then the decoder is synced when
    the faults come), then clean edges: the decoder is synchronised at the right tooth within
    two revolutions after the faults stop and stays so; a wrong count is always followed by a
    SYNC_LOSS (within a revolution once the faults stopped); control events, while the count is right,
    come only at true control points, and at every one once right after the faults, with the true
    h(k) when no fault lay in the interval."""
    ffi, lib = build
    fed, i_end = make_run(sc)
    log = feed(ffi, lib, fed, told=sc["told"])
    check_sync_properties(lib, fed, log, i_end, jitter_us=sc["jitter_us"])


COMPARED = ("tooth", "synced", "phase_known", "rev", "have_ctrl", "h_us", "angle_deg10", "teeth_since_cam",
            "status", "rejected", "sync_losses", "edges", "last_t_us", "last_period_us", "last_ctrl_t_us")


@settings(max_examples=PROPERTY_EXAMPLES, deadline=None)
@given(sc=scenarios())
def test_the_short_paths_change_nothing_in_the_search(sc):
    """The release build against the reference build (every edge fully classified) on the streams of
    the property test: the same events and, settled, the same state after every edge (the search's
    time is counted down by the short path's runs through dg_crank_settle)."""
    from hil.host.build import load

    rel, ref = load("release"), load("reference")
    fed, _ = make_run(sc)
    a, b = rel.ffi.new("dg_crank_t *"), ref.ffi.new("dg_crank_t *")
    rel.lib.dg_crank_init(a, rel.ffi.new("dg_crank_cal_t *", CAL))
    ref.lib.dg_crank_init(b, ref.ffi.new("dg_crank_cal_t *", CAL))
    for f in fed:
        if f.edge.kind == "tooth":
            if sc["told"] and f.lost_before:
                rel.lib.dg_crank_lost(a, f.lost_before)
                ref.lib.dg_crank_lost(b, f.lost_before)
            assert rel.lib.dg_crank_tooth(a, f.edge.t_us) == ref.lib.dg_crank_tooth(b, f.edge.t_us)
        else:
            rel.lib.dg_crank_cam(a, f.edge.t_us)
            ref.lib.dg_crank_cam(b, f.edge.t_us)
        rel.lib.dg_crank_settle(a)
        assert [int(getattr(a, k)) for k in COMPARED] == [int(getattr(b, k)) for k in COMPARED]


# --- the rules, one at a time ----------------------------------------------------------------------

def run_teeth(ffi, lib, times, c=None, *, lost=None):
    """Feed tooth edges at `times` (lost: {index: n} tells n lost edges before times[index])."""
    if c is None:
        c = ffi.new("dg_crank_t *")
        lib.dg_crank_init(c, ffi.new("dg_crank_cal_t *", CAL))
    out = []
    for i, t in enumerate(times):
        if lost and i in lost:
            lib.dg_crank_lost(c, lost[i])
        ev = int(lib.dg_crank_tooth(c, t % WRAP))
        lib.dg_crank_settle(c)
        out.append((ev, int(c.synced), int(c.tooth), int(c.sync_losses), int(c.status)))
    return c, out


@pytest.mark.parametrize("rpm", [100.0, 600.0, 1650.0])
def test_a_clean_start_syncs_within_a_revolution_from_any_tooth_without_a_fault(build, rpm):
    """From every tooth (just before and after the gap too) and at the ends of the speed range: sync
    at the right tooth on the first gap it can see (see first_visible_gap: a search from tooth 56
    sees its first gap on a reference not yet confirmed, and takes the next), within 60 edges after
    the first one, never the timeout, no status bit (but TOOTH_TIME, as ever, for a search whose
    first period is a gap longer than max_period_us: from tooth 57 at 100 r/min here)."""
    ffi, lib = build
    for start10 in range(780 - 60 * 12, 780 + 3600 - 60 * 12, 60):
        seq = teeth_of(edges(rpm=rpm, cycles=2, start_deg=(start10 - 30) / 10.0))
        c, out = run_teeth(ffi, lib, [e.t_us for e in seq])
        i_sync = next(i for i, o in enumerate(out) if o[0] & lib.DG_CRANK_EV_SYNC)
        assert i_sync == first_visible_gap(seq) and i_sync <= 60
        assert all(o[1] == 1 and o[2] == e.tooth for o, e in zip(out[i_sync:], seq[i_sync:]))
        gap_too_long = seq[0].tooth == EDGES_PER_REV - 1 and seq[1].t_us - seq[0].t_us > CAL["max_period_us"]
        assert c.status == (lib.DG_FAULT_TOOTH_TIME if gap_too_long else 0)
        assert c.sync_losses == 0 and c.rejected == 0


def test_below_the_plausible_speed_it_is_too_slow_not_a_sync_loss(build):
    """Teeth a little longer than max_period_us (and the gap three of them): every edge is too slow,
    TOOTH_TIME, and a new search; never a sync, and never the search's timeout (a stop is no sync
    loss). Back at a plausible speed, sync on the first gap it can see."""
    ffi, lib = build
    t, times = 1000, []
    for k in range(5 * EDGES_PER_REV):
        t += 3 * 25_000 if k % EDGES_PER_REV == 0 else 25_000
        times.append(t)
    c, out = run_teeth(ffi, lib, times)
    assert all(o[1] == 0 and o[3] == 0 for o in out) and c.status == lib.DG_FAULT_TOOTH_TIME
    seq = teeth_of(edges(rpm=300.0, cycles=2, start_deg=100.0, t0_us=t + 20_000))
    c, out = run_teeth(ffi, lib, [e.t_us for e in seq], c)
    assert next(i for i, o in enumerate(out) if o[0] & lib.DG_CRANK_EV_SYNC) == first_visible_gap(seq)
    assert c.sync_losses == 0


def test_a_search_that_finds_no_gap_times_out_with_sync_loss_and_recovers(build):
    """Every other edge lost (silently) for five revolutions: the wheel looks like 29 teeth of twice
    the period and the gap never fits. After sync_limit = 2 * 58 + 4 = 120 edges of the search, the
    search times out: SYNC_LOSS, counted, and it starts again (every 120 edges while this goes on).
    Then clean edges: sync at the right tooth within two revolutions."""
    ffi, lib = build
    seq = teeth_of(edges(rpm=900.0, cycles=6))
    n_bad = 5 * EDGES_PER_REV
    fed = [e for i, e in enumerate(seq) if i >= n_bad or i % 2 == 0]
    i_clean = next(i for i, e in enumerate(fed) if seq.index(e) >= n_bad)
    c, out = run_teeth(ffi, lib, [e.t_us for e in fed])
    assert all(o[1] == 0 for o in out[:i_clean])
    losses = [i for i in range(1, i_clean) if out[i][3] > out[i - 1][3]]
    assert losses[0] == SYNC_LIMIT and out[SYNC_LIMIT][4] & lib.DG_FAULT_SYNC_LOSS
    assert all(b - a == SYNC_LIMIT for a, b in zip(losses, losses[1:])) and len(losses) == (i_clean - 1) // SYNC_LIMIT
    i_sync = next(i for i in range(i_clean, len(out)) if out[i][0] & lib.DG_CRANK_EV_SYNC)
    assert fed[i_sync].tooth == 0 and fed[i_sync].abs_deg10 - fed[i_clean].abs_deg10 <= 2 * 3600
    assert all(o[1] == 1 and o[2] == e.tooth for o, e in zip(out[i_sync:], fed[i_sync:]))
    assert c.sync_losses == len(losses)


@pytest.mark.parametrize("lost_at", [(1,), (1, 3), (2, 4, 5), (9, 10), (55,), (56, 57)])
def test_edges_told_lost_while_searching_are_accounted(build, lost_at):
    """Edges lost at power-up and told by dg_crank_lost (the CAN tooth count): the period after them
    spans n + 1 pitches (or more, when the gap was among them) and is only a provisional reference,
    p / (n + 1): no reference of a multiple of the period, sync at the right tooth on the first gap
    the search can see with a confirmed reference. TOOTH_TIME says that teeth were lost."""
    ffi, lib = build
    seq = teeth_of(edges(rpm=1200.0, cycles=2, start_deg=1.0))  # teeth 48.. of the last revolution first
    gone = set(lost_at)
    fed, told, n = [], {}, 0
    for i, e in enumerate(seq):
        if i in gone:
            n += 1
            continue
        if n:
            told[len(fed)] = n
        fed.append(e)
        n = 0
    c, out = run_teeth(ffi, lib, [e.t_us for e in fed], lost=told)
    i_sync = next(i for i, o in enumerate(out) if o[0] & lib.DG_CRANK_EV_SYNC)
    assert i_sync == first_visible_gap(fed)
    assert all(o[1] == 1 and o[2] == e.tooth for o, e in zip(out[i_sync:], fed[i_sync:]))
    assert c.rejected == 0 and c.sync_losses == 0 and c.status == lib.DG_FAULT_TOOTH_TIME


def test_a_reference_of_half_the_period_is_dropped(build):
    """Two extra edges halfway between the first teeth confirm a reference of half the tooth period;
    each real tooth then reads as one tooth missing. The second such edge in a row drops the
    reference, and the search syncs at the right tooth on the next gap."""
    ffi, lib = build
    seq = teeth_of(edges(rpm=700.0, cycles=2, start_deg=90.0))  # tooth 2 first
    half = (seq[1].t_us - seq[0].t_us) // 2
    times = [seq[0].t_us, seq[0].t_us + half, seq[1].t_us, seq[1].t_us + half] + [e.t_us for e in seq[2:]]
    truth = [seq[0], None, seq[1], None] + seq[2:]
    c, out = run_teeth(ffi, lib, times)
    assert out[2][2] == 1  # confirmed at half the period
    i_sync = next(i for i, o in enumerate(out) if o[0] & lib.DG_CRANK_EV_SYNC)
    assert truth[i_sync].tooth == 0 and truth[i_sync].abs_deg10 < seq[0].abs_deg10 + 3600
    assert all(o[1] == 1 and o[2] == e.tooth for o, e in zip(out[i_sync:], truth[i_sync:]))
    assert c.sync_losses == 0 and c.status == lib.DG_FAULT_TOOTH_TIME


def test_two_lost_teeth_that_look_like_the_gap_give_a_sync_that_the_next_gap_drops(build):
    """The limit of any decoder that counts teeth: two teeth lost in a row (silently) during the
    search are a period of three pitches, as the gap is, so the decoder syncs at a wrong tooth. The
    next gap then comes at the wrong count: held, confirmed by tooth 1 after it (dg_crank_track.c,
    T9), SYNC_LOSS, and the decoder resyncs on it at the right tooth, declared with tooth 1. (Told
    losses do not do this: see test_edges_told_lost_while_searching_are_accounted.)"""
    ffi, lib = build
    seq = teeth_of(edges(rpm=1000.0, cycles=3, start_deg=100.0))  # tooth 4 first
    fed = [e for e in seq if not (e.rev == 0 and e.tooth in (20, 21) and e.abs_deg10 < 7200)]
    c, out = run_teeth(ffi, lib, [e.t_us for e in fed])
    syncs = [i for i, o in enumerate(out) if o[0] & lib.DG_CRANK_EV_SYNC]
    assert fed[syncs[0]].tooth == 22  # the wrong tooth: indistinguishable from the gap
    assert fed[syncs[1]].tooth == 1 and out[syncs[1]][3] == 1 and out[syncs[1]][4] & lib.DG_FAULT_SYNC_LOSS
    assert fed[syncs[1] - 1].tooth == 0 and out[syncs[1] - 1][0] == lib.DG_CRANK_EV_REJECTED  # held
    assert all(o[1] == 1 and o[2] == e.tooth for o, e in zip(out[syncs[1]:], fed[syncs[1]:]))
    assert c.sync_losses == 1


def test_a_reference_of_a_third_of_the_period_syncs_wrong_and_is_dropped_with_sync_loss(build):
    """Two extra edges at a third and two thirds of the first interval confirm a reference of a third
    of the tooth period; every real tooth then reads as the gap: a sync at a wrong tooth. The next
    tooth, a gap at a wrong count, is held (dg_crank_track.c, T9); the one after it fits no position
    from the held edge or the count: SYNC_LOSS, the search starts over and syncs at the real gap
    (no control event before it: tooth 0 is none here, and the wrong sync only arms)."""
    ffi, lib = build
    seq = teeth_of(edges(rpm=800.0, cycles=2, start_deg=90.0))  # tooth 2 first
    third = (seq[1].t_us - seq[0].t_us) // 3
    times = [seq[0].t_us, seq[0].t_us + third, seq[0].t_us + 2 * third] + [e.t_us for e in seq[1:]]
    truth = [seq[0], None, None] + seq[1:]
    c, out = run_teeth(ffi, lib, times)
    assert out[2][2] == 1 and out[4][0] & lib.DG_CRANK_EV_SYNC and truth[4].tooth != 0  # synced wrong
    assert out[5][0] == lib.DG_CRANK_EV_REJECTED and out[5][1] == 1 and out[5][3] == 0  # held
    assert out[6][1] == 0 and out[6][3] == 1 and out[6][4] & lib.DG_FAULT_SYNC_LOSS  # dropped
    i_sync = next(i for i in range(7, len(out)) if out[i][0] & lib.DG_CRANK_EV_SYNC)
    assert truth[i_sync].tooth == 0 and i_sync < 7 + EDGES_PER_REV
    assert not any(o[0] & lib.DG_CRANK_EV_CONTROL for o in out[:i_sync])  # never governed on it
    assert all(o[1] == 1 and o[2] == e.tooth for o, e in zip(out[i_sync:], truth[i_sync:]))
    assert c.sync_losses == 1


def test_sanitize_build_search_rules_and_faulty_streams():
    """The rules above and 150 random fault streams of the property test (checked the same way) on
    the -fsanitize=address,undefined build, in a subprocess with libasan preloaded; any finding
    aborts it."""
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    import hil.host.build
    from tests.firmware.test_crank import _libasan

    if not _libasan():
        pytest.skip("libasan not found (gcc -print-file-name=libasan.so gives no path): install libasan")
    here = Path(__file__).resolve()
    code = textwrap.dedent(f"""
        import importlib.util, random, sys
        sys.path.insert(0, {str(here.parents[2])!r})
        from hil.host.build import load
        m = load("sanitize")
        spec = importlib.util.spec_from_file_location("sync_cases", {str(here)!r})
        t = importlib.util.module_from_spec(spec)
        sys.modules["sync_cases"] = t
        spec.loader.exec_module(t)
        b = (m.ffi, m.lib)
        for lost in ((1, 3), (2, 4)):
            for told in (False, True):
                t.test_edges_lost_at_power_up_do_not_lock_the_decoder_on_a_multiple_of_the_period(b, lost, told)
        t.test_a_search_that_finds_no_gap_times_out_with_sync_loss_and_recovers(b)
        t.test_edges_told_lost_while_searching_are_accounted(b, (2, 4, 5))
        t.test_a_reference_of_half_the_period_is_dropped(b)
        t.test_a_reference_of_a_third_of_the_period_syncs_wrong_and_is_dropped_with_sync_loss(b)
        t.test_below_the_plausible_speed_it_is_too_slow_not_a_sync_loss(b)
        rng = random.Random(5)
        for _ in range(150):
            n = t.EDGES_PER_REV
            revs = rng.randint(1, 3)
            sc = dict(rpm=rng.uniform(100.0, 1650.0), rpm_end=None, start_deg=rng.randrange(7200) / 10.0,
                      faults_from=rng.choice([0, 1]), faults_revs=revs,
                      lost=[set(rng.sample(range(n), rng.randint(0, 3))) for _ in range(revs)],
                      extra=[{{k: rng.uniform(0.02, 0.98) for k in rng.sample(range(n), rng.randint(0, 3))}}
                             for _ in range(revs)],
                      told=rng.random() < 0.5, jitter_us=2.0, t0=rng.randrange(2**32), seed=rng.randrange(2**16))
            sc["rpm_end"] = sc["rpm"]
            fed, i_end = t.make_run(sc)
            t.check_sync_properties(m.lib, fed, t.feed(m.ffi, m.lib, fed, told=sc["told"]), i_end, jitter_us=2.0)
        print("sanitize ok")
    """)
    proc = subprocess.run([sys.executable, "-c", code], env=hil.host.build.sanitizer_env(),
                          cwd=str(hil.host.build.ROOT), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "sanitize ok" in proc.stdout
