"""The tuned PIDs in the design file and the gain-scheduled PID (controllers/pid.py, design.py):
the schedule interpolates in the reference speed, the optional fields round-trip through the
JSON and a file without them reads and writes as before."""

import json
from dataclasses import replace

import numpy as np
import pytest

from controllers import registry
from controllers.base import Measurement
from controllers.config import DesignError
from controllers.design import PidGains, PidTuning, interpolate_gains
from controllers.design_file import design_from_json, load_design
from controllers.pid import ScheduledPidController

SPEEDS = (600.0, 900.0, 1200.0, 1500.0)
SCHEDULE = (PidGains(1.0, 0.2, 0.0, 0.02), PidGains(1.6, 0.1, 0.0, 0.02), PidGains(2.2, 0.08, 0.01, 0.02),
            PidGains(1.3, 0.05, 0.0, 0.02))


@pytest.fixture(scope="module")
def design():
    from hil.host.build import DESIGN

    return load_design(DESIGN)


def tuned(design):
    return replace(design, pid_tuned=PidGains(1.8, 0.09, 0.0, 0.02), pid_schedule=SCHEDULE,
                   pid_tuning=PidTuning(20.0, 0, ("load_step", "steady"), 600.0, 300.0, 260.0))


def _m(ref_rpm: float, x_rpm: float) -> Measurement:
    return Measurement(0.0, x_rpm, 20.0 / x_rpm, 100.0, 330.0, np.full(15, ref_rpm))


def test_the_schedule_is_exact_at_the_model_speeds_and_linear_between():
    c = ScheduledPidController(SPEEDS, SCHEDULE)
    for v, g in zip(SPEEDS, SCHEDULE):
        assert c.gains_at(v) == g
    ki = [g.kp / g.ti_s for g in SCHEDULE]
    mid = c.gains_at(1050.0)  # K_p and K_i = K_p / T_i linear (the firmware's PID-GS law)
    assert mid.kp == pytest.approx(1.9) and mid.kp / mid.ti_s == pytest.approx(0.5 * (ki[1] + ki[2]))
    assert mid.td_s == pytest.approx(0.005)
    q = c.gains_at(675.0)  # a quarter of the way from 600 to 900
    assert q.kp == pytest.approx(1.0 + 0.25 * 0.6) and q.kp / q.ti_s == pytest.approx(ki[0] + 0.25 * (ki[1] - ki[0]))
    assert c.gains_at(400.0) == SCHEDULE[0] and c.gains_at(1800.0) == SCHEDULE[-1]  # held outside
    # kp and ki are linear in the reference between two model speeds
    gs = [c.gains_at(v) for v in np.linspace(900.0, 1200.0, 7)]
    assert np.allclose(np.diff([g.kp for g in gs], 2), 0.0) and np.allclose(np.diff([g.kp / g.ti_s for g in gs], 2), 0.0)


def test_the_scheduled_pid_steps_with_the_gains_of_its_reference():
    c = ScheduledPidController(SPEEDS, SCHEDULE)
    c.start(1190.0, 100.0)
    u = c.step(_m(1200.0, 1190.0))
    g = SCHEDULE[2]
    assert c.g == g
    assert u == pytest.approx(100.0 + g.kp * 10.0 + g.kp * (20.0 / 1190.0) / g.ti_s * 10.0)
    assert interpolate_gains(SPEEDS, SCHEDULE, 1200.0) == g


def test_the_optional_fields_round_trip(design):
    d = tuned(design)
    text = d.to_json()
    again = design_from_json(text)
    assert again.to_json() == text
    assert again.pid_tuned == d.pid_tuned and again.pid_schedule == d.pid_schedule and again.pid_tuning == d.pid_tuning
    assert again.scheduled_pid(1050.0) == interpolate_gains(SPEEDS, SCHEDULE, 1050.0)
    raw = json.loads(text)
    assert [g["speed_rpm"] for g in raw["pid_schedule"]] == list(SPEEDS)


def test_a_file_without_them_reads_and_writes_as_before(design):
    text = replace(design, pid_tuned=None, pid_schedule=None, pid_tuning=None).to_json()
    d = design_from_json(text)
    assert d.pid_tuned is None and d.pid_schedule is None and d.pid_tuning is None
    assert d.to_json() == text  # byte for byte, so the design hash is the same
    assert not {"pid_tuned", "pid_schedule", "pid_tuning"} & set(json.loads(d.to_json()))
    with pytest.raises(DesignError, match="no pid_schedule"):
        d.scheduled_pid(900.0)


@pytest.mark.parametrize("edit, match", [
    (lambda r: r["pid_schedule"].pop(), r"pid_schedule: expected 4 gain sets"),
    (lambda r: r["pid_schedule"][1].update(speed_rpm=950.0), r"pid_schedule\[1\].speed_rpm = 950.0 is not"),
    (lambda r: r["pid_schedule"][2].update(kp=-1.0), r"pid_schedule\[2\].kp = -1.0 is out of range"),
    (lambda r: r["pid_tuned"].update(ti_s=0), r"pid_tuned.ti_s = 0 is out of range"),
    (lambda r: r["pid_tuned"].pop("tf_s"), r"pid_tuned: missing key\(s\) tf_s"),
    (lambda r: r["pid_tuning"].update(seed=1.5), r"pid_tuning.seed: expected an integer"),
    (lambda r: r.update(pid_other={}), r"unknown key\(s\) pid_other"),
])
def test_bad_optional_fields_are_refused_by_path(design, edit, match):
    raw = json.loads(tuned(design).to_json())
    edit(raw)
    with pytest.raises(DesignError, match=match):
        design_from_json(json.dumps(raw))


def test_the_registry_makes_the_tuned_pids_from_a_tuned_design(design):
    assert registry.ALL_NAMES == registry.CONTROLLER_NAMES + ("PID-T", "PID-GS", "PID-W")
    for name in ("PID-T", "PID-GS"):
        s = registry.spec(name)
        # PID-GS is in the firmware and selectable over CAN (SpeedReference.Governor 3)
        assert s.in_firmware == s.on_ecu == (name == "PID-GS") and not s.study
        with pytest.raises(DesignError, match="dieselgov tune"):
            registry.make_controller(name, replace(design, pid_tuned=None, pid_schedule=None, pid_tuning=None))
        assert registry.make_controller(name, tuned(design)).name == name
    assert registry.make_controller("PID-T", tuned(design)).g == tuned(design).pid_tuned
    assert registry.make_controller("PID", tuned(design)).g == design.pid  # the SIMC reference stays
