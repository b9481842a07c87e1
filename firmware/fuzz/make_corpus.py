"""Seed corpus of the fuzz target (firmware/fuzz/dg_fuzz.c) from bench traffic and by hand.

Run from the repository root: ``python firmware/fuzz/make_corpus.py [OUT]`` (default
``firmware/fuzz/corpus``). The bench seeds are the plant's and the telegraph's frames of short
software-in-the-loop runs (``hil.sil.run.run_sil``, the firmware closing the loop), fed to the target
byte for byte as raw frames, with the harness clock following their timestamps and a background
check once per EngineSensors frame; the hand-made ones use the target's own events (wheel bursts,
decoder calls, stalls, the timer's wrap). Deterministic: the same files every time.

The input format is the one dg_fuzz.c reads: a header of 7 bytes (select, warm-start fuel, initial
timer value, the clean stream's start position), then events, each an opcode (its value modulo
16) and its arguments, little endian (opcode 15: the XCP slave's event, dg_fuzz_xcp.c).
"""

from __future__ import annotations

import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# opcodes (dg_fuzz.c, LLVMFuzzerTestOneInput)
OP_TOOTH, OP_CAM, OP_SENSORS, OP_REFERENCE, OP_PAYLOAD, OP_RAW = 0, 3, 4, 5, 6, 7
OP_BURST, OP_DEC_TOOTH, OP_DEC_CAM, OP_DEC_LOST, OP_CHECK, OP_TIME, OP_XCP = 8, 10, 11, 12, 13, 14, 15
# the XCP event's sub-operations (dg_fuzz_xcp.c) and its SET_MTA address table's indices
XCP_RAW, XCP_CMD, XCP_UNLOCK, XCP_MTA, XCP_COMMIT, XCP_EVENT, XCP_CONNECT, XCP_DOWNLOAD, XCP_BLOCK, XCP_DAQ, \
    XCP_TIME, XCP_DISCONNECT = 0, 4, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15
XCP_AT_CAL, XCP_AT_U32, XCP_AT_RO, XCP_AT_I32, XCP_AT_U8, XCP_AT_MEAS, XCP_AT_TOP = 0, 1, 3, 6, 8, 10, 12
XCP_ECU = 0x10  # the sub-operation's bit 4: the ECU's own slave, XcpCmd frames through dg_comm_rx
# the ECU's anchor addresses (fe_addrs in dg_fuzz_xcp_ecu.c): the last table's gain row and k_dx, u_max, Kp, dg_meas
ECU_AT_ROW, ECU_AT_KDX, ECU_AT_UMAX, ECU_AT_KP, ECU_AT_MEAS = 0, 1, 2, 3, 4
from hil.canbus import frame_id, load_database  # noqa: E402  (the IDs from the DBC)

# ev_raw's selector: 0..159 a receive ID (sel % 4), 160..239 another (sel % 6 of its table), by frame name
RAW_SEL = {frame_id(name): sel for name, sel in (("CrankTooth", 0), ("CamEdge", 1), ("EngineSensors", 2),
                                                 ("SpeedReference", 3), ("InjectorCommand", 162), ("EcuStatus", 163),
                                                 ("EcuMode", 164), ("PlantTruth", 165))}
ECU_TX = {m.frame_id for m in load_database().messages if "Ecu" in m.senders}
U_MAX_MG = 330.0  # dg_cal.u_max (the warm start's fuel byte is a fraction of it)


def header(*, select: int = 0, warm_fuel_mg: float | None = None, t0_us: int = 0, start: int = 0,
           clean_law: int = 0) -> bytes:
    """select: the law's code (dg_laws.h, taken modulo DG_GOV_N_LAWS from the byte's low two bits: 0
    DOLMMPC, 1 PID, 2 DOLMPC, 3 PID-GS); warm_fuel_mg: a warm start on that fuel; clean_law: the clean
    stream's law (0 DOLMMPC, 1 PID)."""
    h0 = select | (0x04 if warm_fuel_mg is not None else 0) | (clean_law << 3)
    fuel = 0 if warm_fuel_mg is None else max(0, min(255, round(255 * warm_fuel_mg / U_MAX_MG)))
    return struct.pack("<BBIB", h0, fuel, t0_us & 0xFFFFFFFF, start)


def time_advance(dt_us: int) -> bytes:
    """The harness clock forward by dt_us (shift 0: steps of at most 65535 us)."""
    out = b""
    while dt_us > 0:
        step = min(dt_us, 0xFFFF)
        out += struct.pack("<BHB", OP_TIME, step, 0)
        dt_us -= step
    return out


def raw_frame(can_id: int, data: bytes) -> bytes:
    return struct.pack("<BBB", OP_RAW, RAW_SEL[can_id], len(data)) + bytes(data)


def burst(n: int, period_us: int, *, position: int | None = None, cam: bool = True, sensors: bool = True) -> bytes:
    fl = (0x80 if position is not None else 0) | (0 if cam else 0x01) | (0x02 if sensors else 0)
    out = struct.pack("<BBBH", OP_BURST, fl, n - 1, period_us - 200)
    return out + (struct.pack("<B", position) if position is not None else b"")


def reference(target_rpm: float, ramp_rpm_s: float, governor: int = 0) -> bytes:
    return struct.pack("<BBHH", OP_REFERENCE, governor, round(target_rpm * 8), round(ramp_rpm_s * 8))


def sensors(boost_kpa: float) -> bytes:
    return struct.pack("<BH", OP_SENSORS, round(boost_kpa * 100))


def bench_seed(controller: str, scenario_name: str, duration_s: float, *, seed: int = 1, max_frames: int = 400,
               faults=None, start: int = 0, stop_s: float = 0.0) -> bytes:
    """The plant's and the telegraph's frames of a short SIL run as raw-frame events; then, if
    stop_s, the clock advanced by that much (the engine stops) and a background check.

    A seed must let the target's clean stream (1200 r/min) govern again, and the decoder does not
    follow a speed that jumps by a factor of 2 or more between two teeth (see the fuzz finding
    firmware/fuzz/findings/): a run that ends far from 1200 r/min ends with a stop."""
    from hil.sil import Faults, run_sil
    from plant.params import load_engine_params
    from plant.scenarios import scenario

    import tempfile

    import can

    sc = scenario(scenario_name).with_(duration_s=duration_s)
    with tempfile.TemporaryDirectory() as tmp:  # the frames as the bus carried them, from the run's log
        log = Path(tmp) / "run.asc"
        run_sil(controller, sc, seed, faults=faults if faults is not None else Faults(), log=log, preroll=False)
        frames = [m for m in can.LogReader(log) if not m.is_error_frame and m.arbitration_id not in ECU_TX]
    frames = frames[:max_frames]
    t0 = round(frames[0].timestamp * 1e6)
    warm = None if sc.start_from_rest else sc.initial_fuel_mg(load_engine_params())
    out = bytearray(header(select=1 if controller == "PID" else 0, warm_fuel_mg=warm, t0_us=t0, start=start,
                           clean_law=1 if controller == "PID" else 0))
    now = t0
    for m in frames:
        t = round(m.timestamp * 1e6)
        if t > now:
            out += time_advance(t - now)
            now = t
        out += raw_frame(m.arbitration_id, bytes(m.data))
        if m.arbitration_id == frame_id("EngineSensors"):
            out.append(OP_CHECK)
    if stop_s > 0.0:
        out += time_advance(round(stop_s * 1e6)) + bytes([OP_CHECK])
    return bytes(out)


def hand_seeds() -> dict[str, bytes]:
    p1200 = 833  # us per tooth at 1200 r/min
    seeds = {}
    # an engine at 1200 r/min for a cycle, governed
    seeds["burst-1200.bin"] = header(t0_us=1000, start=5) + reference(1200, 100) + sensors(150) + \
        burst(116, p1200, position=0) + burst(116, p1200) + bytes([OP_CHECK])
    # the same across the timer's wrap, a stall and a restart, the PID law
    seeds["wrap-stall-pid.bin"] = header(select=1, t0_us=0xFFFF0000, start=77, clean_law=1) + \
        reference(900, 200, governor=1) + sensors(120) + burst(128, 1111, position=40) + burst(60, 1111) + \
        time_advance(700_000) + bytes([OP_CHECK]) + burst(100, 5000, position=10) + b"".join(burst(30, p) for p in (3800, 2900, 2200, 1700, 1300, 1000)) + burst(128, 850)
    # garbage: raw frames of every kind, bad CRC, short and long frames, decoder calls, big jumps
    g = bytearray(header(select=2, warm_fuel_mg=80.0, t0_us=123456, start=30))
    g += burst(90, 700, position=55)
    g += raw_frame(frame_id("CrankTooth"), bytes(8)) + raw_frame(frame_id("EngineSensors"), b"\x01\x02\x03") + \
        raw_frame(frame_id("PlantTruth"), bytes(range(8)))
    g += struct.pack("<BBB", OP_RAW, 5, 0x80)  # a NULL data pointer, length 0
    g += struct.pack("<BBH", OP_DEC_TOOTH, 0, 300) + struct.pack("<BBH", OP_DEC_CAM, 0, 10)
    g += struct.pack("<BB", OP_DEC_LOST, 3) + struct.pack("<BBI", OP_DEC_LOST, 0x80, 0xFFFFFFFF)
    g += struct.pack("<BBHB", OP_TOOTH, 0x60, 900, 7) + bytes([9])  # tooth count and counter jumps
    g += struct.pack("<BBH", OP_CAM, 0x10 | (15 << 1), 50)  # counter 15
    g += struct.pack("<BBB", OP_PAYLOAD, 3, 0x30) + bytes([0xFF] * 6)  # SpeedReference out of range
    g += reference(2000, 2000) + reference(0, 0) + sensors(0) + sensors(655.35)
    g += struct.pack("<BHB", OP_TIME, 0xFFFF, 16) + bytes([OP_CHECK]) + burst(116, 600)
    seeds["garbage.bin"] = bytes(g)
    seeds["xcp-session.bin"] = xcp_session()
    seeds["xcp-commands.bin"] = xcp_commands()
    seeds["xcp-ecu-session.bin"] = xcp_ecu_session()
    return seeds


def xcp(*args: int) -> bytes:
    return bytes([OP_XCP, *args])


# the command codes of the XCP event's sub-operation 4 (fx_codes in dg_fuzz_xcp.c), by index
XCP_CODES = (0xFF, 0xFE, 0xFD, 0xFC, 0xFB, 0xFA, 0xF8, 0xF7, 0xF6, 0xF5, 0xF4, 0xF0, 0xEF, 0xE2, 0xE1, 0xE0, 0xDE,
             0xDD, 0xDA, 0xD9, 0xD7, 0xD6, 0xD5, 0xD4, 0xD3)


def xcp_cmd(code: int, *args: int) -> bytes:
    """A packet of code and args (1..8 bytes) through the XCP event's sub-operation 4."""
    assert len(args) <= 7
    return xcp(XCP_CMD, len(args), XCP_CODES.index(code), *args)


def xcp_commands() -> bytes:
    """Every command of the XCP slave whole and cut short, the text uploads, a wrong key, the DAQ
    refusals (a running list, pools, sequence), SYNCH; then the ECU's clean stream."""
    le32 = lambda v: tuple(struct.pack("<I", v))  # noqa: E731
    cal, meas = 0x40000000, 0x40001000
    full = {0xFF: (0,), 0xFE: (), 0xFD: (), 0xFC: (), 0xFB: (), 0xFA: (1,), 0xF8: (0, 1), 0xF7: (4, 1, 2, 3, 4),
            0xF6: (0, 0, 0, *le32(meas)), 0xF5: (4,), 0xF4: (4, 0, 0, *le32(meas + 2)), 0xF0: (2, 1, 0),
            0xEF: (2, 1, 0), 0xE2: (0, 0, 0, 0, 0), 0xE1: (0xFF, 2, 0, *le32(meas)), 0xE0: (0x10, 0, 0, 0, 0, 1, 0),
            0xDE: (2, 0, 0), 0xDD: (1,), 0xDA: (), 0xD9: (), 0xD7: (0, 0, 0), 0xD6: (), 0xD5: (0, 1, 0),
            0xD4: (0, 0, 0, 1), 0xD3: (0, 0, 0, 0, 1)}
    s = bytearray(header(t0_us=7000, start=9, select=1, clean_law=1))
    s += reference(1200, 100, governor=1) + sensors(150) + burst(116, 833, position=0)
    s += xcp(XCP_CONNECT)
    for code, args in full.items():
        if code in (0xFF, 0xFE, 0xF7):
            continue
        s += xcp_cmd(code, *args)
        if args:
            s += xcp_cmd(code, *args[:len(args) // 2])  # cut short
    s += xcp_cmd(0xFA, 1) + xcp_cmd(0xF5, 7) + xcp_cmd(0xF5, 7) + xcp_cmd(0xF5, 7)  # the id, then past it
    s += xcp_cmd(0xD7, 0, 0, 0) + xcp_cmd(0xF5, 7) + xcp_cmd(0xF5, 5) + xcp_cmd(0xD7, 0, 1, 0)
    s += xcp_cmd(0xF8, 1, 1) + xcp_cmd(0xF8, 0, 2) + xcp_cmd(0xF7, 4, 0, 0, 0, 0)  # no seed; a key without one
    s += xcp_cmd(0xF8, 0, 1) + xcp_cmd(0xF8, 1, 1) + xcp_cmd(0xF7, 4, 1, 2, 3, 4)  # a wrong key: disconnected
    s += xcp_cmd(0xFD) + xcp(XCP_CONNECT) + xcp(XCP_UNLOCK, 0) + xcp(XCP_UNLOCK, 1) + xcp_cmd(0xF8, 0, 1)
    s += xcp_cmd(0xD6) + xcp_cmd(0xD4, 0, 0, 0, 1) + xcp_cmd(0xD5, 0, 5, 0) + xcp_cmd(0xD5, 0, 2, 0)
    s += xcp_cmd(0xD5, 0, 1, 0) + xcp_cmd(0xD3, 0, 0, 0, 0, 1) + xcp_cmd(0xD4, 0, 0, 0, 17) + xcp_cmd(0xD4, 0, 0, 0, 2)
    s += xcp_cmd(0xD4, 0, 0, 0, 1) + xcp_cmd(0xD3, 0, 0, 0, 0, 8) + xcp_cmd(0xD3, 0, 0, 0, 0, 7)
    s += xcp_cmd(0xD3, 0, 0, 0, 0, 1) + xcp_cmd(0xD3, 0, 0, 0, 1, 7) + xcp_cmd(0xD4, 0, 1, 0, 1)
    s += xcp_cmd(0xE1, 0xFF, 1, 0, *le32(meas)) + xcp_cmd(0xE2, 0, 0, 0, 0, 0)
    s += xcp_cmd(0xE1, 0xFF, 4, 0, *le32(meas)) + xcp_cmd(0xE1, 0xFF, 4, 0, *le32(meas))
    s += xcp_cmd(0xE1, 0xFF, 3, 0, *le32(meas)) + xcp_cmd(0xE1, 0x00, 1, 0, *le32(meas))
    s += xcp_cmd(0xE1, 0xFF, 1, 1, *le32(meas)) + xcp_cmd(0xE1, 0xFF, 1, 0, *le32(cal - 1))
    s += xcp_cmd(0xE0, 0x10, 0, 0, 0, 0, 1, 0) + xcp_cmd(0xE0, 0x02, 0, 0, 0, 0, 1, 0)
    s += xcp_cmd(0xE0, 0x00, 0, 0, 1, 0, 1, 0) + xcp_cmd(0xE0, 0x00, 0, 0, 0, 0, 2, 0)
    s += xcp_cmd(0xDE, 1, 0, 0) + xcp_cmd(0xE2, 0, 0, 0, 0, 0) + xcp_cmd(0xE0, 0, 0, 0, 0, 0, 1, 0)
    s += xcp_cmd(0xDE, 1, 1, 0) + xcp_cmd(0xDE, 3, 0, 0) + xcp_cmd(0xDD, 3) + xcp(XCP_EVENT, 0, 2)
    s += xcp_cmd(0xDE, 2, 0, 0) + xcp_cmd(0xDD, 2) + xcp_cmd(0xDD, 0) + xcp(XCP_EVENT, 0, 2)
    s += xcp_cmd(0xF6, 0, 0, 0, *le32(cal + 0x50)) + xcp(XCP_BLOCK, 20, *range(27)) + xcp_cmd(0xFC)
    s += xcp_cmd(0xEF, 3, 1, 2, 3) + xcp(XCP_COMMIT)
    # session refusals: CONNECT cut short or in another mode, UNLOCK cut short, extension, sizes, denied reads
    s += xcp(XCP_RAW, 1, 0xFF) + xcp_cmd(0xFF, 1) + xcp(XCP_RAW, 1, 0xF7) + xcp_cmd(0xF7, 5, 1, 2)
    s += xcp_cmd(0xF6, 0, 0, 1, *le32(meas)) + xcp_cmd(0xF5, 0) + xcp_cmd(0xF5, 8) + xcp_cmd(0xF4, 8, 0, 0, *le32(meas))
    s += xcp_cmd(0xF4, 2, 0, 0, *le32(meas - 1)) + xcp_cmd(0xF6, 0, 0, 0, *le32(0xFFFFFFFF)) + xcp_cmd(0xF5, 2)
    s += xcp(XCP_CONNECT) + xcp_cmd(0xF8, 1, 1) + xcp(XCP_UNLOCK, 0)
    # staging: an element across a commit, a block closed by a DOWNLOAD, a start inside an element,
    # a DOWNLOAD too long, the runs and the stage full
    s += xcp_cmd(0xF6, 0, 0, 0, *le32(cal + 0x28)) + xcp(XCP_DOWNLOAD, 5, 1, 0, 0, 0, 2, 0) + xcp(XCP_COMMIT)
    s += xcp(XCP_DOWNLOAD, 1, 0, 0) + xcp(XCP_COMMIT)
    s += xcp_cmd(0xF6, 0, 0, 0, *le32(cal)) + xcp_cmd(0xF0, 8, 1, 0, 2, 0, 3, 0) + xcp_cmd(0xF0, 2, 4, 0)
    s += xcp_cmd(0xF6, 0, 0, 0, *le32(cal + 1)) + xcp_cmd(0xF0, 1, 0) + xcp_cmd(0xF0, 253, 0, 0, 0, 0, 0)
    for i in range(9):
        s += xcp_cmd(0xF6, 0, 0, 0, *le32(cal + 0x50 + i)) + xcp_cmd(0xF0, 1, i)
    s += xcp(XCP_COMMIT) + xcp_cmd(0xF6, 0, 0, 0, *le32(cal + 0x50))
    s += xcp(XCP_BLOCK, 33, *range(40)) + xcp(XCP_BLOCK, 1, *range(8)) + xcp(XCP_COMMIT) + xcp_cmd(0xFE)
    s += burst(116, 833) + bytes([OP_CHECK])
    return bytes(s)


def xcp_session() -> bytes:
    """An XCP session on the fuzz target's slave (dg_fuzz_xcp.c): CONNECT, both unlocks, downloads
    normal and in a block with commits between, a refused value and refused writes, a DAQ list with a
    timestamp sampled at a few events, truncated and unknown packets, DISCONNECT; then the ECU's
    clean stream as for every input."""
    s = bytearray(header(t0_us=5000, start=0))
    s += reference(1200, 100) + sensors(150) + burst(116, 833, position=0)  # the ECU governs meanwhile
    s += xcp(XCP_CONNECT) + xcp(XCP_UNLOCK, 0) + xcp(XCP_UNLOCK, 1)
    s += xcp(XCP_MTA, XCP_AT_CAL, 0) + xcp(XCP_DOWNLOAD, 5, *struct.pack("<hhh", -700, 900, 1))  # int16[4] whole
    s += xcp(XCP_DOWNLOAD, 1, *struct.pack("<h", -1)) + xcp(XCP_COMMIT)
    s += xcp(XCP_MTA, XCP_AT_U32, 0) + xcp(XCP_BLOCK, 1, *struct.pack("<II", 100000, 42)) + xcp(XCP_COMMIT)
    s += xcp(XCP_MTA, XCP_AT_I32, 0) + xcp(XCP_BLOCK, 9, *struct.pack("<iiii", 1, -1, 6, 2)) + xcp(XCP_COMMIT)
    s += xcp(XCP_MTA, XCP_AT_U8, 0) + xcp(XCP_BLOCK, 60 + 13, *range(20)) + xcp(XCP_COMMIT)  # one frame lost
    s += xcp(XCP_MTA, XCP_AT_RO, 0) + xcp(XCP_DOWNLOAD, 0, 1) + xcp(XCP_DOWNLOAD, 0, 1)  # the open block, then RO
    s += xcp(XCP_MTA, XCP_AT_MEAS, 0) + xcp(XCP_DOWNLOAD, 1, 1, 2)
    s += xcp(XCP_MTA, XCP_AT_TOP, 12) + xcp(XCP_CMD, 1, 9, 4)  # UPLOAD 4 from 2^32 - 4
    s += xcp(XCP_DAQ, 0, 1, 1, 10, 1, 25, 0, 40, 0, 2, 10, 3, 25, 2, 40, 1, 1)
    for _ in range(3):
        s += xcp(XCP_EVENT, 0, 16) + xcp(XCP_TIME, 0x10, 0x27, 0)
    s += xcp(XCP_EVENT, 0, 1) + xcp(XCP_EVENT, 1, 16)
    s += xcp(XCP_RAW, 1, 0xF6) + xcp(XCP_RAW, 3, 0xF0, 5, 1) + xcp(XCP_RAW, 2, 0xC0, 0) + xcp(XCP_RAW, 0)
    s += xcp(XCP_DISCONNECT) + xcp(XCP_EVENT, 0, 16) + xcp(XCP_RAW, 1, 0xFD)
    s += burst(116, 833) + bytes([OP_CHECK])
    return bytes(s)


def ecu(op: int, *args: int) -> bytes:
    """An XCP operation on the ECU's own slave (through dg_comm_rx)."""
    return xcp(op | XCP_ECU, *args)


def xcp_ecu_session() -> bytes:
    """The ECU's own slave among the engine's frames: both unlocks, the last table's gain row written
    in one block and switched at a step, half a row then DISCONNECT (dropped), a refused block and a
    value written in part (refused), DAQ of dg_meas at the steps, a wrong key and the delay it starts
    (refused until the background clock passed 1 s); then the clean stream on the released calibration."""
    le32 = lambda v: tuple(struct.pack("<i", v))  # noqa: E731
    s = bytearray(header(t0_us=9000, start=3))
    s += reference(1200, 100) + sensors(150) + burst(116, 833, position=0)
    s += ecu(XCP_UNLOCK, 0) + ecu(XCP_UNLOCK, 1) + burst(20, 833)
    # (each gain about 0.05 mg per r/min, the row's sum 0.51: above every table's k_sum_min, half the
    # released row's sum, so that the slave's cross-field rule lets it switch)
    row = b"".join(struct.pack("<i", 50_000_000 + 1_000_000 * j) for j in range(10))
    s += ecu(XCP_MTA, ECU_AT_ROW, 0) + ecu(XCP_BLOCK, 33, *row) + burst(40, 833)       # the whole row: switched
    s += ecu(XCP_MTA, ECU_AT_ROW, 0) + ecu(XCP_DOWNLOAD, 3, *le32(1234))               # half a row, element by
    s += ecu(XCP_MTA, ECU_AT_ROW, 4) + ecu(XCP_DOWNLOAD, 3, *le32(1234))               # element ...
    s += burst(20, 833) + ecu(XCP_DISCONNECT) + burst(20, 833)                          # ... then DISCONNECT
    s += ecu(XCP_CONNECT) + ecu(XCP_UNLOCK, 0) + ecu(XCP_UNLOCK, 1)
    s += ecu(XCP_MTA, ECU_AT_UMAX, 0) + ecu(XCP_BLOCK, 1, *le32(-5), *le32(1))        # a refused block ...
    s += ecu(XCP_CMD, 0, XCP_CODES.index(0xFD)) + ecu(XCP_MTA, ECU_AT_KP, 0) + ecu(XCP_DOWNLOAD, 1, 0, 1)  # ... a half value
    s += ecu(XCP_DAQ, 0, 1, 1, ECU_AT_MEAS, 1, ECU_AT_MEAS, 3, ECU_AT_MEAS, 0, 2, ECU_AT_MEAS, 3,
             ECU_AT_MEAS, 2, ECU_AT_MEAS, 1, 1)
    s += burst(60, 833) + bytes([OP_CHECK])                                             # DAQ at the steps
    s += ecu(XCP_CONNECT) + ecu(XCP_CMD, 2, XCP_CODES.index(0xF8), 0, 1)               # locked again: a seed,
    s += ecu(XCP_CMD, 5, XCP_CODES.index(0xF7), 4, 1, 2, 3, 4)                          # a wrong key
    s += ecu(XCP_CONNECT) + ecu(XCP_UNLOCK, 0)                                          # refused: the delay
    s += ecu(XCP_TIME, 0x40, 0x42, 6) + bytes([OP_CHECK]) + ecu(XCP_UNLOCK, 0)          # 1.09 s on: opens
    s += ecu(XCP_MTA, ECU_AT_KDX, 0) + ecu(XCP_DOWNLOAD, 3, *le32(7)) + bytes([OP_CHECK])
    s += burst(116, 833) + bytes([OP_CHECK])
    return bytes(s)


def main(argv: list[str]) -> int:
    from hil.sil import Faults

    out = Path(argv[1]) if len(argv) > 1 else ROOT / "firmware" / "fuzz" / "corpus"
    out.mkdir(parents=True, exist_ok=True)
    seeds = {
        "bench-start-dolmmpc.bin": bench_seed("DOLMMPC", "start", 0.8, max_frames=300, start=3, stop_s=1.0),
        "bench-steady-pid.bin": bench_seed("PID", "steady", 0.25, max_frames=300, start=60),
        "bench-loadstep-faults.bin": bench_seed("DOLMMPC", "load_step", 0.25, max_frames=300, start=100,
                                                faults=Faults(frame_loss=0.03, corrupt=0.03)),
        **hand_seeds(),
    }
    for name, data in sorted(seeds.items()):
        (out / name).write_bytes(data)
        print(f"{out / name}: {len(data)} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
