"""The overspeed cut forced (issue 13): the rated load rejected and a driving torque push the shaft past
1.15 x rated; no fuel above the cut nor through the hysteresis, the cut reported, fuel again below the
resume speed; for the float governor and the firmware called directly (the SIL run is the same
firmware, read back from its EcuMode frames: one run)."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from controllers.design_file import load_design
from hil.typetest.events import ForcedOverspeed, forced_overspeed_scenario
from hil.typetest.limits import TypeTestError
from hil.typetest.overspeed import run_forced_overspeed
from plant.params import load_engine_params

P = load_engine_params()


@pytest.fixture(scope="module")
def design(pipeline):
    return load_design(pipeline["design"])


@pytest.fixture(scope="module")
def forced(design):
    cache = {}

    def get(governor, transport):
        if (governor, transport) not in cache:
            cache[governor, transport] = run_forced_overspeed(governor, 0, transport=transport, design=design)
        return cache[governor, transport]

    return get


def test_the_forced_scenario_rejects_the_load_and_drives_the_shaft():
    f = ForcedOverspeed()
    sc = forced_overspeed_scenario(f, P)
    kw = P.rated_electrical_w / 1e3
    assert sc.alternator and sc.load.engage_s is None and sc.reference_rpm(2.0) == P.rated.speed_rpm
    assert sc.load.electrical_kw(f.t_event_s - 0.01) == pytest.approx(kw)
    assert sc.load.electrical_kw(f.t_event_s + 0.01) == pytest.approx(0.0)
    assert sc.load.steps == ((f.t_event_s, -f.drive_pct / 100), (f.t_event_s + f.hold_s, 0.0))
    with pytest.raises(TypeTestError, match="drive_pct"):
        ForcedOverspeed(drive_pct=0.0)
    with pytest.raises(TypeTestError, match="hold_s"):
        ForcedOverspeed(hold_s=7.5)


@pytest.mark.parametrize("transport", ["float", "direct"])
@pytest.mark.parametrize("governor", ["DOLMMPC", "PID"])
def test_the_cut_acts_when_forced(forced, governor, transport):
    c = forced(governor, transport)
    assert c.cut_rpm == pytest.approx(1.15 * 1500) and c.resume_rpm == pytest.approx(1.10 * 1500)
    assert c.forced_past_cut and c.peak_ratio > 1.2  # well past the cut, with no fuel
    assert c.fuel_above_cut_mg == 0.0 and c.fuel_in_hysteresis_mg == 0.0
    # the governor said so: on above the cut, off below the resume speed, held in between
    above, below = c.speed_rpm > c.cut_rpm, c.speed_rpm < c.resume_rpm
    assert c.cut_on[above].all() and not c.cut_on[below].any()
    assert not c.cut_on[c.t_s < c.forced.t_event_s].any()
    assert (c.u_mg[c.cut_on] == 0.0).all()
    t_res, x_res = c.resume
    assert x_res < c.resume_rpm and t_res > c.t_s[np.flatnonzero(above)[-1]]
    assert c.cut_released and c.governed_back and c.ok and c.failures() == []
    assert c.run.verdict.outcome == "lost" and "overspeed" in c.run.verdict.kinds and c.run.verdict.passed
    if transport == "direct":
        assert "OVERSPEED" in c.faults


def test_the_firmware_over_the_bus_reports_the_cut_in_its_ecumode_frames(forced):
    c = forced("DOLMMPC", "sil")
    d = forced("DOLMMPC", "direct")
    assert c.ok and "OVERSPEED" in c.faults and c.cut_on.any()
    assert c.peak_ratio == pytest.approx(d.peak_ratio, abs=0.01)
    # the frames lag the step by at most their cycle: the cut seen on the bus overlaps the firmware's own
    assert (c.cut_on & d.cut_on[:c.cut_on.size]).sum() > 0.8 * d.cut_on.sum()


def test_a_cut_that_does_not_act_fails_and_says_why(forced):
    c = forced("DOLMMPC", "float")
    fuelled = replace(c, u_mg=np.where(c.speed_rpm > c.cut_rpm, 50.0, c.u_mg))
    assert not fuelled.ok and any("above the cut" in f for f in fuelled.failures())
    early = replace(c, u_mg=np.where((c.speed_rpm > c.resume_rpm) & (c.t_s > c.forced.t_event_s + c.forced.hold_s)
                                     & (c.speed_rpm < c.cut_rpm), 5.0, c.u_mg))
    assert any("resume speed" in f for f in early.failures())
    silent = replace(c, cut_on=np.zeros_like(c.cut_on))
    assert any("not reported" in f for f in silent.failures())
    stuck = replace(c, cut_on=np.ones_like(c.cut_on), u_mg=np.where(c.t_s >= c.resume[0], 0.0, c.u_mg))
    assert {"no fuel again below the resume speed", "the cut still on at the end"} <= set(stuck.failures())
    weak = replace(c, speed_rpm=np.minimum(c.speed_rpm, c.cut_rpm - 1.0))
    assert weak.failures()[0].startswith("not forced")
    fw = forced("PID", "direct")
    assert any("not reported" in f for f in replace(fw, faults=()).failures())


class _Greedy:
    """A controller that always asks for all the fuel there is: only the cut stops it."""

    name = "greedy"

    def start(self, x, u):
        pass

    def step(self, m):
        return 1e6

    def telemetry(self):
        return {}


def test_the_float_governor_cuts_with_hysteresis(design):
    from hil.loop.governor import FloatGovernor

    sc = forced_overspeed_scenario(ForcedOverspeed(), P)
    gov = FloatGovernor(_Greedy(), design.params)
    gov.begin(None, sc, P, 0.0)

    def fuel(x):
        h = 120.0 / 6.0 / x  # seconds per 120 deg at x r/min
        return gov.control(SimpleNamespace(measured_speed_rpm=x, measured_h_s=h, time_s=2.0, p_im_pa=3e5,
                                           stalled=False), sc).fuel_mg

    assert fuel(1600.0) > 0 and not gov.cut
    assert fuel(1726.0) == 0.0 and gov.cut  # above 1.15 x 1500
    assert fuel(1700.0) == 0.0 and gov.cut  # in the hysteresis band: still cut
    assert fuel(1660.0) == 0.0 and gov.cut
    assert fuel(1649.0) > 0 and not gov.cut  # below 1.10 x 1500: fuel again
    assert fuel(1700.0) > 0 and not gov.cut  # in the band from below: not cut


@pytest.mark.parametrize("governor", ["DOLMMPC", "PID"])
def test_the_firmware_cuts_on_the_tooth_ahead_of_the_step(forced, governor):
    """The firmware's cut (issue 22) is tripped by the first tooth faster than the trip speed (the
    limit less one firing's rise of the fuel already out), not by the step's per-firing speed: it is
    on at a step whose speed is still below the cut, two steps before the float governor's, which
    decides on that speed alone."""
    fw, fl = forced(governor, "direct"), forced(governor, "float")
    k_fw, k_fl = int(np.flatnonzero(fw.cut_on)[0]), int(np.flatnonzero(fl.cut_on)[0])
    assert fw.speed_rpm[k_fw] < fw.cut_rpm < fl.speed_rpm[k_fl]
    assert fw.t_s[k_fw] < fl.t_s[k_fl]
    assert (fw.u_mg[k_fw:] == 0.0)[:k_fl - k_fw + 1].all()  # no fuel from the trip on
    assert "OVERSPEED" in fw.faults
