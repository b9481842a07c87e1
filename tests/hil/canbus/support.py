"""Shared support of the CAN-layer tests: the DBC, a codec, one sample frame of each kind."""

from __future__ import annotations

import math

import can

from candb import E2E_SIGNALS, raw_limits
from hil.canbus import FrameCodec, e2e_crc, load_database
from hil.canbus.codec import _raw_to_physical

DB = load_database()
CODEC = FrameCodec()
E2E_NAMES = [m.name for m in DB.messages if CODEC.is_protected(m.name)]
ECU_READS = ("CrankTooth", "CamEdge", "EngineSensors", "SpeedReference")

# one plausible frame of each kind, in physical units
SAMPLES: dict[str, dict[str, float | int]] = {
    "CrankTooth": {"GapFlag": 1, "ToothCount": 201, "EdgeTime": 4_294_967_000},
    "CamEdge": {"EdgeTime": 123_456_789},
    "InjectorCommand": {"Cylinder": 5, "SOI": -7.3, "PulseWidth": 1834, "TdcAngle": 359.9},
    "EngineSensors": {"BoostPressure": 287.45, "SampleTime": 98_765},
    "SpeedReference": {"TargetSpeed": 1237.625, "RampRate": 100.125, "Governor": 1},
    "EcuStatus": {"MeasuredSpeed": 1499.875, "ObservedDisturbance": -1234, "FuelMass": 295.37},
    "EcuMode": {"Mode": 2, "ActiveModel": 5, "FaultWord": 0x8009},
    "XcpCmd": {"Pid": 0xFF, **{f"Byte{i}": 0 for i in range(1, 8)}},  # CONNECT, padded
    "XcpRes": {"Pid": 0xFF, "Byte1": 0x15, "Byte2": 0x80, "Byte3": 8, "Byte4": 8, "Byte5": 0, "Byte6": 1, "Byte7": 1},
    "PlantTruth": {"TrueSpeed": 1500.125, "LoadTorque": -2546, "SimTime": 3_600_000_000},
}


def app_signals(name: str):
    return [s for s in DB.get_message_by_name(name).signals
            if not (CODEC.is_protected(name) and s.name in E2E_SIGNALS)]


def edge_values(name: str, which: str) -> dict[str, float]:
    """Every signal at its DBC minimum, maximum, or a grid point in between."""
    out = {}
    for s in app_signals(name):
        lo, hi = raw_limits(s)
        raw = {"min": lo, "max": hi, "mid": (lo + hi) // 2}[which]
        out[s.name] = _raw_to_physical(s, raw)
    return out


def protected_frame(frame_id: int, data: bytes | bytearray, **kw) -> can.Message:
    """A frame whose CRC is made right for whatever data it carries."""
    data = bytearray(data)
    data[0] = e2e_crc(frame_id, data)
    return can.Message(arbitration_id=frame_id, is_extended_id=False, data=bytes(data), **kw)


def with_counter(name: str, counter: int) -> can.Message:
    return FrameCodec().encode(name, counter=counter, **SAMPLES[name])


def assert_close(name: str, got: dict, want: dict) -> None:
    assert set(got) == set(want)
    for s in app_signals(name):
        assert math.isclose(got[s.name], want[s.name], abs_tol=s.scale / 2 + 1e-9), (name, s.name)
