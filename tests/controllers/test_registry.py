"""The controller registry (controllers/registry.py): one list of the laws, their float factories,
and which of them the firmware has and the ECU runs; codes come from the firmware and the DBC."""

import pytest

from controllers import registry
from hil.canbus import choice_value, load_database


def test_the_registry_names_every_law_once():
    assert registry.CONTROLLER_NAMES == ("PID", "DONMPC", "DOLMPC", "DOLMMPC")  # the study's default set
    assert registry.ALL_NAMES == registry.CONTROLLER_NAMES + ("PID-T", "PID-GS", "PID-W")  # the tuned PIDs, by name
    assert registry.FIRMWARE_NAMES == ("PID", "DOLMPC", "DOLMMPC", "PID-GS", "PID-W")  # DG_GOV_PID_GS, DG_GOV_PID_W
    assert registry.ECU_GOVERNORS == ("DOLMMPC", "PID", "PID-GS", "PID-W")  # the default first; every firmware law
    # but DOLMPC (in the firmware for the paper's computation comparison) is selectable over CAN
    with pytest.raises(ValueError, match="unknown controller 'MPC'"):
        registry.spec("MPC")


def test_firmware_codes_are_the_headers_and_choices_the_dbcs():
    from hil.host.build import load

    lib = load("release").lib
    assert [registry.firmware_code(n, lib) for n in ("DOLMMPC", "PID", "DOLMPC")] == [
        lib.DG_GOV_DOLMMPC, lib.DG_GOV_PID, lib.DG_GOV_DOLMPC]
    with pytest.raises(ValueError, match="the firmware has no DONMPC"):
        registry.firmware_code("DONMPC", lib)
    # the session's design has the packaged pid_schedule (controllers/pid_gains.toml); without one PID-GS
    # runs the SIMC gains (test_pid_schedule.py)
    assert registry.firmware_code("PID-GS", lib) == lib.DG_GOV_PID_GS
    assert registry.firmware_has_schedule(lib)
    # the registry's codes are the firmware's
    assert {c.name: c.code for c in registry.CONTROLLERS if c.in_firmware} == {
        n: registry.firmware_code(n, lib) for n in registry.FIRMWARE_NAMES}
    assert all(c.code is None for c in registry.CONTROLLERS if not c.in_firmware)
    governor = load_database().get_message_by_name("SpeedReference").get_signal_by_name("Governor")
    assert sorted(str(v) for v in governor.choices.values()) == sorted(registry.ECU_GOVERNORS)
    assert choice_value("SpeedReference", "Governor", "PID") == 1
    with pytest.raises(ValueError, match="no choice 'DOLMPC'"):
        choice_value("SpeedReference", "Governor", "DOLMPC")


def test_the_factories_make_the_float_controllers():
    from hil.host.build import DESIGN
    from controllers.design_file import load_design

    design = load_design(DESIGN)
    for name in registry.CONTROLLER_NAMES:
        assert registry.make_controller(name, design).name == name
