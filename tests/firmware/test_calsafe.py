"""Protection that calibration cannot switch off (issue 22), the firmware's side, called directly:
the overspeed trip on every accepted tooth (synced or not, with a margin for the fuel already out),
the step's hysteresis that lets the fuel back only where it cannot carry the speed past the limit,
the closed loop's underspeed diagnosis and its reaction, and the derived values behind them.

The runs with the calibration written beyond the write ranges (the tester's zero gains) poke the
working page in RAM: what the slave now refuses (tests/firmware/test_calsafe_sil.py), the protection
must hold all the same."""

import dataclasses

import numpy as np
import pytest

from hil.host.ecu import Ecu
from hil.loop.direct import DirectFirmware
from hil.loop.firing import run_loop
from hil.sil.effects import Effects, Faults, expectation
from plant.params import load_engine_params
from plant.scenarios import ALL_SCENARIO_NAMES, Telegraph, scenario
from tests.support.wheel import edges

P = load_engine_params()
LIMIT_RPM = 1.15 * P.rated.speed_rpm  # the class limit, IACS UR M3


@pytest.fixture(autouse=True)
def released_page_after():
    """The host module is one per process: the working page these tests write (directly, or over XCP
    in a run) is put back to the release after each, so that no later test governs with it."""
    yield
    from hil.host.build import load

    load("release").lib.dg_cal_reset()


# --- the derived values ----------------------------------------------------------------------------------

@pytest.mark.parametrize("rpm", [1650.5, 1690.0, 1712.25, 1725.0])
@pytest.mark.parametrize("u_max_mg", [309.75, 330.0])
def test_the_trip_values_are_derived_as_codegen_derives_them(firmware, rpm, u_max_mg):
    from codegen.generate import trip_margin_x, trip_period_us, trip_us_per_mg

    _ffi, lib = firmware
    lib.dg_cal_reset()
    fx, fu = lib.DG_F_X, lib.DG_F_U
    lib.dg_cal.overspeed_x = round(rpm * 2**fx)
    lib.dg_cal.u_max = round(u_max_mg * 2**fu)
    assert lib.dg_cal_derive() == 0
    c = lib.dg_cal
    period = trip_period_us(c.overspeed_x, c.crank.teeth, fx)
    assert c.trip_period_us == period
    assert c.trip_us_per_mg == trip_us_per_mg(period, c.trip_rpm_per_mg, c.overspeed_x, fx)
    assert c.trip_margin_x == trip_margin_x(c.trip_rpm_per_mg, c.u_max, fu, fx)
    assert (period - 1) * c.crank.teeth * rpm < 60e6 <= period * c.crank.teeth * rpm  # ceil of one tooth's time
    lib.dg_cal_reset()


def test_derive_refuses_a_speed_it_cannot_hold_and_keeps_the_trip(firmware):
    _ffi, lib = firmware
    lib.dg_cal_reset()
    lib.dg_cal.overspeed_x = 0
    assert lib.dg_cal_derive() == lib.DG_FAULT_ARITH
    assert lib.dg_cal.trip_period_us == lib.dg_cal_ref.trip_period_us  # left as it was
    lib.dg_cal_reset()


# --- the tooth trip ----------------------------------------------------------------------------------------

def _feed(ecu, evs):
    """Edges in order; per tooth (t_us, period since the last accepted edge, trip_us in force before it,
    OVERSPEED set by it, synced after it)."""
    out = []
    over = ecu.lib.DG_FAULT_OVERSPEED
    for ev in evs:
        if ev.kind == "cam":
            ecu.cam(ev.t_us)
            continue
        before, trip_us, last_t = ecu.status & over, int(ecu.e.trip_us), int(ecu.e.crank.last_t_us)
        ecu.tooth(ev.t_us)
        out.append((ev.t_us, (ev.t_us - last_t) & 0xFFFFFFFF, trip_us, bool(ecu.status & over) and not before,
                    bool(ecu.e.crank.synced)))
    return out


def test_the_trip_acts_on_the_first_tooth_faster_than_the_trip_speed_between_control_points():
    """A cold ECU on a wheel accelerating from 1600 to 1800 r/min: no trip while every tooth is slower
    than trip_us (the period of overspeed_x and the start's fuel); the first accepted tooth shorter
    than it trips, whether or not it is a control point, and the next step commands no fuel."""
    ecu = Ecu("PID")
    seen = _feed(ecu, edges(rpm=1600.0, rpm_end=1800.0, cycles=6))
    trips = [i for i, s in enumerate(seen) if s[3]]
    assert len(trips) == 1 and ecu.e.trips == 1
    k = trips[0]
    assert seen[k][1] < seen[k][2]  # that tooth was faster than the trip speed in force
    assert all(p >= trip for _, p, trip, _, synced in seen[3:k] if synced)  # none before it was
    assert 1e6 / (60 * seen[k][1]) * 60 > 1725.0 - 10.0  # near the limit: 60e6 / (60 x period) r/min
    assert ecu.e.gov.cut == 1 and ecu.mode == ecu.lib.DG_MODE_OVERSPEED
    assert "OVERSPEED" in ecu.faults


def test_the_trip_acts_while_the_decoder_is_still_searching_for_the_gap():
    """A cold ECU whose first edges already come faster than the trip speed (a tooth at 1800 r/min):
    the decoder has no sync yet (no gap seen), but once two periods in a row confirm its reference the
    trip acts on the tooth period alone."""
    ecu = Ecu("DOLMMPC")
    evs = [e for e in edges(rpm=1800.0, cycles=1, start_deg=100.0) if e.kind == "tooth"][:12]  # before the gap
    seen = _feed(ecu, evs)
    k = next(i for i, s in enumerate(seen) if s[3])
    assert not seen[k][4] and ecu.e.crank.synced == 0  # not synchronised
    assert k <= 3  # the first edge has no period, the second a provisional reference, the third confirms it
    assert not any(s[3] for s in seen[:2])
    assert "OVERSPEED" in ecu.faults and ecu.e.trips == 1


def test_a_noise_edge_does_not_trip():
    """At rated speed, synced: an edge halfway between two teeth (two periods of 333 us, far below the
    trip period of 580 us) is rejected by the decoder and trips nothing."""
    ecu = Ecu("PID")
    evs = edges(rpm=1500.0, cycles=3)
    k = next(i for i, e in enumerate(evs) if e.kind == "tooth" and i > 150 and evs[i + 1].kind == "tooth")
    noisy = evs[:k + 1] + [dataclasses.replace(evs[k], t_us=(evs[k].t_us + evs[k + 1].t_us) // 2)] + evs[k + 1:]
    rejected = ecu.e.crank.rejected
    _feed(ecu, noisy)
    assert ecu.e.crank.synced == 1 and ecu.e.crank.rejected == rejected + 1
    assert "OVERSPEED" not in ecu.faults and ecu.e.trips == 0


def test_the_trip_period_grows_with_the_fuel_last_commanded():
    """After a control point that commanded u mg, trip_us = trip_period_us + floor(trip_us_per_mg u) + 1:
    the speed one firing of that fuel adds is taken off the trip speed."""
    ecu = Ecu("PID")
    lib = ecu.lib
    ecu.warm_start(250.0)
    fu = lib.DG_F_U
    u_q = round(250.0 * 2**fu)
    assert ecu.e.trip_us == lib.dg_cal.trip_period_us + ((lib.dg_cal.trip_us_per_mg * u_q) >> (20 + fu)) + 1
    ecu.set_reference(1500.0, 100.0)
    ecu.set_boost(2.5e5)
    for ev in edges(rpm=1500.0, cycles=2):
        if ev.kind == "cam":
            ecu.cam(ev.t_us)
        elif ecu.tooth(ev.t_us) is not None:
            u = int(ecu.e.last.u)
            want = lib.dg_cal.trip_period_us + (((lib.dg_cal.trip_us_per_mg * u) >> (20 + fu)) + 1 if u > 0 else 0)
            assert ecu.e.trip_us == want
    # 37 r/min at u_max: the trip speed with the largest fuel out
    fx = lib.DG_F_X
    assert lib.dg_cal.trip_margin_x / 2**fx == pytest.approx(37.08, abs=0.01)


# --- the closed loop on the engine, with the working page poked beyond the write ranges --------------------

def _run(governor, sc, poke=None, seed=0):
    gov = DirectFirmware(governor)
    lib = gov.ecu.lib
    if poke is not None:
        poke(lib)
        assert lib.dg_cal_derive() == 0
    run = run_loop(gov, governor, sc, seed, params=P, expect=expectation(None, Faults(), Effects())).run
    return run, gov.ecu


def _zero_gains(lib):
    lib.dg_cal.pid_kp = lib.dg_cal.pid_ki = 0
    for i in range(lib.DG_N_TABLES):
        for j in range(lib.DG_P):
            lib.dg_tables[i].k[j] = 0
        lib.dg_tables[i].k_dx = lib.dg_tables[i].k_dd = lib.dg_tables[i].k_du = 0


@pytest.mark.parametrize("governor", ["PID", "DOLMMPC"])
def test_zero_gains_on_a_full_load_rejection_stay_below_the_class_limit(governor):
    """The tester's finding: kp = ki = 0 (here every gain of both laws 0) with the released limit reached
    1 757 r/min on genset_rejection (4920bc8: 1 763 on this tree before the trip). The trip on the
    tooth, with its margin for the fuel already out, holds the true speed at or below 1.15 x rated,
    and says so: OVERSPEED."""
    run, ecu = _run(governor, scenario("genset_rejection"), _zero_gains)
    assert run.verdict.max_speed_rpm <= LIMIT_RPM, run.verdict.max_speed_rpm
    assert "overspeed" not in run.verdict.kinds and "OVERSPEED" in ecu.faults and ecu.e.trips >= 1


@pytest.mark.parametrize("governor", ["PID", "DOLMMPC"])
@pytest.mark.parametrize("load_kw", [0.0, 100.0])
def test_a_telegraph_above_the_limit_with_all_the_fuel_stays_below_it(governor, load_kw):
    """The most the ECU can push: a reference of 2 000 r/min (the DBC's largest) at 2 000 r/min/s on the
    unloaded or lightly loaded generator set, so that the governor drives the fuel to u_max into the
    trip, again and again through the hysteresis."""
    base = scenario("genset_rejection", load_kw=load_kw)
    tg = Telegraph(1500.0, ((2.0, 2000.0),), 2000.0, positions=tuple(sorted(set(base.telegraph.positions) | {2000.0})))
    run, ecu = _run(governor, dataclasses.replace(base, telegraph=tg))
    assert run.verdict.max_speed_rpm <= LIMIT_RPM, run.verdict.max_speed_rpm
    u = np.asarray(run.u_mg)
    assert float(u.max()) > 2.0 * u[0]  # the governor drove the fuel up to its limiter into the trip
    assert "OVERSPEED" in ecu.faults and ecu.e.trips >= 2  # tripped, fuelled again, tripped again


def test_a_resume_just_below_the_limit_cannot_bring_the_fuel_back_above_it():
    """resume_x calibrated one LSB below overspeed_x (its range's end) with the PI at its gain floor:
    the step releases the cut only one firing's rise at u_max below the limit (trip_margin_x), and the
    true speed stays at or below it (without that, 1 726.5 r/min)."""

    def poke(lib):
        lib.dg_cal.pid_kp = -(-lib.dg_cal_ref.pid_kp // 2)
        lib.dg_cal.pid_ki = -(-lib.dg_cal_ref.pid_ki // 2)
        lib.dg_cal.resume_x = lib.dg_cal.overspeed_x - 1

    run, ecu = _run("PID", scenario("genset_rejection"), poke)
    assert run.verdict.max_speed_rpm <= LIMIT_RPM and "OVERSPEED" in ecu.faults
    x, u = np.asarray(run.speed_rpm), np.asarray(run.u_mg)
    # every step that brings the fuel back after a cut does so below overspeed_x - trip_margin_x
    back = np.flatnonzero((u[1:] > 0) & (u[:-1] == 0)) + 1
    cut_ends = back[back > np.flatnonzero(u == 0)[0]]
    assert cut_ends.size >= 1
    margin = ecu.lib.dg_cal.trip_margin_x / 2**ecu.lib.DG_F_X
    assert np.all(x[cut_ends] < 1725.0 - margin), x[cut_ends]


# --- the underspeed diagnosis -------------------------------------------------------------------------------

@pytest.mark.parametrize("governor", ["PID", "DOLMMPC"])
def test_a_starving_smoke_limit_is_diagnosed_and_the_release_put_back(governor):
    """smoke_pa poked to 0.7 x the release (below its range's floor of 0.9): the engine cannot carry the
    load step and loses its speed; the closed loop diagnoses it (UNDERSPEED, on the bus in FaultWord
    too: tests/firmware/test_calsafe_sil.py), puts the released calibration back, and governs again."""

    def poke(lib):
        lib.dg_cal.smoke_pa = int(lib.dg_cal_ref.smoke_pa * 0.7)

    run, ecu = _run(governor, scenario("load_step"), poke)
    lib = ecu.lib
    assert "UNDERSPEED" in ecu.faults and ecu.e.underspeeds == 1
    assert lib.dg_cal.smoke_pa == lib.dg_cal_ref.smoke_pa  # the release in force again
    assert "stalled" not in run.verdict.kinds
    t, x = np.asarray(run.t_s), np.asarray(run.speed_rpm)
    assert abs(x[t > run.scenario.duration_s - 1.0].mean() - 1200.0) < 12.0  # governed again at the end


@pytest.mark.parametrize("governor", ["PID", "DOLMMPC"])
def test_zero_gains_on_a_load_step_are_diagnosed(governor):
    run, ecu = _run(governor, scenario("load_step"), _zero_gains)
    assert "UNDERSPEED" in ecu.faults and "stalled" not in run.verdict.kinds
    assert ecu.lib.dg_cal.pid_kp == ecu.lib.dg_cal_ref.pid_kp  # put back


@pytest.mark.parametrize("governor", ["PID", "DOLMMPC"])
@pytest.mark.parametrize("name", ALL_SCENARIO_NAMES)
def test_the_release_trips_and_diagnoses_nothing(governor, name):
    """The released calibration on every scenario (the start's run-up in closed loop from 300 r/min to
    idle included, the load steps, the ramps, the full load rejection at 1 679 r/min for the PID): no
    trip, no underspeed."""
    run, ecu = _run(governor, scenario(name))
    assert not {"OVERSPEED", "UNDERSPEED"} & set(ecu.faults), (name, ecu.faults)
    assert ecu.e.trips == 0 and ecu.e.underspeeds == 0
