"""candb/scales.py: a signal's scale as the firmware's shift or integer factor, or a clear refusal."""

from __future__ import annotations

import pytest

from candb import DBC_PATH, ScaleError, load_database, raw_per_unit, scale_frac, units_per_raw


def _db(tmp_path, old: str, new: str):
    """The bench DBC with one edit, in a file of its own (load_database caches by path)."""
    text = DBC_PATH.read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / f"engine{len(list(tmp_path.iterdir()))}.dbc"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return load_database(path)


def test_the_bench_scales_as_shifts_and_factors():
    assert scale_frac("SpeedReference", "TargetSpeed") == 3  # 0.125 r/min
    assert scale_frac("SpeedReference", "RampRate") == 3
    assert scale_frac("EcuStatus", "MeasuredSpeed") == 3
    assert scale_frac("EcuStatus", "ObservedDisturbance") == 0  # 1 r/min/s
    assert units_per_raw("EngineSensors", "BoostPressure", 1000.0) == 10  # 0.01 kPa in Pa
    assert raw_per_unit("EcuStatus", "FuelMass") == 100  # 0.01 mg per raw step
    assert raw_per_unit("InjectorCommand", "SOI", 10.0) == 1  # 0.1 deg, held in 0.1 deg
    assert units_per_raw("CrankTooth", "EdgeTime") == 1


def test_a_scale_the_firmware_cannot_convert_exactly_is_refused(tmp_path):
    with pytest.raises(ScaleError, match=r"EcuStatus\.FuelMass has scale 0\.01: .*power of two"):
        scale_frac("EcuStatus", "FuelMass")
    with pytest.raises(ScaleError, match=r"EngineSensors\.BoostPressure has scale 0\.01: 0\.01 units per raw step"):
        units_per_raw("EngineSensors", "BoostPressure")  # in kPa: a hundredth is no integer
    db = _db(tmp_path, "SG_ TargetSpeed : 16|16@1+ (0.125,0)", "SG_ TargetSpeed : 16|16@1+ (0.1,0)")
    with pytest.raises(ScaleError, match=r"SpeedReference\.TargetSpeed has scale 0\.1: .*power of two 2\^-n"):
        scale_frac("SpeedReference", "TargetSpeed", db)
    db = _db(tmp_path, "SG_ FuelMass : 48|16@1+ (0.01,0)", "SG_ FuelMass : 48|16@1+ (0.03,0)")
    with pytest.raises(ScaleError, match=r"EcuStatus\.FuelMass has scale 0\.03: 33\.3333 raw steps per unit"):
        raw_per_unit("EcuStatus", "FuelMass", db=db)
    db = _db(tmp_path, "SG_ TargetSpeed : 16|16@1+ (0.125,0) [0|2000]", "SG_ TargetSpeed : 16|16@1+ (0.125,100) [100|2000]")
    with pytest.raises(ScaleError, match=r"SpeedReference\.TargetSpeed has offset 100: .*make it 0"):
        scale_frac("SpeedReference", "TargetSpeed", db)
    with pytest.raises(KeyError, match="EcuStatus has no signal 'Bogus'"):
        scale_frac("EcuStatus", "Bogus")
