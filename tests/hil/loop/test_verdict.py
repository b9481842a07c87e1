"""The verdict of a run (hil/loop/verdict.py): one function over the run's record, and expectations."""

import math

import numpy as np
import pytest

from hil.loop.record import Run
from hil.loop.verdict import (CAUSE_KINDS, PHASE_SLACK_FIRINGS, DecoderTimeline, Expect, ExpectError, Limits, Timeline,
                         judge, parse_expect)
from plant.params import load_engine_params
from plant.scenarios import SCENARIO_NAMES, scenario

P = load_engine_params()
RATED = P.rated.speed_rpm


def record(speed, *, fuel=200.0, ref=1500.0, due=None, applied=None, dt=0.0133, **timeline) -> Run:
    """A synthetic run record: per-firing speed (measured = true), a constant reference and fuel."""
    speed = np.asarray(speed, dtype=float)
    n = speed.size
    t = (np.arange(n) + 1) * dt
    u = np.full(n, fuel) if np.isscalar(fuel) else np.asarray(fuel, dtype=float)
    nan = np.full(n, np.nan)
    cols = {} if due is None else {"due": np.asarray(due, bool)}
    if applied is not None:
        cols["applied"] = np.asarray(applied, bool)
    return Run.from_arrays("X", scenario("steady"), 0, t_s=t, speed_rpm=speed, true_speed_rpm=speed,
                           ref_rpm=np.full(n, ref), u_cmd_mg=u, u_mg=u, closed_loop=np.ones(n, bool),
                           compute_s=np.zeros(n), load_nm=np.zeros(n), h_s=np.full(n, dt), boost_pa=np.full(n, 2e5),
                           timeline=Timeline(**({"duration_s": n * dt, "rated_rpm": RATED, "first_due_s": dt}
                                                | timeline)), **cols)


def test_a_run_on_its_reference_is_governed():
    v = judge(record(np.full(300, 1500.0) + np.sin(np.arange(300))))
    assert (v.outcome, v.causes, v.misses, v.due, v.fuelled) == ("governed", (), 0, 300, 300)
    assert v.passed and v.expect == Expect("governed")
    assert v.max_dev_pct < 0.1 and v.max_speed_rpm == pytest.approx(1501.0, abs=0.01)


def test_never_fuelled_is_lost():
    v = judge(record(np.linspace(1500, 300, 300), fuel=0.0))
    assert v.outcome == "lost" and "never fuelled" in v.kinds and not v.passed


def test_a_run_without_due_injection_is_never_fuelled():
    v = judge(record(np.full(5, 1500.0), due=np.zeros(5), applied=np.zeros(5), first_due_s=None))
    assert v.outcome == "lost" and v.kinds == ("never fuelled",) and "no injection came due" in str(v.causes[0])


def test_fuel_before_any_due_injection_is_not_fuelling_the_run():
    """Never fuelled means no *due* injection got fuel: fuel on firings before the first due one (a
    start-up the ECU was not yet responsible for) does not count."""
    due = np.r_[np.zeros(5, bool), np.ones(295, bool)]
    applied = ~due  # fuel on the five firings before the first due injection only
    v = judge(record(np.linspace(1500, 300, 300), due=due, applied=applied))
    assert "never fuelled" in v.kinds and v.fuelled == 0


def test_stall_is_lost_and_says_when():
    v = judge(record(np.full(100, 1500.0), stalled_at_s=1.25))
    assert v.outcome == "lost" and v.kinds == ("stalled",) and v.stalled_at_s == 1.25
    assert "1.25 s" in v.summary()


def test_node_death_is_lost_with_its_message():
    v = judge(record(np.full(100, 1500.0), node_error="ValueError: scale < 0"))
    assert v.outcome == "lost" and v.causes[0].kind == "node died" and "scale < 0" in v.summary()


def test_overspeed_is_lost():
    speed = np.full(200, 1500.0)
    speed[100:106] = 1.16 * RATED
    v = judge(record(speed, ref=1500.0, limits=Limits(band_pct=50.0)))
    assert v.outcome == "lost" and v.kinds == ("overspeed",)
    speed[100:106] = 1.14 * RATED  # below the firmware's cut
    assert judge(record(speed, limits=Limits(band_pct=50.0))).outcome == "governed"


def test_an_excursion_off_the_band_degrades_and_one_that_stays_at_the_end_loses():
    speed = np.full(300, 1500.0)
    speed[100:130] = 1300.0  # 13 % low for a while, then back
    v = judge(record(speed))
    assert v.outcome == "degraded" and v.kinds == ("off band",) and v.max_dev_pct > 10.0
    # (the band is judged on the cycle mean: an edge of the excursion moves by up to half a cycle)
    assert v.longest_excursion_s == pytest.approx(30 * 0.0133, abs=6 * 0.0133)
    assert v.off_share == pytest.approx(30 / 300, abs=6 / 300)
    speed = np.full(1500, 1500.0)
    speed[1300:] = 1300.0  # low for the last 2.7 s, flat: not coming back
    v = judge(record(speed))
    assert v.outcome == "lost" and "not coming back" in v.summary()
    speed[:1460] = 1500.0  # low only for the last 0.5 s: the run ended within its allowance
    assert judge(record(speed)).outcome == "degraded"
    assert judge(record(np.full(300, 1200.0))).summary().startswith("lost: off band (never within")


def test_a_run_mostly_off_the_band_is_lost_whatever_its_end():
    """Issue 22: with --missing-tooth-every 37 --extra-tooth-every 41 --seed 3 on steady, 64-69 % of the
    due firings were more than 10 % off the reference, yet the run was degraded, because the last
    sample was 8.4 % off. The verdict is over the whole run: the share off the band loses it."""
    rng = np.random.default_rng(3)
    n = 750  # 10 s
    speed = np.where(rng.random(n) < 0.66, rng.uniform(1090.0, 1340.0, n), 1500.0)
    speed = np.repeat(speed[::6], 6)[:n]  # a cycle at a time, as the cycle mean sees it
    speed[-12:] = 1500.0 * (1 - 0.084)  # 8.4 % off at the end: inside the band
    v = judge(record(speed))
    assert v.outcome == "lost" and v.kinds == ("off band",)
    assert v.off_share > 0.5 and v.off_time_share > 0.5 and "more than 50 % off" in v.summary()


def test_an_events_allowance_forgives_its_recovery_and_nothing_more():
    speed = np.full(1500, 1500.0)
    speed[600:690] = 1320.0  # 1.2 s low, from 8 s (firing 600 is at 8.0 s)
    no_event = judge(record(speed))
    assert no_event.outcome == "degraded"
    assert no_event.longest_excursion_s == pytest.approx(90 * 0.0133, abs=6 * 0.0133)
    step = judge(record(speed, events_s=(7.99,)))  # a load step just before it: within its 2 s allowance
    assert step.outcome == "governed" and step.longest_excursion_s == 0.0 and step.off_share == 0.0
    speed[600:1050] = 1320.0  # 6 s low: 4 s past the allowance, longer than 5 s in all
    late = judge(record(speed, events_s=(7.99,)))
    assert late.outcome == "degraded" and late.longest_excursion_s == pytest.approx(4.0, abs=6 * 0.0133)
    assert judge(record(speed)).outcome == "lost"  # without the event: 6 s > lost_excursion_s


def test_a_long_excursion_loses_below_the_share():
    speed = np.full(4500, 1500.0)  # 60 s
    speed[1000:1450] = 1300.0  # 6 s: 10 % of the run, longer than lost_excursion_s
    v = judge(record(speed))
    assert v.off_share == pytest.approx(0.1, abs=6 / 4500) and v.outcome == "lost"
    assert "an excursion longer than 5 s" in v.summary()


def test_an_excursion_open_at_the_end_that_comes_back_is_not_lost():
    speed = np.full(1500, 1500.0)
    speed[1320:] = np.linspace(1100.0, 1330.0, 180)  # 2.4 s low at the end (12 % of the run), climbing back
    assert judge(record(speed)).outcome == "degraded"
    speed[1320:] = 1200.0  # ... flat: not coming back
    assert judge(record(speed)).outcome == "lost"


def test_the_limits_are_the_design_files():
    from controllers.config import load_design_params

    d, lim = load_design_params(), Limits()
    assert (lim.band_pct, lim.allowance_s, lim.lost_share, lim.lost_excursion_s, lim.overspeed_factor) == (
        d.band_pct, d.allowance_s, d.lost_share, d.lost_excursion_s, d.overspeed_factor)
    for bad in ({"lost_share": 1.5}, {"allowance_s": -1.0}, {"lost_excursion_s": math.inf}):
        with pytest.raises(ValueError):
            Limits(**bad)


def test_scenario_events_are_the_steps_of_its_condition():
    assert scenario("load_step").event_times_s == tuple(t for t, _ in scenario("load_step").load.steps)
    assert scenario("steady").event_times_s == ()
    accel = scenario("accel_decel")
    assert set(t for t, _ in accel.telegraph.commands) <= set(accel.event_times_s)


def test_the_band_is_judged_from_the_first_due_injection():
    speed = np.concatenate((np.linspace(100, 1500, 100), np.full(200, 1500.0)))  # a start from rest
    due = np.arange(300) >= 20
    v = judge(record(speed, due=due, applied=due))
    assert v.outcome == "governed" and v.due == 280


def test_deadline_misses_from_the_first_due_injection_degrade():
    applied = np.ones(300, bool)
    applied[:6] = False  # start-up: not due, not counted
    applied[[50, 51, 200]] = False
    due = np.arange(300) >= 6
    v = judge(record(np.full(300, 1500.0), due=due, applied=applied))
    assert v.outcome == "degraded" and v.kinds == ("deadline misses",) and v.misses == 3 and v.due == 294


def test_causes_come_in_the_documented_order():
    v = judge(record(np.linspace(1500, 200, 300), fuel=0.0, applied=np.zeros(300), stalled_at_s=4.0,
                     node_error="RuntimeError: x"))
    assert v.kinds == ("node died", "never fuelled", "stalled", "off band", "deadline misses")
    assert list(v.kinds) == [k for k in CAUSE_KINDS if k in v.kinds]


@pytest.mark.parametrize("text,outcome,causes", [
    ("governed", "governed", ()), ("degraded", "degraded", ()), ("lost", "lost", ()),
    ("lost:never fuelled", "lost", ("never fuelled",)), ("LOST: stalled , never fuelled", "lost", ("stalled", "never fuelled")),
    ("degraded:deadline misses", "degraded", ("deadline misses",)),
])
def test_expectations_parse_and_print(text, outcome, causes):
    e = parse_expect(text)
    assert (e.outcome, e.causes) == (outcome, causes)
    assert parse_expect(str(e)) == e


@pytest.mark.parametrize("text", ["fine", "lost:broken", "governed:stalled", "lost:never fuelled,oops"])
def test_bad_expectations_are_refused(text):
    with pytest.raises(ExpectError):
        parse_expect(text)


def test_an_expected_failure_passes_when_it_fails_the_documented_way_only():
    never = record(np.linspace(1500, 300, 300), fuel=0.0, expect=Expect("lost", ("never fuelled",)))
    assert judge(never).passed
    # ... and fails when it governs, or fails another way
    assert not judge(record(np.full(300, 1500.0), expect=Expect("lost", ("never fuelled",)))).passed
    assert not judge(record(np.full(300, 1500.0), stalled_at_s=2.0, expect=Expect("lost", ("never fuelled",)))).passed
    died = record(np.linspace(1500, 300, 300), fuel=0.0, node_error="RuntimeError: x",
                  expect=Expect("lost", ("never fuelled",)))
    assert not judge(died).passed  # a node death is never a fault's documented reaction
    assert not judge(record(np.full(300, 1500.0), node_error="E: x", expect=Expect("lost"))).passed
    assert judge(record(np.full(300, 1500.0), node_error="E: x", expect=Expect("lost", ("node died",)))).passed


def test_degraded_is_at_worst_degraded_unless_causes_are_named():
    governed = record(np.full(300, 1500.0), expect=Expect("degraded"))
    assert judge(governed).passed
    assert not judge(record(np.full(300, 1500.0), expect=Expect("degraded", ("deadline misses",)))).passed
    assert not judge(record(np.full(300, 1500.0), stalled_at_s=1.0, expect=Expect("degraded"))).passed


def test_the_first_due_injection_is_bounded_after_the_first_tooth():
    """For every catalog start (from rest and warm), an injection is due within 11 firings of the
    first tooth: 3 edges + a revolution to the gap + two revolutions to the cam + 240 deg."""
    for name in SCENARIO_NAMES:
        eng = scenario(name).make_engine(P, seed=1, record=False)
        tl = DecoderTimeline()
        rec = eng.step_firing()
        tl.observe(rec)
        firings = 0
        while tl.first_due_s is None:
            t_ctrl = rec.time_s
            rec = eng.step_firing()
            tl.observe(rec)
            tl.due(t_ctrl)
            firings += 1
        assert tl.first_tooth_s < tl.sync_s < tl.phase_s < tl.first_due_s
        assert firings <= 11, name
        h = 20.0 / eng.speed_rpm
        assert tl.first_due_s - tl.phase_s <= (PHASE_SLACK_FIRINGS + 1) * h * 1.2


def test_limits_are_checked():
    with pytest.raises(ValueError):
        Limits(band_pct=0.0)
    with pytest.raises(ValueError):
        Limits(overspeed_factor=math.nan)
