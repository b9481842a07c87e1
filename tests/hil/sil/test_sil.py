"""The software-in-the-loop bench over CAN. Written once, parameterised by the interface: the
in-process python-can ``virtual`` bus runs everywhere; SocketCAN ``vcan0`` where the kernel has
it (skipped here with the reason)."""

import copy
import time
import tracemalloc

import numpy as np
import pytest

import hil.host.ecu
from hil.canbus import cycle_times_s, frame_id, load_database, read_log
from hil.loop.metrics import cycle_mean
from hil.loop.cyclic import CyclicSchedule, ScheduleError, TelegraphSource
from hil.sil import BenchConfigError, EcuNode, Effects, Faults, PlantNode, SilError, open_bus, run_direct, run_sil
from plant.params import load_engine_params
from plant.scenarios import SCENARIO_NAMES, scenario

P = load_engine_params()
ECU_READS = {frame_id(m.name) for m in load_database().messages if "Ecu" in m.receivers}
REFERENCE_ID = frame_id("SpeedReference")


def _socketcan_reason():
    try:
        bus = open_bus("socketcan", "vcan0")
    except SilError as exc:
        return str(exc).splitlines()[0]
    bus.shutdown()
    return None


@pytest.fixture(params=["dieselgov-lockstep", "virtual", "socketcan"], scope="module")
def interface(request):
    if request.param == "socketcan":
        reason = _socketcan_reason()
        if reason:
            pytest.skip(f"SocketCAN vcan0 not available: {reason}")
    return request.param


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_bus_run_follows_the_direct_call_run_without_deadline_misses(interface, name):
    sc = scenario(name)
    bus = run_sil("DOLMMPC", sc, 1, params=P, interface=interface)
    direct = run_direct("DOLMMPC", sc, 1, params=P)
    n = min(bus.run.t_s.size, direct.t_s.size)
    assert n > 100 and abs(bus.run.t_s.size - direct.t_s.size) <= 1
    assert np.sqrt(np.mean((bus.run.speed_rpm[:n] - direct.speed_rpm[:n]) ** 2)) < 2.0
    assert bus.deadline_misses == 0
    assert bus.extra["startup_firings"] <= 7  # the ECU needs sync and one cam edge first
    assert sum(v for k, v in bus.ecu_counters.items() if k.startswith("bad")) == 0


def test_frame_loss_and_jitter_keep_the_speed_within_3pct(interface):
    sc = scenario("steady")
    r = run_sil("DOLMMPC", sc, 1, params=P, interface=interface,
                effects=Effects(latency_s=0.5e-3, jitter_s=1e-3), faults=Faults(frame_loss=0.02))
    t, x, ref = r.run.t_s, cycle_mean(r.run.speed_rpm), r.run.ref_rpm
    steady = t > 2.0
    assert np.max(np.abs(x[steady] - ref[steady]) / ref[steady]) <= 0.03
    assert not r.overspeed
    assert r.extra["lost_plant_frames"] > 100 and r.ecu_counters["lost"] > 100  # faults counted
    assert r.extra["crank"]["status"] & 0x2  # the lost teeth show as tooth-time faults


def test_every_corrupted_frame_is_rejected_and_counted(interface):
    r = run_sil("DOLMMPC", scenario("steady", duration_s=4.0), 2, params=P, interface=interface,
                faults=Faults(corrupt=0.05))
    corrupted = sum(v for k, v in r.extra["corrupted"].items() if k in ECU_READS)
    assert corrupted > 100
    assert r.ecu_counters["bad_crc"] == corrupted  # a one-bit flip never passes the CRC
    x = cycle_mean(r.run.speed_rpm)
    assert np.max(np.abs(x[r.run.t_s > 2.0] - 1500.0)) < 45.0  # none reached the controller as data


def test_bus_silence_cuts_fuel_and_is_reported(interface):
    r = run_sil("DOLMMPC", scenario("steady", duration_s=9.0), 3, params=P, interface=interface,
                faults=Faults(silence=(3.0, 4.0)))
    t = r.run.t_s
    silent = (t > 3.05) & (t < 4.0)
    assert np.all(r.run.u_mg[silent] == 0.0)  # no commands: no fuel
    assert r.extra["ecu_status"] & 0x10  # DG_FAULT_STALL reported
    # after the silence the ECU restarts from its start mode and brings the engine back
    assert cycle_mean(r.run.speed_rpm)[t > 8.5].mean() == pytest.approx(1500.0, abs=15.0)


def test_the_log_is_read_back_and_decoded(interface, tmp_path):
    for suffix in (".blf", ".asc"):
        path = tmp_path / f"run{suffix}"
        r = run_sil("DOLMMPC", scenario("steady", duration_s=0.5), 1, params=P, interface=interface, log=path)
        assert r.log == path
        back = read_log(path)
        assert len(back) == r.sent_frames  # every frame on the bus, streamed as it went
        names = {d.name for d in back}
        assert {"CrankTooth", "CamEdge", "EngineSensors", "InjectorCommand", "EcuStatus", "EcuMode",
                "SpeedReference"} <= names
        # the last answer, at the control point that ends the last recorded firing
        assert r.run.t_s[-1] < back[-1].timestamp <= r.run.t_s[-1] + 1.5 * r.run.h_s[-1]


# ------------------------------------------------------------------ cyclic frames --
def test_speed_reference_comes_at_its_dbc_cycle_time_and_on_change(interface, tmp_path):
    """SpeedReference in the log every 100 ms (GenMsgCycleTime) +- one firing, and at each telegraph
    move with the new target."""
    sc = scenario("accel_decel", hold_s=1.0, speeds=(900, 1200, 600))
    r = run_sil("DOLMMPC", sc, 1, params=P, interface=interface, log=tmp_path / "run.blf")
    assert r.verdict.outcome == "governed"
    refs = [d for d in read_log(r.log) if d.name == "SpeedReference"]
    t = np.array([d.timestamp for d in refs])
    period = cycle_times_s()["SpeedReference"]
    one_firing = 20.0 / 600.0  # at the lowest speed of the run
    assert period == pytest.approx(0.1)
    end = max(d.timestamp for d in read_log(r.log))  # the last frame: the last step's
    grid = period * np.arange(int(np.floor(end / period + 1e-6)) + 1)
    assert np.all(np.min(np.abs(t[:, None] - grid[None, :]), axis=0) <= one_firing)  # one at every instant
    assert np.all(np.diff(t) <= period + one_firing) and np.all(np.diff(t) >= 0.0)
    for t_cmd, target in sc.telegraph.commands:
        after = [d for d in refs if t_cmd <= d.timestamp <= t_cmd + one_firing]
        assert after and after[0].signals["TargetSpeed"] == target
    # one frame per instant: the grid, and the moves that are off it
    off_grid = sum(1 for t_cmd, _ in sc.telegraph.commands if abs(t_cmd / period - round(t_cmd / period)) > 1e-6)
    assert len(refs) == grid.size + off_grid


def test_every_transport_sees_the_same_reference_traffic(interface, monkeypatch, tmp_path):
    """run_direct calls set_reference at the instants the bus run sends SpeedReference."""
    given: dict = {}
    real = CyclicSchedule.due

    def spy(self, t_end_s):
        events = real(self, t_end_s)
        given.setdefault(self, []).extend(events)
        return events

    monkeypatch.setattr(CyclicSchedule, "due", spy)
    calls = []
    real_set = hil.host.ecu.Ecu.set_reference
    monkeypatch.setattr(hil.host.ecu.Ecu, "set_reference", lambda self, *a: (calls.append(a), real_set(self, *a))[1])
    sc = scenario("accel_decel", hold_s=1.0, speeds=(900,))
    bus = run_sil("DOLMMPC", sc, 1, params=P, interface=interface, log=tmp_path / "run.asc")
    direct = run_direct("DOLMMPC", sc, 1, params=P)
    ev_bus, ev_direct = given.values()
    n = min(len(ev_bus), len(ev_direct))
    assert n > 30 and ev_bus[:n] == ev_direct[:n]
    assert len(calls) == len(ev_direct) and [c[0] for c in calls] == [e[2]["TargetSpeed"] for e in ev_direct]
    logged = [d.timestamp for d in read_log(bus.log) if d.name == "SpeedReference"]
    assert logged == pytest.approx([e[0] for e in ev_bus if e[0] >= 0.0], abs=1e-6)  # the pre-roll's are not logged
    assert [e[0] for e in ev_bus if e[0] < 0.0]  # but went out: the reference comes before the takeover
    assert direct.verdict.outcome == bus.verdict.outcome == "governed"


def test_a_lost_reference_frame_is_repeated_within_its_cycle(interface, monkeypatch):
    """The frame of a telegraph move is lost: the next cyclic frame, 100 ms later, carries the new
    target (the bench used to send it only on change: the ECU kept governing the old target)."""
    sc = scenario("accel_decel", hold_s=4.0, speeds=(900,))  # 600 -> 900 r/min at 2 s, reached at 5 s
    t_move = sc.telegraph.commands[0][0]
    dropped = []
    real = PlantNode.deliver

    def deliver(self, msgs, **kw):
        keep = [m for m in msgs if not (m.arbitration_id == REFERENCE_ID and m.timestamp == t_move
                                        and not dropped.append(m))]
        return real(self, keep, **kw)

    monkeypatch.setattr(PlantNode, "deliver", deliver)
    r = run_sil("DOLMMPC", sc, 1, params=P, interface=interface)
    assert len(dropped) == 1
    assert r.verdict.outcome == "governed"
    after = r.run.t_s > t_move
    dev = np.abs(cycle_mean(r.run.speed_rpm) - r.run.ref_rpm)[after] / r.run.ref_rpm[after]
    # the ramp starts one cycle (100 ms) late: 2.1 % behind at worst (0.5 % with the frame); sent only on
    # change, the target would not come at all (no later move)
    assert dev.max() < 0.03
    assert cycle_mean(r.run.speed_rpm)[-1] == pytest.approx(900.0, abs=10.0)


def test_a_lost_first_reference_frame_is_harmless(interface, monkeypatch):
    real = PlantNode.deliver
    dropped = []

    def deliver(self, msgs, **kw):  # the first reference frame (in the pre-roll) is lost
        keep = [m for m in msgs if not (m.arbitration_id == REFERENCE_ID and not dropped and not dropped.append(m))]
        return real(self, keep, **kw)

    monkeypatch.setattr(PlantNode, "deliver", deliver)
    r = run_sil("DOLMMPC", scenario("steady", duration_s=4.0), 1, params=P, interface=interface)
    assert r.verdict.outcome != "lost"


def test_a_cycle_time_without_a_source_is_refused():
    db = copy.deepcopy(load_database())
    db.get_message_by_name("EngineSensors").cycle_time = 10
    tg = scenario("steady").telegraph
    with pytest.raises(ScheduleError, match="EngineSensors a cycle time of 10 ms"):
        CyclicSchedule({"SpeedReference": TelegraphSource(tg)}, db=db)
    db.get_message_by_name("EcuStatus").cycle_time = 10  # the ECU's own frames are the firmware's business
    db.get_message_by_name("EngineSensors").cycle_time = 0
    assert CyclicSchedule({"SpeedReference": TelegraphSource(tg)}, db=db).periods_s == {"SpeedReference": 0.1}


# ------------------------------------------------------------------------ verdicts --
@pytest.mark.parametrize("name", ["steady", "start"])
@pytest.mark.parametrize("fault", ["cam loss", "infinite latency"])
def test_a_run_that_never_fuels_is_lost_never_fuelled(interface, name, fault):
    kw = {"faults": Faults(cam_loss=True)} if fault == "cam loss" else {"effects": Effects(latency_s=float("inf"))}
    r = run_sil("DOLMMPC", scenario(name, duration_s=3.0), 1, params=P, interface=interface, **kw)
    v = r.verdict
    assert v.outcome == "lost" and v.kinds[0] == "never fuelled" and not v.passed
    assert not np.any(r.run.u_mg > 0)
    # deadline misses count from the first due injection, not from a first command that never came
    assert r.deadline_misses == v.misses == v.due > 20
    assert v.first_due_s < 11 * 20.0 / 100.0  # at most 11 firings, at the starter's speed for a start


def test_an_expected_failure_passes_when_it_fails_the_documented_way(interface):
    sc = scenario("steady", duration_s=3.0)
    r = run_sil("DOLMMPC", sc, 1, params=P, interface=interface, faults=Faults(cam_loss=True, expect="lost:never fuelled"))
    assert r.verdict.outcome == "lost" and r.verdict.passed
    assert not run_sil("DOLMMPC", sc, 1, params=P, interface=interface,
                       faults=Faults(cam_loss=True), expect="lost:node died").verdict.passed
    # ... and one that unexpectedly governs fails
    assert not run_sil("DOLMMPC", sc, 1, params=P, interface=interface, expect="lost:never fuelled").verdict.passed


def test_an_ecu_node_death_ends_the_run_lost(interface, monkeypatch):
    real = EcuNode._receive

    def dies(self, msg):
        if self.processed >= 300:
            raise np.linalg.LinAlgError("singular matrix in the node")
        real(self, msg)

    monkeypatch.setattr(EcuNode, "_receive", dies)
    t0 = time.perf_counter()
    r = run_sil("DOLMMPC", scenario("steady"), 1, params=P, interface=interface)
    assert time.perf_counter() - t0 < 5.0  # noticed at once: no wait per firing on a dead node
    v = r.verdict
    assert v.outcome == "lost" and v.causes[0].kind == "node died"
    assert "LinAlgError: singular matrix in the node" in v.summary()
    assert r.run.t_s[-1] < 1.0 and "Traceback" in r.extra["node_traceback"]


def test_a_notifier_error_kills_the_node_and_wakes_the_waiter():
    bus = open_bus("virtual", "dieselgov-on-error")
    try:
        node = EcuNode(bus)
        node.on_error(OSError("bus gone"))
        t0 = time.perf_counter()
        assert node.wait_processed(1, 5.0) is False and time.perf_counter() - t0 < 1.0
        assert node.error == "OSError: bus gone"
    finally:
        bus.shutdown()


@pytest.mark.parametrize("kw", [{"jitter_s": -1e-3}, {"latency_s": float("nan")}, {"timer_quantum_us": 0}])
def test_bad_effects_are_refused_before_the_run(kw):
    with pytest.raises(BenchConfigError, match=next(iter(kw))):
        Effects(**kw)


@pytest.mark.parametrize("kw", [{"frame_loss": 1.0}, {"silence": (3.0, 2.0)}, {"expect": "lost:exploded"}])
def test_bad_faults_are_refused_before_the_run(kw):
    with pytest.raises(BenchConfigError):
        Faults(**kw)


# -------------------------------------------------------------------------- memory --
@pytest.mark.parametrize("log", [None, ".blf"])
def test_memory_does_not_grow_with_the_run(interface, tmp_path, log):
    """No frame is kept: traced memory grows by the per-firing trace only (about 12 values of 8 B a
    firing, 7 KB per simulated second at rated speed), not by the ~1 800 frames a second."""
    run_sil("DOLMMPC", scenario("steady", duration_s=0.3), 1, params=P, interface=interface)  # warm up
    peaks = []
    # from 2 s on, the BLF writer's buffer (one 128 KB container, ~1.5 s of frames) is full: it is
    # compressed and written whenever it fills
    for i, duration in enumerate((2.0, 5.0)):
        tracemalloc.start()
        try:
            r = run_sil("DOLMMPC", scenario("steady", duration_s=duration), 1, params=P, interface=interface,
                        log=tmp_path / f"run{i}{log}" if log else None)
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
        assert r.sent_frames > 1500 * duration
    per_s = (peaks[1] - peaks[0]) / 3.0
    assert per_s < 60_000, f"{per_s / 1e3:.0f} KB per simulated second"
    assert not any(isinstance(v, list) for node in (PlantNode, EcuNode) for v in vars(node).values())


def test_socketcan_missing_is_a_clear_error():
    reason = _socketcan_reason()
    if reason is None:
        pytest.skip("SocketCAN is available here")
    with pytest.raises(SilError, match=r"(?s)vcan0.*ip link add dev vcan0 type vcan.*--interface virtual"):
        open_bus("socketcan", "vcan0")


def test_two_node_mode_plant_and_ecu_on_separate_buses_of_one_channel():
    """`dieselgov plant` and `dieselgov ecu` as they run as two processes on vcan0, here as two
    threads on one virtual channel (the ECU starts cold and governs from its start mode)."""
    import threading

    from hil.sil import run_plant, serve_ecu

    chan = "dieselgov-two-node-test"
    nodes = {}
    t = threading.Thread(target=lambda: nodes.setdefault("ecu", serve_ecu("virtual", chan, duration_s=20.0)),
                         daemon=True)
    t.start()
    import time

    time.sleep(0.2)
    r = run_plant("DOLMMPC", scenario("start", duration_s=4.0), 1, params=P, interface="virtual", channel=chan,
                  wait_s=0.5)
    assert r.run.t_s[-1] > 3.5
    assert abs(cycle_mean(r.run.speed_rpm)[-1] - 600.0) < 10.0  # started and idling under the remote ECU
    assert r.deadline_misses <= 2
