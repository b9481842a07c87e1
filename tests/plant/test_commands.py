"""The injection-command interface of the cylinder-by-cylinder engine (plant/engine.py)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from plant.engine import CommandStatus, CylinderEngine

BAD = {s for s in CommandStatus if s.name.startswith("BAD_")}


def make_engine(**kw) -> CylinderEngine:
    args = dict(seed=0, speed_rpm=1500, fuel_mg=200, noise=False, record=False)
    args.update(kw)
    return CylinderEngine(**args)


TEMPLATE = make_engine()
INJ = TEMPLATE.params.injector
assert (INJ.soi_min_deg, INJ.soi_max_deg, INJ.fuel_max_mg, INJ.pulse_max_us) == (-30.0, 10.0, 330.0, 2600.0)


@pytest.fixture
def engine() -> CylinderEngine:
    return make_engine()


def fresh() -> CylinderEngine:
    return copy.deepcopy(TEMPLATE)


def snapshot(e: CylinderEngine) -> tuple:
    """Everything a command could change, besides counters.rejected."""
    c = e.counters
    return (
        e.angle_deg, e.time_s, e._energy, e.last_fuel_mg, e.last_lambda,
        list(e.cylinders.pending), list(e.cylinders.target_tdc), list(e.cylinders.latched_tdc), list(e.cylinders.recent_fuel_mg),
        c.accepted, c.replaced, c.late, c.fired, c.missed,
        e.next_cylinder, [e.tdc_deg(k) for k in range(1, 7)], e.gas_state,
    )


# ---------------------------------------------------------------------------- rejected --
BAD_COMMANDS = [
    # (args, kwargs, status)
    ((0, -8.0), {"fuel_mg": 100.0}, CommandStatus.BAD_CYLINDER),
    ((7, -8.0), {"fuel_mg": 100.0}, CommandStatus.BAD_CYLINDER),
    ((-1, -8.0), {"fuel_mg": 100.0}, CommandStatus.BAD_CYLINDER),
    ((1.5, -8.0), {"fuel_mg": 100.0}, CommandStatus.BAD_CYLINDER),
    ((1.0, -8.0), {"fuel_mg": 100.0}, CommandStatus.BAD_CYLINDER),
    ((True, -8.0), {"fuel_mg": 100.0}, CommandStatus.BAD_CYLINDER),
    (("3", -8.0), {"fuel_mg": 100.0}, CommandStatus.BAD_CYLINDER),
    ((None, -8.0), {"fuel_mg": 100.0}, CommandStatus.BAD_CYLINDER),
    ((1, -30.001), {"fuel_mg": 100.0}, CommandStatus.BAD_SOI),
    ((1, -45.0), {"fuel_mg": 100.0}, CommandStatus.BAD_SOI),
    ((1, 10.001), {"fuel_mg": 100.0}, CommandStatus.BAD_SOI),
    ((1, 90.0), {"fuel_mg": 100.0}, CommandStatus.BAD_SOI),
    ((1, -8.0), {"fuel_mg": -1e-9}, CommandStatus.BAD_FUEL),
    ((1, -8.0), {"fuel_mg": -5.0}, CommandStatus.BAD_FUEL),
    ((1, -8.0), {"fuel_mg": 330.001}, CommandStatus.BAD_FUEL),
    ((1, -8.0), {"fuel_mg": 1e6}, CommandStatus.BAD_FUEL),
    ((1, -8.0), {"fuel_mg": math.nan}, CommandStatus.BAD_FORM),
    ((1, -8.0), {"fuel_mg": math.inf}, CommandStatus.BAD_FORM),
    ((1, -8.0), {"fuel_mg": -math.inf}, CommandStatus.BAD_FORM),
    ((1, -8.0), {"pulse_us": -1.0}, CommandStatus.BAD_PULSE),
    ((1, -8.0), {"pulse_us": 2600.5}, CommandStatus.BAD_PULSE),
    ((1, -8.0), {"pulse_us": math.nan}, CommandStatus.BAD_FORM),
    ((1, -8.0), {"fuel_mg": 100.0, "pulse_us": 1000.0}, CommandStatus.BAD_FORM),
    ((1, -8.0), {}, CommandStatus.BAD_FORM),
    ((1, math.nan), {"fuel_mg": 100.0}, CommandStatus.BAD_FORM),
    ((1, math.inf), {"fuel_mg": 100.0}, CommandStatus.BAD_FORM),
    ((1, None), {"fuel_mg": 100.0}, CommandStatus.BAD_FORM),
    ((1, "-8"), {"fuel_mg": 100.0}, CommandStatus.BAD_FORM),
    ((1, -8.0), {"fuel_mg": "100"}, CommandStatus.BAD_FORM),
    ((1, -8.0), {"fuel_mg": True}, CommandStatus.BAD_FORM),
]


def _ids():
    for args, kw, status in BAD_COMMANDS:
        yield f"cyl={args[0]!r}-soi={args[1]!r}-{','.join(f'{k}={v!r}' for k, v in kw.items()) or 'none'}"


@pytest.mark.parametrize("args, kw, status", BAD_COMMANDS, ids=list(_ids()))
def test_bad_command_is_rejected_counted_and_changes_nothing(engine, args, kw, status):
    before = snapshot(engine)
    got = engine.inject(*args, **kw)
    assert got is status
    assert not got.accepted
    assert engine.counters.rejected == {status.name: 1}
    assert engine.counters.rejected_total == 1
    assert snapshot(engine) == before


def test_bad_commands_do_not_disturb_a_pending_command_or_the_run():
    a, b = make_engine(), make_engine()
    for e in (a, b):
        assert e.inject(1, -8.0, fuel_mg=150.0) is CommandStatus.ACCEPTED
    pending = list(a.cylinders.pending)
    expected: dict[str, int] = {}
    for args, kw, status in BAD_COMMANDS:
        assert a.inject(*args, **kw) is status
        expected[status.name] = expected.get(status.name, 0) + 1
    assert a.counters.rejected == expected
    assert a.counters.rejected_total == len(BAD_COMMANDS)
    assert a.cylinders.pending == pending
    for _ in range(3):
        ra, rb = a.step_firing(), b.step_firing()
        assert ra.speed_rpm == rb.speed_rpm and ra.time_s == rb.time_s
    assert a.last_fuel_mg == b.last_fuel_mg
    assert (a.counters.fired, a.counters.missed, a.counters.accepted) == (b.counters.fired, b.counters.missed, 1)


@pytest.mark.parametrize(
    "kw", [{"fuel_mg": 0.0}, {"fuel_mg": 330.0}, {"pulse_us": 0.0},
           {"pulse_us": INJ.pulse_us_from_fuel(INJ.fuel_max_mg)}]
)
@pytest.mark.parametrize("soi", [-30.0, 10.0])
def test_limits_themselves_are_accepted(engine, soi, kw):
    assert engine.inject(1, soi, **kw) is CommandStatus.ACCEPTED
    assert engine.counters.rejected == {}


def test_a_pulse_that_delivers_more_than_fuel_max_is_rejected(engine):
    # 2600 us is within pulse_max_us but would deliver 352.5 mg > fuel_max_mg = 330 mg
    assert INJ.fuel_mg_from_pulse(INJ.pulse_max_us) > INJ.fuel_max_mg
    assert engine.inject(1, -8.0, pulse_us=INJ.pulse_max_us) is CommandStatus.BAD_PULSE
    assert engine.counters.rejected == {"BAD_PULSE": 1} and engine.cylinders.pending[0] is None


@pytest.mark.parametrize("cyl", [1, 6, np.int64(3), np.int32(2)])
def test_integer_like_cylinders_are_accepted(engine, cyl):
    assert engine.inject(cyl, -8.0, fuel_mg=np.float64(100.0)) is CommandStatus.ACCEPTED


def _expected_status(soi: float, fuel: float) -> CommandStatus:
    if not (math.isfinite(soi) and math.isfinite(fuel)):
        return CommandStatus.BAD_FORM
    if not (INJ.soi_min_deg <= soi <= INJ.soi_max_deg):
        return CommandStatus.BAD_SOI
    if not (0.0 <= fuel <= INJ.fuel_max_mg):
        return CommandStatus.BAD_FUEL
    return CommandStatus.ACCEPTED


_interesting = st.sampled_from([0.0, -0.0, 330.0, -30.0, 10.0, 1e-300, -1e-300, 5e-324])
FLOATS = st.floats(allow_nan=True, allow_infinity=True) | _interesting
SOI = FLOATS | st.floats(-31.0, 11.0)
FUEL = FLOATS | st.floats(-1.0, 331.0)


@settings(max_examples=300, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(soi=SOI, fuel=FUEL)
@example(soi=-8.0, fuel=150.0)
@example(soi=0.0, fuel=5e-324)
def test_property_fuel_commands_are_accepted_exactly_or_rejected_never_clamped(soi, fuel):
    e = fresh()
    cyl = e.next_cylinder
    fired0 = e.counters.fired
    try:
        status = e.inject(cyl, soi, fuel_mg=fuel)
    except Exception as exc:  # pragma: no cover - the property is that this never happens
        pytest.fail(f"inject({cyl}, {soi!r}, fuel_mg={fuel!r}) raised {exc!r}")
    assert status is _expected_status(soi, fuel)
    if status.accepted:
        assert e.cylinders.pending[cyl - 1][1:] == (soi, fuel)
        e.step_firing()  # from 60 deg before its TDC to 60 deg after: past its window
        assert e.last_fuel_mg == fuel  # exactly the commanded value
        assert e.counters.fired == fired0 + (1 if fuel > 0.0 else 0)
        assert e.counters.missed == 0
    else:
        assert status in BAD
        assert e.counters.rejected == {status.name: 1}
        assert e.cylinders.pending == [None] * 6


@settings(max_examples=200, deadline=None, database=None)
@given(pulse=FLOATS | st.floats(-1.0, 2601.0), cyl=st.integers(-2, 9))
def test_property_pulse_commands_never_raise(pulse, cyl):
    e = fresh()
    status = e.inject(cyl, -8.0, pulse_us=pulse)
    if not 1 <= cyl <= 6:
        assert status is CommandStatus.BAD_CYLINDER
    elif not math.isfinite(pulse):
        assert status is CommandStatus.BAD_FORM
    elif not 0.0 <= pulse <= INJ.pulse_max_us or INJ.fuel_mg_from_pulse(pulse) > INJ.fuel_max_mg:
        assert status is CommandStatus.BAD_PULSE
    else:
        assert status is CommandStatus.ACCEPTED
        assert e.cylinders.pending[cyl - 1][2] == INJ.fuel_mg_from_pulse(pulse)


@pytest.mark.parametrize("fuel", [1e-300, 1e-318, 5e-324])
def test_tiny_positive_fuel_is_accepted_and_fired_without_error(engine, fuel):
    # 0 < fuel <= fuel_max_mg is a valid command; the step must not fail on it
    assert engine.inject(1, -8.0, fuel_mg=fuel) is CommandStatus.ACCEPTED
    engine.step_firing()
    assert engine.last_fuel_mg == fuel
    assert engine.counters.fired == 1


# ---------------------------------------------------------------------------- accepted --
def test_command_before_soi_is_applied(engine):
    cyl = engine.next_cylinder
    assert cyl == 1 and engine.tdc_deg(1) - engine.angle_deg == 60.0
    assert engine.inject(cyl, -8.0, fuel_mg=150.0) is CommandStatus.ACCEPTED
    assert engine.counters.accepted == 1
    fired0 = engine.counters.fired
    engine.step_firing()
    assert engine.counters.fired == fired0 + 1
    assert engine.last_fuel_mg == 150.0
    assert engine.counters.missed == 0
    assert engine.cylinders.pending[cyl - 1] is None
    assert engine.next_cylinder == 5
    # the next command for the same cylinder goes to its next cycle
    assert engine.tdc_deg(1) == 720.0 + 720.0


def test_every_cylinder_in_firing_order(engine):
    order = list(engine.params.geometry.firing_order)
    seen = []
    for k in range(12):
        cyl = engine.next_cylinder
        seen.append(cyl)
        mass = 100.0 + k
        assert engine.inject(cyl, -8.0, fuel_mg=mass) is CommandStatus.ACCEPTED
        engine.step_firing()
        assert engine.last_fuel_mg == mass
    assert seen == order * 2
    assert (engine.counters.fired, engine.counters.missed, engine.counters.accepted) == (12, 0, 12)


def test_command_well_ahead_is_held_until_its_window(engine):
    # cylinder 4 fires last in the order: five firings ahead of the start
    assert engine.inject(4, -10.0, fuel_mg=123.0) is CommandStatus.ACCEPTED
    for _ in range(5):
        engine.step_firing()
        assert engine.cylinders.pending[3] is not None
    assert engine.counters.missed == 5 and engine.counters.fired == 0
    engine.step_firing()
    assert engine.cylinders.pending[3] is None
    assert engine.counters.fired == 1 and engine.last_fuel_mg == 123.0


def test_second_command_replaces_the_first(engine):
    assert engine.inject(1, -8.0, fuel_mg=100.0) is CommandStatus.ACCEPTED
    assert engine.inject(1, -20.0, fuel_mg=180.0) is CommandStatus.REPLACED
    assert CommandStatus.REPLACED.accepted
    assert engine.counters.replaced == 1 and engine.counters.accepted == 2
    assert engine.cylinders.pending[0][1:] == (-20.0, 180.0)
    engine.step_firing()
    assert engine.counters.fired == 1
    assert engine.last_fuel_mg == 180.0


def test_replacement_with_a_later_soi_and_pulse(engine):
    assert engine.inject(1, -25.0, fuel_mg=300.0) is CommandStatus.ACCEPTED
    assert engine.inject(1, 5.0, pulse_us=INJ.pulse_us_from_fuel(90.0)) is CommandStatus.REPLACED
    engine.step_firing()
    assert engine.counters.fired == 1
    assert engine.last_fuel_mg == pytest.approx(90.0)


def _advance_until_past_soi(e: CylinderEngine, cyl: int, soi: float) -> None:
    """Step in 1 deg steps until the crank is just past ``tdc(cyl) + soi``."""
    tdc = e.tdc_deg(cyl)
    while e.angle_deg <= tdc + soi:
        e.advance(1.0)
    assert tdc + soi < e.angle_deg < tdc + INJ.soi_max_deg
    assert e.tdc_deg(cyl) == tdc  # the window is still this cycle's


@pytest.mark.parametrize("cyl", [1, 5])
def test_command_after_soi_with_the_window_open_is_late(engine, cyl):
    _advance_until_past_soi(engine, cyl, -20.0)
    before = snapshot(engine)
    assert engine.inject(cyl, -20.0, fuel_mg=100.0) is CommandStatus.LATE
    assert not CommandStatus.LATE.accepted
    assert engine.counters.late == 1
    assert engine.counters.accepted == 0 and engine.counters.rejected == {}
    late = list(before)
    late[11] += 1  # counters.late
    assert snapshot(engine) == tuple(late)
    # a start of injection still ahead of the crank is accepted for this cycle
    assert engine.inject(cyl, 5.0, fuel_mg=100.0) is CommandStatus.ACCEPTED
    fired = engine.counters.fired
    while engine.angle_deg < engine.tdc_deg(cyl) + INJ.soi_max_deg and engine.cylinders.pending[cyl - 1] is not None:
        engine.advance(1.0)
    assert engine.counters.fired == fired + 1 and engine.last_fuel_mg == 100.0


def test_late_command_leaves_the_cylinder_unfuelled(engine):
    _advance_until_past_soi(engine, 1, -20.0)
    assert engine.inject(1, -20.0, fuel_mg=100.0) is CommandStatus.LATE
    missed = engine.counters.missed
    engine.advance(60.0)  # past the window of cylinder 1 (TDC + 10)
    assert engine.counters.missed == missed + 1
    assert engine.counters.fired == 0
    assert engine.last_fuel_mg == 0.0
    # now a command for cylinder 1 targets its next cycle
    assert engine.tdc_deg(1) == 1440.0
    assert engine.inject(1, -20.0, fuel_mg=100.0) is CommandStatus.ACCEPTED


def test_command_for_a_fired_cylinder_targets_its_next_cycle(engine):
    assert engine.inject(1, -25.0, fuel_mg=100.0) is CommandStatus.ACCEPTED
    engine.advance(40.0)  # 700: past SOI (695), window open until 730
    assert engine.counters.fired == 1
    assert engine.tdc_deg(1) == 1440.0
    assert engine.inject(1, -25.0, fuel_mg=200.0) is CommandStatus.ACCEPTED  # not LATE
    engine.advance(40.0)
    assert engine.counters.missed == 0 and engine.counters.fired == 1
    assert engine.cylinders.pending[0] == (1440, -25.0, 200.0)


# ------------------------------------------------------------------------------ missed --
def test_missing_commands_are_counted_and_the_engine_slows(engine):
    fed = make_engine()
    for k in range(1, 7):
        assert fed.inject(fed.next_cylinder, INJ.soi_nominal_deg, fuel_mg=200.0) is CommandStatus.ACCEPTED
        fed.step_firing()
        engine.step_firing()
        assert engine.counters.missed == k
        assert engine.counters.fired == 0
        assert engine.last_fuel_mg == 0.0
        assert fed.counters.missed == 0 and fed.counters.fired == k
    assert engine.cylinders.recent_fuel_mg == [0.0] * 6
    assert fed.speed_rpm - engine.speed_rpm > 20.0
    assert engine.speed_rpm < 1500.0


def test_one_missed_cylinder(engine):
    fed = make_engine()
    for k in range(6):
        cyl = engine.next_cylinder
        fed.inject(cyl, -8.0, fuel_mg=200.0)
        if k != 2:
            engine.inject(cyl, -8.0, fuel_mg=200.0)
        else:
            skipped = cyl
        fed.step_firing()
        engine.step_firing()
        if k == 2:
            assert engine.counters.missed == 1 and engine.last_fuel_mg == 0.0
            assert engine.cylinders.recent_fuel_mg[skipped - 1] == 0.0
    assert engine.counters.missed == 1 and engine.counters.fired == 5
    assert engine.speed_rpm < fed.speed_rpm


def test_last_fuel_mg_follows_the_latest_event_within_a_step(engine):
    # a step that covers the close of cylinder 5's window (TDC 840 + 10) without a command and,
    # later in the same step, the injection of cylinder 3 (TDC 960 - 30 = 930)
    engine.advance(120.0)
    engine.advance(60.0)
    assert engine.angle_deg == 840.0
    assert engine.inject(3, -30.0, fuel_mg=123.0) is CommandStatus.ACCEPTED
    engine.advance(90.0)  # 840 -> 930
    assert engine.counters.fired == 1 and engine.counters.missed == 2
    assert engine.last_fuel_mg == 123.0  # the injection at 930 came after the miss at 850


# ------------------------------------------------------------------------------- pulses --
def test_pulse_command_uses_the_injector_characteristic(engine):
    pulse = INJ.pulse_us_from_fuel(150.0)
    assert pulse == pytest.approx(1250.0)
    assert engine.inject(1, -8.0, pulse_us=pulse) is CommandStatus.ACCEPTED
    engine.step_firing()
    assert engine.counters.fired == 1
    assert engine.last_fuel_mg == pytest.approx(150.0)


def test_pulse_within_dead_time_delivers_nothing(engine):
    assert engine.inject(1, -8.0, pulse_us=INJ.dead_time_us * 0.5) is CommandStatus.ACCEPTED
    engine.step_firing()
    assert engine.last_fuel_mg == 0.0
    assert engine.counters.fired == 0
    assert engine.counters.missed == 0  # it was commanded


def test_pulse_and_fuel_twins_run_identically():
    a, b = make_engine(), make_engine()
    for _ in range(6):
        a.inject(a.next_cylinder, -8.0, fuel_mg=180.0)
        b.inject(b.next_cylinder, -8.0, pulse_us=INJ.pulse_us_from_fuel(180.0))
        ra, rb = a.step_firing(), b.step_firing()
        assert rb.speed_rpm == pytest.approx(ra.speed_rpm, rel=1e-12)


# ------------------------------------------------------------------------------ advance --
@pytest.mark.parametrize("angle", [0, 0.0, -1.0, -120.0, 121.0, 120.5, 0.5, 1.5, math.nan, math.inf])
def test_advance_with_a_bad_angle_raises(engine, angle):
    before = snapshot(engine)
    with pytest.raises(ValueError) as info:
        engine.advance(angle)
    msg = str(info.value)
    assert "(0, 120]" in msg and "multiple of 1 deg" in msg
    assert snapshot(engine) == before


@pytest.mark.parametrize("angle", [1.0, 2, 7.0, 60.0, 119.0, 120.0])
def test_advance_with_a_good_angle(engine, angle):
    a0 = engine.angle_deg
    rec = engine.advance(angle)
    assert engine.angle_deg == a0 + angle == rec.angle_deg


def test_advance_in_small_steps_matches_step_firing():
    a, b = make_engine(), make_engine()
    a.inject(1, -8.0, fuel_mg=150.0)
    b.inject(1, -8.0, fuel_mg=150.0)
    a.step_firing()
    for _ in range(12):
        b.advance(10.0)
    assert b.angle_deg == a.angle_deg
    assert b.counters.fired == a.counters.fired == 1
    assert b.last_fuel_mg == a.last_fuel_mg == 150.0
    assert b.speed_rpm == pytest.approx(a.speed_rpm, rel=1e-3)
