"""The software-in-the-loop bench over CAN. Written once, parameterised by the interface: the
in-process python-can ``virtual`` bus runs everywhere; SocketCAN ``vcan0`` where the kernel has
it (skipped here with the reason)."""

import numpy as np
import pytest

from hil.frames import read_log, write_log
from hil.metrics import cycle_mean
from hil.sil import Effects, Faults, SilError, open_bus, run_direct, run_sil
from plant.params import load_engine_params
from plant.scenarios import SCENARIO_NAMES, scenario

P = load_engine_params()
ECU_READS = {0x80, 0x81, 0xA0, 0x100}


def _socketcan_reason():
    try:
        bus = open_bus("socketcan", "vcan0")
    except SilError as exc:
        return str(exc).splitlines()[0]
    bus.shutdown()
    return None


@pytest.fixture(params=["virtual", "socketcan"], scope="module")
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
    r = run_sil("DOLMMPC", scenario("steady", duration_s=0.5), 1, params=P, interface=interface, keep_frames=True)
    for suffix in (".blf", ".asc"):
        path = tmp_path / f"run{suffix}"
        write_log(path, r.frames)
        back = read_log(path)
        assert len(back) == len(r.frames)
        names = {d.name for d in back}
        assert {"CrankTooth", "CamEdge", "EngineSensors", "InjectorCommand", "EcuStatus", "EcuMode"} <= names
        assert back[-1].timestamp == pytest.approx(r.frames[-1].timestamp, abs=1e-5)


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
