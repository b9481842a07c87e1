"""The crank decoder under faults in combination (issue 22). Lost frames (told by the frame count),
sensor teeth missing (told by nothing) and extra edges (anywhere in a pitch) each pass alone; here
two come together, at one pitch or at two neighbouring ones, the gap among them, at constant and
changing speeds, in the release build and in the build that classifies every edge in full. The
rules are in firmware/src/dg_crank_track.c (T1..T9).

Without an extra edge in the pair (lost and missing teeth; a pair every 9 to 13 teeth) the decoder
keeps sync and phase (no SYNC_LOSS), gives every tooth it accepts its true position and angle, and
times every control point once, within a pitch of its true time. With one, a pair can look like the
wheel with a count one tooth off (a missing tooth and a noise edge 1.3 pitches after the tooth
before it read as a late tooth; a missing tooth 57 and a noise edge where the gap would be if the
count were one behind): the decoder may then take the count one tooth off until the next gap, which
brings it back with SYNC_LOSS and the phase kept. So there: the phase is never lost, every tooth
within one position, the control points as many as on the wheel, within two pitches; and the pairs
come a revolution apart, so that a third fault does not meet a count still off.

Two pairs are left out, as no decoder can tell them from the wheel: two missing teeth side by side
(m + 1 pitches without an edge is what the gap looks like), and two extra edges inside one gap (a
pitch apart they are what teeth where the gap is due look like: a count that ran ahead, which the
decoder must drop; T9).
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import pytest

from tests.support.wheel import CAL, CTRL_ANGLES_DEG10, EDGES_PER_REV, PITCH_DEG10 as CAL_PITCH_DEG10, WRAP, edges

FAULTS = ("lost", "missing", "extra_early", "extra_mid", "extra_late")
PAIRS = [(a, b) for i, a in enumerate(FAULTS) for b in FAULTS[i:] if (a, b) != ("missing", "missing")]
EXTRA_FRACTION = {"extra_early": (0.05, 0.3), "extra_mid": (0.3, 0.7), "extra_late": (0.7, 0.95)}
SPEEDS = [(1500.0, None), (600.0, None), (1500.0, 900.0), (300.0, 1200.0)]


@dataclass
class Frame:
    kind: str  # "tooth" or "cam"
    t_us: int
    t_true_us: float
    tooth: int = -1  # true tooth; -1 for an extra edge
    angle_deg10: int = -1  # true cycle angle (teeth)
    lost: bool = False  # lost on the bus: told (dg_crank_lost) with the next tooth frame that arrives
    missing: bool = False  # never seen by the sensor: no frame, no count (kept here for the truth)


def faulty_stream(rng: random.Random, pair: tuple[str, str], *, rpm: float, rpm_end: float | None,
                  cycles: int = 12, spacing: tuple[int, int] = (9, 14)) -> list[Frame]:
    """The wheel's edges with a fault site every `spacing` teeth (randrange's bounds) after the first
    cam edge: the two faults of `pair` at one tooth, or at two neighbouring ones. "missing": the tooth never comes;
    "lost": its frame is lost; "extra_*": an extra edge after the tooth, early, mid or late in the
    pitch (its own frame lost too, at random, when the site also loses a frame)."""
    seq = edges(rpm=rpm, rpm_end=rpm_end, cycles=cycles, seed=rng.randrange(2**31))
    t0 = seq[0].t_us - round(seq[0].t_true_us)
    teeth = [i for i, e in enumerate(seq) if e.kind == "tooth"]
    first_cam = next(i for i, e in enumerate(seq) if e.kind == "cam")
    sites: dict[int, list[str]] = {}
    k = next(n for n, i in enumerate(teeth) if i > first_cam) + rng.randrange(3, 9)
    while k < len(teeth) - 6:
        sites.setdefault(k, []).append(pair[0])
        both_extra = pair[0] in EXTRA_FRACTION and pair[1] in EXTRA_FRACTION
        at_gap = seq[teeth[k]].tooth == EDGES_PER_REV - 1
        sites.setdefault(k + (1 if both_extra and at_gap else rng.choice((0, 1))), []).append(pair[1])
        k += rng.randrange(*spacing)
    out: list[Frame] = []
    for n, i in enumerate(teeth):
        e = seq[i]
        kinds = sites.get(n, [])
        out.append(Frame("tooth", e.t_us, e.t_true_us, e.tooth, e.angle_deg10, lost="lost" in kinds,
                         missing="missing" in kinds))
        for x in kinds:
            if x in EXTRA_FRACTION:
                nxt = seq[teeth[n + 1]]
                t = e.t_true_us + rng.uniform(*EXTRA_FRACTION[x]) * (nxt.t_true_us - e.t_true_us)
                out.append(Frame("tooth", int(round(t0 + t)) % WRAP, t, lost="lost" in kinds and rng.random() < 0.5))
    out += [Frame("cam", e.t_us, e.t_true_us) for e in seq if e.kind == "cam"]
    out.sort(key=lambda f: f.t_true_us)
    return out


def run_stream(ffi, lib, frames: list[Frame]):
    """Feed the frames in time order (the lost tooth frames told before the next tooth frame that
    arrives, as dg_comm_rx does from ToothCount); returns [(frame, events or None, state)]."""
    c = ffi.new("dg_crank_t *")
    lib.dg_crank_init(c, ffi.new("dg_crank_cal_t *", CAL))
    log, told = [], 0
    for f in frames:
        if f.missing:
            continue
        if f.kind == "cam":
            lib.dg_crank_cam(c, f.t_us)
            ev = None
        elif f.lost:
            told += 1
            continue
        else:
            if told:
                lib.dg_crank_lost(c, told)
                told = 0
            ev = int(lib.dg_crank_tooth(c, f.t_us))
        lib.dg_crank_settle(c)
        log.append((f, ev, {k: int(getattr(c, k)) for k in ("tooth", "synced", "phase_known", "angle_deg10",
                                                              "sync_losses", "h_us", "last_period_us", "odd_edge", "doubt_p")}))
    return log


def check_kept(lib, frames: list[Frame], log, what: str, *, exact: bool) -> int:
    """The assertions of the module docstring; returns the number of control points checked.

    exact: no sync loss, every tooth at its true position, every control point within a pitch of
    its true time. Otherwise (an extra edge in the pair) the phase is still never lost, but the count
    may be one tooth off between a resync and the next gap (module docstring): every tooth within one
    position, the control points as many as on the wheel (one may come a tooth early or late next to
    a resync), each within two pitches."""
    i0 = next(i for i, (f, _, s) in enumerate(log) if f.kind == "cam" and s["phase_known"])
    real = [f for f in frames if f.kind == "tooth" and f.tooth >= 0 and f.t_true_us > log[i0][0].t_true_us]
    losses = log[i0][2]["sync_losses"]
    for i, (f, ev, s) in enumerate(log[i0:]):
        assert s["synced"] == 1 and s["phase_known"] == 1, \
            f"{what}: sync or phase lost at edge {i} after the phase, true tooth {f.tooth} at {f.t_true_us:.0f} us"
        if exact:
            assert s["sync_losses"] == losses, f"{what}: SYNC_LOSS at true tooth {f.tooth} at {f.t_true_us:.0f} us"
        if f.kind == "tooth" and f.tooth >= 0 and ev & lib.DG_CRANK_EV_TOOTH:
            off = (s["angle_deg10"] - f.angle_deg10 + 3600) % 7200 - 3600
            if exact:
                assert (s["tooth"], off) == (f.tooth, 0), \
                    f"{what}: true tooth {f.tooth} at {f.t_true_us:.0f} us taken as tooth {s['tooth']}"
            else:
                assert abs(off) <= CAL_PITCH_DEG10 or (f.tooth <= 1 and abs(off) <= 4 * CAL_PITCH_DEG10), \
                    f"{what}: true tooth {f.tooth} at {f.t_true_us:.0f} us at {off / 10:+.1f} deg"
    # every control point of the wheel after the phase, but the last (a skipped one is reported on the
    # next edge: its edge must be in the run)
    ctrl_true = [f for f in real if f.angle_deg10 in CTRL_ANGLES_DEG10][:-1]
    limit = real[real.index(ctrl_true[-1]) + 3].t_true_us
    got = [(f, s) for f, ev, s in log[i0 + 1:] if ev is not None and ev & lib.DG_CRANK_EV_CONTROL
           and f.t_true_us <= limit]
    if exact:
        assert len(got) == len(ctrl_true), f"{what}: {len(got)} control points timed, {len(ctrl_true)} on the wheel"
    else:
        assert abs(len(got) - len(ctrl_true)) <= 1 + 2 * (log[-1][2]["sync_losses"] - losses), \
            f"{what}: {len(got)} control points timed, {len(ctrl_true)} on the wheel"
    slack = 1.0 if exact else 2.0
    for (f, s), a, b in zip(got[1:], ctrl_true, ctrl_true[1:]):
        if not exact and abs(len(got) - len(ctrl_true)):
            break  # a control point came twice or not at all next to a resync: h is not comparable past it
        pitch = (b.t_true_us - a.t_true_us) / 20.0
        assert abs(s["h_us"] - (b.t_true_us - a.t_true_us)) <= slack * pitch + 2, \
            f"{what}: h {s['h_us']} us at {f.t_true_us:.0f} us, true {b.t_true_us - a.t_true_us:.0f} us"
    return len(got)


@pytest.fixture(scope="module", params=["release", "reference"])
def build(request):
    """(ffi, lib) of the release build (short paths) and of the build that classifies every edge."""
    from hil.host.build import load

    m = load(request.param)
    return m.ffi, m.lib


@pytest.mark.parametrize("rpm, rpm_end", SPEEDS, ids=[f"{a:g}-{b or a:g}" for a, b in SPEEDS])
@pytest.mark.parametrize("pair", PAIRS, ids=["+".join(p) for p in PAIRS])
def test_two_faults_together_keep_sync_phase_and_every_control_point(build, pair, rpm, rpm_end):
    ffi, lib = build
    exact = not any(x in EXTRA_FRACTION for x in pair)
    checked = 0
    for seed in range(3):
        frames = faulty_stream(random.Random(f"{pair}{rpm}{rpm_end}{seed}"), pair, rpm=rpm, rpm_end=rpm_end,
                               spacing=(9, 14) if exact else (EDGES_PER_REV + 2, EDGES_PER_REV + 12))
        checked += check_kept(lib, frames, run_stream(ffi, lib, frames), f"{'+'.join(pair)} seed {seed}",
                              exact=exact)
    assert checked > 100


# --- what the count knows when the sync is lost -----------------------------------------------------

def _teeth_and_cams(seq):
    return [(e.kind, e.t_us) for e in seq]


@pytest.mark.parametrize("start_deg", [100.0, 300.0, 500.0, 650.0])
def test_a_cam_edge_before_the_first_gap_gives_the_phase_with_the_sync(build, start_deg):
    """S7 (dg_crank.c): a cam edge while the decoder searches is kept; the gap found within a
    revolution of it tells which tooth it followed, and at the cam tooth the phase comes with the
    sync (a start whose cam edge comes first no longer waits a cycle for the next)."""
    ffi, lib = build
    seq = edges(rpm=800.0, cycles=3, start_deg=start_deg)
    c = ffi.new("dg_crank_t *")
    lib.dg_crank_init(c, ffi.new("dg_crank_cal_t *", CAL))
    first_cam = next(i for i, e in enumerate(seq) if e.kind == "cam")
    at_sync = None
    for i, e in enumerate(seq):
        ev = lib.dg_crank_tooth(c, e.t_us) if e.kind == "tooth" else lib.dg_crank_cam(c, e.t_us)
        if e.kind == "tooth" and ev & lib.DG_CRANK_EV_SYNC:
            at_sync = (i, int(c.phase_known), int(c.rev), e.rev)
            break
    i_sync, known, rev, true_rev = at_sync
    came_first = first_cam < i_sync and seq[i_sync].abs_deg10 - seq[first_cam].abs_deg10 < 3600
    assert known == (1 if came_first else 0)
    if known:
        assert rev == true_rev == 0  # the gap after the cam's revolution starts revolution 0
    assert c.status & lib.DG_FAULT_CAM == 0


@pytest.mark.parametrize("rpm, silence_s, bridged", [(1200.0, 0.3, False), (1500.0, 0.25, False), (600.0, 0.2, True),
                                                    (900.0, 0.4, False), (900.0, 0.25, True)])
def test_the_count_across_a_silence_keeps_or_restores_the_phase(build, rpm, silence_s, bridged):
    """A bus silence, the engine slowing meanwhile, the cam dead from before it. The frames' count tells
    the edges that went by, modulo 256. Fewer than 256: the count places the next edge (T4, a long loss:
    its time only has to be one the engine can take), sync and phase kept. More: the edge fits no
    position, the count is lost and a search starts; at the gap it finds, the one count n + 256 k that
    puts the gap there within a period between the ones before and after the silence gives the
    revolution (T8): the phase comes back with the sync, without the cam."""
    ffi, lib = build
    seq = edges(rpm=rpm, rpm_end=rpm * 0.7, cycles=8)
    teeth = [e for e in seq if e.kind == "tooth"]
    t_cut = teeth[len(teeth) // 3].t_true_us
    c = ffi.new("dg_crank_t *")
    # the engine's slowest plausible tooth (150 ms: the ECU's calibration), so that the silence is shorter
    # than a stop ((missing + 2) x 150 ms), as on the bench
    lib.dg_crank_init(c, ffi.new("dg_crank_cal_t *", {**CAL, "max_period_us": 150_000}))
    lost = 0
    after = []  # (events, state) of the teeth after the silence
    for e in seq:
        quiet = t_cut <= e.t_true_us < t_cut + silence_s * 1e6
        if e.kind == "cam":
            if e.t_true_us < t_cut - 10_000:  # the cam dies before the silence
                lib.dg_crank_cam(c, e.t_us)
            continue
        if quiet:
            lost += 1
            continue
        if lost:
            lib.dg_crank_lost(c, lost % 256)  # what ToothCount can tell
            assert (lost < 256) == bridged
            lost = 0
        ev = lib.dg_crank_tooth(c, e.t_us)
        lib.dg_crank_settle(c)
        if e.t_true_us > t_cut:
            after.append((e, int(ev), int(c.synced), int(c.phase_known), int(c.tooth), int(c.rev), int(c.sync_losses)))
    if bridged:
        assert all(s[1:5] == [1, 1, e.tooth, e.rev] and s[5] == 0 for e, *s in after), "the count bridges it"
    else:
        i = next(i for i, (e, ev, *_) in enumerate(after) if ev & lib.DG_CRANK_EV_SYNC)
        assert after[0][-1] == 1  # the count was lost: SYNC_LOSS
        assert all((syn, known, tooth, rev) == (1, 1, e.tooth, e.rev) for e, _, syn, known, tooth, rev, _ in after[i:])
        assert i <= 60  # the first gap after the silence
