"""Code generation: deterministic output, formats, refusals, the render context."""

import json
import re

import jinja2
import numpy as np
import pytest

import codegen.generate as gen
from codegen.fixedpoint import FormatError, choose
from codegen.generate import GenerationError, build_context, generate, render
from controllers.design_file import design_from_json, load_design
from hil.host.build import DESIGN, GENERATED


@pytest.fixture(scope="module")
def design_text():
    return DESIGN.read_text()


def test_output_is_byte_identical_and_carries_the_design_hash_not_a_date(design_text):
    d = design_from_json(design_text)
    a = generate(d, design_text=design_text)
    b = generate(design_from_json(design_text), design_text=design_text)
    assert a == b
    assert set(a) == {"dg_formats.h", "dg_tables.h", "dg_tables.c", "dg_context.json"}
    digest = json.loads(a["dg_context.json"])["design_sha256"]
    for name in ("dg_formats.h", "dg_tables.h", "dg_tables.c"):
        assert digest in a[name]
        assert not re.search(r"\b20\d\d-\d\d-\d\d\b|\d\d:\d\d:\d\d", a[name])


def test_quantised_tables_are_within_half_an_lsb(design_text):
    d = design_from_json(design_text)
    ctx = build_context(d, design_text=design_text)
    fk = ctx["formats"]["K"]["frac"]
    for t, ref in zip(ctx["tables"], d.gain_tables()):
        np.testing.assert_allclose(np.array(t["k"]) / 2**fk, ref.k, atol=0.5 * 2**-fk + 1e-15)
    assert ctx["error_bound_mg"] < ctx["tolerance_mg"]


def test_templates_refuse_a_missing_value(design_text):
    ctx = build_context(design_from_json(design_text), design_text=design_text)
    del ctx["cal"]["r0"]
    with pytest.raises(jinja2.UndefinedError):
        render(ctx)


def test_a_value_that_would_overflow_is_refused_by_name(design_text):
    import dataclasses

    from controllers.design import LinearModel

    d = design_from_json(design_text)
    wild = (LinearModel(600.0, -1.45, 1e6),) + d.linear[1:]  # C u_max: a model rate of 3e8 r/min/s
    with pytest.raises(GenerationError, match="disturbance"):
        build_context(dataclasses.replace(d, linear=wild))
    with pytest.raises(FormatError, match="speed"):
        choose("speed", 2.0**28, unit="r/min")


def test_an_error_bound_over_the_tolerance_is_refused(design_text, monkeypatch):
    monkeypatch.setattr(gen, "TOLERANCE_SHARE", 1e-9)
    with pytest.raises(GenerationError, match="worst-case error"):
        build_context(design_from_json(design_text), design_text=design_text)


def test_a_design_without_engine_facts_is_refused(design_text):
    import dataclasses

    d = dataclasses.replace(design_from_json(design_text), engine={})
    with pytest.raises(GenerationError, match="engine facts"):
        build_context(d)


def test_generated_files_on_disk_match_the_design():
    text = DESIGN.read_text()
    files = generate(load_design(DESIGN), design_text=text)
    for name, content in files.items():
        assert (GENERATED / name).read_text() == content


def test_every_feedback_gain_generates_its_own_constant(design_text):
    import dataclasses

    d = design_from_json(design_text)
    etas = {}
    for eta in (0.0, 0.5, 1.0):
        dd = dataclasses.replace(d, params=d.params.replace(mpc={"feedback_gain": eta}))
        etas[eta] = build_context(dd)["cal"]["eta"]
    assert etas[0.0] == 0 and etas[1.0] == 2 * etas[0.5] > 0


def test_tables_carry_the_exact_sums_of_their_gain_row(design_text):
    """k_cum and w_cum (the closed-form first move over the ramped reference) are the integer
    prefix sums of the quantised row, in every table."""
    ctx = build_context(design_from_json(design_text), design_text=design_text)
    for t in ctx["tables"]:
        k = t["k"]
        assert t["k_cum"] == [sum(k[:n]) for n in range(len(k) + 1)]
        assert t["w_cum"] == [sum((j + 1) * v for j, v in enumerate(k[:n])) for n in range(len(k) + 1)]
        assert sum(abs(v) for v in k) < 2**32


def test_a_gain_row_too_large_for_the_int64_first_move_is_refused(design_text, monkeypatch):
    import dataclasses

    d = design_from_json(design_text)
    rows = d.gain_tables()
    # 0.3 per entry over the paper's 15 (4.5 in all), whatever the design's horizon
    big = [dataclasses.replace(t, k=np.full_like(np.asarray(t.k, dtype=float), 4.5 / len(t.k))) for t in rows]
    monkeypatch.setattr(type(d), "gain_tables", lambda self: big)
    with pytest.raises(GenerationError, match="gain row .* sums to"):
        build_context(d, design_text=design_text)


def test_a_model_without_a_guard_bit_for_the_table_switch_is_refused(design_text, monkeypatch):
    """B or C at the top of its format (|B| = 2^30 in Q F_B) would overflow the int32 difference
    the firmware's bumpless table switch forms: refused by name."""
    import dataclasses

    d = design_from_json(design_text)
    rows = d.gain_tables()
    edge = [dataclasses.replace(rows[0], b=-4.0)] + list(rows[1:])  # the largest |B|, 4 -> Q28: exactly 2^30
    monkeypatch.setattr(type(d), "gain_tables", lambda self: edge)
    with pytest.raises(GenerationError, match="B of the .* no guard bit"):
        build_context(d, design_text=design_text)


# ------------------------------------------------------------------ validation (validate.py) --
def test_the_engine_fact_ranges_are_those_of_the_engine_file():
    """codegen does not import plant: its copy of the ranges is held to plant/params.py's."""
    import dataclasses

    from codegen.validate import ENGINE_FACTS
    from plant import params as pp

    sections = {"rated": pp.Rated, "geometry": pp.Geometry, "injector": pp.Injector, "sensors": pp.Sensors}
    for key, (toml, lo, hi, hi_open) in ENGINE_FACTS.items():
        section, name = toml.split(".")
        meta = {f.name: f.metadata for f in dataclasses.fields(sections[section])}[name]
        if "range" in meta:
            plo, phi, lo_open, phi_open = meta["range"]
            assert (lo, hi, hi_open) == (plo, phi, phi_open) and not lo_open, key


def test_engine_facts_of_the_engine_file_are_the_ones_identify_writes(design_text):
    from codegen.validate import engine_facts
    from plant.params import load_engine_params

    assert engine_facts(load_engine_params()) == json.loads(design_text)["engine"]


def test_the_decoder_gets_the_control_points_of_the_design_timing(design_text):
    d = design_from_json(design_text)
    assert (d.params.control_phase_deg, d.params.control_interval_deg) == (60.0, 120.0)  # design.toml [timing]
    crank = build_context(d, design_text=design_text)["cal"]["crank"]
    # 60 deg before the TDCs at k x 120 deg: control points at 60 deg + k x 120 deg
    assert (crank["ctrl_phase_deg10"], crank["ctrl_interval_deg10"]) == (600, 1200)


def test_the_overspeed_cut_and_stall_time_come_from_the_design_limits(design_text):
    import dataclasses

    d = design_from_json(design_text)
    rated = d.engine["rated_speed_rpm"]
    cal = build_context(d, design_text=design_text)["cal"]
    fx = build_context(d, design_text=design_text)["formats"]["X"]["frac"]
    assert (d.params.overspeed_factor, d.params.overspeed_resume_factor, d.params.stall_time_s) == (1.15, 1.10, 0.5)
    assert (cal["overspeed_x"], cal["resume_x"], cal["stall_us"]) == (
        round(1.15 * rated * 2**fx), round(1.10 * rated * 2**fx), 500_000)
    other = dataclasses.replace(d, params=d.params.replace(limits={"overspeed_factor": 1.12, "stall_time_s": 0.25}))
    cal2 = build_context(other)["cal"]
    assert cal2["overspeed_x"] == round(1.12 * rated * 2**fx) and cal2["stall_us"] == 250_000
    assert cal2["trip_period_us"] > cal["trip_period_us"]  # the trip's tooth period follows the limit
    # a limit above the class's (IACS UR M3: 1.15 x rated), or below the governor's own on a rejection
    for factor in (1.2, 1.05):
        bad = dataclasses.replace(d, params=d.params.replace(limits={"overspeed_factor": factor,
                                                                     "overspeed_resume_factor": 1.01}))
        with pytest.raises(GenerationError, match=rf"limits.overspeed_factor = {factor:g} is .*allowed \[1.1, 1.15\]"):
            build_context(bad)
    # the boost plausibility limits come from the same table
    lim = build_context(d, design_text=design_text)["limits"]
    assert (lim["boost_min_pa"], lim["boost_max_pa"]) == (20_000, 1_000_000)
    lim2 = build_context(dataclasses.replace(d, params=d.params.replace(limits={"boost_min_kpa": 30.0})))["limits"]
    assert lim2["boost_min_pa"] == 30_000


@pytest.mark.parametrize("section,changes,match", [
    ("limits", {"overspeed_factor": 1.6}, r"limits.overspeed_factor = 1.6 is out of range; allowed \[1.01, 1.5\]"),
    ("limits", {"overspeed_resume_factor": 1.15}, "must be below limits.overspeed_factor"),
    ("limits", {"stall_time_s": 0.0}, r"limits.stall_time_s = 0.0 is out of range; allowed \[0.01, 10\]"),
    ("limits", {"boost_min_kpa": 400.0, "boost_max_kpa": 300.0}, "must be below limits.boost_max_kpa"),
    ("limits", {"boost_max_kpa": 5000.0}, r"limits.boost_max_kpa = 5000.0 is out of range; allowed \[100, 4000\]"),
    ("timing", {"control_interval_deg": 100.0}, "must divide the 720 deg cycle"),
    ("timing", {"control_phase_deg": 130.0}, "must be at most timing.control_interval_deg"),
])
def test_the_limits_and_timing_are_validated_by_name(design_text, section, changes, match):
    from controllers.config import DesignError

    with pytest.raises(DesignError, match=match):
        design_from_json(design_text).params.replace(**{section: changes})


@pytest.mark.parametrize("changes,match", [
    ({"control_interval_deg": 90.0}, "not one firing of engine.cylinders = 6"),
    ({"control_phase_deg": 15.0}, r"the command comes 7 deg before the start of injection .* at least 2 teeth"),
])
def test_generation_refuses_a_timing_the_firmware_does_not_run(design_text, changes, match):
    import dataclasses

    from codegen.validate import check_design
    from controllers.config import DesignError

    d = design_from_json(design_text)
    with pytest.raises(DesignError, match=match):
        check_design(dataclasses.replace(d, params=d.params.replace(timing=changes)))


@pytest.mark.parametrize("cam_deg,tooth", [(687.0, 41), (30.0, 52), (438.0 + 1.0, 0), (59.0, 56)])
def test_the_cam_tooth_is_counted_in_revolution_1(design_text, cam_deg, tooth):
    """Revolution 1 runs from first_tooth_deg + 360 to first_tooth_deg + 720, wrapping at 720: a cam
    edge at 30 deg follows tooth 52 of it (the C once got -8 there, which the decoder refuses)."""
    import dataclasses

    d = design_from_json(design_text)
    dd = dataclasses.replace(d, engine={**d.engine, "cam_edge_deg": cam_deg})
    generate(dd)  # accepted
    assert build_context(dd)["cal"]["crank"]["cam_tooth"] == tooth


def test_a_design_made_in_memory_is_validated_by_generate_too(design_text):
    import dataclasses

    from controllers.config import DesignError
    from controllers.design import PidGains

    d = design_from_json(design_text)
    with pytest.raises(DesignError, match=r"pid\.ti_s = 0\.0 is out of range; allowed \(0, inf\)"):
        generate(dataclasses.replace(d, pid=PidGains(d.pid.kp, 0.0, 0.0, d.pid.tf_s)))
    with pytest.raises(DesignError, match=r"engine\.teeth = 7: .*0\.1 deg"):
        generate(dataclasses.replace(d, engine={**d.engine, "teeth": 7}))


def test_generate_compares_the_engine_facts_with_the_engine_file_it_is_given(design_text):
    import dataclasses

    from controllers.config import DesignError
    from plant.params import load_engine_params

    d = design_from_json(design_text)
    engine = load_engine_params()
    assert generate(d, design_text=design_text, engine=engine) == generate(d, design_text=design_text)
    other = dataclasses.replace(d, engine={**d.engine, "injector_dead_time_us": 260.0})
    generate(other)  # a plausible engine
    with pytest.raises(DesignError, match=r"engine\.injector_dead_time_us = 260\.0 .* injector\.dead_time_us = 250\.0"):
        generate(other, engine=engine)


def test_a_copy_of_a_design_read_from_a_file_computes_its_own_tables(design_text):
    """dataclasses.replace makes a new design (other weights here): it must not hand out the
    tables of the file the original came from."""
    import dataclasses

    d = design_from_json(design_text)
    dd = dataclasses.replace(d, params=d.params.replace(mpc={"gamma_u": 0.8}))
    assert not np.allclose(dd.gain_tables()[0].k, d.gain_tables()[0].k)
    np.testing.assert_array_equal(dd.gain_tables()[0].k, dd.model_tables()[0].k)
