"""pyxcp 0.29.20 as the master of the firmware's XCP slave: the slave (the host build's dg_xcp_rx,
dg_xcp_event, dg_xcp_commit over test_xcp's guarded layout) answers on one end of a python-can
``virtual`` bus, a pyxcp Master configured in code (no TOML, no argv) talks on the other: CONNECT,
seed and key through pyxcp's seed_n_key_function (hil.xcp.seedkey.key_for), GET_ID, uploads,
pushes in master block mode (pyxcp's own split into DOWNLOAD and DOWNLOAD_NEXT), a refused value,
DAQ lists set up by raw commands and by pyxcp's DaqList, their packets decoded by pyxcp."""

from __future__ import annotations

import logging
import queue
import struct
import threading
import time
import uuid

import can
import pytest

from hil.xcp.master import DaqPolicy, frame_ids, open_master  # first: it imports pyxcp, keeping the excepthook
from tests.firmware.test_xcp import BIG, I16, I32, MEAS, Slave

from pyxcp.daq_stim import DaqList, DaqOnlinePolicy  # noqa: E402
from pyxcp.types import XcpResponseError  # noqa: E402

CMD_ID, RES_ID = frame_ids()


class Bridge:
    """The slave on a bus: every command frame through dg_xcp_rx, the response sent back; events and
    commits on request from the test (the bench's control step), under one lock."""

    def __init__(self, slave: Slave, bus: can.BusABC):
        self.s, self.bus = slave, bus
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.trace: list[bytes] = []
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        while not self.stop.is_set():
            msg = self.bus.recv(0.02)
            if msg is None or msg.arbitration_id != CMD_ID:
                continue
            with self.lock:
                self.trace.append(bytes(msg.data))
                r = self.s.rx(bytes(msg.data))
            if r:
                self.bus.send(can.Message(arbitration_id=RES_ID, data=r, is_extended_id=False))

    def commit(self):
        with self.lock:
            return self.s.commit()

    def event(self, now):
        with self.lock:
            dtos = self.s.event(now=now)
        for d in dtos:
            self.bus.send(can.Message(arbitration_id=RES_ID, data=d, is_extended_id=False))
        return dtos

    def close(self):
        self.stop.set()
        self.thread.join(1.0)


def make_master(bus, policy=None):
    """hil.xcp.master's master (configured in code, no TOML, no argv), commands at their exact
    length: the slave must take short frames too."""
    return open_master(bus, timeout_s=2.0, policy=policy, pad=False)


@pytest.fixture
def link(firmware):
    ffi, lib = firmware
    channel = f"xcp-{uuid.uuid4().hex}"
    slave_bus = can.Bus(interface="virtual", channel=channel)
    master_bus = can.Bus(interface="virtual", channel=channel)
    slave = Slave(ffi, lib)
    bridge = Bridge(slave, slave_bus)
    yield slave, bridge, master_bus
    bridge.close()
    slave_bus.shutdown()
    master_bus.shutdown()


def test_pyxcp_connects_unlocks_reads_and_writes(link):
    slave, bridge, bus = link
    slave.poke(MEAS, bytes(range(32)))
    with make_master(bus) as x:
        c = x.connect()
        assert c.maxCto == 8 and c.resource.calpag and c.resource.daq
        cm = x.getCommModeInfo()
        assert cm.commModeOptional.masterBlockMode and cm.maxBs == 42
        assert x.getStatus().resourceProtectionStatus.calpag
        x.cond_unlock("calpag, daq")
        assert not any(x.getCurrentProtectionStatus().values())
        assert x.identifier(1) == "dieselgov_test"
        x.setMta(MEAS)
        assert x.fetch(32) == bytes(range(32))
        assert x.shortUpload(4, MEAS + 4) == bytes(range(4, 8))
        # pushes: master block mode, DOWNLOAD n and DOWNLOAD_NEXT
        table = struct.pack("<iiii", 1, -2, 3, -4)
        x.push(I32, 0, table)
        shorts = struct.pack("<hhhh", 10, 20, -30, 40)  # 8 bytes: pyxcp sends the tail as a DOWNLOAD
        x.push(I16, 0, shorts)
        assert slave.mem(I32, 16) == bytes(16)  # staged
        assert bridge.commit() == 1
        assert slave.mem(I32, 16) == table and slave.mem(I16, 8) == shorts
        x.setMta(I32)
        assert x.fetch(16) == table
        big = bytes(i % 200 for i in range(256))  # the whole table: a block of 252 bytes and a DOWNLOAD of 4
        x.push(BIG, 0, big)
        assert bridge.commit() == 1 and slave.mem(BIG, 256) == big
        # a value out of its range
        x.setMta(I16)
        with pytest.raises(XcpResponseError) as e:
            x.download(struct.pack("<h", 1001))
        assert int(e.value.get_error_code()) == 0x22
        with pytest.raises(XcpResponseError) as e:
            x.shortUpload(2, 0x10)
        assert int(e.value.get_error_code()) == 0x24
        x.disconnect()
    assert slave.x.connected == 0 and slave.x.out_of_range == 1 and slave.x.access_denied == 1
    # the frames pyxcp sent for the 16-byte table: DOWNLOAD 16, DOWNLOAD_NEXT 10, DOWNLOAD_NEXT 4
    blk = [t for t in bridge.trace if t[0] in (0xF0, 0xEF)]
    assert [(t[0], t[1]) for t in blk[:3]] == [(0xF0, 16), (0xEF, 10), (0xEF, 4)]
    assert [(t[0], t[1]) for t in blk[3:5]] == [(0xF0, 8), (0xF0, 2)]


def test_pyxcp_daq_list_by_raw_commands(link):
    slave, bridge, bus = link
    pol = DaqPolicy()
    with make_master(bus, policy=pol) as x:
        x.connect()
        x.getCommModeInfo()
        x.cond_unlock("daq")
        info = x.getDaqInfo(include_event_lists=True)
        assert info["processor"]["properties"]["configType"] == "DYNAMIC"
        assert [ch["name"] for ch in info["channels"]] == ["control step"]
        x.freeDaq()
        x.allocDaq(1)
        x.allocOdt(0, 2)
        x.allocOdtEntry(0, 0, 1)
        x.allocOdtEntry(0, 1, 2)
        x.setDaqPtr(0, 0, 0)
        x.writeDaq(0xFF, 2, 0, MEAS)
        x.setDaqPtr(0, 1, 0)
        x.writeDaq(0xFF, 4, 0, MEAS + 4)
        x.writeDaq(0xFF, 1, 0, MEAS + 8)
        x.setDaqListMode(0x10, 0, 0, 1, 0)
        assert x.startStopDaqList(0x02, 0).firstPid == 0
        x.startStopSynch(0x01)
        assert x.getStatus().sessionStatus.daqRunning
        for i in range(20):
            slave.poke(MEAS, struct.pack("<HxxIB", i, 1000 + i, i & 0xFF))
            bridge.event(now=1_000_000 + 100 * i)
        got = []
        deadline = time.monotonic() + 5.0
        while len(got) < 40 and time.monotonic() < deadline:
            try:
                got.append(pol.packets.get(timeout=0.1)[1])
            except queue.Empty:
                pass
        x.startStopSynch(0x00)
        x.disconnect()
    assert len(got) == 40
    for i in range(20):
        first, second = got[2 * i], got[2 * i + 1]
        assert first == bytes([0]) + struct.pack("<IH", 1_000_000 + 100 * i, i)
        assert second == bytes([1]) + struct.pack("<IB", 1000 + i, i & 0xFF)
    assert slave.x.daq_sent == 40 and slave.x.daq_overruns == 0


class Collect(DaqOnlinePolicy):
    def __init__(self, lists):
        super().__init__(lists, logger=logging.getLogger("test_xcp_daq"))
        self.pid_off = False
        self.rows = []

    def initialize(self):
        pass

    def finalize(self):
        pass

    def on_daq_list(self, daq_list, timestamp0, timestamp1, payload):
        self.rows.append((daq_list, timestamp1, list(payload)))


def test_pyxcp_daq_list_by_its_own_set_up(link):
    """pyxcp's DaqList: its DAQ information requests, bin packing into ODTs (with the timestamp's room
    in the first), allocation and start; its decoder reads the slave's packets back into values."""
    slave, bridge, bus = link
    dl = DaqList(name="meas", event_num=0, stim=False, enable_timestamps=True, priority=0, prescaler=1,
                 measurements=[("ctr", MEAS, 0, "U16"), ("val", MEAS + 4, 0, "U32"), ("b", MEAS + 8, 0, "U8"),
                               ("w", MEAS + 10, 0, "I16")])
    pol = Collect([dl])
    with make_master(bus, policy=pol) as x:
        x.connect()
        x.getCommModeInfo()
        x.cond_unlock("daq")
        pol.setup()
        pol.start()
        for i in range(10):
            slave.poke(MEAS, struct.pack("<HxxIBxh", i, 70000 + i, 7 * i, -i))
            bridge.event(now=5_000 + 1_000 * i)
            time.sleep(0.01)
        deadline = time.monotonic() + 5.0
        while len(pol.rows) < 10 and time.monotonic() < deadline:
            time.sleep(0.02)
        pol.stop()
        x.disconnect()
    assert len(pol.rows) == 10
    names = [h[0] for h in dl.headers]
    for i, (_lst, ts1, payload) in enumerate(pol.rows):
        values = dict(zip(names, payload))
        assert values == {"ctr": i, "val": 70000 + i, "b": 7 * i, "w": -i}
        assert ts1 == 1_000 * i * 1000  # the slave's 1 us timestamps, in ns from the first
    assert slave.x.daq_overruns == 0
    # pyxcp's layout: ctr alone in the first ODT (3 bytes beside the timestamp), val and b merged
    # into one 5-byte entry with w in the second
    assert [[(e.address, e.length) for e in m.entries] for m in dl.measurements_opt] == \
        [[(MEAS, 2)], [(MEAS + 4, 5), (MEAS + 10, 2)]]


def test_pyxcp_stays_in_step_after_a_refused_block(link):
    """pyxcp pushes a block whose second frame holds a value out of range (DOWNLOAD 16, DOWNLOAD_NEXT 10,
    DOWNLOAD_NEXT 4: the last one sent before pyxcp reads the refusal): one refusal, then every later
    request gets its own answer."""
    slave, bridge, bus = link
    slave.poke(MEAS, bytes(range(32)))
    with make_master(bus) as x:
        x.connect()
        x.getCommModeInfo()
        x.cond_unlock("calpag")
        with pytest.raises(XcpResponseError) as e:
            x.push(I32, 0, struct.pack("<iiii", 1, 2, 6, 3))  # 6 > 5
        assert int(e.value.get_error_code()) == 0x22
        for k in range(5):
            assert x.shortUpload(4, MEAS + 4 * k) == bytes(range(4 * k, 4 * k + 4))
        x.push(I32, 0, struct.pack("<iiii", 1, 2, 5, 3))
        assert bridge.commit() == 1 and slave.mem(I32, 16) == struct.pack("<iiii", 1, 2, 5, 3)
        x.disconnect()
    blk = [t[:2] for t in bridge.trace if t[0] in (0xF0, 0xEF)]
    assert blk[:3] == [b"\xf0\x10", b"\xef\x0a", b"\xef\x04"] and slave.x.blk_skipped == 1
