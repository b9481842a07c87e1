"""The XCP slave's cycles per frame on the emulated e200z4.

A master's session is replayed into the PowerPC build: every XcpCmd frame enters the firmware's CAN
layer (``dg_comm_rx``, as the FlexCAN receive interrupt hands it over) and is answered there. The
session is what ``dieselgov xcp`` does: CONNECT, the seed and key of both resources, SET_MTA and
UPLOADs of a gain row, a SHORT_UPLOAD, a DOWNLOAD of a gain, a dynamic DAQ list of four entries, its
start; then the control steps with that list running (the DAQ event's own cycles), and a few
refusals (out of range, outside the segments, an unknown command; truncated frames are the unit tests').

Each frame is counted with the memory system cold (as an interrupt arriving between other software)
and without the memory system. Interrupt entry and exit (the port's IVOR4 code and the core's
exception entry) come on top of each frame, as for every interrupt (``hil.budget.isr``).

:class:`XcpMaster` is the same session as a tool attached during a replay (``hil.budget.isr``): its
commands arrive as receive interrupts inside the 120 deg windows, and the DAQ list it starts runs
at every control step.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

from hil.budget.elf import ELF
from hil.canbus import frame_id
from hil.budget.emulator import Emulator, load_timing
from hil.budget.memory import MemoryModel, load_memory
from hil.xcp.names import CalMap
from hil.xcp.seedkey import key_for



@dataclass(frozen=True)
class FrameCycles:
    command: str
    cycles: int          # with the memory system, cold
    cycles_flat: int     # without it
    answer: bytes


def _session(cm: CalMap) -> list[tuple[str, bytes]]:
    """(label, command bytes) of the master's session, the seed-dependent UNLOCKs left as None."""
    row, kp, x = cm["t1500.k"] if "t1500.k" in cm.entries else next(e for e in cm if e.name.endswith(".k")), \
        cm["cal.pid_kp"], cm["meas.x"]
    be = lambda a: struct.pack(">I", a)  # noqa: E731 (the PowerPC build is big-endian)
    daq = [cm["meas.steps"], x, cm["meas.u"], cm["meas.mode"]]  # ODTs: steps | x | u + mode
    out = [("CONNECT", b"\xff\x00"), ("GET_STATUS", b"\xfd"), ("GET_COMM_MODE_INFO", b"\xfb"),
           ("GET_SEED (CAL_PAG)", b"\xf8\x00\x01"), ("UNLOCK (CAL_PAG)", None),
           ("GET_SEED (DAQ)", b"\xf8\x00\x04"), ("UNLOCK (DAQ)", None),
           ("SET_MTA", b"\xf6\x00\x00\x00" + be(row.address)), ("UPLOAD 7", b"\xf5\x07"),
           ("SHORT_UPLOAD 4", b"\xf4\x04\x00\x00" + be(kp.address)),
           ("SET_MTA", b"\xf6\x00\x00\x00" + be(kp.address)),
           ("DOWNLOAD 4", b"\xf0\x04" + struct.pack(">i", (kp.raw_min + kp.raw_max) // 4)),
           ("FREE_DAQ", b"\xd6"), ("ALLOC_DAQ", b"\xd5\x00\x00\x01"), ("ALLOC_ODT", b"\xd4\x00\x00\x00\x03"),
           ("ALLOC_ODT_ENTRY", b"\xd3\x00\x00\x00\x00\x01"), ("ALLOC_ODT_ENTRY", b"\xd3\x00\x00\x00\x01\x01"),
           ("ALLOC_ODT_ENTRY", b"\xd3\x00\x00\x00\x02\x02")]
    for odt, entries in enumerate(([daq[0]], [daq[1]], [daq[2], daq[3]])):
        out.append(("SET_DAQ_PTR", b"\xe2\x00\x00\x00" + bytes([odt, 0])))
        for e in entries:
            out.append(("WRITE_DAQ", b"\xe1\xff" + bytes([e.size, 0]) + be(e.address)))
    out += [("SET_DAQ_LIST_MODE", b"\xe0\x00\x00\x00\x00\x00\x01\x00"), ("START_STOP_DAQ_LIST", b"\xde\x02\x00\x00"),
            ("START_STOP_SYNCH", b"\xdd\x01"),
            ("refused: DOWNLOAD out of range", b"\xf0\x04" + struct.pack(">i", -1)),
            ("refused: SHORT_UPLOAD outside", b"\xf4\x04\x00\x00" + be(0x7FFFFF00)),
            ("refused: unknown command", b"\xc0")]
    return out


class XcpMaster:
    """A calibration tool on the bus during a replay: the session of :func:`_session` (CONNECT, both
    unlocks, uploads, a download, the DAQ list of four signals at the control step started, three
    refusals), one command every ``period_us`` from the first time it is asked (a master that waits
    for each answer), then a SHORT_UPLOAD of a calibration value every ``poll_us`` (a tool polling
    what its DAQ list does not carry).

    Parameters
    ----------
    context : Path
        The generated dg_context.json the ELF was built from (the addresses).
    elf : Path
        The PowerPC ELF.
    period_us, poll_us : int
        The session's pace and the polling period (estimates of a tool's pace; 0: no polling).
    """

    def __init__(self, context: Path, elf: Path = ELF, *, period_us: int = 1000, poll_us: int = 10_000):
        if period_us <= 0 or poll_us < 0:
            raise ValueError(f"XcpMaster: period_us = {period_us} must be > 0 and poll_us = {poll_us} >= 0")
        cm = CalMap(json.loads(Path(context).read_text()), elf)
        self.session = _session(cm)
        self.poll = b"\xf4\x04\x00\x00" + struct.pack(">I", cm["cal.pid_kp"].address)
        self.cmd_id = frame_id("XcpCmd")
        self.period_us, self.poll_us = period_us, poll_us
        self.next = 0  # the session's next command
        self.t_next: int | None = None  # unwrapped us
        self.seed = b""
        self.last = ""
        self.sent: list[str] = []
        self.session_end_us: int | None = None  # (unwrapped) when the session's last command went out
        self._base = self._prev = None

    def _unwrap(self, t: int) -> int:
        if self._prev is not None and t < self._prev and self._prev - t > 2**31:
            self._base = (self._base or 0) + 2**32
        self._prev = t
        return (self._base or 0) + t

    def due(self, t_us: int):
        """The commands due by ``t_us`` (the ECU's 32-bit us timer), one at a time, each as (its time on
        that timer, its 8-byte frame): the caller hands each one's answer to :meth:`answer` before it
        takes the next (an UNLOCK's key is made from the answer to the GET_SEED before it)."""
        t = self._unwrap(t_us)
        if self.t_next is None:
            self.t_next = t
        while self.t_next <= t:
            at = self.t_next
            if self.next < len(self.session):
                label, data = self.session[self.next]
                self.next += 1
                if self.next == len(self.session):
                    self.session_end_us = at
                if data is None:  # the key of the last seed
                    data = b"\xf7\x04" + key_for(1 if "CAL_PAG" in label else 4, self.seed)
                self.t_next += self.period_us
            elif self.poll_us:
                label, data = "SHORT_UPLOAD 4 (poll)", self.poll
                self.t_next += self.poll_us
            else:
                break
            self.last = label
            self.sent.append(label)
            yield at % 2**32, data + bytes(8 - len(data))

    def answer(self, data: bytes) -> None:
        """The slave's answer to the last command (its seed, for the UNLOCK that follows)."""
        if self.last.startswith("GET_SEED"):
            self.seed = data[2:6]

    @property
    def daq_running(self) -> bool:
        """The session got as far as starting its DAQ list."""
        return "START_STOP_SYNCH" in self.sent


def measure_xcp(*, elf: Path = ELF, timing_path: Path | None = None, context: Path, select: int = 0) -> list[FrameCycles]:
    """Replay the session into the PowerPC build; cycles per frame, cold and flat. ``context``: the
    generated dg_context.json the ELF was built from."""
    from hil.host.build import load

    cm = CalMap(json.loads(Path(context).read_text()), elf)
    # where a dg_frame_t holds its data: the host build's layout is the PowerPC's (a uint32_t, then bytes)
    data_offset = load("release").ffi.offsetof("dg_frame_t", "data")
    timing = load_timing(timing_path)
    cold = Emulator(elf, timing, memory=MemoryModel(load_memory(timing_path)))
    flat = Emulator(elf, timing)
    out: list[FrameCycles] = []
    for emu in (cold, flat):
        emu.call_uncounted("dg_b_init", select, 0, 0)
    seed: bytes = b""
    xcp_cmd = frame_id("XcpCmd")
    for label, data in _session(cm):
        if data is None:  # the key of the last seed
            res = 1 if "CAL_PAG" in label else 4
            data = b"\xf7\x04" + key_for(res, seed)
        frame = data + bytes(8 - len(data))
        results = []
        for emu in (cold, flat):
            emu.write("dg_b_rx", frame)
            if emu.memory is not None:
                emu.memory.invalidate()
            emu.reset_counts()
            n = emu.call("dg_b_rx_frame", xcp_cmd)
            ans = bytes(emu.uc.mem_read(emu.symbols["dg_b_out"] + data_offset, 8)) if n else b""
            results.append((emu.total_cycles, ans))
        if label.startswith("GET_SEED"):
            seed = results[0][1][2:6]
        out.append(FrameCycles(label, results[0][0], results[1][0], results[0][1]))
    # a control step's XCP work with that list running: the first after the DOWNLOAD commits it (dg_xcp_commit
    # and dg_cal_derive), the next has nothing staged; both run dg_meas and the DAQ event
    for what in ("after a DOWNLOAD: commit and derive, dg_meas, DAQ event", "commit check, dg_meas, DAQ event"):
        step = []
        for emu in (cold, flat):
            if emu.memory is not None:
                emu.memory.invalidate()
            emu.reset_counts()
            n = emu.call("dg_comm_xcp_step", emu.symbols["dg_b_comm"], emu.symbols["dg_b_ecu"], emu.symbols["dg_b_out"], 8)
            step.append((emu.total_cycles, n))
        out.append(FrameCycles(f"control step {what} ({step[0][1]} DTOs)", step[0][0], step[1][0], b""))
    return out


def xcp_section(rows: list[FrameCycles]) -> str:
    """The report's table."""
    lines = ["## The XCP slave per frame (PowerPC build, dg_comm_rx of an XcpCmd frame)\n",
             "Cold: the memory system of hil/e200z4_timing.toml with the cache invalidated before each frame; "
             "flat: without it. Interrupt entry and exit (the IVOR4 code and the core's exception entry) come on "
             "top of each; in the budget runs \"with XCP\" these frames arrive inside the 120 deg windows.\n",
             "| frame | cycles (cold) | cycles (flat) | answer |", "| --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r.command} | {r.cycles} | {r.cycles_flat} | {r.answer[:2].hex() or '-'} |")
    worst = max(rows, key=lambda r: r.cycles)
    lines.append(f"\nWorst: {worst.command}, {worst.cycles} cycles cold ({worst.cycles_flat} flat).")
    return "\n".join(lines) + "\n"
