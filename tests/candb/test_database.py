"""candb/database.py: the DBC's layout and the bench's rules, and the facts read from it."""

from __future__ import annotations

import pytest

from candb import (DBC_PATH, DbcError, choice_value, clip_to_signal, cycle_times_s, frame_id, is_protected,
                   load_database, physical_to_raw, signal_range)

DB = load_database()
E2E_NAMES = [m.name for m in DB.messages if is_protected(m)]
FRAMES = {"CrankTooth", "CamEdge", "InjectorCommand", "EngineSensors", "SpeedReference", "EcuStatus", "EcuMode",
          "XcpCmd", "XcpRes", "PlantTruth"}


def test_dbc_layout_and_rules():
    ids = {m.name: m.frame_id for m in DB.messages}
    assert set(ids) == FRAMES
    assert len(set(ids.values())) == len(ids)
    assert min(ids, key=ids.get) == "CrankTooth"  # highest priority
    assert max(ids, key=ids.get) == "PlantTruth"  # bench only, lowest priority
    assert DB.buses[0].baudrate == 500_000
    assert set(E2E_NAMES) == FRAMES - {"PlantTruth", "XcpCmd", "XcpRes"}  # XCP has its own checks
    for m in DB.messages:
        assert m.length == 8 and not m.is_extended_frame and m.comment
        for s in m.signals:
            assert s.byte_order == "little_endian" and s.comment, (m.name, s.name)
    for name in E2E_NAMES:
        m = DB.get_message_by_name(name)
        crc, ctr = m.get_signal_by_name("E2E_CRC"), m.get_signal_by_name("E2E_Counter")
        assert (crc.start, crc.length, ctr.start, ctr.length, ctr.maximum) == (0, 8, 8, 4, 14)
    units = {s.name: s.unit for m in DB.messages for s in m.signals}
    assert units["EdgeTime"] == "us" and units["BoostPressure"] == "kPa" and units["FuelMass"] == "mg"
    assert units["TargetSpeed"] == "r/min" and units["SOI"] == "deg" and units["ObservedDisturbance"] == "r/min/s"
    gov = DB.get_message_by_name("SpeedReference").get_signal_by_name("Governor")
    mode = DB.get_message_by_name("EcuMode").get_signal_by_name("Mode")
    assert {k: str(v) for k, v in gov.choices.items()} == {0: "DOLMMPC", 1: "PID", 3: "PID-GS", 4: "PID-W"}
    assert {k: str(v) for k, v in mode.choices.items()} == {0: "CRANKING", 1: "CLOSED", 2: "OVERSPEED", 3: "STOPPED"}
    # 0..600 kPa at 0.01 kPa fits 16 bits; 0.125 r/min covers the speeds
    boost = DB.get_message_by_name("EngineSensors").get_signal_by_name("BoostPressure")
    assert boost.scale == 0.01 and boost.maximum == 600 and 600 / boost.scale < 2**16


def test_dbc_missing_or_invalid_names_the_file(tmp_path):
    missing = tmp_path / "nope.dbc"
    with pytest.raises(FileNotFoundError, match="nope.dbc"):
        load_database(missing)
    bad = tmp_path / "bad.dbc"
    bad.write_text('VERSION ""\nBO_ 1 Foo: 8 X\n SG_ A : 0|80@1+ (1,0) [0|1] "" X\n')
    with pytest.raises(DbcError, match="bad.dbc"):
        load_database(bad)
    uncommented = tmp_path / "uncommented.dbc"
    text = DBC_PATH.read_text()
    uncommented.write_text("\n".join(l for l in text.splitlines() if not l.startswith("CM_ SG_ 129 EdgeTime")))
    with pytest.raises(DbcError, match=r"uncommented\.dbc.*CamEdge \(0x081\)\.EdgeTime: no comment"):
        load_database(uncommented)


def test_cycle_times_come_from_the_dbc():
    times = cycle_times_s()
    assert times == {m.name: m.cycle_time / 1000.0 for m in DB.messages if m.cycle_time}
    assert times["SpeedReference"] == pytest.approx(0.1)  # GenMsgCycleTime 100 ms in engine.dbc


def test_frame_ids_ranges_and_clipping_come_from_the_dbc():
    msg = DB.get_message_by_name("EngineSensors")
    sig = msg.get_signal_by_name("BoostPressure")
    assert frame_id("EngineSensors") == msg.frame_id
    assert signal_range("EngineSensors", "BoostPressure") == (float(sig.minimum), float(sig.maximum))
    assert signal_range("InjectorCommand", "SOI", DB) == (-60.0, 30.0)
    hi = signal_range("EngineSensors", "BoostPressure")[1]
    assert clip_to_signal("EngineSensors", "BoostPressure", hi + 1.0) == hi
    assert clip_to_signal("EngineSensors", "BoostPressure", 123.4) == 123.4
    with pytest.raises(KeyError, match="Bogus"):
        frame_id("Bogus")
    with pytest.raises(KeyError, match="EngineSensors has no signal 'Bogus'"):
        signal_range("EngineSensors", "Bogus")


def test_choice_value_reads_the_dbc():
    assert choice_value("SpeedReference", "Governor", "PID") == 1
    with pytest.raises(ValueError, match="no choice 'Bogus'"):
        choice_value("SpeedReference", "Governor", "Bogus")


def test_physical_to_raw_is_what_cantools_puts_on_the_bus():
    msg = DB.get_message_by_name("EngineSensors")
    for kpa in (0.0, 123.4, 287.455, 599.996, 600.0):
        data = msg.encode({"E2E_CRC": 0, "E2E_Counter": 0, "BoostPressure": kpa, "SampleTime": 0})
        assert physical_to_raw("EngineSensors", "BoostPressure", kpa) == msg.decode(data, scaling=False)["BoostPressure"]


def test_the_dbc_ships_with_the_package():
    assert DBC_PATH.parent.name == "candb" and DBC_PATH.name == "engine.dbc" and DBC_PATH.is_file()
