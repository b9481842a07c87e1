"""The firmware's XCP slave (firmware/include/dg_xcp.h) through its real API (cffi, the host build):
segments and calibration objects the test lays out in guarded buffers, command packets in,
response and DAQ packets out. pyxcp's own response parsers read the responses; the last tests put
pyxcp itself on the other end of a python-can bus (test_xcp_pyxcp.py)."""

from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pyxcp import types as xt

from hil.xcp.seedkey import key_for

# --- the layout ---------------------------------------------------------------------------------------
CAL = 0x40001000      # calibration RAM: read and write
CAL_SIZE = 0x200
MEAS = 0x40002000     # measurements: read only
MEAS_SIZE = 32
TOP = 0xFFFFFFF0      # a readable segment ending at 2^32
TOP_SIZE = 16
GUARD = 32            # bytes around each segment, filled with GUARD_BYTE
GUARD_BYTE = 0xA5

# objects: (offset in CAL, count, elem_size, signed, writable, min, max)
OBJS = [
    (0x000, 4, 2, 1, 1, -1000, 1000),        # int16[4]
    (0x008, 3, 4, 0, 1, 0, 100000),          # uint32[3], then 4 bytes of padding
    (0x018, 2, 1, 0, 0, 0, 255),             # uint8[2] read-only, then padding
    (0x020, 2, 8, 1, 1, -(1 << 40), 1 << 40),  # int64[2]
    (0x030, 4, 4, 1, 1, -5, 5),              # int32[4]
    (0x040, 1, 8, 0, 1, 0, (1 << 63) - 1),   # uint64
    (0x100, 256, 1, 0, 1, 0, 200),           # uint8[256]: a table larger than a block
]
I16, U32, RO, I64, I32, U64, BIG = (CAL + o[0] for o in OBJS)

E_SYNCH, E_UNKNOWN, E_SYNTAX = 0x00, 0x20, 0x21
E_RANGE, E_WPROT, E_DENIED, E_LOCKED, E_SEQ, E_DAQCFG, E_DAQACT, E_MEMOVF = 0x22, 0x23, 0x24, 0x25, 0x29, 0x2A, 0x11, 0x30
E_TEMP = 0x33  # ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE: the delay after a wrong key
COUNTER = {E_UNKNOWN: "cmd_unknown", E_SYNTAX: "cmd_syntax", E_RANGE: "out_of_range", E_WPROT: "write_protected",
           E_DENIED: "access_denied", E_LOCKED: "access_locked", E_SEQ: "sequence", E_DAQCFG: "daq_config",
           E_DAQACT: "daq_active", E_MEMOVF: "memory_overflow", E_SYNCH: "synch", E_TEMP: "key_delayed"}


def u16(v):
    return list(struct.pack("<H", v))


def u32(v):
    return list(struct.pack("<I", v & 0xFFFFFFFF))


class Slave:
    """A dg_xcp_t over guarded buffers: CAL (objects OBJS), MEAS (read-only) and TOP."""

    def __init__(self, ffi, lib, *, objs=OBJS, segs=None, ident=b"dieselgov_test"):
        self.ffi, self.lib = ffi, lib
        self.raw = {}
        self.seg_list = segs or [(CAL, CAL_SIZE, 3), (MEAS, MEAS_SIZE, 1), (TOP, TOP_SIZE, 1)]
        self.segs = ffi.new("dg_xcp_seg_t[]", max(1, len(self.seg_list)))
        for i, (addr, size, flags) in enumerate(self.seg_list):
            buf = ffi.new("uint8_t[]", size + 2 * GUARD)
            ffi.memmove(buf, bytes([GUARD_BYTE]) * (size + 2 * GUARD), size + 2 * GUARD)
            ffi.memmove(buf + GUARD, bytes(size), size)
            self.raw[addr] = (buf, size)
            self.segs[i].addr, self.segs[i].size, self.segs[i].ptr, self.segs[i].flags = addr, size, buf + GUARD, flags
        self.objs = ffi.new("dg_xcp_obj_t[]", max(1, len(objs)))
        for i, (off, count, es, signed, wr, lo, hi) in enumerate(objs):
            o = self.objs[i]
            o.addr, o.count, o.elem_size, o.is_signed, o.writable, o.min, o.max = CAL + off, count, es, signed, wr, lo, hi
        self.obj_list = objs
        self.ident = ffi.new("char[]", ident) if ident is not None else ffi.NULL
        self.cfg = ffi.new("dg_xcp_cfg_t *", {"segs": self.segs, "n_segs": len(self.seg_list), "objs": self.objs,
                                              "n_objs": len(objs), "id": self.ident})
        self.x = ffi.new("dg_xcp_t *")
        lib.dg_xcp_init(self.x, self.cfg)
        self.resp = ffi.new("uint8_t[16]")
        self.now = 1000
        self.clock_us = 0  # the slave's background clock (dg_xcp_tick)
        self.tick(0)
        self.tally = {}  # responses by kind: "ok", an error code, None (no response)

    def tick(self, dt_us):
        """The ECU's background timer moves by dt_us (dg_xcp_tick: the delay after wrong keys, the
        transfer timeout), in steps of at most 10 ms as the port's PIT ticks."""
        while True:
            step = min(dt_us, 10_000)
            self.clock_us += step
            self.lib.dg_xcp_tick(self.x, self.clock_us & 0xFFFFFFFF)
            dt_us -= step
            if dt_us <= 0:
                return

    # --- packets
    def rx(self, *data, now=None):
        """One command packet; the response (b"" for none). The response buffer's bytes past MAX_CTO
        must stay untouched."""
        data = bytes(data[0]) if len(data) == 1 and isinstance(data[0], (bytes, bytearray, list)) else bytes(data)
        self.ffi.memmove(self.resp, b"\x5a" * 16, 16)
        self.now += 100
        n = self.lib.dg_xcp_rx(self.x, data, len(data), self.now if now is None else now, self.resp)
        assert n <= 8 and bytes(self.resp[8:16]) == b"\x5a" * 8
        r = bytes(self.resp[0:n])
        key = None if not r else ("ok" if r[0] == 0xFF else r[1])
        assert r[:1] in (b"", b"\xff", b"\xfe")
        self.tally[key] = self.tally.get(key, 0) + 1
        return r

    def ok(self, *data):
        r = self.rx(*data)
        assert r[:1] == b"\xff", f"{bytes(data).hex() if not isinstance(data[0], list) else bytes(data[0]).hex()}: {r.hex()}"
        return r

    def refused(self, code, *data):
        before = getattr(self.x, COUNTER[code])
        r = self.rx(*data)
        assert r[:2] == bytes([0xFE, code]), r.hex()
        assert getattr(self.x, COUNTER[code]) == before + 1
        return r

    # --- memory
    def mem(self, addr, n):
        buf, size = self.raw[self.base(addr)]
        off = addr - self.base(addr)
        return bytes(buf[GUARD + off:GUARD + off + n])

    def poke(self, addr, data):
        buf, _ = self.raw[self.base(addr)]
        self.ffi.memmove(buf + GUARD + addr - self.base(addr), bytes(data), len(data))

    def base(self, addr):
        return next(a for a, s, _ in self.seg_list if a <= addr < a + s)

    def guards_intact(self):
        for buf, size in self.raw.values():
            if bytes(buf[0:GUARD]) != bytes([GUARD_BYTE]) * GUARD or \
                    bytes(buf[GUARD + size:2 * GUARD + size]) != bytes([GUARD_BYTE]) * GUARD:
                return False
        return True

    def values_in_range(self):
        for off, count, es, signed, _wr, lo, hi in self.obj_list:
            raw = self.mem(CAL + off, count * es)
            for i in range(count):
                v = int.from_bytes(raw[i * es:(i + 1) * es], "little", signed=bool(signed))
                if v != 0 and not lo <= v <= hi:  # 0: the initial value (inside every range here but RO)
                    return False
        return True

    def commit(self):
        return self.lib.dg_xcp_commit(self.x)

    def event(self, ch=0, now=None, max_dto=8):
        dto = self.ffi.new("uint8_t[16][8]")
        ln = self.ffi.new("uint8_t[16]")
        self.ffi.memmove(dto, b"\x5a" * 128, 128)
        n = self.lib.dg_xcp_event(self.x, ch, self.now if now is None else now, dto, ln, max_dto)
        assert n <= max_dto
        assert all(bytes(dto[i][0:8]) == b"\x5a" * 8 for i in range(n, 16))
        return [bytes(dto[i][0:ln[i]]) for i in range(n)]

    # --- sessions
    def connect(self, unlock=(1, 4)):
        self.ok(0xFF, 0x00)
        for res in unlock:
            self.unlock(res)
        return self

    def unlock(self, res):
        r = self.ok(0xF8, 0x00, res)
        assert r[1] == 4
        key = key_for(res, r[2:6])
        return self.ok(0xF7, 4, *key)

    def set_mta(self, addr):
        return self.ok(0xF6, 0, 0, 0, *u32(addr))

    def download(self, addr, data):
        """SET_MTA and DOWNLOADs of up to 6 bytes (normal mode); the responses."""
        self.set_mta(addr)
        return [self.rx(0xF0, len(data[i:i + 6]), *data[i:i + 6]) for i in range(0, len(data), 6)]

    def block(self, addr, data, set_mta=True):
        """A master-block transfer: DOWNLOAD n + DOWNLOAD_NEXT; the responses of every frame."""
        if set_mta:
            self.set_mta(addr)
        out = [self.rx(0xF0, len(data), *data[:6])]
        for i in range(6, len(data), 6):
            out.append(self.rx(0xEF, len(data) - i, *data[i:i + 6]))
        return out

    def upload(self, addr, n):
        self.set_mta(addr)
        out = b""
        while n:
            k = min(n, 7)
            out += self.ok(0xF5, k)[1:]
            n -= k
        return out


@pytest.fixture
def slave(firmware):
    ffi, lib = firmware
    return Slave(ffi, lib)


def le(fmt, *v):
    return list(struct.pack("<" + fmt, *v))


# --- CONNECT and the session commands --------------------------------------------------------------------


def test_connect_response_as_pyxcp_parses_it(slave, firmware):
    _ffi, lib = firmware
    r = slave.rx(0xFF, 0x00)
    assert r == bytes([0xFF, 0x05, 0x80, 0x08, 0x08, 0x00, 0x01, 0x01])
    assert lib.DG_XCP_BIG_ENDIAN == 0  # the host build
    part = xt.ConnectResponsePartial.parse(r[1:])
    c = xt.ConnectResponse.parse(r[1:], byteOrder=part.commModeBasic.byteOrder)
    assert c.resource.calpag and c.resource.daq and not (c.resource.pgm or c.resource.stim or c.resource.dbg)
    assert c.commModeBasic.byteOrder == "INTEL" and c.commModeBasic.addressGranularity == "BYTE"
    assert c.commModeBasic.optional and not c.commModeBasic.slaveBlockMode
    assert (c.maxCto, c.maxDto, c.protocolLayerVersion, c.transportLayerVersion) == (8, 8, 1, 1)
    assert slave.x.connected == 1 and slave.x.locked == 0x05 and slave.x.positive == 1


def test_nothing_is_answered_before_connect(slave):
    for pkt in ([0xFD], [0xFC], [0xF5, 1], [0xF0, 1, 0], [0xDA], [0x00], [0x12, 0x34], []):
        assert slave.rx(pkt) == b""
    assert slave.x.ignored == 8 and slave.x.frames == 8 and slave.x.connected == 0
    assert slave.x.cmd_syntax == 0 and slave.x.cmd_unknown == 0
    slave.refused(E_RANGE, 0xFF, 0x01)  # user-defined mode
    slave.refused(E_SYNTAX, 0xFF)       # CONNECT without its mode byte
    assert slave.x.connected == 0
    slave.ok(0xFF, 0x00)


def test_get_status_synch_comm_mode_info_disconnect(slave, firmware):
    _ffi, lib = firmware
    slave.connect(unlock=())
    r = slave.ok(0xFD)
    st = xt.GetStatusResponse.parse(r[1:], byteOrder="INTEL")
    assert not st.sessionStatus.daqRunning and st.resourceProtectionStatus.calpag and st.resourceProtectionStatus.daq
    assert len(r) == 6
    assert slave.rx(0xFC) == bytes([0xFE, 0x00]) and slave.x.synch == 1
    r = slave.ok(0xFB)
    cm = xt.GetCommModeInfoResponse.parse(r[1:], byteOrder="INTEL")
    assert cm.commModeOptional.masterBlockMode and not cm.commModeOptional.interleavedMode
    assert cm.maxBs == lib.DG_XCP_MAX_BS == 42 and cm.minSt == 0 and cm.queueSize == 0
    # pyxcp's push: blocks of min(MAX_BS * 6, 255) bytes, which the stage holds
    assert min(cm.maxBs * 6, 255) == lib.DG_XCP_BLOCK_MAX <= lib.DG_XCP_STAGE_MAX
    slave.unlock(1)
    assert slave.ok(0xFE) == b"\xff"
    assert slave.x.connected == 0 and slave.x.locked == 0x05
    assert slave.rx(0xFD) == b""  # disconnected: silent again
    slave.connect(unlock=())
    assert slave.ok(0xFD)[2] == 0x05  # CONNECT locks again


def test_get_id_is_uploaded_from_the_mta(slave):
    slave.connect(unlock=())
    r = slave.ok(0xFA, 0x01)
    gid = xt.GetIDResponse.parse(r[1:], byteOrder="INTEL")
    assert gid.mode == 0 and gid.length == len(b"dieselgov_test") and gid.identification is None
    text = slave.ok(0xF5, 7)[1:] + slave.ok(0xF5, 7)[1:]
    assert text == b"dieselgov_test"
    slave.refused(E_DENIED, 0xF5, 1)  # past the text's end
    assert xt.GetIDResponse.parse(slave.ok(0xFA, 0x05)[1:], byteOrder="INTEL").length == 0  # EPK: none
    slave.set_mta(MEAS)                                  # SET_MTA leaves the text
    assert slave.ok(0xF5, 2) == b"\xff\x00\x00"


def test_commands_this_slave_does_not_have_are_unknown(slave):
    slave.connect(unlock=())
    for code in (0xF9, 0xF3, 0xF2, 0xF1, 0xEE, 0xED, 0xEC, 0xEB, 0xE3, 0xDF, 0xDC, 0xDB, 0xD8, 0xC0, 0xD0, 0x00, 0x7F):
        slave.refused(E_UNKNOWN, code, 0, 0, 0, 0, 0, 0, 0)
    assert slave.x.cmd_unknown == 17


# every command and the bytes it needs (the frame is refused when shorter)
MIN_LEN = {0xFF: 2, 0xFA: 2, 0xF8: 3, 0xF7: 2, 0xF6: 8, 0xF5: 2, 0xF4: 8, 0xF0: 2, 0xEF: 2, 0xD7: 4, 0xD5: 4,
           0xD4: 5, 0xD3: 6, 0xE2: 6, 0xE1: 8, 0xE0: 8, 0xDE: 4, 0xDD: 2}


@pytest.mark.parametrize("code", sorted(MIN_LEN))
def test_truncated_frames_are_syntax_errors(slave, code):
    slave.connect()
    before = bytes(slave.ffi.buffer(slave.x))
    for n in range(1, MIN_LEN[code]):
        pkt = bytes([code]) + bytes([6] * (n - 1))  # a length byte 6 asks for the whole frame
        slave.refused(E_SYNTAX, pkt)
    # a length byte announcing more data than the frame carries
    if code in (0xF0, 0xEF, 0xF7):
        slave.refused(E_SYNTAX, code, 4, 1, 2, 3)
        slave.refused(E_SYNTAX, code, 200, 1, 2, 3, 4, 5)
    after = bytes(slave.ffi.buffer(slave.x))
    fields = {name for name, _ in slave.ffi.typeof("dg_xcp_t").fields}
    assert "cmd_syntax" in fields
    # nothing but the counters moved
    x = slave.ffi.new("dg_xcp_t *")
    slave.ffi.memmove(x, after, len(after))
    x.frames = x.cmd_syntax = x.pool = 0  # the pool: every frame stirs it (dg_xcp_seed.c)
    y = slave.ffi.new("dg_xcp_t *")
    slave.ffi.memmove(y, before, len(before))
    y.frames = y.cmd_syntax = y.pool = 0
    assert bytes(slave.ffi.buffer(x)) == bytes(slave.ffi.buffer(y))


def test_empty_and_oversized_packets_are_syntax_errors(slave):
    slave.connect(unlock=())
    slave.refused(E_SYNTAX, b"")
    slave.refused(E_SYNTAX, bytes([0xFD] + [0] * 8))


# --- seed and key ------------------------------------------------------------------------------------------


def test_seed_and_key_unlock_the_resources(slave):
    slave.connect(unlock=())
    r = slave.ok(0xF8, 0x00, 0x01)
    seed = xt.GetSeedResponse.parse(r[1:])
    assert seed.length == 4 and len(r) == 6
    r = slave.ok(0xF7, 4, *key_for(1, r[2:6]))
    assert xt.ResourceType.parse(r[1:]).daq and not xt.ResourceType.parse(r[1:]).calpag
    assert slave.ok(0xF8, 0x00, 0x01) == b"\xff\x00"  # unlocked: no seed
    slave.refused(E_SEQ, 0xF7, 4, 1, 2, 3, 4)          # and no UNLOCK without one
    slave.unlock(4)
    assert slave.ok(0xFD)[2] == 0


def test_wrong_key_is_refused_and_ends_the_session(slave):
    slave.connect(unlock=())
    r = slave.ok(0xF8, 0x00, 0x04)
    key = bytearray(key_for(4, r[2:6]))
    key[3] ^= 1
    slave.refused(E_LOCKED, 0xF7, 4, *key)
    assert slave.x.bad_key == 1 and slave.x.connected == 0
    assert slave.rx(0xFD) == b""
    slave.connect(unlock=())
    slave.tick(1_000_000)  # the delay after the first wrong key
    r = slave.ok(0xF8, 0x00, 0x04)
    slave.refused(E_LOCKED, 0xF7, 3, *key_for(4, r[2:6])[:3])  # a key of another length
    assert slave.x.bad_key == 2


def test_key_of_the_wrong_resource_is_refused(slave):
    slave.connect(unlock=())
    r = slave.ok(0xF8, 0x00, 0x01)
    slave.refused(E_LOCKED, 0xF7, 4, *key_for(4, r[2:6]))


def test_get_seed_refusals(slave):
    slave.connect(unlock=())
    for res in (0x00, 0x02, 0x05, 0x08, 0x10, 0x20):
        slave.refused(E_RANGE, 0xF8, 0x00, res)
    slave.refused(E_RANGE, 0xF8, 0x02, 0x01)
    slave.refused(E_SEQ, 0xF8, 0x01, 0x01)            # the rest of no seed
    slave.ok(0xF8, 0x00, 0x01)
    assert slave.ok(0xF8, 0x01, 0x01) == b"\xff\x00"  # nothing remains of a 4-byte seed


def test_seeds_never_repeat_even_at_the_same_time(slave):
    slave.connect(unlock=())
    seeds = [slave.rx(0xF8, 0x00, 0x01, now=12345)[2:6] for _ in range(2000)]
    assert len(set(seeds)) == len(seeds)
    assert all(len(s) == 4 for s in seeds)


@settings(max_examples=300, deadline=None)
@given(seed=st.binary(min_size=4, max_size=4), resource=st.sampled_from([1, 4]))
def test_the_seed_and_key_librarys_key_is_the_firmwares(firmware, seed, resource):
    """hil.xcp.seedkey's key comes from the seed&key library (XCP_ComputeKeyFromSeed), built from the
    same source and secret as the firmware's dg_xcp_key."""
    ffi, lib = firmware
    key = ffi.new("uint8_t[8]", [0x5A] * 8)
    assert lib.dg_xcp_key(seed, 4, resource, key) == 4
    assert bytes(key[0:4]) == key_for(resource, seed) and bytes(key[4:8]) == b"\x5a" * 4


def test_key_refuses_other_seed_lengths(firmware):
    ffi, lib = firmware
    key = ffi.new("uint8_t[4]", [7] * 4)
    assert lib.dg_xcp_key(b"\x01\x02\x03", 3, 1, key) == 0 and bytes(key) == b"\x07" * 4
    with pytest.raises(ValueError):
        key_for(1, b"\x01\x02\x03")


def test_protected_commands_are_locked_until_unlock(slave):
    slave.connect(unlock=())
    slave.set_mta(I16)
    slave.refused(E_LOCKED, 0xF0, 2, 1, 0)
    slave.refused(E_LOCKED, 0xEF, 2, 1, 0)
    for pkt in ([0xD6], [0xD5, 0, 1, 0], [0xD4, 0, 0, 0, 1], [0xD3, 0, 0, 0, 0, 1], [0xE2, 0, 0, 0, 0, 0],
                [0xE1, 0xFF, 1, 0, *u32(MEAS)], [0xE0, 0, 0, 0, 0, 0, 1, 0], [0xDE, 1, 0, 0], [0xDD, 1]):
        slave.refused(E_LOCKED, pkt)
    # the information commands and the reads need no unlock
    slave.ok(0xDA)
    slave.ok(0xD9)
    slave.ok(0xD7, 0, 0, 0)
    slave.ok(0xF4, 2, 0, 0, *u32(MEAS))
    slave.unlock(1)
    slave.set_mta(I16)
    slave.ok(0xF0, 2, 1, 0)
    slave.refused(E_LOCKED, 0xD6)  # DAQ still locked


# --- reads ------------------------------------------------------------------------------------------------


def test_upload_and_short_upload_read_memory(slave):
    slave.poke(MEAS, bytes(range(1, 33)))
    slave.connect(unlock=())
    slave.set_mta(MEAS + 2)
    assert slave.ok(0xF5, 7) == b"\xff" + bytes(range(3, 10))
    assert slave.ok(0xF5, 3) == b"\xff" + bytes(range(10, 13))  # the MTA moved on
    assert slave.ok(0xF4, 4, 0, 0, *u32(MEAS + 28)) == b"\xff" + bytes(range(29, 33))
    assert slave.upload(MEAS, 32) == bytes(range(1, 33))
    slave.poke(TOP, bytes(range(16)))
    assert slave.ok(0xF4, 7, 0, 0, *u32(0xFFFFFFF9)) == b"\xff" + bytes(range(9, 16))  # up to 2^32 - 1


def test_reads_outside_the_segments_are_denied(slave):
    slave.connect(unlock=())
    for addr, n in ((MEAS - 1, 2), (MEAS + MEAS_SIZE - 1, 2), (MEAS + MEAS_SIZE, 1), (MEAS - 1, 1),
                    (CAL + CAL_SIZE - 3, 4), (0, 1), (0xFFFFFFFF, 2), (0xFFFFFFFA, 7), (TOP - 1, 1),
                    (CAL + CAL_SIZE, 7)):
        slave.refused(E_DENIED, 0xF4, n, 0, 0, *u32(addr))
        slave.set_mta(addr)
        slave.refused(E_DENIED, 0xF5, n)
        assert slave.x.mta == addr  # not moved by a refused read
    # a wrapped MTA (2^32 - 1 + 1 = 0) fails the next read, it does not reach the bottom of memory
    slave.set_mta(0xFFFFFFFF)
    slave.ok(0xF5, 1)
    assert slave.x.mta == 0
    slave.refused(E_DENIED, 0xF5, 1)
    assert slave.x.access_denied == 21


def test_read_parameters_out_of_range(slave):
    slave.connect(unlock=())
    slave.set_mta(MEAS)
    slave.refused(E_RANGE, 0xF5, 0)
    slave.refused(E_RANGE, 0xF5, 8)  # no slave block mode: at most 7 bytes
    slave.refused(E_RANGE, 0xF4, 8, 0, 0, *u32(MEAS))
    slave.refused(E_RANGE, 0xF4, 0, 0, 0, *u32(MEAS))
    slave.refused(E_RANGE, 0xF4, 2, 0, 1, *u32(MEAS))   # address extension
    slave.refused(E_RANGE, 0xF6, 0, 0, 1, *u32(MEAS))


# --- calibration: staging and the commit -------------------------------------------------------------------


def test_download_is_staged_until_the_commit(slave):
    slave.connect()
    assert slave.download(I16, le("hh", 7, -300)) == [b"\xff"]
    assert slave.mem(I16, 4) == bytes(4) and slave.upload(I16, 4) == bytes(4)  # not before the commit
    assert slave.commit() == 1
    assert slave.mem(I16, 8) == bytes(le("hh", 7, -300)) + bytes(4)
    assert slave.commit() == 0 and slave.x.commits == 1 and slave.x.committed == 4
    assert slave.x.mta == I16 + 4


def test_elements_straddle_frames_and_an_array_commits_whole(slave):
    slave.connect()
    data = le("III", 100, 99999, 7)
    slave.set_mta(U32)
    assert slave.ok(0xF0, 6, *data[:6])  # a full frame may end inside an element
    assert slave.commit() == 0           # the array is half written: nothing of it
    assert slave.mem(U32, 12) == bytes(12)
    assert slave.ok(0xF0, 6, *data[6:])
    assert slave.commit() == 1
    assert slave.mem(U32, 12) == bytes(data)
    assert slave.x.st_len == 0 and slave.x.n_runs == 0


def test_a_table_written_between_two_steps_switches_at_once(slave):
    slave.connect()
    assert slave.download(I32, le("iiii", 1, -2, 3, -4)) == [b"\xff"] * 3
    assert slave.download(I16, le("hhhh", 1, 2, 3, 4)) == [b"\xff"] * 2  # another transfer, another run
    assert slave.mem(I32, 16) == bytes(16)
    assert slave.commit() == 1
    assert slave.mem(I32, 16) == bytes(le("iiii", 1, -2, 3, -4)) and slave.mem(I16, 8) == bytes(le("hhhh", 1, 2, 3, 4))
    assert slave.x.committed == 24


def test_block_transfer_is_committed_only_once_complete(slave):
    slave.connect()
    data = le("qq", -(1 << 40), 123456789)  # 16 bytes: DOWNLOAD 16, DOWNLOAD_NEXT 10, DOWNLOAD_NEXT 4
    slave.set_mta(I64)
    assert slave.rx(0xF0, 16, *data[:6]) == b""
    assert slave.commit() == 0
    assert slave.rx(0xEF, 10, *data[6:12]) == b""  # the first element is complete: still held back
    assert slave.commit() == 0 and slave.mem(I64, 16) == bytes(16)
    assert slave.rx(0xEF, 4, *data[12:]) == b"\xff"
    assert slave.commit() == 1 and slave.mem(I64, 16) == bytes(data)


def test_block_then_a_commit_keeps_the_earlier_transfer_apart(slave):
    slave.connect()
    slave.download(I16, le("h", 5))
    slave.set_mta(I32)
    data = le("iii", 1, 2, 3)
    assert slave.rx(0xF0, 12, *data[:6]) == b""
    assert slave.commit() == 1  # the earlier transfer (released: the master moved on), not the open block
    assert slave.mem(I16, 2) == bytes(le("h", 5)) and slave.mem(I32, 12) == bytes(12)
    assert slave.rx(0xEF, 6, *data[6:]) == b"\xff"
    assert slave.commit() == 0  # three of the row's four elements: held
    slave.ok(0xFD)              # the master moved on: the row commits as it is
    assert slave.commit() == 1 and slave.mem(I32, 16) == bytes(data) + bytes(4)


def test_pyxcp_short_block_tail_as_a_download(slave):
    """pyxcp's push sends a 7..11-byte block as DOWNLOAD n + DOWNLOAD of the tail."""
    slave.connect()
    data = le("hhhh", -1, -2, -3, -4)
    slave.set_mta(I16)
    assert slave.rx(0xF0, 8, *data[:6]) == b""
    assert slave.rx(0xF0, 2, *data[6:]) == b"\xff"
    assert slave.commit() == 1 and slave.mem(I16, 8) == bytes(data)


def test_the_largest_block_and_a_second_one(slave):
    slave.connect()
    data = bytes(i % 200 for i in range(252))
    out = slave.block(BIG, data)
    assert out[:-1] == [b""] * 41 and out[-1] == b"\xff"
    assert slave.block(BIG + 252, bytes([1, 2, 3, 4])) == [b"\xff"]  # the stage's last 4 bytes
    more = slave.block(I16, le("hhhh", 1, 2, 3, 4))  # does not fit beside them
    assert more[0] == bytes([0xFE, E_MEMOVF]) and slave.x.memory_overflow == 1
    assert slave.commit() == 1 and slave.mem(BIG, 256) == data + bytes([1, 2, 3, 4])
    assert slave.block(I16, le("hhhh", 1, 2, 3, 4)) == [b"", b"\xff"]
    assert slave.commit() == 1 and slave.mem(I16, 8) == bytes(le("hhhh", 1, 2, 3, 4))


def test_a_refused_element_discards_the_whole_transfer(slave):
    slave.connect()
    slave.download(I16, le("h", 9))  # an earlier transfer: kept
    data = le("iiii", 1, 2, 6, 3)    # the third element is above its maximum 5
    slave.set_mta(I32)
    assert slave.rx(0xF0, 16, *data[:6]) == b""
    slave.refused(E_RANGE, 0xEF, 10, *data[6:12])
    assert slave.x.blk_left == 0
    assert slave.rx(0xEF, 4, *data[12:]) == b""  # the block's last frame: dropped unanswered
    assert slave.x.blk_skipped == 1 and slave.x.sequence == 0
    assert slave.commit() == 1
    assert slave.mem(I32, 16) == bytes(16) and slave.mem(I16, 2) == bytes(le("h", 9))
    assert slave.x.stage_dropped == 12
    # normal mode: a later frame of the same transfer refused takes the earlier frames with it
    slave.set_mta(I16)
    assert slave.ok(0xF0, 6, *le("hhh", 1, 2, 3))
    slave.refused(E_RANGE, 0xF0, 2, *le("h", 1001))
    assert slave.commit() == 0 and slave.mem(I16, 8) == bytes(le("h", 9)) + bytes(6)
    assert slave.x.sequence == 0
    # signed bounds, both sides
    slave.download(I16, le("h", -1000))
    slave.set_mta(I16)
    slave.refused(E_RANGE, 0xF0, 2, *le("h", -1001))
    slave.set_mta(I32)
    slave.refused(E_RANGE, 0xF0, 4, *le("i", -6))
    slave.set_mta(U64)
    assert slave.ok(0xF0, 6, 0, 0, 0, 0, 0, 0x80)      # an incomplete element: not checked yet
    assert slave.x.out_of_range == 4 and slave.x.sequence == 0
    assert slave.commit() == 1 and slave.mem(I16, 2) == bytes(le("h", -1000))


def test_unsigned_64_bit_values_above_int64(slave):
    slave.connect()
    slave.set_mta(U64)
    assert slave.ok(0xF0, 6, *le("Q", (1 << 63) - 1)[:6])
    assert slave.ok(0xF0, 2, *le("Q", (1 << 63) - 1)[6:])
    slave.set_mta(U64)
    assert slave.ok(0xF0, 6, *le("Q", 1 << 63)[:6])
    slave.refused(E_RANGE, 0xF0, 2, *le("Q", 1 << 63)[6:])
    assert slave.commit() == 1 and slave.mem(U64, 8) == bytes(le("Q", (1 << 63) - 1))


def test_writes_to_read_only_objects_and_padding_are_write_protected(slave):
    slave.connect()
    for addr, data in ((RO, [1]), (RO, [1, 2]), (U32 + 12, [0]), (U32 + 8, [1, 0, 0, 0, 0]), (RO + 2, [0, 0]),
                       (CAL + 0x48, [0]), (CAL + 0x50, [0, 0, 0, 0, 0, 0])):
        slave.set_mta(addr)
        slave.refused(E_WPROT, 0xF0, len(data), *data)
    # a block over padding is refused at its first frame, whole
    slave.set_mta(U32)
    slave.refused(E_WPROT, 0xF0, 16, 1, 0, 0, 0, 2, 0)
    assert slave.commit() == 0 and slave.mem(CAL, 0x50) == bytes(0x50)
    assert slave.x.write_protected == 8


def test_writes_outside_writable_segments_are_denied(slave):
    slave.connect()
    for addr in (MEAS, MEAS + 4, CAL - 2, CAL + CAL_SIZE - 1, 0xFFFFFFFE, TOP, 0):
        slave.set_mta(addr)
        slave.refused(E_DENIED, 0xF0, 4, 1, 2, 3, 4)
    slave.set_mta(BIG + 250)
    slave.refused(E_DENIED, 0xF0, 12, 1, 2, 3, 4, 5, 6)  # the block runs past the segment
    slave.ok(0xFA, 1)                                    # the MTA in the id text: not writable
    slave.refused(E_DENIED, 0xF0, 1, 0)
    assert slave.commit() == 0 and slave.guards_intact()
    assert all(b == 0 for b in slave.mem(CAL, CAL_SIZE)) and slave.mem(MEAS, 32) == bytes(32)


def test_a_transfer_starts_at_an_element(slave):
    slave.connect()
    slave.set_mta(I16 + 1)
    slave.refused(E_RANGE, 0xF0, 1, 0)
    slave.set_mta(U32 + 6)
    slave.refused(E_RANGE, 0xF0, 2, 0, 0)
    slave.refused(E_RANGE, 0xF0, 0)      # nothing to write
    assert slave.x.st_len == 0


def test_an_abandoned_element_is_dropped_with_err_sequence(slave):
    slave.connect()
    slave.set_mta(U32)
    assert slave.ok(0xF0, 6, *le("I", 7), 1, 2)  # a uint32, and half of the next (a full frame)
    slave.set_mta(I16)
    slave.refused(E_SEQ, 0xF0, 2, 5, 0)  # elsewhere: the transfer dropped, this DOWNLOAD not done
    assert slave.x.stage_dropped == 6 and slave.x.st_len == 0
    assert slave.ok(0xF0, 2, 5, 0)       # repeated: done
    slave.ok(0xFD)                       # the master moved on: the half-written I16 commits as it is
    assert slave.commit() == 1 and slave.mem(U32, 8) == bytes(8) and slave.mem(I16, 2) == b"\x05\x00"
    # continued at its address after a SET_MTA there: still the same transfer
    slave.set_mta(U32)
    assert slave.ok(0xF0, 6, *le("I", 7), 1, 2)
    slave.set_mta(U32 + 6)
    assert slave.ok(0xF0, 6, 0, 0, *le("I", 9))
    assert slave.commit() == 1 and slave.mem(U32, 12) == bytes(le("III", 7, 0x201, 9))


def test_download_next_out_of_sequence(slave):
    slave.connect()
    assert slave.refused(E_SEQ, 0xEF, 2, 1, 0) == bytes([0xFE, E_SEQ, 0])  # no block open
    slave.set_mta(I16)
    assert slave.rx(0xF0, 8, 1, 0, 2, 0, 3, 0) == b""
    assert slave.refused(E_SEQ, 0xEF, 1, 4) == bytes([0xFE, E_SEQ, 2])     # 2 expected
    assert slave.x.blk_left == 0 and slave.x.st_len == 0                   # the block dropped
    assert slave.commit() == 0
    # a SET_MTA inside a block: the next DOWNLOAD_NEXT does not follow it
    slave.set_mta(I16)
    assert slave.rx(0xF0, 8, 1, 0, 2, 0, 3, 0) == b""
    slave.set_mta(I32)
    slave.refused(E_SEQ, 0xEF, 2, 4, 0)
    assert slave.commit() == 0 and slave.mem(I16, 8) == bytes(8)


def test_synch_and_disconnect_drop_an_open_block_but_keep_acknowledged_writes(slave):
    slave.connect()
    slave.download(I16, le("h", 3))
    slave.set_mta(I32)
    assert slave.rx(0xF0, 8, 1, 0, 0, 0, 2, 0) == b""
    assert slave.rx(0xFC) == bytes([0xFE, 0])
    assert slave.x.blk_left == 0
    slave.set_mta(I32)
    assert slave.ok(0xF0, 6, 1, 0, 0, 0, 2, 0)  # one int32 and half of the next
    assert slave.ok(0xFE)                       # DISCONNECT
    # the released write stays, the half-written row goes
    assert slave.commit() == 1 and slave.mem(I16, 2) == b"\x03\x00" and slave.mem(I32, 16) == bytes(16)


def test_stage_runs_are_bounded(slave, firmware):
    _ffi, lib = firmware
    slave.connect()
    for i in range(lib.DG_XCP_STAGE_RUNS):
        slave.download(BIG + 2 * i, [1])
    slave.set_mta(BIG + 100)
    slave.refused(E_MEMOVF, 0xF0, 1, 1)
    assert slave.commit() == 0  # the table is written in part: held
    slave.ok(0xFD)              # until the master moves on
    assert slave.commit() == 1
    assert slave.download(BIG + 100, [1]) == [b"\xff"]


# --- DAQ ---------------------------------------------------------------------------------------------------


def test_daq_information_as_pyxcp_parses_it(slave):
    slave.connect(unlock=())
    pi = xt.GetDaqProcessorInfoResponse.parse(slave.ok(0xDA)[1:], byteOrder="INTEL")
    assert pi.daqProperties.daqConfigType == "DYNAMIC" and pi.daqProperties.timestampSupported
    assert not (pi.daqProperties.prescalerSupported or pi.daqProperties.pidOffSupported or
                pi.daqProperties.resumeSupported or pi.daqProperties.bitStimSupported)
    assert (pi.maxDaq, pi.maxEventChannel, pi.minDaq) == (4, 1, 0)
    assert pi.daqKeyByte.Identification_Field == "IDF_ABS_ODT_NUMBER"
    ri = xt.GetDaqResolutionInfoResponse.parse(slave.ok(0xD9)[1:], byteOrder="INTEL")
    assert (ri.granularityOdtEntrySizeDaq, ri.maxOdtEntrySizeDaq) == (1, 7)
    assert ri.timestampMode.size == "S4" and ri.timestampMode.unit == "DAQ_TIMESTAMP_UNIT_1US"
    assert not ri.timestampMode.fixed and ri.timestampTicks == 1
    r = slave.ok(0xD7, 0, 0, 0)
    ei = xt.GetEventChannelInfoResponse.parse(r[1:], byteOrder="INTEL")
    assert ei.daqEventProperties.daq and not ei.daqEventProperties.stim and ei.maxDaqList == 4
    assert ei.eventChannelTimeCycle == 0
    assert slave.ok(0xF5, 7)[1:] + slave.ok(0xF5, ei.eventChannelNameLength - 7)[1:] == b"control step"
    slave.refused(E_RANGE, 0xD7, 0, 1, 0)


def daq_setup(s, lists):
    """lists: [(timestamp, [[(addr, size), ...] per ODT])]; returns the FIRST_PIDs (lists selected)."""
    s.ok(0xD6)
    s.ok(0xD5, 0, *u16(len(lists)))
    for i, (_ts, odts) in enumerate(lists):
        s.ok(0xD4, 0, *u16(i), len(odts))
    for i, (_ts, odts) in enumerate(lists):
        for j, entries in enumerate(odts):
            s.ok(0xD3, 0, *u16(i), j, len(entries))
    for i, (_ts, odts) in enumerate(lists):
        for j, entries in enumerate(odts):
            s.ok(0xE2, 0, *u16(i), j, 0)
            for addr, size in entries:
                s.ok(0xE1, 0xFF, size, 0, *u32(addr))
    pids = []
    for i, (ts, _odts) in enumerate(lists):
        s.ok(0xE0, 0x10 if ts else 0x00, *u16(i), *u16(0), 1, 0)
        pids.append(s.ok(0xDE, 2, *u16(i))[1])
    return pids


def test_daq_lists_sample_at_the_event(slave):
    slave.poke(MEAS, bytes(range(0x10, 0x30)))
    slave.connect()
    pids = daq_setup(slave, [(True, [[(MEAS, 2), (MEAS + 8, 1)], [(MEAS + 16, 4), (MEAS + 2, 3)]]),
                             (False, [[(MEAS + 20, 7)]])])
    assert pids == [0, 2]
    assert slave.event() == []            # selected, not started
    slave.ok(0xDD, 1)                     # start the selected
    assert xt.GetStatusResponse.parse(slave.ok(0xFD)[1:], byteOrder="INTEL").sessionStatus.daqRunning
    dtos = slave.event(now=0x12345678)
    assert dtos == [bytes([0]) + struct.pack("<I", 0x12345678) + bytes([0x10, 0x11, 0x18]),
                    bytes([1, 0x20, 0x21, 0x22, 0x23, 0x12, 0x13, 0x14]),
                    bytes([2]) + bytes(range(0x24, 0x2B))]
    assert slave.x.daq_sent == 3
    slave.poke(MEAS, b"\x99")
    assert slave.event(now=5)[0][5] == 0x99  # sampled anew
    assert slave.event(ch=1) == []           # no list on another channel
    slave.ok(0xDE, 0, *u16(0))               # stop list 0
    assert slave.event() == [bytes([2]) + bytes(range(0x24, 0x2B))]
    slave.ok(0xDD, 0)                        # stop all
    assert slave.event() == []


def test_daq_overruns_are_counted_per_odt_and_whole_lists_are_kept_together(slave):
    slave.connect()
    daq_setup(slave, [(False, [[(MEAS, 1)], [(MEAS, 1)], [(MEAS, 1)]]), (False, [[(MEAS, 2)]])])
    slave.ok(0xDD, 1)
    out = slave.event(max_dto=2)             # list 0 (3 ODTs) does not fit, list 1 does
    assert [d[0] for d in out] == [3] and slave.x.daq_overruns == 3 and slave.x.daq_sent == 1
    assert slave.event(max_dto=0) == [] and slave.x.daq_overruns == 7
    assert len(slave.event(max_dto=4)) == 4 and slave.x.daq_overruns == 7


def test_disconnect_stops_daq(slave):
    slave.connect()
    daq_setup(slave, [(False, [[(MEAS, 1)]])])
    slave.ok(0xDD, 1)
    assert len(slave.event()) == 1
    slave.ok(0xFE)
    assert slave.event() == []
    slave.connect()
    assert slave.x.n_daq == 0  # CONNECT starts from no list


def test_daq_allocation_order_and_pools(slave):
    slave.connect()
    slave.ok(0xD6)
    slave.refused(E_SEQ, 0xD4, 0, 0, 0, 1)            # ODT before the lists
    slave.refused(E_SEQ, 0xD3, 0, 0, 0, 0, 1)         # entries before the ODTs
    slave.refused(E_MEMOVF, 0xD5, 0, *u16(5))         # 4 lists at most
    slave.ok(0xD5, 0, *u16(3))
    slave.refused(E_SEQ, 0xD5, 0, *u16(1))            # ALLOC_DAQ twice
    slave.refused(E_RANGE, 0xD4, 0, *u16(3), 1)       # no list 3
    slave.ok(0xD4, 0, *u16(0), 10)
    slave.refused(E_SEQ, 0xD4, 0, *u16(0), 1)         # each list once
    slave.refused(E_MEMOVF, 0xD4, 0, *u16(1), 7)      # 16 ODTs at most
    slave.ok(0xD4, 0, *u16(1), 6)
    slave.refused(E_RANGE, 0xD3, 0, *u16(0), 10, 1)   # no ODT 10 in list 0
    slave.refused(E_RANGE, 0xD3, 0, *u16(0), 0, 8)    # 7 entries per ODT at most
    for j in range(9):
        slave.ok(0xD3, 0, *u16(0), j, 7)              # 63 entries
    slave.refused(E_SEQ, 0xD3, 0, *u16(0), 0, 1)      # each ODT once
    slave.refused(E_MEMOVF, 0xD3, 0, *u16(0), 9, 2)   # 64 entries at most
    slave.ok(0xD3, 0, *u16(0), 9, 1)
    slave.refused(E_SEQ, 0xD4, 0, *u16(2), 1)         # no more ODTs after an entry
    slave.refused(E_SEQ, 0xD5, 0, *u16(1))
    slave.ok(0xD6)                                    # FREE_DAQ restarts the sequence
    slave.ok(0xD5, 0, *u16(4))
    assert slave.x.memory_overflow == 3 and slave.x.sequence == 7 and slave.x.out_of_range == 3


def test_daq_entries_are_checked(slave):
    slave.connect()
    slave.ok(0xD6)
    slave.ok(0xD5, 0, *u16(1))
    slave.ok(0xD4, 0, *u16(0), 2)
    slave.ok(0xD3, 0, *u16(0), 0, 3)
    slave.ok(0xD3, 0, *u16(0), 1, 1)
    slave.refused(E_SEQ, 0xE1, 0xFF, 1, 0, *u32(MEAS))             # no DAQ pointer yet
    slave.refused(E_RANGE, 0xE2, 0, *u16(0), 0, 3)                 # no entry 3
    slave.refused(E_RANGE, 0xE2, 0, *u16(1), 0, 0)                 # no list 1
    slave.ok(0xE2, 0, *u16(0), 0, 0)
    for addr, size in ((MEAS - 1, 2), (MEAS + MEAS_SIZE - 1, 2), (0xFFFFFFFF, 2), (0x10, 1), (CAL - 4, 4)):
        slave.refused(E_DENIED, 0xE1, 0xFF, size, 0, *u32(addr))
    slave.refused(E_RANGE, 0xE1, 0xFF, 0, 0, *u32(MEAS))           # size 0
    slave.refused(E_RANGE, 0xE1, 0xFF, 8, 0, *u32(MEAS))           # above 7
    slave.refused(E_RANGE, 0xE1, 0x00, 1, 0, *u32(MEAS))           # a bit
    slave.refused(E_RANGE, 0xE1, 0xFF, 1, 1, *u32(MEAS))           # an address extension
    slave.ok(0xE1, 0xFF, 4, 0, *u32(CAL))                          # calibration RAM is readable
    slave.ok(0xE1, 0xFF, 2, 0, *u32(MEAS))
    slave.refused(E_DAQCFG, 0xE1, 0xFF, 2, 0, *u32(MEAS))          # 8 bytes in one ODT
    slave.ok(0xE1, 0xFF, 1, 0, *u32(MEAS))                         # 7
    slave.refused(E_RANGE, 0xE1, 0xFF, 1, 0, *u32(MEAS))           # past the ODT's 3 entries
    slave.ok(0xE2, 0, *u16(0), 0, 2)
    slave.refused(E_DAQCFG, 0xE1, 0xFF, 2, 0, *u32(MEAS))          # entry 2 rewritten: 4 + 2 + 2
    # the timestamp leaves 3 bytes in the list's first ODT
    slave.refused(E_DAQCFG, 0xE0, 0x10, *u16(0), *u16(0), 1, 0)    # 7 written
    slave.ok(0xE2, 0, *u16(0), 0, 0)
    slave.ok(0xE1, 0xFF, 1, 0, *u32(MEAS))                         # 1 + 2 + 1
    slave.refused(E_DAQCFG, 0xE0, 0x10, *u16(0), *u16(0), 1, 0)
    slave.ok(0xE1, 0xFF, 1, 0, *u32(MEAS))                         # 1 + 1 + 1
    slave.ok(0xE0, 0x10, *u16(0), *u16(0), 1, 0)
    slave.ok(0xE2, 0, *u16(0), 0, 2)
    slave.refused(E_DAQCFG, 0xE1, 0xFF, 2, 0, *u32(MEAS))          # 1 + 1 + 2 with the timestamp
    slave.ok(0xE1, 0xFF, 1, 0, *u32(MEAS))
    slave.ok(0xE2, 0, *u16(0), 1, 0)
    slave.ok(0xE1, 0xFF, 7, 0, *u32(MEAS))                         # the second ODT has all 7
    # list mode parameters
    slave.refused(E_RANGE, 0xE0, 0x00, *u16(0), *u16(1), 1, 0)     # event 1
    slave.refused(E_RANGE, 0xE0, 0x00, *u16(0), *u16(0), 2, 0)     # prescaler 2
    slave.refused(E_RANGE, 0xE0, 0x00, *u16(0), *u16(0), 0, 0)     # prescaler 0
    slave.refused(E_RANGE, 0xE0, 0x02, *u16(0), *u16(0), 1, 0)     # STIM
    slave.refused(E_RANGE, 0xE0, 0x20, *u16(0), *u16(0), 1, 0)     # PID_OFF
    slave.refused(E_RANGE, 0xE0, 0x00, *u16(1), *u16(0), 1, 0)     # no list 1
    slave.refused(E_RANGE, 0xDE, 3, *u16(0))
    slave.refused(E_RANGE, 0xDE, 1, *u16(1))
    slave.refused(E_RANGE, 0xDD, 3)
    assert slave.ok(0xDE, 1, *u16(0)) == b"\xff\x00"               # started directly
    slave.refused(E_DAQACT, 0xE2, 0, *u16(0), 0, 0)
    slave.refused(E_DAQACT, 0xE0, 0x00, *u16(0), *u16(0), 1, 0)
    out = slave.event(now=7)
    assert [len(d) for d in out] == [1 + 4 + 3, 8] and out[0][:5] == bytes([0]) + struct.pack("<I", 7)


def test_a_list_without_odts_cannot_start(slave):
    slave.connect()
    slave.ok(0xD6)
    slave.ok(0xD5, 0, *u16(2))
    slave.ok(0xD4, 0, *u16(1), 1)
    slave.refused(E_DAQCFG, 0xDE, 1, *u16(0))
    slave.refused(E_DAQCFG, 0xDE, 2, *u16(0))
    assert slave.ok(0xDE, 2, *u16(1)) == b"\xff\x00"
    slave.ok(0xDD, 1)
    assert slave.event() == [b"\x00"]  # an ODT without entries: its PID alone


# --- the configuration ------------------------------------------------------------------------------------


@pytest.mark.parametrize("objs, segs", [
    ([(0x008, 3, 4, 0, 1, 0, 9), (0x000, 4, 2, 1, 1, -1, 1)], None),     # unsorted
    ([(0x000, 4, 2, 1, 1, -1, 1), (0x006, 1, 2, 1, 1, -1, 1)], None),    # overlapping
    ([(0x000, 1, 3, 1, 1, -1, 1)], None),                                 # 3-byte elements
    ([(0x000, 0, 2, 1, 1, -1, 1)], None),                                 # no element
    ([(0x000, 1, 2, 1, 1, 1, -1)], None),                                 # min > max
    ([(0x000, 1, 2, 0, 1, -1, 1)], None),                                 # unsigned with min < 0
    ([(0x1FF, 2, 1, 0, 1, 0, 1)], None),                                  # past the writable segment
    ([(0x000, 1, 1, 0, 1, 0, 1)], [(CAL, CAL_SIZE, 1)]),                  # a writable object in a read-only segment
    ([], [(CAL, CAL_SIZE, 7)]),                                           # an unknown flag
    ([], [(0xFFFFFFF1, 16, 1)]),                                          # a segment past 2^32
    ([], [(CAL, 0, 3)]),                                                  # an empty segment
])
def test_an_invalid_configuration_makes_nothing_addressable(firmware, objs, segs):
    ffi, lib = firmware
    s = Slave(ffi, lib, objs=objs, segs=segs)
    assert s.x.cfg_ok == 0
    s.connect()
    for addr, size, _ in s.seg_list:
        s.refused(E_DENIED, 0xF4, 1, 0, 0, *u32(addr))
        s.set_mta(addr)
        s.refused(E_DENIED, 0xF0, 1, 0)
    assert s.commit() == 0


def test_a_valid_configuration_and_no_id(firmware):
    ffi, lib = firmware
    s = Slave(ffi, lib, ident=None)
    assert s.x.cfg_ok == 1 and s.x.id_len == 0
    s.connect(unlock=())
    assert xt.GetIDResponse.parse(s.ok(0xFA, 1)[1:], byteOrder="INTEL").length == 0


# --- random sequences -------------------------------------------------------------------------------------

COMMANDS = [0xFF, 0xFE, 0xFD, 0xFC, 0xFB, 0xFA, 0xF8, 0xF7, 0xF6, 0xF5, 0xF4, 0xF0, 0xEF, 0xE2, 0xE1, 0xE0,
            0xDE, 0xDD, 0xDA, 0xD9, 0xD7, 0xD6, 0xD5, 0xD4, 0xD3]
ADDRS = [CAL, I16, U32, RO, I64, I32, U64, BIG, BIG + 250, MEAS, MEAS + 30, TOP, 0xFFFFFFFF, CAL - 1, 0]


@st.composite
def frames(draw):
    kind = draw(st.integers(0, 9))
    if kind == 0:
        return ("commit",)
    if kind == 1:
        return ("event", draw(st.integers(0, 2)), draw(st.integers(0, 8)))
    if kind == 2:  # a SET_MTA or a DOWNLOAD at an interesting address
        return ("raw", bytes([0xF6, 0, 0, 0]) + struct.pack("<I", (draw(st.sampled_from(ADDRS)) + draw(st.integers(-3, 8))) & 0xFFFFFFFF))
    if kind == 3:
        return ("unlock", draw(st.sampled_from([1, 4])))
    code = draw(st.sampled_from(COMMANDS))
    body = draw(st.binary(min_size=0, max_size=7))
    if code in (0xF0, 0xEF) and draw(st.booleans()):
        n = draw(st.integers(1, 20))
        body = bytes([n]) + draw(st.binary(min_size=min(n, 6), max_size=min(n, 6)))
    return ("raw", bytes([code]) + body)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(seq=st.lists(frames(), min_size=1, max_size=60))
def test_random_frame_sequences_keep_the_invariants(firmware, seq):
    ffi, lib = firmware
    s = Slave(ffi, lib)
    s.poke(CAL + 0x48, b"\x77" * 8)  # padding between objects: never written
    s.connect(unlock=())
    for f in seq:
        if f[0] == "commit":
            s.commit()
        elif f[0] == "event":
            for d in s.event(ch=f[1], max_dto=f[2]):
                assert 1 <= len(d) <= 8 and d[0] < s.x.n_odt
        elif f[0] == "unlock":
            r = s.rx(0xF8, 0, f[1])
            if r[:2] == b"\xff\x04":
                s.rx(0xF7, 4, *key_for(f[1], r[2:6]))
        else:
            s.rx(f[1])
        assert s.guards_intact()
        assert s.mem(RO, 2) == b"\x00\x00" and s.mem(CAL + 0x48, 8) == b"\x77" * 8
        assert s.mem(MEAS, MEAS_SIZE) == bytes(MEAS_SIZE)
        assert s.values_in_range()
        assert s.x.st_chk <= s.x.st_len <= lib.DG_XCP_STAGE_MAX and s.x.n_runs <= lib.DG_XCP_STAGE_RUNS
    s.commit()
    assert s.guards_intact() and s.values_in_range()
    # every response counted: positive ones, and each refusal under its own code
    assert s.tally.get("ok", 0) == s.x.positive
    for code, name in COUNTER.items():
        assert s.tally.get(code, 0) == getattr(s.x, name), name
    assert set(s.tally) <= {"ok", None, *COUNTER}
    assert s.x.frames == sum(s.tally.values())


# --- the big-endian build -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def big_endian(tmp_path_factory):
    """The slave alone compiled for the host with DG_XCP_BIG_ENDIAN=1 (the PowerPC's byte order)."""
    import cffi

    from hil.host.build import FIRMWARE, STRICT, secret_header
    from hil.host.cdef import render_cdef

    out = tmp_path_factory.mktemp("xcp_be")
    ffi = cffi.FFI()
    ffi.cdef(render_cdef(["dg_xcp.h"], [FIRMWARE / "include"], extra=["-DDG_XCP_BIG_ENDIAN=1"]))
    srcs = sorted(str(p) for p in (FIRMWARE / "src").glob("dg_xcp*.c"))
    ffi.set_source("_dg_xcp_be", '#include "dg_xcp.h"\n', sources=srcs,
                   include_dirs=[str(FIRMWARE / "include"), str(secret_header().parent)],
                   define_macros=[("DG_XCP_BIG_ENDIAN", "1")],
                   extra_compile_args=[f for f in STRICT if f != "-pedantic"] + ["-O1"])
    so = ffi.compile(tmpdir=str(out), verbose=False)
    import importlib.util

    spec = importlib.util.spec_from_file_location("_dg_xcp_be", so)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.ffi, mod.lib


def test_big_endian_build_reports_and_uses_motorola_order(big_endian):
    ffi, lib = big_endian
    assert lib.DG_XCP_BIG_ENDIAN == 1
    s = Slave(ffi, lib)
    r = s.rx(0xFF, 0)
    assert r == bytes([0xFF, 0x05, 0x81, 0x08, 0x00, 0x08, 0x01, 0x01])
    c = xt.ConnectResponse.parse(r[1:], byteOrder=xt.ConnectResponsePartial.parse(r[1:]).commModeBasic.byteOrder)
    assert c.commModeBasic.byteOrder == "MOTOROLA" and c.maxDto == 8
    for res in (1, 4):
        seed = s.ok(0xF8, 0, res)[2:6]
        s.ok(0xF7, 4, *key_for(res, seed))  # the key does not depend on the byte order
    be32 = lambda v: list(struct.pack(">I", v))  # noqa: E731
    s.ok(0xF6, 0, 0, 0, *be32(I16))
    s.ok(0xF0, 4, *struct.pack(">hh", -1000, 1000))
    s.ok(0xF6, 0, 0, 0, *be32(I16 + 4))
    assert s.rx(0xF0, 2, *struct.pack(">h", 1001))[:2] == bytes([0xFE, E_RANGE])  # the row's write rolled back
    assert s.commit() == 0
    s.ok(0xF6, 0, 0, 0, *be32(I16))
    s.ok(0xF0, 6, *struct.pack(">hhh", -1000, 1000, 0))
    s.ok(0xF0, 2, *struct.pack(">h", 0))
    assert s.commit() == 1 and s.mem(I16, 8) == struct.pack(">hhhh", -1000, 1000, 0, 0)
    assert s.ok(0xF4, 2, 0, 0, *be32(I16 + 2)) == b"\xff" + struct.pack(">h", 1000)
    pi = xt.GetDaqProcessorInfoResponse.parse(s.ok(0xDA)[1:], byteOrder="MOTOROLA")
    assert (pi.maxDaq, pi.maxEventChannel) == (4, 1)
    s.poke(MEAS, b"\x01\x02")
    s.ok(0xD6)
    s.ok(0xD5, 0, 0, 1)
    s.ok(0xD4, 0, 0, 0, 1)
    s.ok(0xD3, 0, 0, 0, 0, 1)
    s.ok(0xE2, 0, 0, 0, 0, 0)
    s.ok(0xE1, 0xFF, 2, 0, *be32(MEAS))
    s.ok(0xE0, 0x10, 0, 0, 0, 0, 1, 0)
    s.ok(0xDE, 1, 0, 0)
    assert s.event(now=0x01020304) == [bytes([0, 1, 2, 3, 4, 1, 2])]


# --- more of the session ------------------------------------------------------------------------------------


def test_connect_while_connected_starts_a_new_session(slave):
    slave.connect()
    daq_setup(slave, [(False, [[(MEAS, 1)]])])
    slave.ok(0xDD, 1)
    slave.set_mta(I32)
    slave.ok(0xF0, 6, *le("ih", 1, 0))  # one int32 and half of the next
    assert slave.ok(0xFF, 0) == bytes([0xFF, 0x05, 0x80, 0x08, 0x08, 0x00, 0x01, 0x01])
    assert slave.x.locked == 0x05 and slave.x.n_daq == 0 and slave.event() == []
    slave.refused(E_LOCKED, 0xF0, 2, 0, 0)
    assert slave.commit() == 0 and slave.mem(I32, 16) == bytes(16)  # a row half written: dropped
    assert slave.x.stage_dropped == 6


def test_a_new_seed_replaces_the_last(slave):
    slave.connect(unlock=())
    old = slave.ok(0xF8, 0, 1)[2:6]
    new = slave.ok(0xF8, 0, 1)[2:6]
    assert new != old
    slave.refused(E_LOCKED, 0xF7, 4, *key_for(1, old))
    slave.connect(unlock=())
    slave.tick(1_000_000)  # the delay after the first wrong key
    seed = slave.ok(0xF8, 0, 1)[2:6]
    slave.refused(E_LOCKED, 0xF7, 6, *key_for(1, seed), 0, 0)  # the key's length byte says 6
    assert slave.x.bad_key == 2


def test_download_length_limits(slave, firmware):
    _ffi, lib = firmware
    slave.connect()
    slave.set_mta(BIG)
    for n in (lib.DG_XCP_BLOCK_MAX + 1, 255):
        slave.refused(E_RANGE, 0xF0, n, 1, 2, 3, 4, 5, 6)
    assert slave.x.st_len == 0


def test_start_stop_synch_stops_the_selected(slave):
    slave.connect()
    daq_setup(slave, [(False, [[(MEAS, 1)]]), (False, [[(MEAS + 1, 1)]])])
    slave.ok(0xDD, 1)
    assert [d[0] for d in slave.event()] == [0, 1]
    slave.ok(0xDE, 2, *u16(1))  # select list 1
    slave.ok(0xDD, 2)           # stop the selected
    assert [d[0] for d in slave.event()] == [0]
    slave.ok(0xDD, 2)           # nothing selected any more: as it is
    assert [d[0] for d in slave.event()] == [0]


def test_a_transfer_continued_past_its_segment_is_denied_and_dropped(slave):
    slave.connect()
    slave.set_mta(BIG + 250)
    assert slave.ok(0xF0, 6, 1, 2, 3, 4, 5, 6)       # up to the segment's end
    slave.refused(E_DENIED, 0xF0, 1, 7)             # on past it: the transfer dropped
    assert slave.commit() == 0 and slave.x.stage_dropped == 6
    slave.set_mta(U64)
    assert slave.ok(0xF0, 6, 1, 2, 3, 4, 5, 6)      # an incomplete element (a full frame)
    slave.refused(E_WPROT, 0xF0, 200, 7, 8, 0, 0, 0, 0)  # a block from it over padding: dropped with it
    assert slave.x.st_len == 0 and slave.commit() == 0 and slave.mem(U64, 8) == bytes(8)
