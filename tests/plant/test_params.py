"""The engine parameter file: schema, loader, validation (plant/params.py)."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tomllib
from pathlib import Path

import pytest

from plant import params as params_mod
from plant.params import (
    DEFAULT_PATH,
    EngineParams,
    Injector,
    ParameterError,
    Valves,
    load_engine_params,
    params_from_dict,
    to_dict,
)

SECTIONS = (
    "rated", "geometry", "valves", "combustion", "manifolds", "turbo",
    "friction", "inertia", "propeller", "alternator", "injector", "starter", "sensors",
)

with DEFAULT_PATH.open("rb") as _fh:
    DEFAULT_DOC: dict = tomllib.load(_fh)

DEFAULT = load_engine_params()


# ------------------------------------------------------------------------ helpers --
def _toml_value(v) -> str:
    if isinstance(v, bool):  # before int: bool is an int subclass
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string for plain text
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def dump_toml(doc: dict) -> str:
    """A tiny TOML writer for a document of flat tables (numbers, bools, strings, lists).

    A top-level non-table value is written before the tables, as TOML requires.
    """
    head, body = [], []
    for name, table in doc.items():
        if isinstance(table, dict):
            body.append(f"[{name}]")
            body.extend(f"{k} = {_toml_value(v)}" for k, v in table.items())
            body.append("")
        else:
            head.append(f"{name} = {_toml_value(table)}")
    return "\n".join(head + [""] + body)


def modified(changes: dict[str, dict] | None = None, *, drop: tuple[str, ...] = ()) -> dict:
    """The default document with ``{section: {key: value}}`` changes; ``drop`` = "sec" or "sec.key"."""
    doc = copy.deepcopy(DEFAULT_DOC)
    for sec, kv in (changes or {}).items():
        doc.setdefault(sec, {}).update(kv)
    for item in drop:
        if "." in item:
            sec, key = item.split(".", 1)
            del doc[sec][key]
        else:
            del doc[item]
    return doc


@pytest.fixture
def write(tmp_path: Path):
    """write(doc or text, name="engine.toml") -> path of the file in tmp_path."""

    def _write(doc, name: str = "engine.toml") -> Path:
        path = tmp_path / name
        if isinstance(doc, bytes):
            path.write_bytes(doc)
        else:
            path.write_text(doc if isinstance(doc, str) else dump_toml(doc), encoding="utf-8")
        return path

    return _write


@pytest.fixture
def load_error(write):
    """load_error(doc) -> the ParameterError message of loading ``doc`` from a file."""

    def _load_error(doc) -> str:
        path = write(doc)
        with pytest.raises(ParameterError) as info:
            load_engine_params(path)
        msg = str(info.value)
        assert str(path) in msg, f"message does not name the file: {msg}"
        return msg

    return _load_error


def test_toml_writer_round_trips_the_default_file():
    assert tomllib.loads(dump_toml(DEFAULT_DOC)) == DEFAULT_DOC
    odd = {"s": {"a": math.inf, "b": -math.inf, "c": True, "d": "x\"y", "e": [1, 2], "f": 1e-5}}
    back = tomllib.loads(dump_toml(odd))
    assert back == odd
    assert math.isnan(tomllib.loads(dump_toml({"s": {"n": math.nan}}))["s"]["n"])


# ---------------------------------------------------------------- default & round trip --
def test_default_file_loads_with_every_section():
    p = load_engine_params()
    assert isinstance(p, EngineParams)
    assert set(DEFAULT_DOC) == set(SECTIONS)
    for name in SECTIONS:
        section = getattr(p, name)
        assert dataclasses.is_dataclass(section)
        assert {f.name for f in dataclasses.fields(section)} == set(DEFAULT_DOC[name])
    assert p.source == str(DEFAULT_PATH)
    assert load_engine_params(DEFAULT_PATH) == p
    assert load_engine_params(str(DEFAULT_PATH)) == p
    # a few values straight from the file
    assert p.rated.speed_rpm == 1500.0
    assert p.geometry.cylinders == 6 and isinstance(p.geometry.cylinders, int)
    assert p.geometry.firing_order == (1, 5, 3, 6, 2, 4)


def test_to_dict_has_the_shape_of_the_file():
    d = to_dict(DEFAULT)
    assert list(d) == list(SECTIONS)
    assert d == DEFAULT_DOC
    assert d["geometry"]["firing_order"] == [1, 5, 3, 6, 2, 4]


def test_to_dict_params_from_dict_round_trip_is_equal():
    p = DEFAULT
    back = params_from_dict(to_dict(p), source=p.source)
    assert back == p
    assert to_dict(back) == to_dict(p)
    # without the source the objects differ only in it (source takes part in ==)
    assert params_from_dict(to_dict(p)) == dataclasses.replace(p, source="<dict>")


def test_round_trip_through_a_written_file(write):
    path = write(to_dict(DEFAULT))
    p = load_engine_params(path)
    assert dataclasses.replace(p, source=DEFAULT.source) == DEFAULT
    assert p.source == str(path)


def test_a_file_read_again_is_the_same_parameters_until_its_text_changes(write):
    """load_engine_params keeps its answer per (path, text): a campaign reads the file every run."""
    doc = to_dict(DEFAULT)
    path = write(doc)
    a = load_engine_params(path)
    assert load_engine_params(path) is a
    doc["rated"]["speed_rpm"] = 1400.0
    write(doc)  # the same path, another text: read again, validated again
    b = load_engine_params(path)
    assert b is not a and b.rated.speed_rpm == 1400.0 and a.rated.speed_rpm == DEFAULT.rated.speed_rpm
    doc["rated"]["speed_rpm"] = -1.0
    write(doc)
    with pytest.raises(ParameterError, match="speed_rpm"):
        load_engine_params(path)


def test_integer_values_of_float_keys_become_floats(write):
    p = load_engine_params(write(modified({"rated": {"speed_rpm": 1400}})))
    assert p.rated.speed_rpm == 1400.0 and type(p.rated.speed_rpm) is float


# ------------------------------------------------------------- unknown and missing --
def test_unknown_key_in_a_section(load_error):
    msg = load_error(modified({"geometry": {"bore_mm": 135.0}}))
    assert "[geometry]" in msg and "bore_mm" in msg and "unknown key" in msg


def test_unknown_section(load_error):
    doc = modified()
    doc["gearbox"] = {"ratio": 1.0}
    msg = load_error(doc)
    assert "gearbox" in msg and "unknown section" in msg


@pytest.mark.parametrize(
    "section, key, rng",
    [
        ("geometry", "bore_m", "[0.05, 0.5]"),
        ("rated", "speed_rpm", "[100, 5000]"),
        ("combustion", "kt6", "[-10, 0)"),
        ("sensors", "teeth", "[12, 360]"),
        ("alternator", "efficiency", "(0.5, 1]"),
        ("alternator", "inertia_kg_m2", "[0, 10000]"),
    ],
)
def test_missing_key_names_it_and_its_range(load_error, section, key, rng):
    msg = load_error(modified(drop=(f"{section}.{key}",)))
    assert f"[{section}]" in msg and "missing" in msg
    assert key in msg and rng in msg


def test_missing_firing_order_is_named(load_error):
    msg = load_error(modified(drop=("geometry.firing_order",)))
    assert "[geometry]" in msg and "firing_order" in msg


@pytest.mark.parametrize("section", ["turbo", "sensors", "rated", "alternator"])
def test_missing_section(load_error, section):
    msg = load_error(modified(drop=(section,)))
    assert f"[{section}]" in msg and "missing section" in msg


def test_section_that_is_not_a_table(load_error):
    doc = modified(drop=("friction",))
    doc = {"friction": 5, **doc}  # a top-level key, not a table
    msg = load_error(doc)
    assert "[friction]" in msg and "table" in msg


def test_document_that_is_not_a_dict():
    with pytest.raises(ParameterError):
        params_from_dict([1, 2, 3])  # type: ignore[arg-type]


# ----------------------------------------------------------------------- wrong type --
@pytest.mark.parametrize(
    "section, key, value, rng",
    [
        ("geometry", "bore_m", "0.135", "[0.05, 0.5]"),  # a string where a number is expected
        ("rated", "speed_rpm", "fast", "[100, 5000]"),
        ("geometry", "cylinders", 6.0, "[6, 6]"),  # a float where an int is expected
        ("sensors", "teeth", 60.0, "[12, 360]"),
        ("sensors", "teeth", "60", "[12, 360]"),
        ("rated", "speed_rpm", True, "[100, 5000]"),  # a bool where a number is expected
        ("geometry", "cylinders", True, "[6, 6]"),
        ("friction", "kf1", False, "[0, 100]"),
        ("geometry", "bore_m", [0.135], "[0.05, 0.5]"),
    ],
)
def test_wrong_type(load_error, section, key, value, rng):
    msg = load_error(modified({section: {key: value}}))
    assert f"{section}.{key}" in msg
    assert rng in msg
    assert "expected" in msg


@pytest.mark.parametrize(
    "value",
    [
        [1.0, 5.0, 3.0, 6.0, 2.0, 4.0],
        ["1", "5", "3", "6", "2", "4"],
        [True, 5, 3, 6, 2, 4],
        [1, 5, 3, 6, 2, 4.5],
        154362,
        "1-5-3-6-2-4",
    ],
)
def test_firing_order_must_be_a_list_of_ints(load_error, value):
    msg = load_error(modified({"geometry": {"firing_order": value}}))
    assert "geometry.firing_order" in msg and "list of integers" in msg


# --------------------------------------------------------------------- out of range --
# (section, key, lo, hi, lo_open, hi_open, printed range)
RANGES = [
    ("geometry", "bore_m", 0.05, 0.5, False, False, "[0.05, 0.5]"),
    ("rated", "speed_rpm", 100.0, 5000.0, False, False, "[100, 5000]"),
    ("rated", "power_w", 1e3, 10e6, False, False, "[1000, 1e+07]"),
    ("combustion", "kt1", -1e-6, 1e-6, False, False, "[-1e-06, 1e-06]"),
    ("combustion", "kt6", -10.0, 0.0, False, True, "[-10, 0)"),
    ("manifolds", "volumetric_efficiency", 0.5, 1.1, False, False, "[0.5, 1.1]"),
    ("turbo", "compressor_efficiency", 0.3, 0.9, False, False, "[0.3, 0.9]"),
    ("injector", "dead_time_us", 0.0, 2000.0, False, False, "[0, 2000]"),
    ("friction", "kf1", 0.0, 100.0, False, False, "[0, 100]"),
    ("sensors", "first_tooth_deg", 0.0, 360.0, False, True, "[0, 360)"),
    ("sensors", "cam_edge_deg", 0.0, 720.0, False, True, "[0, 720)"),
    ("alternator", "inertia_kg_m2", 0.0, 1e4, False, False, "[0, 10000]"),
    ("alternator", "efficiency", 0.5, 1.0, True, False, "(0.5, 1]"),
]
INT_RANGES = [
    ("sensors", "teeth", 12, 360, "[12, 360]"),
    ("sensors", "missing_teeth", 1, 3, "[1, 3]"),
    ("geometry", "cylinders", 6, 6, "[6, 6]"),
]


def _out_of_range_cases():
    for sec, key, lo, hi, lo_open, hi_open, rng in RANGES:
        span = hi - lo
        below = lo if lo_open else lo - 0.01 * span
        above = hi if hi_open else hi + 0.01 * span
        for label, v in (("below", below), ("above", above), ("nan", math.nan),
                         ("inf", math.inf), ("-inf", -math.inf)):
            yield pytest.param(sec, key, v, rng, id=f"{sec}.{key}-{label}")
    for sec, key, lo, hi, rng in INT_RANGES:
        for label, v in (("below", lo - 1), ("above", hi + 1)):
            yield pytest.param(sec, key, v, rng, id=f"{sec}.{key}-{label}")


@pytest.mark.parametrize("section, key, value, rng", list(_out_of_range_cases()))
def test_out_of_range(load_error, section, key, value, rng):
    msg = load_error(modified({section: {key: value}}))
    assert f"{section}.{key}" in msg
    assert rng in msg


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_nan_and_inf_for_an_int_key(load_error, value):
    msg = load_error(modified({"sensors": {"teeth": value}}))
    assert "sensors.teeth" in msg and "[12, 360]" in msg


@pytest.mark.parametrize(
    "section, key, value",
    [
        ("geometry", "bore_m", 0.05), ("geometry", "bore_m", 0.5),
        ("rated", "speed_rpm", 100.0), ("rated", "speed_rpm", 5000.0),
        ("rated", "power_w", 1e3), ("rated", "power_w", 10e6),
        ("combustion", "kt1", -1e-6), ("combustion", "kt1", 1e-6),
        ("combustion", "kt6", -10.0), ("combustion", "kt6", -1e-9),
        ("friction", "kf1", 0.0), ("friction", "kf1", 100.0),
        ("injector", "dead_time_us", 0.0),
        ("sensors", "first_tooth_deg", 0.0), ("sensors", "first_tooth_deg", 359.999),
        ("sensors", "teeth", 12), ("sensors", "teeth", 360),
        ("sensors", "missing_teeth", 1), ("sensors", "missing_teeth", 3),
    ],
)
def test_values_at_the_ends_of_closed_ranges_are_accepted(write, section, key, value):
    p = load_engine_params(write(modified({section: {key: value}})))
    assert getattr(getattr(p, section), key) == value


def test_huge_integer_is_a_parameter_error(load_error):
    # tomllib accepts integers of any size; 10**400 does not fit a float
    msg = load_error(modified({"geometry": {"bore_m": 10**400}}))
    assert "geometry.bore_m" in msg and "[0.05, 0.5]" in msg


def test_huge_integer_via_replace_is_a_parameter_error():
    with pytest.raises(ParameterError, match=r"geometry\.bore_m"):
        DEFAULT.replace(geometry={"bore_m": 10**400})


# --------------------------------------------------------------------- cross checks --
@pytest.mark.parametrize(
    "order",
    [[1, 5, 3, 6, 2, 2], [1, 2, 3, 4, 5], [1, 2, 3, 4, 5, 6, 1], [0, 1, 2, 3, 4, 5], [1, 2, 3, 4, 5, 7]],
)
def test_firing_order_not_a_permutation(load_error, order):
    msg = load_error(modified({"geometry": {"firing_order": order}}))
    assert "geometry.firing_order" in msg and "permutation" in msg


def test_evo_plus_blowdown_past_ivo_cannot_be_written_in_range(write):
    # evo_deg <= 180, blowdown_deg <= 120 and ivo_deg >= 300: the ranges alone make
    # evo + blowdown <= ivo, so the extreme combination is valid ...
    p = load_engine_params(write(modified({"valves": {"evo_deg": 180.0, "blowdown_deg": 120.0, "ivo_deg": 300.0}})))
    assert p.valves.evo_deg + p.valves.blowdown_deg == p.valves.ivo_deg


def test_evo_plus_blowdown_past_ivo_check_itself():
    # ... and the cross check can only be reached with values that bypass the range checks
    bad = dataclasses.replace(DEFAULT, valves=dataclasses.replace(DEFAULT.valves, evo_deg=180.0, blowdown_deg=121.0, ivo_deg=300.0))
    with pytest.raises(ParameterError, match=r"evo_deg \+ blowdown_deg \(301\) must not pass ivo_deg \(300\)"):
        params_mod._cross_checks(bad)
    params_mod._cross_checks(DEFAULT)  # the default is consistent


def test_evc_not_after_ivo(load_error):
    msg = load_error(modified({"valves": {"ivo_deg": 360.0, "evc_deg": 360.0}}))
    assert "valves.evc_deg" in msg and "ivo_deg" in msg


@pytest.mark.parametrize(
    "soi",
    [
        {"soi_nominal_deg": -40.0},  # before soi_min = -30
        {"soi_nominal_deg": 20.0},  # after soi_max = 10
        {"soi_min_deg": 5.0, "soi_max_deg": 0.0, "soi_nominal_deg": 2.0},  # min after max
    ],
)
def test_soi_nominal_outside_soi_window(load_error, soi):
    msg = load_error(modified({"injector": soi}))
    assert "soi_nominal_deg" in msg and "soi_min_deg" in msg and "soi_max_deg" in msg


def test_soi_min_too_close_to_ivc(load_error):
    msg = load_error(modified({"injector": {"soi_min_deg": -50.0}, "valves": {"ivc_deg": 620.0}}))
    assert "injector.soi_min_deg" in msg and "need >= -40" in msg


def test_fuel_max_below_rated_fuel(load_error):
    msg = load_error(modified({"injector": {"fuel_max_mg": 290.0}}))  # rated.fuel_mg = 295
    assert "injector.fuel_max_mg" in msg and "rated.fuel_mg" in msg


def test_pulse_max_too_short_for_fuel_max(load_error):
    # (2000 - 250) us x 150 mg/ms = 262.5 mg < 330 mg; 330 mg needs 250 + 2200 = 2450 us
    msg = load_error(modified({"injector": {"pulse_max_us": 2000.0}}))
    assert "injector.pulse_max_us" in msg and "fuel_max_mg" in msg and "need >= 2450" in msg


def test_pulse_max_exactly_enough_is_accepted(write):
    p = load_engine_params(write(modified({"injector": {"pulse_max_us": 2450.0}})))
    assert p.injector.fuel_mg_from_pulse(p.injector.pulse_max_us) == pytest.approx(330.0)


@pytest.mark.parametrize("conrod", [0.10, 0.12, 0.12225])  # 1.5 x crank radius = 0.12225 m
def test_conrod_too_short(load_error, conrod):
    msg = load_error(modified({"geometry": {"conrod_m": conrod}}))
    assert "geometry.conrod_m" in msg and "crank radius" in msg


@pytest.mark.parametrize(
    "sensors", [{"teeth": 50}, {"teeth": 13}, {"teeth": 359}, {"teeth": 12, "missing_teeth": 3}]
)
def test_teeth_must_divide_360_and_exceed_missing(load_error, sensors):
    msg = load_error(modified({"sensors": sensors}))
    assert f"teeth = {sensors['teeth']}" in msg and "divide 360" in msg


@pytest.mark.parametrize("cutout", [50.0, 60.0])  # initial_speed_rpm = 60
def test_starter_cutout_not_above_initial_speed(load_error, cutout):
    msg = load_error(modified({"starter": {"cutout_rpm": cutout}}))
    assert "starter.cutout_rpm" in msg and "initial_speed_rpm" in msg


# -------------------------------------------------------------- unreadable files --
def test_invalid_toml_names_the_path(load_error):
    msg = load_error("[rated\npower_w = 400e3\n")
    assert "not valid TOML" in msg


def test_duplicate_key_is_invalid_toml(load_error):
    text = dump_toml(DEFAULT_DOC).replace("[rated]\n", "[rated]\nspeed_rpm = 1400.0\n", 1)
    msg = load_error(text)
    assert "not valid TOML" in msg


def test_missing_file_names_the_path(tmp_path):
    path = tmp_path / "no" / "such.toml"
    with pytest.raises(ParameterError) as info:
        load_engine_params(path)
    assert type(info.value) is ParameterError and not isinstance(info.value, OSError)
    assert str(path) in str(info.value)


def test_directory_instead_of_file_names_the_path(tmp_path):
    with pytest.raises(ParameterError) as info:
        load_engine_params(tmp_path)
    assert str(tmp_path) in str(info.value)


def test_file_that_is_not_utf8_is_a_parameter_error(write):
    # a file that is not UTF-8 text is not valid TOML either: it should be refused like one
    path = write(b"[rated]\npower_w = 4\xff00.0\n")
    with pytest.raises(ParameterError) as info:
        load_engine_params(path)
    assert str(path) in str(info.value)


# ------------------------------------------------------------------------- replace --
def test_replace_changes_one_value_and_validates():
    new = DEFAULT.replace(rated={"speed_rpm": 1400.0})
    assert isinstance(new, EngineParams)
    assert new.rated.speed_rpm == 1400.0
    assert new.rated.power_w == DEFAULT.rated.power_w and new.rated.fuel_mg == DEFAULT.rated.fuel_mg
    assert new.geometry == DEFAULT.geometry and new.injector == DEFAULT.injector
    assert DEFAULT.rated.speed_rpm == 1500.0  # the original is untouched
    assert "(modified)" in new.source
    assert new.replace(rated={"speed_rpm": 1500.0}).rated == DEFAULT.rated


def test_replace_several_sections():
    new = DEFAULT.replace(rated={"speed_rpm": 1400}, sensors={"teeth": 36, "missing_teeth": 1})
    assert new.rated.speed_rpm == 1400.0 and type(new.rated.speed_rpm) is float
    assert (new.sensors.teeth, new.sensors.missing_teeth) == (36, 1)


def test_replace_with_out_of_range_value_raises():
    with pytest.raises(ParameterError) as info:
        DEFAULT.replace(rated={"speed_rpm": 50.0})
    assert "rated.speed_rpm" in str(info.value) and "[100, 5000]" in str(info.value)


def test_replace_with_inconsistent_values_raises():
    with pytest.raises(ParameterError, match=r"injector\.fuel_max_mg"):
        DEFAULT.replace(rated={"fuel_mg": 340.0})


def test_replace_unknown_section_raises():
    with pytest.raises(ParameterError, match="gearbox"):
        DEFAULT.replace(gearbox={"ratio": 1.0})


def test_replace_unknown_key_raises():
    with pytest.raises(ParameterError, match="speed_rmp"):
        DEFAULT.replace(rated={"speed_rmp": 1400.0})


def test_parameter_error_is_a_value_error():
    assert issubclass(ParameterError, ValueError)
    with pytest.raises(ValueError):
        DEFAULT.replace(rated={"speed_rpm": -1.0})


# ------------------------------------------------------------------------- injector --
@pytest.mark.parametrize("mass", [1e-6, 0.5, 1.0, 10.0, 150.0, 295.0, 330.0, 1000.0, 4999.0])
def test_pulse_fuel_inverse(mass):
    inj = DEFAULT.injector
    pulse = inj.pulse_us_from_fuel(mass)
    assert pulse > inj.dead_time_us
    assert inj.fuel_mg_from_pulse(pulse) == pytest.approx(mass, rel=1e-12, abs=1e-12)


def test_pulse_fuel_inverse_other_injector():
    inj = Injector(flow_mg_per_ms=37.5, dead_time_us=0.0, fuel_max_mg=100.0, pulse_max_us=5000.0,
                   soi_min_deg=-30.0, soi_max_deg=10.0, soi_nominal_deg=-8.0)
    for mass in (0.1, 1.0, 33.3, 100.0):
        assert inj.fuel_mg_from_pulse(inj.pulse_us_from_fuel(mass)) == pytest.approx(mass, rel=1e-12)


@pytest.mark.parametrize("pulse", [-100.0, 0.0, 1.0, 100.0, 249.9, 250.0])
def test_no_fuel_below_dead_time(pulse):
    assert DEFAULT.injector.dead_time_us == 250.0
    assert DEFAULT.injector.fuel_mg_from_pulse(pulse) == 0.0


def test_no_pulse_for_no_fuel():
    inj = DEFAULT.injector
    assert inj.pulse_us_from_fuel(0.0) == 0.0
    assert inj.pulse_us_from_fuel(-5.0) == 0.0
    assert inj.pulse_us_from_fuel(150.0) == pytest.approx(250.0 + 1000.0)
    assert inj.fuel_mg_from_pulse(1250.0) == pytest.approx(150.0)
