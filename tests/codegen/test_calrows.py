"""The calibration rows (codegen/calrows.py): each value of dg_cal declared once, and codegen, the
calibration page, the campaign and the float loop reading the same row."""

import json
import math
from pathlib import Path

import pytest

from codegen.calrows import (CRANK_ROWS, ROWS, all_rows, firmware_design_keys, rows_reading, smoke_limit_mg,
                             varied_values)
from controllers.config import BY_NAME, load_design_params
from controllers.design import ENGINE_KEYS

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ctx(pipeline):
    return json.loads((pipeline["generated"] / "dg_context.json").read_text(encoding="utf-8"))


def test_every_value_of_the_page_is_one_row_and_the_context_holds_exactly_the_rows(ctx):
    names = [r.name for r in ROWS]
    assert len(names) == len(set(names)) and len({r.name for r in CRANK_ROWS}) == len(CRANK_ROWS)
    assert set(ctx["cal"]) - {"m"} == set(names) | {"crank"}
    assert set(ctx["cal"]["crank"]) == {r.name for r in CRANK_ROWS}
    objs = {o["name"]: o for o in ctx["calibration"]["objects"] if o["symbol"] == "dg_cal"}
    assert list(objs) == [n for n, _ in all_rows()]
    for name, r in all_rows():  # the A2L's description, unit, rule and count are the row's
        o = objs[name]
        assert (o["comment"], o["unit"], o["writable"], o["derived"], o["count"]) == \
            (r.comment, r.unit, r.writable, r.rule == "derived", r.count), name


def test_every_source_a_row_names_is_a_key_of_the_design_or_an_engine_fact():
    for name, r in all_rows():
        assert set(r.design) <= set(BY_NAME), name
        assert set(r.engine) <= set(ENGINE_KEYS), name
        assert r.physical is not None or r.raw is not None, name
        assert not r.writable or r.why, f"{name}: a writable row says why its range is what it is"


def test_the_campaign_computes_each_design_key_as_codegen_did(ctx):
    """A design key drawn at its released value gives, by the row's formula, the raw value codegen
    rendered: the campaign has no formula of its own that could drift from codegen's."""
    from hil.campaign.runner import design_calibration, to_raw

    dp = load_design_params().to_dict()
    checked = set()
    for key in firmware_design_keys():
        sec, name = key.split(".")
        cal = design_calibration({key: dp[sec][name]})
        assert cal, key
        for obj, value in cal.items():
            assert to_raw(obj, value, quantised=True) == ctx["cal"][obj[len("cal."):]], (key, obj)
            checked.add(obj)
    assert checked == {n for n, r in all_rows() if r.writable and r.design}


def test_an_engine_key_drawn_recomputes_the_writable_rows_that_read_it_and_only_those():
    from hil.campaign.runner import design_calibration

    dp = load_design_params()
    got = design_calibration({}, {"rated.speed_rpm": 1400.0})
    assert got == {"cal.overspeed_x": dp.overspeed_factor * 1400.0, "cal.resume_x": dp.overspeed_resume_factor * 1400.0,
                   "cal.droop_k": dp.droop_pct / 100.0 * 1400.0 / 300.0}
    assert design_calibration({}, {"inertia.engine_kg_m2": 6.5, "combustion.kt4": 0.9}) == {}
    # a design key together with an engine key: both in force in the one formula
    got = design_calibration({"limits.overspeed_factor": 1.12}, {"rated.speed_rpm": 1400.0})
    assert got["cal.overspeed_x"] == pytest.approx(1.12 * 1400.0)


def test_a_design_key_no_writable_row_reads_is_refused_by_name():
    from hil.campaign.runner import design_calibration
    from hil.campaign.spec import CampaignError

    with pytest.raises(CampaignError, match="mpc.prediction_horizon"):
        design_calibration({"mpc.prediction_horizon": 12})


def test_the_rows_a_key_reads_are_found_from_the_rows():
    assert [n for n, _ in rows_reading(["limits.lambda_min"])] == ["cal.smoke_pa"]
    assert [n for n, _ in rows_reading((), ["rated_fuel_mg"])] == ["cal.droop_k"]
    assert rows_reading((), ["teeth"]) == ()  # the crank wheel's rows are read-only


def test_the_float_loop_and_the_firmware_have_one_smoke_limit(ctx):
    """The float governor's limit is the row's formula, and the firmware's smoke_pa is that formula
    per pascal within half an LSB of its format."""
    from hil.loop.governor import fuel_limit

    dp = load_design_params()
    for boost_pa in (1.0e5, 2.5e5, 4.0e5):
        assert fuel_limit(dp, boost_pa) == min(dp.u_max_mg, smoke_limit_mg(dp, boost_pa))
    frac = ctx["formats"]["SMP"]["frac"]
    assert abs(ctx["cal"]["smoke_pa"] / 2.0**frac - smoke_limit_mg(dp, 1.0)) <= 0.5 * 2.0**-frac
    assert varied_values(dp, {}, ["limits.afr_stoich"]) == {"cal.smoke_pa": smoke_limit_mg(dp, 1000.0) / 1000.0}
    assert math.isclose(smoke_limit_mg(dp, 1000.0) / 1000.0, smoke_limit_mg(dp, 1.0), rel_tol=1e-15)


def test_the_spec_takes_the_design_keys_the_rows_read():
    from hil.campaign.spec import FIRMWARE_DESIGN_KEYS

    assert set(FIRMWARE_DESIGN_KEYS) == {k for _, r in all_rows() if r.writable and r.physical for k in r.design}
    assert "limits.u_max_mg" in FIRMWARE_DESIGN_KEYS and "mpc.prediction_horizon" not in FIRMWARE_DESIGN_KEYS


@pytest.mark.parametrize("key, low, high", [("limits.lambda_min", 1.25, 1.3), ("limits.afr_stoich", 14.5, 15.0),
                                            ("limits.air_mg_per_bar", 2200.0, 2350.0)])
def test_a_campaign_may_draw_a_design_key_up_to_its_released_value(key, low, high):
    """A design key drawn at its released value gives the released raw value (the row quantises it as
    codegen did): the spec must not refuse it as outside the write range. (It did for the smoke limit:
    the released physical value lies a fraction of an LSB above the rounded raw maximum.)"""
    import tomllib

    from hil.campaign.spec import spec_from_dict

    raw = tomllib.loads((ROOT / "campaigns" / "tiny.toml").read_text(encoding="utf-8"))
    raw["design"] = {key: {"dist": "uniform", "low": low, "high": high}}
    spec = spec_from_dict(raw, source="tiny+")
    assert key in spec.dists["design"]


def test_the_c_initialiser_of_the_page_is_laid_out_from_the_rows(ctx, pipeline):
    """Every row's member appears once in the generated dg_cal initialiser, with its context value
    (and the U suffix of an unsigned scalar)."""
    import re

    text = (pipeline["generated"] / "dg_tables.c").read_text(encoding="utf-8")
    for name, r in all_rows():
        member = name.rsplit(".", 1)[1]
        v = ctx["cal"]["crank"][member] if name.startswith("cal.crank.") else ctx["cal"][member]
        want = "{ " + ", ".join(map(str, v)) + " }" if isinstance(v, list) else \
            f"{v}U" if r.ctype.startswith("uint") else str(v)
        page = text.split("dg_cal_ref", 1)[1].split("};", 1)[0]
        assert len(re.findall(rf"\.{member} = {re.escape(want)}(?=[, \n])", page)) == 1, (name, want)


def test_a_firmware_campaign_refuses_an_engine_draw_that_takes_a_row_outside_its_write_range():
    """rated.speed_rpm drawn down to 1400 r/min takes cal.overspeed_x (1.15 x rated) below its write
    range (above 1.10 x the generated 1500): refused when the spec is read, naming both; a draw whose
    rows stay inside is taken."""
    import tomllib

    from hil.campaign.spec import CampaignError, spec_from_dict

    raw = tomllib.loads((ROOT / "campaigns" / "tiny.toml").read_text(encoding="utf-8"))
    raw["engine"]["rated.speed_rpm"] = {"dist": "uniform", "low": 1400.0, "high": 1500.0}
    with pytest.raises(CampaignError, match=r"\[engine\] rated.speed_rpm = 1400: cal.overspeed_x .* outside its write"):
        spec_from_dict(raw, source="tiny+")
    raw["engine"]["rated.speed_rpm"] = {"dist": "uniform", "low": 1480.0, "high": 1500.0}
    assert "rated.speed_rpm" in spec_from_dict(raw, source="tiny+").dists["engine"]
