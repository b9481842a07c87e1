"""Code generation: deterministic output, formats, refusals, the render context."""

import json
import re

import jinja2
import numpy as np
import pytest

import codegen.generate as gen
from codegen.fixedpoint import FormatError, choose
from codegen.generate import GenerationError, build_context, generate, render
from controllers.design import design_from_json, load_design
from hil.ecu_build import DESIGN, ensure_generated


@pytest.fixture(scope="module")
def design_text():
    ensure_generated()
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
    ensure_generated()
    from hil.ecu_build import GENERATED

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
    big = [dataclasses.replace(t, k=np.full_like(np.asarray(t.k, dtype=float), 0.3)) for t in rows]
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
