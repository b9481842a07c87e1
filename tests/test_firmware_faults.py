"""Fault reactions of the ECU application (firmware/README.md, the fault-reaction table), on the
engine model closed loop with the firmware called directly: the speed reference's timeout, the
default reference and the stop request, the cam dead from power-up and the cam lost mid-run.

The speed reference goes through the firmware's CAN layer (``dg_comm_rx``) as frames the codec
packs from ``hil/engine.dbc``; crank and cam edges go straight to the ECU's handlers."""

import pytest

from hil.ecu import Ecu
from hil.frames import load_database
from plant.params import load_engine_params

P = load_engine_params()
CYCLE_S = load_database().get_message_by_name("SpeedReference").cycle_time / 1000.0  # 0.1 s
CONTROL_POINTS_PER_CYCLE = P.geometry.cylinders  # one per firing, 720 deg


# ---------------------------------------------------------------- calibration and status --


def test_codegen_derives_the_reference_timeout_from_the_dbc_cycle_time(tmp_path):
    from codegen.generate import GenerationError, build_context
    from controllers.design import design_from_json
    from hil.ecu_build import DESIGN, ensure_generated
    from hil.frames import DBC_PATH

    ensure_generated()
    text = DESIGN.read_text()
    d = design_from_json(text)
    assert build_context(d, design_text=text)["cal"]["ref_timeout_us"] == 3 * 100 * 1000
    dbc = DBC_PATH.read_text()
    line = 'BA_ "GenMsgCycleTime" BO_ 256 100;'
    assert line in dbc
    (tmp_path / "slow.dbc").write_text(dbc.replace(line, 'BA_ "GenMsgCycleTime" BO_ 256 250;'))
    assert build_context(d, design_text=text, dbc_path=tmp_path / "slow.dbc")["cal"]["ref_timeout_us"] == 750_000
    (tmp_path / "none.dbc").write_text(dbc.replace(line, ""))
    with pytest.raises(GenerationError, match="SpeedReference has no GenMsgCycleTime"):
        build_context(d, design_text=text, dbc_path=tmp_path / "none.dbc")


@pytest.mark.parametrize("value,match", [(0.0, "out of range"), (500.0, "within reference.speeds_rpm"),
                                         (1600.0, "within reference.speeds_rpm")])
def test_the_default_reference_is_a_governed_speed(value, match):
    from controllers.config import DesignError, load_design_params

    with pytest.raises(DesignError, match=match):
        load_design_params().replace(reference={"default_rpm": value})


def test_the_calibration_carries_the_reference_timeout_from_the_dbc_and_the_default_reference():
    ecu = Ecu()
    cal = ecu.lib.dg_cal
    assert cal.ref_timeout_us == round(3 * CYCLE_S * 1e6)  # three cycles: single lost frames pass
    from controllers.config import load_design_params

    default = load_design_params().default_rpm
    assert default == min(load_design_params().speeds_rpm)  # idle, the lowest telegraph position
    assert cal.default_ref_x == round(default * 2**ecu.fx)
    assert cal.cam_wait_steps == 2 * CONTROL_POINTS_PER_CYCLE
