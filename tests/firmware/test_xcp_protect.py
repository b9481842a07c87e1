"""The XCP slave's protection (issue 22), through its real API on test_xcp's guarded layout: the seed
generator and the key under the device secret (a build input, in no file of the repository), the
growing delay after wrong keys, objects that commit whole or not at all, an error inside a block
answered once, and writes that do not cover whole elements refused. The Python models here are the
published algorithms (firmware/src/dg_xcp_seed.c, dg_xcp_key.c), held to their test vectors and to
the firmware."""

from __future__ import annotations

import struct

import pytest

from hil.host import secret
from hil.xcp.seedkey import key_for
from tests.firmware.test_xcp import BIG, E_LOCKED, E_RANGE, E_SEQ, E_TEMP, I16, I32, U32, U64, Slave, le

M32, M16 = 0xFFFFFFFF, 0xFFFF


# --- the published algorithms ---------------------------------------------------------------------------

def xtea(v0: int, v1: int, k: tuple[int, int, int, int]) -> tuple[int, int]:
    s = 0
    for _ in range(32):
        v0 = (v0 + ((((v1 << 4) & M32) ^ (v1 >> 5)) + v1 ^ (s + k[s & 3]) & M32)) & M32
        s = (s + 0x9E3779B9) & M32
        v1 = (v1 + ((((v0 << 4) & M32) ^ (v0 >> 5)) + v0 ^ (s + k[(s >> 11) & 3]) & M32)) & M32
    return v0, v1


def _rol(v, r):
    return ((v << r) | (v >> (16 - r))) & M16


def _ror(v, r):
    return ((v >> r) | (v << (16 - r))) & M16


def speck_schedule(key: tuple[int, int, int, int]) -> list[int]:
    """Speck32/64's round keys of key = (k0, l0, l1, l2)."""
    rk, l = [key[0]], list(key[1:])
    for i in range(21):
        li = ((rk[i] + _ror(l[i % 3], 7)) & M16) ^ i
        l[i % 3] = li
        rk.append(_rol(rk[i], 2) ^ li)
    return rk


def speck(rk: list[int], block: int) -> int:
    x, y = block >> 16, block & M16
    for k in rk:
        x = ((_ror(x, 7) + y) & M16) ^ k
        y = _rol(y, 2) ^ x
    return (x << 16) | y


def model_key(words, seed: bytes, resource: int) -> bytes:
    return xtea(int.from_bytes(seed, "big"), 0x4B455900 | resource, words)[0].to_bytes(4, "big")


def model_seed_rk(words) -> list[int]:
    a, b = xtea(0x53454544, 0x44524247, words)
    return speck_schedule((a >> 16, a & M16, b >> 16, b & M16))


@pytest.fixture
def slave(firmware):
    ffi, lib = firmware
    return Slave(ffi, lib)


def seed_of(s: Slave, res: int = 1) -> bytes:
    r = s.ok(0xF8, 0, res)
    assert r[1] == 4
    return r[2:6]


def wrong_key(s: Slave, res: int = 1):
    key = bytearray(key_for(res, seed_of(s, res)))
    key[0] ^= 0x80
    s.refused(E_LOCKED, 0xF7, 4, *key)


# --- the ciphers and the secret -------------------------------------------------------------------------

def test_the_ciphers_meet_their_published_test_vectors(firmware):
    ffi, lib = firmware
    assert xtea(0x41424344, 0x45464748, (0x00010203, 0x04050607, 0x08090A0B, 0x0C0D0E0F)) == (0x497DF3D0, 0x72612CB5)
    rk = ffi.new("uint16_t[22]")
    lib.dg_xcp_speck32_schedule([0x0100, 0x0908, 0x1110, 0x1918], rk)  # the paper's key 1918 1110 0908 0100
    assert lib.dg_xcp_speck32(rk, 0x6574694C) == 0xA86842F2 == speck(speck_schedule((0x0100, 0x0908, 0x1110, 0x1918)),
                                                                   0x6574694C)


def test_the_firmwares_key_is_xtea_under_the_build_secret(firmware):
    ffi, lib = firmware
    words = secret.secret_words()
    out = ffi.new("uint8_t[4]")
    for i in range(200):
        seed = struct.pack(">I", (i * 0x9E3779B1) & M32)
        for res in (1, 4):
            assert lib.dg_xcp_key(seed, 4, res, out) == 4
            assert bytes(out) == model_key(words, seed, res) == key_for(res, seed)
        res = i % 256  # any resource byte (the library itself unlocks CAL_PAG and DAQ only)
        assert lib.dg_xcp_key(seed, 4, res, out) == 4 and bytes(out) == model_key(words, seed, res)


# --- seeds -------------------------------------------------------------------------------------------------

def test_seeds_are_speck_of_a_hidden_counter_keyed_by_the_secret(slave):
    """The published generator: with the secret and the hidden counter (read from RAM here, never on the
    bus), every seed is predicted; the counter moves by 1 .. 256 and never repeats."""
    rk = model_seed_rk(secret.secret_words())
    assert list(slave.x.seed_rk) == rk
    slave.connect(unlock=())
    ctrs = []
    for i in range(300):
        slave.tick(7_000 + 13 * i)
        seed = seed_of(slave)
        ctrs.append(slave.x.seed_ctr)
        assert seed == struct.pack(">I", speck(rk, slave.x.seed_ctr))
    steps = [(b - a) & M32 for a, b in zip(ctrs, ctrs[1:])]
    assert 1 <= min(steps) and max(steps) <= 256 and len(set(ctrs)) == len(ctrs)


def test_seeds_depend_on_the_ecus_own_timing(firmware):
    """Two slaves fed the same frames but ticked at other instants give other seeds: the pool, not the
    frames, moves the counter."""
    ffi, lib = firmware
    out = []
    for phase in (0, 1):
        s = Slave(ffi, lib)
        s.tick(10_000 + phase)
        s.connect(unlock=())
        out.append([seed_of(s) for _ in range(20)])
    assert not set(out[0]) & set(out[1])


# --- the delay after wrong keys -------------------------------------------------------------------------

def test_a_wrong_key_starts_a_delay_that_doubles_and_survives_a_reconnect(slave):
    slave.connect(unlock=())
    for n, delay_s in enumerate((1, 2, 4, 8, 16, 32, 64, 64, 64), start=1):
        wrong_key(slave)
        assert slave.x.connected == 0 and slave.x.key_fails == n
        slave.connect(unlock=())  # a reconnect is at once: the delay is not reset by it
        for cmd in ([0xF8, 0, 1], [0xF8, 0, 4], [0xF8, 1, 1], [0xF7, 4, 1, 2, 3, 4]):
            slave.refused(E_TEMP, cmd)
        slave.ok(0xFE)
        slave.connect(unlock=())
        slave.tick(delay_s * 1_000_000 - 10_000)
        slave.refused(E_TEMP, 0xF8, 0, 1)  # 10 ms short of it
        slave.tick(10_000)
    slave.unlock(1)  # the right key: unlocked, and the doubling starts again
    assert slave.x.key_fails == 0 and slave.x.locked == 0x04
    wrong_key(slave, 4)
    slave.connect(unlock=())
    slave.tick(999_000)
    slave.refused(E_TEMP, 0xF8, 0, 4)
    slave.tick(1_000)
    slave.unlock(4)


def test_a_thousand_wrong_keys_take_hours_not_seconds(slave):
    """An attacker at the delay's pace: each guess waits for the delay, which caps at 64 s."""
    slave.connect(unlock=())
    waited_us = 0
    for _ in range(1000):
        wrong_key(slave)
        slave.connect(unlock=())
        wait = slave.x.key_wait_us
        slave.refused(E_TEMP, 0xF8, 0, 1)
        slave.tick(wait)
        waited_us += wait
    assert slave.x.bad_key == 1000 and slave.x.key_delayed == 1000
    assert waited_us >= (1000 - 7) * 64_000_000  # more than 17 hours for a thousand guesses


def test_a_power_up_ends_the_delay(firmware):
    ffi, lib = firmware
    s = Slave(ffi, lib)
    s.connect(unlock=())
    wrong_key(s)
    s.connect(unlock=())
    s.refused(E_TEMP, 0xF8, 0, 1)
    lib.dg_xcp_init(s.x, s.cfg)
    s.tick(0)
    s.connect()  # unlocks both at once


def test_the_frames_time_is_not_the_delays_clock(slave):
    """The delay runs on dg_xcp_tick only: a frame's now_us (which the master chooses, e.g. EdgeTime)
    does not shorten it."""
    slave.connect(unlock=())
    wrong_key(slave)
    slave.connect(unlock=())
    for t in (0, 2_000_000, 0xFFFFFFFF, 10**9):
        assert slave.rx(0xF8, 0, 1, now=t) == bytes([0xFE, E_TEMP])
    slave.tick(500_000)
    slave.lib.dg_xcp_tick(slave.x, (slave.clock_us - 400_000) & M32)  # a step back of the timer counts as none
    assert slave.x.key_wait_us == 500_000


# --- objects commit whole ---------------------------------------------------------------------------------

def write_elements(s: Slave, addr: int, values, fmt="i"):
    """Element by element, in order, each its own SET_MTA and DOWNLOAD (as a master writing cells)."""
    size = struct.calcsize(fmt)
    for j, v in enumerate(values):
        s.set_mta(addr + j * size)
        s.ok(0xF0, size, *le(fmt, v))


def test_a_row_written_element_by_element_commits_whole(slave):
    slave.connect()
    write_elements(slave, I32, [1, -2, 3])
    assert slave.commit() == 0 and slave.mem(I32, 16) == bytes(16)
    write_elements(slave, I32 + 12, [4])
    assert slave.x.n_runs == 1  # one transfer: the SET_MTAs land where it ended, inside the row
    assert slave.commit() == 1 and slave.mem(I32, 16) == bytes(le("iiii", 1, -2, 3, 4))


@pytest.mark.parametrize("end", ["disconnect", "connect", "timeout", "wrong key", "refused"])
def test_a_half_written_row_is_dropped_when_the_master_goes(slave, end):
    slave.connect(unlock=(1,))
    daq_seed = seed_of(slave, 4)           # a seed for the DAQ resource, for a wrong key later
    slave.download(I16, le("h", 7))        # released later by the move to another object: kept
    write_elements(slave, I32, [1, -2])    # half a row
    if end == "disconnect":
        slave.ok(0xFE)
    elif end == "connect":
        slave.ok(0xFF, 0)
    elif end == "timeout":
        slave.tick(990_000)
        assert slave.x.n_runs == 2 and slave.commit() == 1  # only the released I16
        slave.tick(10_000)
        assert slave.x.timeouts == 1
    elif end == "wrong key":
        slave.refused(E_LOCKED, 0xF7, 4, *bytes(b ^ 0xFF for b in key_for(4, daq_seed)))
    else:
        slave.set_mta(I32 + 8)
        slave.refused(E_RANGE, 0xF0, 4, *le("i", 6))  # the row's third element out of range
    slave.commit()
    assert slave.mem(I32, 16) == bytes(16) and slave.mem(I16, 2) == bytes(le("h", 7))
    assert slave.x.n_runs == 0 and slave.x.stage_dropped >= 8


def test_the_timeout_counts_silence_only(slave):
    slave.connect()
    write_elements(slave, I32, [1])
    for _ in range(5):
        slave.tick(900_000)
        slave.ok(0xFD)  # any command shows the master is there ... and moves on: the row is released
    assert slave.x.timeouts == 0 and slave.commit() == 1 and slave.mem(I32, 4) == bytes(le("i", 1))


@pytest.mark.parametrize("cmd", [[0xFD], [0xF4, 2, 0, 0, *le("I", BIG)], [0xF5, 1], [0xDA], [0xFA, 1]])
def test_a_row_commits_as_it_is_once_the_master_moved_on(slave, cmd):
    slave.connect()
    write_elements(slave, I32, [5, -5])
    assert slave.commit() == 0
    slave.rx(cmd)
    assert slave.commit() == 1 and slave.mem(I32, 16) == bytes(le("ii", 5, -5)) + bytes(8)


def test_writing_another_object_is_moving_on_and_synch_is_not(slave):
    slave.connect()
    write_elements(slave, I32, [5])
    assert slave.rx(0xFC) == bytes([0xFE, 0])  # SYNCH: the master recovers, it did not move on
    assert slave.commit() == 0
    write_elements(slave, I32 + 4, [4])       # the same row, on
    write_elements(slave, I16, [9], "h")      # another object: the row is released
    assert slave.commit() == 1 and slave.mem(I32, 16) == bytes(le("ii", 5, 4)) + bytes(8)
    assert slave.mem(I16, 2) == bytes(2)      # the object now in writing is held


def test_a_block_commits_whole_or_not_at_all(slave):
    slave.connect()
    data = le("iiii", 1, 2, 3, 4)
    slave.set_mta(I32)
    assert slave.rx(0xF0, 16, *data[:6]) == b""
    assert slave.rx(0xEF, 10, *data[6:12]) == b""
    slave.ok(0xFD)                               # a command inside the block: the block is broken
    assert slave.commit() == 0 and slave.x.stage_dropped == 12
    assert slave.refused(E_SEQ, 0xEF, 4, *data[12:]) == bytes([0xFE, E_SEQ, 0])


# --- an error inside a block, answered once ---------------------------------------------------------------

@pytest.mark.parametrize("where", ["first", "middle", "count", "locked"])
def test_an_error_inside_a_block_is_answered_once(firmware, where):
    """A master sends a block's frames before it reads the answer (on CAN the frames are queued): the
    slave answers the error once and drops the block's other frames, so the next answer is the next
    command's."""
    ffi, lib = firmware
    s = Slave(ffi, lib)
    s.connect(unlock=() if where == "locked" else (1, 4))
    data = bytearray(range(40))              # 40 bytes of BIG's uint8 in [0, 200]
    if where == "first":
        data[3] = 201                        # out of range in the first frame
    elif where == "middle":
        data[20] = 201                       # in the fourth
    s.set_mta(BIG)
    data = bytes(data)
    frames = [bytes([0xF0, 40]) + data[:6]] + [bytes([0xEF, 40 - i]) + data[i:i + 6] for i in range(6, 40, 6)]
    if where == "count":
        del frames[2]                                        # a frame lost on the bus
    answers = [s.rx(f) for f in frames]
    assert sum(1 for a in answers if a) == 1 and answers[[bool(a) for a in answers].index(True)][0] == 0xFE
    assert s.x.blk_skipped == len(frames) - 1 - [bool(a) for a in answers].index(True)
    assert s.commit() == 0
    # the master is in step: its next command gets its own answer
    assert s.ok(0xF4, 4, 0, 0, *le("I", U32)) == b"\xff" + bytes(4)


def test_the_skip_ends_at_a_frame_that_is_not_the_blocks(slave):
    slave.connect()
    slave.set_mta(BIG + 250)
    slave.refused(0x24, 0xF0, 12, 1, 2, 3, 4, 5, 6)   # past the segment: refused at its first frame
    assert slave.x.blk_skip == 6
    slave.set_mta(BIG)                                 # the master goes on without the block's rest
    assert slave.x.blk_skip == 0
    assert slave.download(BIG, [1]) == [b"\xff"]
    slave.set_mta(BIG + 1)
    slave.refused(E_RANGE, 0xF0, 8, 0, 0, 0, 0, 0, 201)  # a pyxcp push of 8 bytes: DOWNLOAD 8 (201 > 200) ...
    assert slave.rx(0xF0, 2, 0, 0) == b""                # ... and its tail as a DOWNLOAD: dropped with it
    assert slave.x.blk_skipped == 1


# --- whole elements ---------------------------------------------------------------------------------------

def test_a_write_of_part_of_a_value_is_refused(slave):
    slave.connect()
    slave.set_mta(U32)
    slave.refused(E_RANGE, 0xF0, 2, 1, 0)              # 2 of a uint32's 4 bytes
    slave.set_mta(U64)
    slave.refused(E_RANGE, 0xF0, 5, 1, 2, 3, 4, 5)     # 5 of 8
    slave.refused(E_RANGE, 0xF0, 7, 1, 2, 3, 4, 5, 6)  # a block of 7 bytes ending inside the uint64
    slave.set_mta(I32)
    slave.refused(E_RANGE, 0xF0, 10, 1, 0, 0, 0, 2, 0)  # a block of 10 ends inside the third int32
    assert slave.x.blk_skip == 4 and slave.rx(0xEF, 4, 0, 0, 0, 0) == b""
    assert slave.x.st_len == 0 and slave.commit() == 0
    # a full frame may end inside an element: the next completes it
    slave.set_mta(U64)
    assert slave.ok(0xF0, 6, 1, 2, 3, 4, 5, 6)
    slave.refused(E_RANGE, 0xF0, 1, 7)                 # but the rest must complete it
    slave.set_mta(U64)
    assert slave.ok(0xF0, 6, 1, 2, 3, 4, 5, 6)
    assert slave.ok(0xF0, 2, 7, 0)
    assert slave.commit() == 1 and slave.mem(U64, 8) == bytes([1, 2, 3, 4, 5, 6, 7, 0])


def test_a_full_length_block_may_end_inside_an_element(firmware):
    """pyxcp's push of more than 252 bytes: blocks of 252 (MAX_BS 42 x 6), the next continuing."""
    ffi, lib = firmware
    objs = [(0x000, 40, 8, 1, 1, -(1 << 40), 1 << 40)]  # int64[40]: 320 bytes ... larger than the stage
    s = Slave(ffi, lib, objs=objs)
    assert s.x.cfg_ok == 0  # a writable object larger than the stage could not commit whole: refused
    objs = [(0x000, 32, 8, 1, 1, -(1 << 40), 1 << 40)]  # int64[32]: 256 bytes
    s = Slave(ffi, lib, objs=objs)
    assert s.x.cfg_ok == 1
    s.connect()
    data = b"".join(struct.pack("<q", i - 16) for i in range(32))
    out = s.block(0x40001000, data[:252])
    assert out[-1] == b"\xff" and s.commit() == 0  # 31.5 elements
    assert s.ok(0xF0, 4, *data[252:])
    assert s.commit() == 1 and s.mem(0x40001000, 256) == data


def test_an_object_a_block_completed_waits_for_the_blocks_last_frame(slave):
    slave.connect()
    data = le("hhhhII", 1, 2, 3, 4, 50, 60)   # I16 whole, then two of U32's three elements
    slave.set_mta(I16)
    assert slave.rx(0xF0, 16, *data[:6]) == b""
    assert slave.rx(0xEF, 10, *data[6:12]) == b""
    assert slave.commit() == 0                 # I16 is whole, but its block is open
    assert slave.rx(0xEF, 4, *data[12:]) == b"\xff"
    assert slave.commit() == 1 and slave.mem(I16, 8) == bytes(data[:8]) and slave.mem(U32, 12) == bytes(12)
    assert slave.rx(0xFC) == bytes([0xFE, 0])  # SYNCH: nothing incomplete, the row stays in writing
    slave.set_mta(U32 + 8)
    slave.ok(0xF0, 4, *le("I", 70))            # the rest of U32
    assert slave.commit() == 1 and slave.mem(U32, 12) == bytes(le("III", 50, 60, 70))


def test_synch_drops_an_incomplete_element_and_the_row_goes_on(slave):
    slave.connect()
    slave.set_mta(U32)
    slave.ok(0xF0, 6, *le("I", 5), 1, 0)       # an element and half of the next
    assert slave.rx(0xFC) == bytes([0xFE, 0])  # the master lost an answer: SYNCH
    assert slave.x.st_len == 4 and slave.x.stage_dropped == 2
    slave.set_mta(U32 + 4)                     # it sets the MTA where the whole elements end, and repeats
    slave.ok(0xF0, 6, *le("I", 6), 7, 0)
    slave.ok(0xF0, 2, 0, 0)
    assert slave.commit() == 1 and slave.mem(U32, 12) == bytes(le("III", 5, 6, 7))
