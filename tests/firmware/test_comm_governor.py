"""The CAN layer's SpeedReference (firmware/src/dg_comm.c) through the generated dg_can_map.h: every
Governor value selects the law the registry gives it or is refused as BAD_INPUT, and the target,
ramp and boost arrive in the firmware's units exactly as the DBC scales them."""

from __future__ import annotations

from candb import governor_choices, law_macro, load_database
from hil.canbus import FrameCodec
from hil.host.ecu import Ecu

GOVERNOR = load_database().get_message_by_name("SpeedReference").get_signal_by_name("Governor")


def test_every_governor_value_selects_its_registry_law_or_is_refused():
    choices = governor_choices()
    codec = FrameCodec()
    for value in range(2**GOVERNOR.length):  # every value the signal's bits carry
        ecu = Ecu("DOLMMPC")
        lib = ecu.lib
        other = next(v for v in choices if v != value) if value in choices else min(choices)
        ecu.receive(*_frame(codec, other))  # a known law first, so a refusal visibly keeps it
        before = ecu.e.gov.select
        ecu.receive(*_frame(codec, value))
        if value in choices:
            assert ecu.e.gov.select == getattr(lib, law_macro(choices[value])), value
            assert ecu.comm.bad_value == 0 and ecu.faults == ()
        else:
            assert ecu.e.gov.select == before, value
            assert ecu.comm.bad_value == 1 and ecu.faults == ("BAD_INPUT",), value


def _frame(codec: FrameCodec, governor: int) -> tuple[int, bytes]:
    msg = codec.encode_raw("SpeedReference", TargetSpeed=9901, RampRate=801, Governor=governor)
    return msg.arbitration_id, bytes(msg.data)


def test_the_reference_and_boost_arrive_in_the_firmwares_units():
    ecu = Ecu("DOLMMPC")
    codec = FrameCodec()
    ecu.receive(*_frame(codec, min(governor_choices())))
    inputs = getattr(ecu.e, "in")
    assert ecu.target_rpm == 9901 * 0.125 and inputs.target_x == 9901 << (ecu.fx - 3)  # exact: raw << (F_X - 3)
    assert inputs.ramp_x == 801 << (ecu.fx - 3)
    msg = codec.encode("EngineSensors", BoostPressure=287.45, SampleTime=0)
    ecu.receive(msg.arbitration_id, bytes(msg.data))
    assert inputs.boost_pa == 287_450 and ecu.faults == ()  # 0.01 kPa steps x 10 Pa
