"""Faults in combination over the SIL bus (issue 22): the findings that lost the engine with two
faults that each pass alone, and the fault matrix in pairs in the reduced form CI runs (one case per
kind on three scenarios, both firmware governors); `make faults PAIRS=1` runs every pair of the
matrix on every scenario (hil/sil/pairs.py)."""

from __future__ import annotations

import pickle

import pytest

from hil.sil import Faults, run_sil
from hil.sil.matrix import CASES, FIRMWARE_GOVERNORS, FaultCase, _why_failed, case_by_name, run_matrix
from hil.sil.pairs import CI_CASES, CI_SCENARIOS, PairCase, combine, kinds_of, pair_cases, pair_expect
from plant.scenarios import SCENARIO_NAMES, scenario


def _sil(faults: Faults, scenario_name: str, governor: str, seed: int):
    return run_sil(governor, scenario(scenario_name), seed, faults=faults)


@pytest.mark.parametrize("governor", FIRMWARE_GOVERNORS)
def test_a_lost_frame_next_to_a_missing_tooth_keeps_the_engine(governor):
    """`sil --controllers DOLMMPC,PID --scenarios steady --seed 3 --loss 0.05 --missing-tooth-every 37`
    lost both runs (sync lost 55 times in 10 s, 26 % of the due firings unfuelled): a frame lost next to
    a missing tooth spans three pitches, which the decoder read as the gap at a wrong count."""
    res = _sil(Faults(frame_loss=0.05, missing_tooth_every=37), "steady", governor, 3)
    v = res.verdict
    assert v.outcome != "lost", v.summary()
    assert v.misses <= 0.02 * v.due, v.summary()  # the due firings get their fuel
    assert v.off_share == 0.0


@pytest.mark.parametrize("seed", [3, 7, 13])
def test_missing_and_extra_teeth_together_lose_no_run(seed):
    """`--missing-tooth-every 37 --extra-tooth-every 41` lost 11 of 36 runs over seeds 3/7/13 and six
    scenarios (an extra edge halfway after a missing tooth taken as a tooth); and the verdict was
    degraded with 64-69 % of the due firings more than 10 % off (tests/hil/loop/test_verdict.py)."""
    for name in SCENARIO_NAMES:
        for governor in FIRMWARE_GOVERNORS:
            v = _sil(Faults(missing_tooth_every=37, extra_tooth_every=41), name, governor, seed).verdict
            assert v.outcome != "lost", f"{name} {governor}: {v.summary()}"
            assert v.off_share < 0.01, f"{name} {governor}: {v.summary()}"


def test_heavy_loss_with_extra_teeth_loses_no_run():
    """`--loss 0.15 --extra-tooth-every 29` lost 10 of 12 runs (a lost frame of an extra edge, or of the
    tooth before one, put the extra in the tooth's place)."""
    for name in SCENARIO_NAMES:
        for governor in FIRMWARE_GOVERNORS:
            v = _sil(Faults(frame_loss=0.15, extra_tooth_every=29), name, governor, 0).verdict
            assert v.outcome != "lost", f"{name} {governor}: {v.summary()}"


def test_the_reduced_pair_matrix_governs_or_loses_the_documented_way():
    rows = run_matrix(pair_cases(CI_CASES), CI_SCENARIOS, FIRMWARE_GOVERNORS)
    assert len(rows) == 36 * len(CI_SCENARIOS) * len(FIRMWARE_GOVERNORS)
    failures = [f"{r.case} / {r.scenario} / {r.governor}: {_why_failed(r)}" for r in rows if not r.ok]
    assert not failures, "\n".join(failures)
    assert all(r.max_speed_pct < 115.0 for r in rows)
    # no pair of the reduced form loses the engine: a dead cam with a 0.3 s silence (348 crank edges on
    # load_step, more than the frame count tells) keeps the phase through the count and the time (T8)
    assert not [r for r in rows if r.verdict.startswith("lost")]


def test_pairs_are_every_two_single_faults_of_different_kinds():
    pairs = pair_cases()
    single = [c for c in CASES if len(kinds_of(c)) == 1]
    assert all(len(kinds_of(p)) == 2 for p in pairs)
    assert len(pairs) == sum(1 for i, a in enumerate(single) for b in single[i + 1:] if kinds_of(a) != kinds_of(b))
    assert "loss 5 % + jitter 2 ms" not in {c.name for c in single}  # a ready-made pair is not paired again
    assert {k for c in CI_CASES for k in kinds_of(case_by_name(c))} == {k for c in single for k in kinds_of(c)}
    p = pair_cases(("loss 5 %", "cam dead from power-up"))[0]
    assert p.faults.frame_loss == 0.05 and p.faults.cam_loss and set(p.bits) == {"TOOTH_TIME", "CAM"}
    assert pickle.loads(pickle.dumps(p)) == p  # the matrix's workers take it


def test_a_pairs_expectation_is_its_faults_or_the_documented_loss():
    cam_dead, loss = case_by_name("cam dead from power-up"), case_by_name("loss 5 %")
    assert pair_expect(cam_dead, loss, "steady") == "lost:never fuelled"
    assert pair_expect(cam_dead, case_by_name("bus silence 1 s"), "load_step") == "lost:never fuelled"
    assert pair_expect(loss, case_by_name("bus silence 1 s"), "load_step") == "lost:stalled"
    cam_dies, short, long = (case_by_name(n) for n in ("cam dies at 2 s", "bus silence 0.3 s", "bus silence 1 s"))
    # a silence shorter than a stop to the decoder (600 ms) keeps the count: the phase comes back
    assert pair_expect(cam_dies, short, "load_step") is None and pair_expect(cam_dies, short, "steady") is None
    # a longer one: the sync comes back without it, and the dead cam cannot give it
    assert pair_expect(cam_dies, long, "steady") == "lost" and combine(cam_dies, long).expect_for("steady") == "lost"
    assert isinstance(combine(cam_dies, long), PairCase)
    assert set(combine(cam_dies, long).bits_for("steady")) == {"CAM", "TOOTH_TIME", "STALL"}
    assert combine(cam_dead, case_by_name("bus silence 0.3 s")).bits_for("load_step") == ("CAM",)
    assert pair_expect(loss, case_by_name("missing tooth every 37"), "steady") is None
    # the reference never heard (the ECU at its 600 r/min default) and a silence while the step load is on
    never, held = case_by_name("reference never heard"), case_by_name("reference lost 3-4.5 s")
    assert pair_expect(never, short, "load_step") == "lost:stalled"
    assert pair_expect(never, short, "steady") is None  # no step load on the steady run
    assert pair_expect(held, short, "load_step") is None  # the last reference (1200 r/min) is held


def test_a_silence_at_the_default_reference_under_a_step_load_stops_the_engine_reported():
    """The pairs matrix's finding: governed alone each, together a documented, reported stop."""
    rows = run_matrix(pair_cases(("bus silence 0.3 s", "reference never heard")), scenarios=("load_step",),
                      governors=("PID",), jobs=1)
    assert [r.expected for r in rows] == ["lost:stalled"] and all(r.ok for r in rows), [r.verdict for r in rows]


def test_a_documented_chance_admits_a_loss_only_by_its_causes():
    """A pair the seed may lose (PAIR_CHANCES): the matrix passes the lost run only by the causes the
    chance names, and never where the pair is an expected loss anyway."""
    silence, corrupt = case_by_name("bus silence 1 s"), case_by_name("corruption 20 %")
    pair = combine(silence, corrupt)
    assert set(pair.chance_for("steady")) == {"off band", "deadline misses"}
    assert pair.chance_for("load_step") == ()  # a stall there, expected
    assert combine(case_by_name("bus silence 0.3 s"), corrupt).chance_for("steady") == ()
    cam = combine(case_by_name("cam dies at 2 s"), corrupt)
    assert "never fuelled" in cam.chance_for("start") and cam.chance_for("steady") == ()
    assert case_by_name("corruption 20 %").chance_for("steady") == ()


def test_a_run_lost_by_a_documented_chance_passes_only_so():
    """The finding of the full pairs matrix: 1 s of silence and 20 % corruption, PID at 1500 r/min; on
    seed 0 the frame before 5 of the 6 gaps after the silence is corrupted, the search takes 1 s and the
    recovery's excursion 5.05 s here (lost by the band: a chance the report names), on seed 1 3.9 s."""
    (pair,) = pair_cases(("bus silence 1 s", "corruption 20 %"))
    (r,) = run_matrix([pair], scenarios=("steady",), governors=("PID",), seed=0, jobs=1)
    assert r.ok and "by chance" in r.expected, r.verdict
    assert r.longest_excursion_s > 4.5 and r.verdict.split(":")[0] in ("degraded", "lost")
    assert "overspeed" not in r.verdict and "stalled" not in r.verdict and r.bits_ok
    # the same faults as a case without the chance: its lost run would fail
    plain = FaultCase("plain", pair.faults, pair.effects, bits=pair.bits)
    (q,) = run_matrix([plain], scenarios=("steady",), governors=("PID",), seed=0, jobs=1)
    assert q.verdict == r.verdict and q.verdict_ok == (not q.verdict.startswith("lost"))
