"""The calibration page's write ranges where the engine's safety hangs on a value (issue 22):
the overspeed limit bounded by the class limit, the resume speed below it, floors on the gains and
on the fuel limits, and what codegen refuses of a design that would break them."""

import dataclasses
import json
import math

import numpy as np
import pytest

from codegen.calpage import (CLASS_OVERSPEED_FACTOR, GAIN_FLOOR, GOVERNOR_REJECTION_FACTOR, SMOKE_FLOOR,
                             U_MAX_FLOOR, calibration, k_sum_min, krow_range, ranges)
from codegen.generate import (GenerationError, build_context, check_loop_gain, trip_margin_x, trip_period_us,
                              trip_rpm_per_mg)
from controllers.design import step_time_s
from controllers.design_file import design_from_json
from hil.host.build import DESIGN, GENERATED


@pytest.fixture(scope="module")
def ctx():
    return json.loads((GENERATED / "dg_context.json").read_text())


@pytest.fixture(scope="module")
def objects(ctx):
    return {o["name"]: o for o in ctx["calibration"]["objects"]}


def _x(ctx, rpm):
    return round(rpm * 2 ** ctx["formats"]["X"]["frac"])


def test_the_overspeed_limit_lies_between_the_governors_limit_and_the_class_limit(ctx, objects):
    rated = ctx["engine"]["rated_speed_rpm"]
    os_, rs = objects["cal.overspeed_x"], objects["cal.resume_x"]
    assert (CLASS_OVERSPEED_FACTOR, GOVERNOR_REJECTION_FACTOR) == (1.15, 1.10)  # IACS UR M3
    assert os_["raw_max"] == _x(ctx, 1.15 * rated) == _x(ctx, 1725.0)  # the class limit itself is allowed
    assert os_["raw_min"] == _x(ctx, 1.10 * rated) + 1  # strictly above the governor's +10 %
    # resume: from the highest telegraph speed to just below the class limit
    assert rs["raw_min"] == _x(ctx, max(ctx["speeds_rpm"])) == _x(ctx, 1500.0)
    assert rs["raw_max"] == _x(ctx, 1.15 * rated) - 1
    # each end of one is writable whatever the other holds within its range but the other's own end
    assert os_["raw_min"] > ctx["cal"]["resume_x"] and rs["raw_max"] < ctx["cal"]["overspeed_x"]
    assert "below overspeed_x" in rs["comment"]


def test_the_gains_are_floored_at_half_the_release(ctx, objects):
    cal = ctx["cal"]
    assert GAIN_FLOOR == 2
    assert objects["cal.pid_kp"]["raw_min"] == math.ceil(cal["pid_kp"] / 2) > 0
    assert objects["cal.pid_ki"]["raw_min"] == math.ceil(cal["pid_ki"] / 2) > 0
    p = ctx["horizon"]
    for t in ctx["tables"]:
        name = f"t{t['speed_rpm']:g}".replace(".", "_")
        k = t["k"]
        assert t["k_sum_min"] == k_sum_min(k) == math.ceil(sum(k) / 2) > 0
        lo, hi = krow_range(k, p)
        row = objects[name + ".k"]
        assert (row["raw_min"], row["raw_max"]) == (lo, hi) and hi == (2**32 - 1) // p
        # any one element of the released row written to the floor keeps the sum at k_sum_min or above,
        # and the largest element written there leaves exactly k_sum_min
        sums = [sum(k) - k[j] + lo for j in range(p)]
        assert min(sums) == t["k_sum_min"] and all(s >= t["k_sum_min"] for s in sums)
        assert not objects[name + ".k_sum_min"]["writable"]


def test_the_fuel_limits_keep_what_the_engine_needs(ctx, objects):
    cal, fu = ctx["cal"], ctx["formats"]["U"]["frac"]
    rated_fuel = ctx["engine"]["rated_fuel_mg"]
    u = objects["cal.u_max"]
    assert (U_MAX_FLOOR, SMOKE_FLOOR) == (1.05, 0.9)
    assert u["raw_min"] == math.ceil(1.05 * rated_fuel * 2**fu) and u["raw_max"] == round(330.0 * 2**fu)
    s = objects["cal.smoke_pa"]
    # never richer than the release (the design's lambda_min), never below 0.9 x it
    assert s["raw_max"] == cal["smoke_pa"] and s["raw_min"] == math.ceil(0.9 * cal["smoke_pa"])


def test_every_released_value_satisfies_the_cross_field_rules(ctx):
    cal = ctx["cal"]
    assert cal["resume_x"] < cal["overspeed_x"]
    assert all(sum(t["k"]) >= t["k_sum_min"] for t in ctx["tables"])
    rng = ranges(ctx)
    for rule in ("overspeed", "resume", "kp", "ki", "u_max", "smoke"):
        lo, hi = rng[rule]
        assert lo <= hi, rule


def test_the_trips_derived_values_are_codegens_formulas(ctx):
    cal, fx, fu = ctx["cal"], ctx["formats"]["X"]["frac"], ctx["formats"]["U"]["frac"]
    teeth = cal["crank"]["teeth"]
    # one tooth at overspeed_x, rounded up: 60e6 / (60 x 1725) us = 579.7 -> 580
    assert cal["trip_period_us"] == trip_period_us(cal["overspeed_x"], teeth, fx) == 580
    assert math.ceil(60e6 * 2**fx / (teeth * cal["overspeed_x"])) == cal["trip_period_us"]
    # the margin per mg: the identified models' largest C (r/min/s per mg) over one firing at 1.10 x rated
    c_max = max(t["c"] for t in ctx["tables"]) / 2 ** ctx["formats"]["C"]["frac"]
    h = step_time_s(1.10 * ctx["engine"]["rated_speed_rpm"], 120.0)
    assert cal["trip_rpm_per_mg"] == math.ceil(c_max * h * 2**20)
    assert cal["trip_rpm_per_mg"] / 2**20 == pytest.approx(0.1124, abs=1e-4)
    assert cal["trip_us_per_mg"] == (cal["trip_period_us"] * cal["trip_rpm_per_mg"] << fx) // cal["overspeed_x"]
    # one firing at u_max: 37 r/min
    assert cal["trip_margin_x"] == trip_margin_x(cal["trip_rpm_per_mg"], cal["u_max"], fu, fx)
    assert cal["trip_margin_x"] / 2**fx == pytest.approx(330.0 * cal["trip_rpm_per_mg"] / 2**20, abs=1e-5)
    assert trip_rpm_per_mg([1.0], 0.5) == 2**19


@pytest.fixture(scope="module")
def design():
    text = DESIGN.read_text()
    return design_from_json(text), text


def test_a_design_above_the_class_limit_or_without_a_loop_gain_is_refused(design):
    d, _text = design
    with pytest.raises(GenerationError, match=r"limits.overspeed_factor = 1.16 is above the class limit 1.15"):
        build_context(dataclasses.replace(d, params=d.params.replace(limits={"overspeed_factor": 1.16})))
    ok = build_context(dataclasses.replace(d, params=d.params.replace(limits={"overspeed_factor": 1.13})))
    assert ok["cal"]["overspeed_x"] == round(1.13 * 1500 * 2 ** ok["formats"]["X"]["frac"])
    # a gain row that sums below nothing (not all zeros: check_context refuses those): no integral gain
    # for the loop to keep, nothing for its floor to be half of
    tables = d.gain_tables()
    broken = dataclasses.replace(d)
    k = np.array(tables[0].k, dtype=float)
    # the design file's tables, one of them with its row turned negative (what design_from_json hands on)
    object.__setattr__(broken, "_file_tables", (dataclasses.replace(tables[0], k=-k),) + tuple(tables[1:]))
    ctx = build_context(broken)
    assert ctx["tables"][0]["k_sum_min"] < 0
    with pytest.raises(GenerationError, match=r"the gain row of the 600 r/min table sums to -\d+ \(raw, Q30\): "
                                              r"DOLMMPC needs a positive integral gain"):
        check_loop_gain(ctx)
    check_loop_gain(build_context(d))  # the release: positive everywhere


def test_the_page_descriptors_state_the_derived_trip_values_read_only(ctx):
    cal = calibration(ctx)
    by = {o["name"]: o for o in cal["objects"]}
    for name in ("cal.trip_period_us", "cal.trip_us_per_mg", "cal.trip_margin_x"):
        assert by[name]["derived"] and not by[name]["writable"], name
    assert not by["cal.trip_rpm_per_mg"]["writable"] and not by["cal.trip_rpm_per_mg"]["derived"]
