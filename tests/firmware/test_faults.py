"""Fault reactions of the ECU application (firmware/README.md, the fault-reaction table), on the
engine model closed loop with the firmware called directly: the speed reference's timeout, the
default reference and the stop request, the cam dead from power-up and the cam lost mid-run.

The speed reference goes through the firmware's CAN layer (``dg_comm_rx``) as frames the codec
packs from ``candb/engine.dbc``; crank and cam edges go straight to the ECU's handlers."""

from dataclasses import dataclass, field

import numpy as np
import pytest

from hil.host.ecu import Ecu
from hil.canbus import FrameCodec, load_database
from plant.params import load_engine_params
from plant.scenarios import scenario
from tests.support.wheel import firing_edges

P = load_engine_params()
CYCLE_S = load_database().get_message_by_name("SpeedReference").cycle_time / 1000.0  # 0.1 s
CONTROL_POINTS_PER_CYCLE = P.geometry.cylinders  # one per firing, 720 deg


@dataclass
class Telegraph:
    """The bridge telegraph: a SpeedReference frame every ``CYCLE_S`` (the DBC's cycle time), or only
    when the target changes (``periodic=False``: what the bench does today); ``lost(t)`` drops the
    frame of time t on the bus."""

    targets: tuple = ((0.0, 1500.0),)  # (from time s, target r/min)
    ramp: float = 100.0
    periodic: bool = True
    lost: object = staticmethod(lambda t: False)
    codec: FrameCodec = field(default_factory=FrameCodec)
    next_s: float = 0.0
    last_target: float | None = None
    sent: list = field(default_factory=list)

    def target(self, t):
        return [v for t0, v in self.targets if t >= t0][-1]

    def due(self, now_s):
        """The frames sent up to now_s (lost ones included, flagged)."""
        out = []
        while self.next_s <= now_s:
            t = self.next_s
            target = self.target(t)
            if self.periodic or target != self.last_target:
                msg = self.codec.encode("SpeedReference", timestamp=t, TargetSpeed=target, RampRate=self.ramp,
                                        Governor="DOLMMPC")
                out.append((t, msg, bool(self.lost(t))))
                self.sent.append((t, target, bool(self.lost(t))))
            self.last_target = target
            self.next_s = round(t + CYCLE_S, 9)
        return out


class Bench:
    """The ECU (its CAN layer for the reference) on the engine model, one firing at a time."""

    def __init__(self, ecu, eng, telegraph=None, *, cam=lambda t: True, cam_shift_s=0.0):
        """``cam(t)``: the cam edge of time t reaches the ECU (a dead sensor: False), ``cam_shift_s``
        later (a cam edge at the wrong tooth)."""
        self.ecu, self.eng, self.tg, self.cam, self.cam_shift_s = ecu, eng, telegraph, cam, cam_shift_s
        self.steps = []  # per control step: dict t, inj, mode, status, speed, expected cylinder
        self.rx = []     # per delivered reference frame: (t, status right after it)
        self.rec = eng.step_firing()

    def run(self, until_s):
        ecu, eng = self.ecu, self.eng
        while eng.time_s < until_s:
            rec = self.rec
            ecu.set_boost(rec.p_im_pa)
            if self.tg is not None:
                for t, msg, lost in self.tg.due(eng.time_s):
                    if not lost:
                        ecu.receive(msg.arbitration_id, msg.data)
                        self.rx.append((t, ecu.status))
            inj = None
            for t, t_us, kind in firing_edges(rec, cam=self.cam, cam_shift_s=self.cam_shift_s):
                if kind:
                    ecu.cam(t_us)
                else:
                    step = ecu.tooth(t_us)
                    if step is not None:
                        inj = step
                        self.steps.append({"t": t, "inj": step, "mode": ecu.mode, "status": ecu.status,
                                           "fuel": ecu.e.last.u / 2**ecu.fu,
                                           "cam_wait": ecu.e.cam_wait, "speed": rec.mean_speed_rpm, "next": rec.next_cylinder})
            if inj is not None and inj.cylinder:
                eng.inject(inj.cylinder, inj.soi_deg, pulse_us=inj.pulse_us)
            ecu.check(round(eng.time_s * 1e6))
            self.rec = eng.step_firing()
        return self

    def speeds(self, t0, t1):
        return np.array([s["speed"] for s in self.steps if t0 <= s["t"] < t1])


def warm(name="steady", **kw):
    sc = scenario(name, noise_fraction=0.0, **kw)
    eng = sc.make_engine(P, seed=7, record=False)
    ecu = Ecu("DOLMMPC")
    ecu.warm_start(sc.initial_fuel_mg(P))
    return ecu, eng


def cold():
    sc = scenario("start")
    return Ecu("DOLMMPC"), sc.make_engine(P, seed=3, record=False)


# ---------------------------------------------------------------- calibration and status --


def test_codegen_derives_the_reference_timeout_from_the_dbc_cycle_time(tmp_path):
    from codegen.generate import GenerationError, build_context
    from controllers.design_file import design_from_json
    from hil.host.build import DESIGN
    from hil.canbus import DBC_PATH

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


def test_the_status_word_names_every_bit_once():
    from hil.host.ecu import FAULT_NAMES

    lib = Ecu().lib
    bits = [getattr(lib, n) for n in dir(lib) if n.startswith("DG_FAULT_") and n != "DG_FAULT_ALL"]
    assert len(bits) == 10 and all(b & (b - 1) == 0 for b in bits)
    assert [getattr(lib, "DG_FAULT_" + n) for n in FAULT_NAMES] == [1 << i for i in range(len(FAULT_NAMES))]
    assert sum(bits) == lib.DG_FAULT_ALL == 0x3FF and lib.DG_FAULT_REF_TIMEOUT == 1 << 8
    assert lib.DG_FAULT_UNDERSPEED == 1 << 9
    assert lib.DG_FAULT_ALL <= 0xFFFF  # all of them in the EcuMode frame's FaultWord


# ------------------------------------------------------------------------- speed reference --


def test_the_calibration_carries_the_reference_timeout_from_the_dbc_and_the_default_reference():
    ecu = Ecu()
    cal = ecu.lib.dg_cal
    assert cal.ref_timeout_us == round(3 * CYCLE_S * 1e6)  # three cycles: single lost frames pass
    from controllers.config import load_design_params

    default = load_design_params().default_rpm
    assert default == min(load_design_params().speeds_rpm)  # idle, the lowest telegraph position
    assert cal.default_ref_x == round(default * 2**ecu.fx)
    assert cal.cam_wait_steps == 2 * CONTROL_POINTS_PER_CYCLE


def test_lost_first_speed_reference_governs_to_the_default_and_reports_it():
    """The bench sends SpeedReference only when the target changes; its one frame is lost."""
    ecu, eng = warm()
    tg = Telegraph(periodic=False, lost=lambda t: t == 0.0)
    b = Bench(ecu, eng, tg).run(6.0)
    assert not eng.stalled
    x = b.speeds(5.0, 6.0)
    assert x.size > 20 and x.mean() > 500.0  # governed, not to 0 r/min
    default = ecu.lib.dg_cal.default_ref_x / 2**ecu.fx
    assert abs(x.mean() - default) < 10.0  # at the default
    assert all(s["mode"] == ecu.lib.DG_MODE_CLOSED and s["fuel"] > 0 for s in b.steps if s["t"] > 5.0)
    timeout_s = ecu.lib.dg_cal.ref_timeout_us * 1e-6
    # the bit from the timeout on (counted by the background check, once per firing here)
    assert all(s["status"] & ecu.lib.DG_FAULT_REF_TIMEOUT == 0 for s in b.steps if s["t"] < timeout_s)
    assert all(s["status"] & ecu.lib.DG_FAULT_REF_TIMEOUT for s in b.steps if s["t"] > timeout_s + 0.03)
    assert ecu.e.ref_timeouts == 1


def test_cold_start_without_any_speed_reference_idles_at_the_default():
    ecu, eng = cold()
    b = Bench(ecu, eng, None).run(5.0)
    x = b.speeds(4.0, 5.0)
    assert abs(x.mean() - ecu.lib.dg_cal.default_ref_x / 2**ecu.fx) < 5.0
    assert ecu.mode == ecu.lib.DG_MODE_CLOSED and ecu.status & ecu.lib.DG_FAULT_REF_TIMEOUT


def test_the_first_frame_after_a_lost_one_is_taken_at_once():
    """A lost first frame, then the next one within the timeout: the target is taken as it is
    (nothing has been governed to but the placeholder default), not ramped to from the default."""
    ecu, eng = warm()
    tg = Telegraph(lost=lambda t: t < 0.05)
    b = Bench(ecu, eng, tg).run(1.5)
    assert ecu.e.ref_timeouts == 0 and ecu.status & ecu.lib.DG_FAULT_REF_TIMEOUT == 0
    assert ecu.reference_rpm == ecu.target_rpm == 1500.0
    assert abs(b.speeds(1.0, 1.5).mean() - 1500.0) < 10.0


def test_one_lost_frame_passes_without_a_report():
    ecu, eng = warm()
    tg = Telegraph(lost=lambda t: abs(t - 0.5) < 1e-6)
    Bench(ecu, eng, tg).run(1.5)
    assert [t for t, _, lost in tg.sent if lost] == [0.5]
    assert ecu.status & ecu.lib.DG_FAULT_REF_TIMEOUT == 0 and ecu.e.ref_timeouts == 0


def test_reference_lost_mid_run_holds_target_and_ramp_and_recovers_on_the_next_frame():
    ecu, eng = warm()
    lost = (1.5, 3.0)  # frames lost during the ramp from 1500 to 1200 r/min (100 r/min/s, 1 .. 4 s)
    tg = Telegraph(targets=((0.0, 1500.0), (1.0, 1200.0)), lost=lambda t: lost[0] <= t < lost[1])
    b = Bench(ecu, eng, tg).run(lost[1] - 0.01)
    fx, bit = ecu.fx, ecu.lib.DG_FAULT_REF_TIMEOUT
    timeout_s = ecu.lib.dg_cal.ref_timeout_us * 1e-6
    last_rx = max(t for t, _, dropped in tg.sent if not dropped and t < lost[0])
    # held: the target and the ramp of the last valid frame; the reference kept ramping toward it
    assert ecu.target_rpm == 1200.0 and getattr(ecu.e, "in").ramp_x == 100 << fx
    assert ecu.status & bit and ecu.e.ref_timeouts == 1
    assert all(s["status"] & bit == 0 for s in b.steps if s["t"] < last_rx + timeout_s)
    assert all(s["status"] & bit for s in b.steps if s["t"] > last_rx + timeout_s + 0.03)
    assert ecu.reference_rpm == pytest.approx(1500.0 - 100.0 * (eng.time_s - 1.0), abs=5.0)
    x = b.speeds(2.5, lost[1])
    assert np.all(np.abs(x - (1500.0 - 100.0 * (np.array([s["t"] for s in b.steps if 2.5 <= s["t"] < lost[1]]) - 1.0)))
                  < 15.0)
    # recovery: the first valid frame clears the bit (it is live, see firmware/README.md)
    n_rx = len(b.rx)
    b.run(6.0)
    assert b.rx[n_rx][0] == pytest.approx(lost[1]) and b.rx[n_rx][1] & bit == 0
    assert ecu.status & bit == 0 and ecu.e.ref_timeouts == 1
    assert abs(b.speeds(5.0, 6.0).mean() - 1200.0) < 5.0


def test_a_reference_frame_that_is_refused_does_not_refresh_the_reference():
    ecu = Ecu()
    codec = FrameCodec()

    def deliver(msg, data=None):
        ecu.receive(msg.arbitration_id, msg.data if data is None else data)

    timeout = ecu.lib.dg_cal.ref_timeout_us
    bit = ecu.lib.DG_FAULT_REF_TIMEOUT
    default = ecu.target_rpm
    # a target above the DBC's range (raw 17000 x 0.125 r/min): dropped, counted, flagged
    deliver(codec.encode_raw("SpeedReference", TargetSpeed=17000, RampRate=800, Governor=0))
    assert ecu.comm.bad_value == 1 and ecu.faults == ("BAD_INPUT",) and ecu.target_rpm == default
    ecu.check(1_000)
    deliver(codec.encode("SpeedReference", TargetSpeed=900.0, RampRate=50.0, Governor="DOLMMPC"))
    ecu.check(2_000)
    assert ecu.target_rpm == 900.0 and ecu.status & bit == 0
    # bad CRC, a ramp of 0 with a target (set_reference refuses it), a repeated counter: none is valid
    good = codec.encode("SpeedReference", TargetSpeed=1200.0, RampRate=50.0, Governor="DOLMMPC")
    deliver(good, bytes([good.data[0] ^ 0xFF]) + bytes(good.data[1:]))
    no_ramp = codec.encode("SpeedReference", TargetSpeed=1200.0, RampRate=0.0, Governor="DOLMMPC")
    deliver(no_ramp)
    deliver(no_ramp)
    ecu.check(2_000 + timeout)
    assert ecu.status & bit == 0  # not older than the timeout yet
    ecu.check(2_001 + timeout)
    assert ecu.status & bit and ecu.target_rpm == 900.0  # held
    assert ecu.faults == ("BAD_INPUT", "REF_TIMEOUT")
    assert ecu.comm.bad_crc == 1 and ecu.comm.bad_counter == 1 and ecu.comm.bad_value == 1
    deliver(codec.encode("SpeedReference", TargetSpeed=1200.0, RampRate=50.0, Governor="DOLMMPC"))
    assert ecu.status & bit == 0 and ecu.target_rpm == 1200.0
    assert ecu.e.ref_timeouts == 1


def test_a_commanded_target_of_zero_is_a_reported_stop():
    ecu, eng = warm(duration_s=16.0)
    tg = Telegraph(targets=((0.0, 1500.0), (1.0, 0.0)))
    b = Bench(ecu, eng, tg).run(9.0)  # the engine coasts down on the propeller and stops
    after = [s for s in b.steps if s["t"] > 1.0 + 0.01]
    assert after and all(s["mode"] == ecu.lib.DG_MODE_STOPPED and s["inj"].pulse_us == 0 and s["fuel"] == 0
                         for s in after)
    assert eng.stalled and ecu.e.stalled
    # deliberate: not a fault (no stall report for the stop it asked for, no timeout: frames flow)
    assert ecu.status & (ecu.lib.DG_FAULT_STALL | ecu.lib.DG_FAULT_REF_TIMEOUT) == 0
    assert ecu.mode == ecu.lib.DG_MODE_STOPPED
    # a new target restarts it: the reference starts at the target, the start mode takes it there
    tg.targets += ((9.5, 600.0),)
    b.run(9.6)
    assert ecu.reference_rpm == 600.0
    eng.crank()  # the starter
    b.run(15.0)
    assert abs(b.speeds(14.0, 15.0).mean() - 600.0) < 5.0 and ecu.mode == ecu.lib.DG_MODE_CLOSED
    assert ecu.status & ecu.lib.DG_FAULT_STALL == 0


# --------------------------------------------------------------------------------- cam --


@pytest.mark.parametrize("fault", ["dead", "wrong tooth"])
def test_cam_dead_from_power_up_is_diagnosed_within_two_cycles_and_stops_the_engine_deliberately(fault):
    """Warm start at rated speed with the cam sensor dead, or its edge 10 teeth late: crank sync,
    but never the phase."""
    ecu, eng = warm()
    tooth_s = 60.0 / 1500.0 / P.sensors.teeth
    cam = {"dead": {"cam": lambda t: False}, "wrong tooth": {"cam_shift_s": 10 * tooth_s}}[fault]
    b = Bench(ecu, eng, Telegraph(), **cam).run(1.0)
    lib = ecu.lib
    assert b.steps and all(s["inj"].cylinder == 0 and s["inj"].pulse_us == 0 for s in b.steps)
    assert eng.counters.accepted == 0  # no fuel at all
    # never reported as closed loop: nothing can be injected without the phase
    assert all(s["mode"] == lib.DG_MODE_STOPPED and s["fuel"] == 0 for s in b.steps)
    # diagnosed (and stopped: the governor held in its start mode) at the 12th control point after
    # sync; a cam edge at the wrong tooth is flagged by the decoder already, at the edge
    bound = 2 * CONTROL_POINTS_PER_CYCLE
    flagged = [i for i, s in enumerate(b.steps) if s["status"] & lib.DG_FAULT_CAM]
    stopped = [i for i, s in enumerate(b.steps) if s["cam_wait"] == bound]
    assert stopped[0] == bound - 1 and stopped == list(range(bound - 1, len(b.steps)))
    assert flagged[0] == bound - 1 if fault == "dead" else flagged[0] < bound - 1
    assert ecu.e.gov.loop == ecu.lib.DG_GOV_OPEN_LOOP and ecu.e.gov.u_prev == 0
    assert ecu.e.crank.phase_known == 0 and ecu.e.crank.synced == 1


def test_cam_dead_from_power_up_stops_and_the_engine_starts_when_the_cam_comes_back():
    ecu, eng = cold()
    back_s = 3.0
    b = Bench(ecu, eng, Telegraph(targets=((0.0, 600.0),)), cam=lambda t: t > back_s).run(back_s)
    lib = ecu.lib
    assert len(b.steps) > 2 * CONTROL_POINTS_PER_CYCLE
    assert all(s["inj"].cylinder == 0 and s["mode"] == lib.DG_MODE_STOPPED for s in b.steps)
    assert eng.counters.accepted == 0
    assert [s["status"] & lib.DG_FAULT_CAM != 0 for s in b.steps].index(True) == 2 * CONTROL_POINTS_PER_CYCLE - 1
    assert ecu.e.gov.loop == ecu.lib.DG_GOV_OPEN_LOOP  # held in the start mode
    n = len(b.steps)
    b.run(8.0)
    fuelled = [s for s in b.steps[n:] if s["inj"].cylinder]
    assert fuelled and fuelled[0]["t"] < back_s + 0.8  # within a cycle or so of the first cam edge
    for s in fuelled:
        assert s["inj"].cylinder == s["next"]
    assert abs(b.speeds(7.0, 8.0).mean() - 600.0) < 5.0
    assert ecu.mode == lib.DG_MODE_CLOSED and ecu.status & lib.DG_FAULT_CAM  # the report stays


def test_cam_lost_mid_run_keeps_the_engine_running_on_the_counted_phase():
    ecu, eng = warm()
    lost_s = 1.0
    b = Bench(ecu, eng, Telegraph(), cam=lambda t: t < lost_s).run(4.0)
    lib = ecu.lib
    assert ecu.status & lib.DG_FAULT_CAM and ecu.e.crank.phase_known == 1
    late = [s for s in b.steps if s["t"] > lost_s + 0.5]
    assert late and all(s["mode"] == lib.DG_MODE_CLOSED and s["inj"].cylinder == s["next"] for s in late)
    assert abs(b.speeds(3.0, 4.0).mean() - 1500.0) < 3.0
    assert not eng.stalled


def test_the_mode_never_says_closed_loop_without_the_phase():
    """A warm start: nothing is injected before the phase is known, and the mode says so. (Here the
    cam edge comes before the first gap: the search keeps it and the phase comes with the sync,
    dg_crank.c S7; tests/firmware/test_crank_fault_pairs.py covers the cam after the sync.)"""
    ecu, eng = warm()
    b = Bench(ecu, eng, Telegraph()).run(1.0)
    lib = ecu.lib
    unfuelled = [s for s in b.steps if s["inj"].cylinder == 0]
    assert len(unfuelled) <= CONTROL_POINTS_PER_CYCLE + 1
    assert all(s["mode"] == lib.DG_MODE_STOPPED and s["fuel"] == 0 for s in unfuelled)
    assert all(s["mode"] == lib.DG_MODE_CLOSED for s in b.steps if s["inj"].cylinder)
    assert ecu.status & lib.DG_FAULT_CAM == 0


# ------------------------------------------------------------------------- sanitizers --


def test_sanitizers_find_nothing_in_the_fault_paths():
    """A steady 60-2 wheel with the cam dead, then working, then at the wrong tooth; references of
    every kind (stop, refused, huge) and background checks across the timer's wrap, on the
    -fsanitize=address,undefined build."""
    import subprocess
    import sys

    from hil.host.build import sanitizer_env

    env = sanitizer_env()
    if env["LD_PRELOAD"] in ("", "libasan.so"):
        pytest.skip("libasan not found (gcc -print-file-name=libasan.so)")
    code = r"""
import numpy as np
from hil.host.build import load
m = load("sanitize"); ffi, lib = m.ffi, m.lib
e = ffi.new("dg_ecu_t *"); inj = ffi.new("dg_injection_t *")
rng = np.random.default_rng(5)
refs = [-5, 0, 600 << lib.DG_F_X, 1500 << lib.DG_F_X, 2**31 - 1]
ramps = [-1, 0, 100 << lib.DG_F_X, 2**31 - 1]
for case in range(3):
    lib.dg_ecu_init(e, case)
    if case == 1:
        lib.dg_ecu_warm_start(e, 150 << lib.DG_F_U)
    t = 2**32 - 3_000_000 + case  # the timer wraps during the run
    for k in range(40_000):
        pos = k % 58
        t = (t + (3000 if pos == 0 else 1000) + int(rng.integers(-3, 4))) & 0xFFFFFFFF
        lib.dg_ecu_tooth(e, t, inj)
        cycle = k // 116
        if pos == 41 and (k // 58) % 2 == 1 and cycle > 20:
            lib.dg_ecu_cam(e, (t + (0 if cycle < 200 else 9000)) & 0xFFFFFFFF)
        if k % 20 == 0:
            lib.dg_ecu_check(e, (t + int(rng.integers(0, 700_000))) & 0xFFFFFFFF)
        if k % 300 == 0:
            lib.dg_ecu_set_reference(e, int(rng.choice(refs)), int(rng.choice(ramps)))
print("sanitize ok")
"""
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "sanitize ok" in proc.stdout


# ---------------------------------------------------------------- EcuMode from the background --
def _background(ecu, now_us):
    """dg_comm_background at now_us: the frames it sends, decoded."""
    n = ecu.lib.dg_comm_background(ecu.comm, ecu.e, now_us, ecu._out)
    codec = FrameCodec()
    import can

    return [codec.decode(can.Message(arbitration_id=int(ecu._out[i].id), is_extended_id=False,
                                     data=bytes(ecu.ffi.buffer(ecu._out[i].data, ecu._out[i].len))))
            for i in range(n)]


def _mode_gaps_are_cyclic_or_a_change(sent, period_us, slack_us):
    """Consecutive EcuModes (t, decoded): the same content again after the cycle time (within
    ``slack_us``, how often the background runs), never later; sooner only with a change."""
    for (a, fa), (b, fb) in zip(sent, sent[1:]):
        assert b - a < period_us + slack_us, (a, b)
        if fa.signals == fb.signals:
            assert b - a >= period_us, (a, b, fa.signals)


def test_the_background_reports_the_mode_when_no_control_step_does():
    """Without control steps (no sync: here no edge at all) the background task sends EcuMode at its
    first run, then once per its DBC cycle time (100 ms) and at the run after a change (the
    reference's timeout), with Mode STOPPED and the fault word."""
    period_us = load_database().get_message_by_name("EcuMode").cycle_time * 1000
    ecu = Ecu("DOLMMPC")
    sent, rose = [], []
    for t in range(0, 1_000_001, 10_000):
        before = ecu.status
        frames = _background(ecu, t)
        sent += [(t, f) for f in frames]
        if ecu.status != before:  # the background's check changed the word: sent in the same run
            rose.append(t)
            assert frames and frames[0].signals["FaultWord"] == ecu.status & 0xFFFF
    assert sent[0][0] == 0 and sent[0][1].signals["FaultWord"] == 0
    _mode_gaps_are_cyclic_or_a_change(sent, period_us, 10_000)
    assert len(rose) == 1 and len(sent) <= 1_000_000 // period_us + 1 + len(rose)
    assert all(f.name == "EcuMode" and f.signals["Mode"] in ("STOPPED", 3) for _, f in sent)
    # the reference has timed out by then (no SpeedReference at all): the word says so
    assert sent[-1][1].signals["FaultWord"] & ecu.lib.DG_FAULT_REF_TIMEOUT


def test_the_background_sends_the_mode_at_its_cycle_time_while_the_governor_steps_and_reports_a_stall():
    """The steps send none (EcuMode is the background's): running closed loop without a change, one
    per cycle time, the background run once per firing here."""
    period_us = load_database().get_message_by_name("EcuMode").cycle_time * 1000
    ecu, eng = warm()
    bench = Bench(ecu, eng, Telegraph())
    sent = []
    while eng.time_s < 2.0:  # one firing at a time, the background after each
        bench.run(eng.time_s + 1e-6)
        t = round(eng.time_s * 1e6)
        frames = _background(ecu, t)
        if eng.time_s > 0.5:  # synced and phased long before
            sent += [(t, f) for f in frames]
    firing_us = 120.0 / (6.0 * 1500.0) * 1e6 * 1.1  # 120 deg at 1500 r/min, a margin
    assert ecu.mode == ecu.lib.DG_MODE_CLOSED and all(f.name == "EcuMode" for _, f in sent)
    assert all(f.signals["Mode"] in ("CLOSED", 1) and f.signals["FaultWord"] == 0 for _, f in sent)
    _mode_gaps_are_cyclic_or_a_change(sent, period_us, firing_us)
    assert 1_500_000 // (period_us + firing_us) <= len(sent) <= 1_500_000 // period_us + 1
    # the edges stop: the background reports the stall on the bus, Mode STOPPED
    t0 = round(eng.time_s * 1e6)
    frames = [f for t in range(t0, t0 + 1_000_001, 10_000) for f in _background(ecu, t)]
    assert frames and all(f.name == "EcuMode" for f in frames)
    assert frames[-1].signals["FaultWord"] & ecu.lib.DG_FAULT_STALL
    assert frames[-1].signals["Mode"] in ("STOPPED", 3)
