"""hil/mdf.py: MDF4 traces (units, comments, conversions), and the MF4 bus log of a real SIL run
(hil/canbus/mf4.py), read back with asammdf and decoded with candb/engine.dbc; the bus log's writer alone
is tested in tests/hil/canbus/test_mf4.py."""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from asammdf import MDF

from hil.canbus import DBC_PATH, read_log
from hil.loop.record import FIELDS
from hil.canbus.mf4 import decode_bus_log
from hil.mdf import SIMULATED_START, linear, read_trace_mdf, value_to_text, write_trace_mdf
from hil.sil import run_sil, write_trace_csv, write_trace_mf4
from plant.params import load_engine_params
from plant.scenarios import scenario

CHANNELS = [f for f in FIELDS if f.name != "t_s"]


@pytest.fixture(scope="module")
def sil(tmp_path_factory):
    """The shortest run of the SIL tests (0.5 s steady, lockstep bus), logged as BLF and MF4, its
    trace written as CSV and MDF4."""
    d = tmp_path_factory.mktemp("sil")
    res = run_sil("DOLMMPC", scenario("steady", duration_s=0.5), 1, params=load_engine_params(),
                  log=[d / "run.blf", d / "run.mf4"])
    write_trace_csv(d / "run_trace.csv", res)
    write_trace_mf4(d / "run_trace.mf4", res)
    return d, res


def test_the_trace_reads_back_with_units_comments_and_the_csvs_values(sil):
    d, res = sil
    tr = read_trace_mdf(d / "run_trace.mf4")
    assert list(tr) == [f.name for f in CHANNELS]
    t = res.run.t_s
    with (d / "run_trace.csv").open() as f:
        rows = list(csv.reader(f))
    head, body = rows[0], np.array(rows[1:], dtype=float)
    assert body.shape == (t.size, len(FIELDS)) and t.size > 30
    for f in CHANNELS:
        m = tr[f.name]
        assert m.unit == f.unit and m.comment == f.doc
        np.testing.assert_array_equal(m.timestamps, t)  # the time channel: t_s, float64 as recorded
        col = body[:, head.index(f"{f.name} [{f.unit}]" if f.unit else f.name)]
        if f.kind == "b":  # stored raw 0/1, the CSV's integers
            np.testing.assert_array_equal(m.raw, col.astype(np.uint8))
        else:  # float64 exactly as the run recorded it; the CSV to its printed digits
            np.testing.assert_array_equal(m.raw, res.run.columns[f.name])
            digits = int(f.fmt[1:-1]) if f.fmt.endswith("f") else None
            tol = dict(atol=0.51 * 10.0 ** -digits, rtol=0) if digits is not None else dict(rtol=1e-5, atol=0)
            np.testing.assert_allclose(m.values, col, equal_nan=True, **tol)
    np.testing.assert_array_equal(tr["closed_loop"].values, np.where(res.run.closed_loop, "closed loop", "open loop"))
    assert set(tr["applied"].values) <= {"applied", "not applied"}


def test_asammdf_sees_the_conversions_the_time_base_and_the_run(sil):
    d, res = sil
    with MDF(d / "run_trace.mf4") as mdf:
        assert mdf.version == "4.10" and mdf.header.start_time == SIMULATED_START
        assert "DOLMMPC-SIL on steady, seed 1; verdict governed" in mdf.header.comment
        raw = mdf.get("closed_loop", raw=True)
        assert raw.conversion.convert(np.array([0, 1])).tolist() == [b"open loop", b"closed loop"]
        assert mdf.get("due").samples[0] == b"due"
        assert mdf.get("speed_rpm").unit == "r/min" and mdf.get("speed_rpm").conversion is None
        master = mdf.get_master(0)
        np.testing.assert_array_equal(master, res.run.t_s)


def test_the_mf4_bus_log_decodes_with_the_dbc_one_sample_per_frame(sil):
    d, res = sil
    blf = read_log(d / "run.blf")
    per_message = Counter(x.name for x in blf)
    assert sum(per_message.values()) == res.sent_frames  # the bus load's frame count
    dec = decode_bus_log(d / "run.mf4")
    for name, n in per_message.items():
        assert dec[f"{name}.E2E_CRC" if name != "PlantTruth" else "PlantTruth.SimTime"].values.size == n, name
    assert per_message["CrankTooth"] > 500 and per_message["InjectorCommand"] >= res.run.t_s.size
    inj = [x for x in blf if x.name == "InjectorCommand"]
    np.testing.assert_allclose(dec["InjectorCommand.PulseWidth"].values, [x.signals["PulseWidth"] for x in inj])
    np.testing.assert_allclose(dec["InjectorCommand.PulseWidth"].timestamps, [x.timestamp for x in inj], atol=1e-9)
    soi = dec["InjectorCommand.SOI"]  # the DBC's scale: 0.1 deg per bit, raw beside
    assert soi.unit == "deg" and "Start of injection" in soi.comment
    np.testing.assert_allclose(soi.values, 0.1 * soi.raw.astype(float))
    np.testing.assert_allclose(soi.values, [x.signals["SOI"] for x in inj], atol=1e-9)
    teeth = [x for x in blf if x.name == "CrankTooth"]
    np.testing.assert_array_equal(dec["CrankTooth.EdgeTime"].values, [x.signals["EdgeTime"] for x in teeth])
    assert dec["CrankTooth.EdgeTime"].unit == "us"
    mode = dec["EcuMode.Mode"]  # the DBC's choices as value-to-text
    assert set(mode.values) == {"CLOSED"} and set(mode.raw.tolist()) == {1}


def test_python_cans_reader_gives_the_mf4_log_as_the_blf(sil):
    d, _ = sil
    a, b = read_log(d / "run.blf"), read_log(d / "run.mf4")
    assert [(x.name, x.counter, x.signals) for x in a] == [(x.name, x.counter, x.signals) for x in b]
    np.testing.assert_allclose([x.timestamp for x in b], [x.timestamp for x in a], atol=1e-9, rtol=0)
    with MDF(d / "run.mf4") as mdf:  # the DBC travels with the log
        assert [Path(att.file_name).name for att in mdf.attachments] == [DBC_PATH.name]


# ------------------------------------------------------------------------------- the writer --
def _write(path, **kw):
    t = np.arange(5) * 0.1
    args = dict(columns={"q": np.arange(5, dtype=np.int16), "x": np.ones(5)}, time_s=t,
                units={"q": "mg", "x": "r/min"}, comments={"q": "fixed point"},
                conversions={"q": linear(0.5, 1.0)})
    args.update(kw)
    return write_trace_mdf(path, **args)


def test_a_linear_and_a_text_conversion_give_raw_and_physical(tmp_path):
    names = {0: "CRANKING", 1: "CLOSED", 2: "OVERSPEED", 3: "STOPPED"}
    p = _write(tmp_path / "c.mf4", columns={"q": np.arange(5, dtype=np.int16), "mode": np.array([0, 1, 1, 2, 9])},
               units={"q": "mg", "mode": ""}, conversions={"q": linear(0.5, 1.0), "mode": value_to_text(names, "?")})
    tr = read_trace_mdf(p)
    assert tr["q"].raw.tolist() == [0, 1, 2, 3, 4] and tr["q"].values.tolist() == [1.0, 1.5, 2.0, 2.5, 3.0]
    assert tr["q"].unit == "mg" and tr["q"].comment == "fixed point" and tr["mode"].comment == ""
    assert tr["mode"].values.tolist() == ["CRANKING", "CLOSED", "CLOSED", "OVERSPEED", "?"]


@pytest.mark.parametrize("kw,says", [
    ({"units": {"q": "mg"}}, r"no unit for columns \['x'\]"),
    ({"comments": {"y": "?"}}, r"comments for unknown columns \['y'\]"),
    ({"time_s": np.array([0.0, 0.2, 0.1, 0.3, 0.4])}, "non-decreasing"),
    ({"columns": {"q": np.arange(4), "x": np.ones(5)}}, "'q' must be 5 numbers"),
    ({"conversions": {"x": value_to_text({0: "a"})}}, "needs integer samples"),
])
def test_bad_columns_are_refused_and_leave_the_old_file(tmp_path, kw, says):
    path = tmp_path / "t.mf4"
    path.write_bytes(b"old")
    with pytest.raises(ValueError, match=says):
        _write(path, **kw)
    assert path.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [path]


def test_a_missing_or_unusable_folder_is_a_clear_error_and_leaves_nothing(tmp_path):
    with pytest.raises(FileNotFoundError, match="folder does not exist") as exc:
        _write(tmp_path / "nope" / "t.mf4")
    assert exc.value.filename == str(tmp_path / "nope") and not (tmp_path / "nope").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotADirectoryError, match="not a folder"):
        _write(tmp_path / "file" / "t.mf4")
    with pytest.raises(ValueError, match="suffix"):
        _write(tmp_path / "t.mdf")
    # a failure after the whole file is written (the name is taken by a folder): no partial file
    (tmp_path / "busy.mf4").mkdir()
    with pytest.raises(IsADirectoryError, match="cannot write the MDF4 file") as exc:
        _write(tmp_path / "busy.mf4")
    assert exc.value.filename == str(tmp_path / "busy.mf4")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy.mf4", "file"]
    assert not list((tmp_path / "busy.mf4").iterdir())
