"""pyxcp, the real master, against the firmware's XCP slave during SIL runs on the bench's bus."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from controllers.pid import PidController
from hil.host.build import GENERATED
from hil.sil.run import run_sil
from hil.study.runs import simulate
from hil.xcp.master import XcpError
from hil.xcp.names import CalMap
from hil.xcp.session import Read, Write, XcpSession
from plant.scenarios import scenario

CONTEXT = GENERATED / "dg_context.json"


@pytest.fixture(scope="module")
def ctx():
    return json.loads(CONTEXT.read_text())


@pytest.fixture(scope="module")
def calmap(firmware, tmp_path_factory):
    """The names as the host module's A2L gives them (written and re-imported by pya2ldb)."""
    from hil.cli.calibration import host_a2l

    return CalMap.of_a2l(host_a2l(tmp_path_factory.mktemp("a2l") / "dg_ecu_host.a2l"))


@pytest.fixture(scope="module")
def firmware():
    from hil.host.build import load

    return load("release")


def _generated_raw(ctx, o) -> list[int]:
    """The raw value(s) codegen rendered for calibration object ``o`` (from the render context)."""
    parts = [int(x[1:-1]) if x.startswith("[") else x for x in o["member"].replace("[", ".[").split(".")[1:]]
    root = {"dg_tables": ctx["tables"], "dg_cal": ctx["cal"],
            "dg_pid_sched": (ctx.get("pid_schedule") or {}).get("rows")}[o["symbol"]]
    v = root
    for p in parts:
        v = v[{"switch_hi_x": "switch_hi"}.get(p, p) if isinstance(p, str) else p]
    v = v if isinstance(v, list) else [v]
    return [2**31 - 1 if x == "INT32_MAX" else int(x) for x in v]


def test_every_calibration_value_uploads_as_generated(ctx, calmap):
    """Connect, unlock, UPLOAD every calibration object of the A2L's source by its address and
    compare with the generated tables through its conversion (raw = physical 2^frac)."""
    objects = ctx["calibration"]["objects"]
    sess = XcpSession(calmap, actions=[Read(0.2, o["name"]) for o in objects], stop_s=0.4)
    res = run_sil("DOLMMPC", scenario("steady", duration_s=0.5), 0, attach=sess.attach)
    sess.close()
    assert res.verdict.passed and not sess.errors
    got = {name: values for _, name, values in sess.reads}
    assert len(got) == len(objects)
    for o in objects:
        want = _generated_raw(ctx, o)
        assert calmap[o["name"]].to_raw(got[o["name"]]) == want, o["name"]


def _dip(run, t0: float, t1: float) -> float:
    t, x = np.asarray(run.t_s), np.asarray(run.speed_rpm)
    w = (t >= t0) & (t < t1)
    return float(1200.0 - x[w].min())


def test_a_gain_downloaded_live_changes_the_response_as_the_float_design_predicts(calmap, firmware):
    """PID on load_step: Kp is halved by a download at 1 s (before the load step at 2 s); the speed
    dip of the step is then the float PID's with that Kp (and the released Ki), not the released one's."""
    from controllers.design_file import load_design
    from hil.host.build import DESIGN

    design = load_design(DESIGN)
    sc = scenario("load_step", hold_s=3.0)
    new_kp = 0.5 * design.pid.kp
    sess = XcpSession(calmap, actions=[Write(1.0, "cal.pid_kp", [new_kp]), Read(1.1, "cal.pid_kp")],
                      stop_s=sc.duration_s - 0.5)
    sil = run_sil("PID", sc, 0, attach=sess.attach)
    sess.close()
    assert not sess.errors
    assert abs(sess.reads[0][2][0] - new_kp) < 2**-20
    released = simulate("PID", sc, 0, design=design, ecu_inputs=True)
    # the firmware's PI holds Kp and Ki = Kp / Ti apart (cal.pid_ki unchanged): Ti scales with Kp
    changed = simulate(PidController(dataclasses.replace(design.pid, kp=new_kp, ti_s=design.pid.ti_s * 0.5)), sc, 0,
                       design=design, ecu_inputs=True)
    d_sil, d_rel, d_new = (_dip(r, 2.0, 5.0) for r in (sil.run, released, changed))
    # the two float designs differ clearly; the firmware with the downloaded gain is the changed one's
    assert abs(d_new - d_rel) > 2.0
    assert abs(d_sil - d_new) < 0.1 * abs(d_new - d_rel), (d_sil, d_new, d_rel)


def test_daq_at_the_control_step_loses_nothing_at_rated_speed(calmap):
    sc = scenario("steady", duration_s=2.0)
    sess = XcpSession(calmap, daq=["meas.x", "meas.u", "meas.z2", "meas.mode", "meas.status"], stop_s=1.9)
    run_sil("DOLMMPC", sc, 0, attach=sess.attach)
    sess.close()
    s = sess.samples()
    assert int(s["lost"][0]) == 0
    rate = (len(s["t_s"]) - 1) / (s["t_s"][-1] - s["t_s"][0])
    assert abs(rate - 75.0) < 1.0  # one sample per firing: 1500 r/min x 3 firings per revolution / 60
    assert np.all(np.abs(s["meas.x"][5:] - 1500.0) < 30.0)


def test_refusals_reach_the_master_with_their_error_codes(calmap, firmware):
    """Outside the segments, out of range, before UNLOCK: each the right XCP error, nothing written."""
    kp = calmap["cal.pid_kp"]
    codes = {}

    def probe():
        c = sess.client
        for label, fn in (("outside", lambda: c.read(0x7FFF_FF00, 4)),
                          ("range", lambda: c.write(kp.address, (kp.raw_max + 1).to_bytes(4, "little" if c.little_endian else "big",
                                                                                          signed=True))),
                          ("readonly", lambda: c.write(calmap["cal.crank.teeth"].address, b"\x00\x00\x00\x00"))):
            try:
                fn()
                codes[label] = None
            except XcpError as exc:
                codes[label] = exc.code

    sess = XcpSession(calmap, stop_s=0.45)
    run_sil("PID", scenario("steady", duration_s=0.5), 0,
            attach=lambda i, ch: sess.attach(i, ch) + [(0.3, probe), (0.35, lambda: sess._act(Read(0.35, "cal.pid_kp")))])
    sess.close()
    assert codes == {"outside": 0x24, "range": 0x22, "readonly": 0x23}
    assert kp.to_raw(sess.reads[0][2]) == [firmware.lib.dg_cal_ref.pid_kp]  # nothing written


def test_calibration_before_unlock_is_refused(calmap):
    kp = calmap["cal.pid_kp"]
    seen = {}

    def probe():
        try:
            sess.client.write(kp.address, b"\x00\x00\x00\x10")
            seen["code"] = None
        except XcpError as exc:
            seen["code"] = exc.code

    sess = XcpSession(calmap, unlock=None, stop_s=0.45)
    run_sil("PID", scenario("steady", duration_s=0.5), 0, attach=lambda i, ch: sess.attach(i, ch) + [(0.3, probe)])
    sess.close()
    assert seen["code"] == 0x25  # ERR_ACCESS_LOCKED


def test_a_gain_row_written_in_seven_frames_switches_at_one_step_boundary(calmap, firmware):
    """DOLMMPC's 1500 r/min gain row (10 x int32: seven DOWNLOADs) switches whole, at one step
    boundary: the calibration switch counter DAQ samples moves by one, and the row reads back."""
    row = calmap["t1500.k"]
    ref = [firmware.lib.dg_tables_ref[3].k[j] / 2**row.frac for j in range(row.count)]
    new = [0.9 * v for v in ref]
    sess = XcpSession(calmap, actions=[Write(1.0, "t1500.k", new), Read(1.2, "t1500.k"), Read(1.2, "t1500.k_cum")],
                      daq=["meas.cal_changes", "meas.x"], stop_s=1.9)
    res = run_sil("DOLMMPC", scenario("steady", duration_s=2.0), 0, attach=sess.attach)
    sess.close()
    assert res.verdict.passed and not sess.errors
    s = sess.samples()
    changes = s["meas.cal_changes"]
    assert changes[0] == 0 and changes[-1] == 1 and np.all(np.diff(changes) >= 0)
    t_switch = s["t_s"][np.argmax(changes == 1)]
    assert 1.0 <= t_switch < 1.0 + 0.02  # the first step after the write
    got = dict((n, v) for _, n, v in sess.reads)
    assert row.to_raw(got["t1500.k"]) == row.to_raw(new)
    # the derived sums follow the new row (dg_cal_derive at the switch)
    cum = calmap["t1500.k_cum"]
    assert cum.to_raw(got["t1500.k_cum"])[-1] == sum(row.to_raw(new))


def test_the_daq_record_reads_back_from_mdf4(calmap, tmp_path):
    from hil.mdf import read_trace_mdf

    sess = XcpSession(calmap, daq=["meas.x", "meas.u"], stop_s=0.9)
    run_sil("DOLMMPC", scenario("steady", duration_s=1.0), 0, attach=sess.attach)
    sess.close()
    path = tmp_path / "daq.mf4"
    sess.write_daq_mdf(path)
    back = read_trace_mdf(path)
    s = sess.samples()
    assert back["meas.x"].unit == "r/min" and back["meas.u"].unit == "mg"
    assert np.allclose(back["meas.x"].values, s["meas.x"]) and np.allclose(back["meas.x"].timestamps, s["t_s"])
