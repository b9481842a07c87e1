"""The honest budget: a SIL run's inputs replayed into the emulated firmware the way the MPC5644A
gets them (the work split of ``firmware/port/dg_port_hw.h``), every interrupt entered through the
port layer's IVOR4 code (``dg_port_isr.S``), the memory system priced (:mod:`hil.budget.memory`),
and the worst taken over every 120 deg window of crank angle.

Per input of the recorded run:

* a crank tooth or cam edge: the eDMA puts its 24-bit capture into its RAM ring (no CPU work);
* a boost reading: the eDMA leaves the eQADC result word in RAM (no CPU work);
* a SpeedReference frame: FlexCAN's receive interrupt (the frame in the message buffer);
* a background tick: the PIT interrupt at that time;
* the control point: the control-point interrupt at the control tooth's time, which drains both
  rings through the decoder and runs the governor task. Which tooth is the control point, the
  same firmware built for the host says, fed the same edges in the same order (it must agree:
  the emulated handler counts its steps and a difference is an error); before the decoder has
  sync, the interrupt comes once per 120 deg of teeth (the eTPU's periodic compare).

Each interrupt is an event at its time with its cycles, with and without the memory system; a
window is every event from one event's time to 120 deg later (h, the control interval's time
then), and the worst window is the budget's figure. By default the instruction cache and the
flash page buffers are cold at every interrupt, whatever its source (other ECU software may have run
between any two; only the lines the port locks stay), and each interrupt pays the core's exception
entry (the timing table's ``exception_entry``; :meth:`Emulator.interrupt`).

With an XCP tool attached (``xcp``, :class:`hil.budget.xcp.XcpMaster`), its commands arrive as FlexCAN
receive interrupts at their times (the session that sets up and starts a DAQ list of four signals,
then its polling), and the DAQ list's event runs in every control step: all inside the windows.
"""

from __future__ import annotations

import numpy as np

from controllers.registry import firmware_code

from hil.budget.elf import BudgetError, build_elf
from hil.budget.emulator import Emulator
from hil.budget.memory import MemoryModel, load_memory

from hil.budget.windows import (KINDS, VEC_CAN, VEC_CRANK, VEC_PIT, Event, IsrBudget, _windows,  # noqa: F401
                                 describe, summary, worst_breakdown, worst_functions)
INTC_IACKR = 0xFFF48010
STM_CNT = 0xFFF3C004
EDMA_DADDR = {0: 0xFFF45010, 1: 0xFFF45030}  # TCD 0 (teeth), TCD 1 (cam): DADDR at +0x10
CAN_MB_RX = 0xFFFC0080
TOOTH_RING, CAM_RING = 64, 8
BOOST_PA_PER_COUNT = 250
PIT_US = 10_000  # the port's background period: well within the stall (500 ms) and reference timeouts
CAN_MB0 = 0xFFFC0080  # FlexCAN A's message buffers, 16 bytes each; the port transmits from 8 to 31
CAN_TX_MBS = range(8, 32)
# a transmitted frame's time on the bus: an 8-byte standard frame with its worst-case stuffing and the
# interframe space, 135 bits, at the DBC's 500 kbit/s
CAN_FRAME_US = 270


class _Unwrap:
    def __init__(self):
        self.last = None
        self.base = 0

    def __call__(self, t: int) -> int:
        if self.last is not None and t < self.last and self.last - t > 2**31:
            self.base += 2**32
        self.last = t
        return self.base + t


class RandomTeeth:
    """A random sequence of tooth patterns over a recorded run, seeded: each edge is dropped with
    ``drop``, followed by an extra edge half a period later with ``extra``, or moved by up to
    ``noise`` of the last period (the edges stay in time order)."""

    def __init__(self, seed: int, drop: float = 0.03, extra: float = 0.03, noise: float = 0.25, moved: float = 0.05):
        self.rng = np.random.default_rng(seed)
        self.drop, self.extra, self.noise, self.moved = drop, extra, noise, moved
        self.last = None
        self.period = 0

    def __call__(self, t: int) -> list[int]:
        r = self.rng.random()
        last, self.last = self.last, t
        if last is not None:
            self.period = (t - last) % 2**32
        if self.period <= 0 or self.period > 200_000:
            return [t]
        if r < self.drop:
            return []
        if r < self.drop + self.extra:
            return [t, (t + self.period // 2) % 2**32]
        if r < self.drop + self.extra + self.moved:
            dt = int(self.rng.uniform(-self.noise, self.noise) * self.period)
            return [(t + dt) % 2**32]
        return [t]


class _Replay:
    """One replay of recorded inputs into the emulated firmware (``emu``, its memory system ``mem`` or
    None) through the port layer, and into the same firmware built for the host (``host``), which says
    where the control points are; the ECU and its CAN layer initialised for law ``code``
    (:func:`measure_isr`)."""

    def __init__(self, emu: Emulator, mem, host, code: int, *, warm: bool, pit_us: int, scenario_name: str,
                 label: str):
        from hil.budget.replay import interval_positions
        from hil.canbus import FrameCodec

        self.emu, self.mem, self.warm, self.pit_us = emu, mem, warm, pit_us
        self.scenario_name, self.label = scenario_name, label
        self.ffi, self.lib = host.ffi, host.lib
        lib = self.lib
        self.he, self.hc = self.ffi.new("dg_ecu_t *"), self.ffi.new("dg_comm_t *")
        self.inj = self.ffi.new("dg_injection_t *")
        self.hout = self.ffi.new("dg_frame_t[]", lib.DG_COMM_TX_FRAMES)
        lib.dg_ecu_init(self.he, code)
        lib.dg_comm_init(self.hc)
        self.hc.governor = code
        sym = emu.symbols
        self.sym = sym
        self.vectors, self.tooth_ring, self.cam_ring = sym["dg_port_vectors"], sym["dg_port_tooth_ring"], \
            sym["dg_port_cam_ring"]
        self.steps_addr, self.boost_addr = sym["dg_port_steps"], sym["dg_port_adc_boost"]
        self.codec = FrameCodec()
        self.per_interval = interval_positions()  # wheel positions per 120 deg
        self.unwrap, self.edge_unwrap = _Unwrap(), _Unwrap()
        self.events: list[Event] = []
        self.hs: list[float] = []  # the 120 deg time in force at each event
        self.edge_times: list[int] = []
        self.wt = self.wc = 0  # ring write positions
        self.pending = 0
        self.boost_counts = 0
        self.t_now = 0
        self.h_now = None
        self.steps = 0
        self.next_pit = None
        self.tx_done: dict[int, int] = {}  # transmit buffer -> when FlexCAN will have sent it (unwrapped us)
        self.bus_free = 0  # when the bus is free of the frames queued so far
        self.last_tx: list[int] = []  # the transmit buffers the last interrupt queued
        self.xcp = None  # an XCP tool on the bus (hil.budget.xcp.XcpMaster), or None

    def irq(self, vector: int, t_us: int, step: bool = False) -> None:
        """One interrupt through the port layer at ``t_us``: its event (cycles, misses, stack, parts)."""
        emu, mem = self.emu, self.mem
        if mem is not None and not self.warm:
            mem.invalidate()  # every interrupt at its worst cache state: only the locked lines stay
        now = self.unwrap(t_us)
        self._transmitted(now)
        emu.write_u32(INTC_IACKR, self.vectors + 4 * vector)
        emu.write_u32(STM_CNT, t_us % 2**32)
        c0, o0, m0, p0 = emu.total_cycles, emu.cycles, mem.fetch_misses if mem else 0, dict(emu.by_part)
        f0 = dict(emu.by_function)
        emu.stack_low = emu.idle_sp
        emu.interrupt()  # the core's entry (the timing table's exception_entry), IVOR4, the handler, rfi
        self._queued(now)
        parts = {k: v - p0.get(k, 0) for k, v in emu.by_part.items() if v != p0.get(k, 0)}
        stack = max(0, emu.idle_sp - emu.stack_low)
        funcs = {k: v - f0.get(k, 0) for k, v in emu.by_function.items() if v != f0.get(k, 0)}
        self.events.append(Event(now, vector, emu.total_cycles - c0, emu.cycles - o0,
                                 (mem.fetch_misses - m0) if mem else 0, stack, parts, step, funcs))
        self.hs.append(self.h_now if self.h_now is not None else np.nan)

    def _transmitted(self, now: int) -> None:
        """FlexCAN's side: every transmit buffer whose frame has left the bus by ``now`` is inactive
        again (CODE 8), as the module leaves it after a transmission."""
        for mb, done in list(self.tx_done.items()):
            if done <= now:
                addr = CAN_MB0 + 16 * mb
                self.emu.write_u32(addr, (self.emu.read_u32(addr) & ~0x0F000000) | 0x08000000)
                del self.tx_done[mb]

    def _queued(self, now: int) -> None:
        """The frames the handler queued (CODE 12 in a buffer not yet on the bus): each leaves the
        bus :data:`CAN_FRAME_US` after the one before it."""
        self.last_tx = []
        for mb in CAN_TX_MBS:
            if mb not in self.tx_done and (self.emu.read_u32(CAN_MB0 + 16 * mb) >> 24) & 0xF == 0xC:
                self.bus_free = max(self.bus_free, now) + CAN_FRAME_US
                self.tx_done[mb] = self.bus_free
                self.last_tx.append(mb)

    def advance(self, t: int) -> None:
        """The PIT's interrupts up to time t (the ECU's timer), at its period."""
        if not self.pit_us:
            return
        if self.next_pit is None:
            self.next_pit = t
        while (t - self.next_pit) % 2**32 < 2**31:  # next_pit <= t on the wrapping timer
            self.lib.dg_comm_background(self.hc, self.he, self.next_pit, self.hout)
            self.t_now = self.next_pit
            self.irq(VEC_PIT, self.next_pit)
            self.next_pit = (self.next_pit + self.pit_us) % 2**32

    def tooth(self, t: int) -> None:
        """A crank edge at t: into the capture ring; the control point when the host firmware steps."""
        emu, lib, he = self.emu, self.lib, self.he
        self.xcp_commands(t)
        self.advance(t)
        self.edge_times.append(self.edge_unwrap(t))
        emu.write_u32(self.tooth_ring + 4 * (self.wt % TOOTH_RING), t & 0xFFFFFF)
        self.wt += 1
        emu.write_u32(EDMA_DADDR[0], self.tooth_ring + 4 * (self.wt % TOOTH_RING))
        self.pending += 1
        lib.dg_ecu_set_boost(he, self.boost_counts * BOOST_PA_PER_COUNT)
        step = bool(lib.dg_ecu_tooth(he, t, self.inj))
        self.t_now = t
        # the control point; without one (no sync, no phase, a stop) the eTPU's periodic compare
        # after 24 edges (120 deg of wheel positions and a margin for a control point the decoder
        # reports one edge late), so that the rings never overflow
        if step or self.pending >= self.per_interval + 4:
            if step:
                self.steps += 1
                self.h_now = he.crank.h_us * 1e-6 if he.crank.h_us else self.h_now
            self.irq(VEC_CRANK, t, step)
            self.pending = 0
            got = emu.read_u32(self.steps_addr)
            if got != self.steps:
                raise BudgetError(f"{self.scenario_name}{self.label}: the emulated control handler ran {got} governor "
                                  f"steps where the host firmware ran {self.steps} (at t = {t} us; decoder "
                                  f"host/emulated: {self._decoders()}): the port layer and the firmware disagree")

    def _decoders(self) -> str:
        """The host's and the emulated decoder's state, for the disagreement's error."""
        ffi, he, emu = self.ffi, self.he, self.emu
        layout = dict(ffi.typeof("dg_crank_t").fields)
        base = self.sym["dg_b_ecu"] + ffi.offsetof("dg_ecu_t", "crank")

        def emu_field(f: str) -> int:  # the emulated decoder's field (big-endian, the host's layout)
            fld = layout[f]
            return int.from_bytes(bytes(emu.uc.mem_read(base + fld.offset, ffi.sizeof(fld.type))), "big")
        return ", ".join(f"{f} {getattr(he.crank, f)}/{emu_field(f)}"
                         for f in ("edges", "tooth", "synced", "phase_known", "status", "rejected"))

    def cam(self, t: int) -> None:
        """A cam edge at t: into its capture ring (and the host decoder)."""
        self.xcp_commands(t)
        self.advance(t)
        self.emu.write_u32(self.cam_ring + 4 * (self.wc % CAM_RING), t & 0xFFFFFF)
        self.wc += 1
        self.emu.write_u32(EDMA_DADDR[1], self.cam_ring + 4 * (self.wc % CAM_RING))
        self.lib.dg_ecu_cam(self.he, t)

    def xcp_commands(self, t: int) -> None:
        """The XCP tool's commands due by t: each a FlexCAN receive interrupt, its answer read back from
        the transmit buffer the handler filled (the master's next UNLOCK needs the seed)."""
        if self.xcp is None:
            return
        for t_cmd, data in self.xcp.due(t):
            self.emu.write_u32(CAN_MB_RX + 4, self.xcp.cmd_id << 18)
            self.emu.write_u32(CAN_MB_RX + 8, int.from_bytes(data[:4], "big"))
            self.emu.write_u32(CAN_MB_RX + 12, int.from_bytes(data[4:8], "big"))
            self.irq(VEC_CAN, t_cmd)  # at its own time (the master's pace), before the input at t
            if not self.last_tx:
                raise BudgetError(f"{self.scenario_name}{self.label}: the XCP command at {t_cmd} us got no answer "
                                  f"(no transmit buffer queued; {self.emu.read_u32(self.sym['dg_port_tx_dropped'])} "
                                  "frames dropped)")
            mb = CAN_MB0 + 16 * self.last_tx[0]  # the buffer the handler queued its answer in
            self.xcp.answer(self.emu.read_u32(mb + 8).to_bytes(4, "big") + self.emu.read_u32(mb + 12).to_bytes(4, "big"))

    def tick(self, t: int) -> None:
        """The bench's background tick: the time (pit_us), or an interrupt of its own (pit_us 0)."""
        self.xcp_commands(t)
        if self.pit_us:
            self.advance(t)
        else:
            self.lib.dg_comm_background(self.hc, self.he, t, self.hout)
            self.t_now = t
            self.irq(VEC_PIT, t)

    def frame(self, fid: int, data: bytes) -> None:
        """A recorded CAN frame: the boost reading left in RAM, or a SpeedReference received by FlexCAN."""
        import can

        try:
            d = self.codec.decode(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        except ValueError:
            return  # a frame the CAN layer refuses never reaches the ECU (and a real ECU gets no edges over CAN)
        s = d.signals
        if d.name == "EngineSensors":
            self.boost_counts = min(4095, max(0, round(float(s["BoostPressure"]) * 1000 / BOOST_PA_PER_COUNT)))
            self.emu.write_u32(self.boost_addr, self.boost_counts)
        elif d.name == "SpeedReference":
            self.lib.dg_comm_rx(self.hc, self.he, fid, data, 8, self.hout)
            self.emu.write_u32(CAN_MB_RX + 4, fid << 18)
            self.emu.write_u32(CAN_MB_RX + 8, int.from_bytes(data[:4], "big"))
            self.emu.write_u32(CAN_MB_RX + 12, int.from_bytes(data[4:8], "big"))
            self.irq(VEC_CAN, self.t_now)


def measure_isr(controller: str, scenario, *, seed: int = 0, inputs=None, emulator: Emulator | None = None,
                warm: bool = False, memory: bool = True, breakdown: bool = False, timing_path=None,
                teeth=None, label: str = "", lock: bool = True, pit_us: int = PIT_US, xcp=None) -> IsrBudget:
    """Replay a scenario's recorded inputs into the emulated firmware through the port layer.

    Parameters
    ----------
    controller : str
        The firmware law (a registry name).
    scenario : Scenario
        The operating condition whose SIL run is replayed.
    seed : int
        The recorded run's seed.
    inputs : tuple, optional
        The recorded inputs (:func:`hil.budget.replay.record_inputs`), recorded here when None.
    emulator : Emulator, optional
        An emulator to reuse (its memory system, e.g. for a profile), else a new one of the ELF.
    warm, memory, breakdown : bool
        Keep the caches warm between control points (default: cold at each); price the memory system
        (``timing_path``'s, default the e200z4's); attribute the cycles to the source parts.
    timing_path : Path, optional
        Another timing file.
    teeth : callable, optional
        Maps each recorded tooth time to the edge times the capture sees (e.g. :class:`RandomTeeth`).
    label : str
        Appended to the scenario's name in errors.
    lock : bool
        Lock the port's hottest code lines in the cache (when the memory system locks any).
    pit_us : int
        The background timer's period (the port's PIT); the recorded run's ticks then only tell the
        time (the bench ticks once per plant step); 0: a background interrupt at every recorded tick.
    xcp : hil.budget.xcp.XcpMaster, optional
        An XCP tool on the bus: its commands as CAN receive interrupts at their times (from the first
        recorded tick), the DAQ list they start run at every control step.

    Returns
    -------
    IsrBudget
        The events and the 120 deg windows.

    Raises
    ------
    BudgetError
        The emulated firmware and the host firmware disagree on the governor steps.
    """
    from hil.budget.replay import record_inputs
    from hil.host.build import load

    if inputs is None:
        inputs = record_inputs(controller, scenario, seed)
    log, _, u0 = inputs  # a warm run's takeover is the log's "warm" input
    if not memory:
        mem = None
    elif emulator is not None and emulator.memory is not None:
        mem = emulator.memory  # the caller's (e.g. profiling)
    else:
        mem = MemoryModel(load_memory(timing_path))
    emu = emulator or Emulator(build_elf(), memory=mem, breakdown=breakdown)
    emu.memory = mem
    lines = locked_lines(controller, timing_path) if mem is not None and mem.cfg.icache_locked_bytes and lock else ()
    host = load("release")
    code = firmware_code(controller, host.lib)
    r = _Replay(emu, mem, host, code, warm=warm, pit_us=pit_us, scenario_name=scenario.name, label=label)
    r.xcp = xcp
    u0q = round(u0 * 2**host.lib.DG_F_U)
    emu.boot(boot_law=code, lock_lines=lines)  # from reset: the firmware sets up the chip and locks the lines
    if emu.read_u32(INTC_IACKR) & ~0x7FF != r.vectors:
        raise BudgetError(f"the start-up left the INTC's vector table base at 0x{emu.read_u32(INTC_IACKR):08X}, "
                          f"not dg_port_vectors (0x{r.vectors:08X})")
    r.boot_cycles = emu.boot_cycles
    if mem is not None and mem.profile is not None:
        mem.profile.clear()  # the profile the lock list is chosen from: the interrupts', not the start-up's
    emu.reset_counts()
    for kind, fid, data in _edges_in_time_order(log, r.codec, teeth):
        if kind == "tooth":
            r.tooth(fid)
        elif kind == "cam":
            r.cam(fid)
        elif kind == "warm":
            host.lib.dg_ecu_warm_start(r.he, u0q)
            emu.call_uncounted("dg_b_warm", u0q)
        elif kind == "tick":
            r.tick(fid)
        else:
            r.frame(fid, data)
    b = _windows(scenario.name, r.events, r.hs, r.steps, warm, np.array(r.edge_times, dtype=float), r.per_interval)
    b.boot_cycles = r.boot_cycles
    return b


_LOCKED: dict[tuple, frozenset[int]] = {}


def locked_lines(controller: str, timing_path=None) -> frozenset[int]:
    """The code lines the port locks in the cache: the most fetched in a profile of a fault-free
    run (2 s of ``steady``, cold, nothing locked), within the timing file's icache_locked_bytes
    (:meth:`MemoryModel.choose_locked`). One profile per ELF, controller and timing file."""
    from plant.scenarios import scenario

    from hil.budget.replay import record_inputs

    elf = build_elf()
    key = (str(elf), elf.stat().st_mtime_ns, controller, str(timing_path))
    if key not in _LOCKED:
        cfg = load_memory(timing_path)
        mem = MemoryModel(cfg)
        mem.profile = {}
        sc = scenario("steady", duration_s=2.0)
        measure_isr(controller, sc, inputs=record_inputs(controller, sc, 0), emulator=Emulator(elf, memory=mem),
                    timing_path=timing_path, lock=False)
        _LOCKED[key] = frozenset(mem.choose_locked(mem.profile or {}))
    return _LOCKED[key]


def _edges_in_time_order(log, codec, teeth=None) -> list[tuple[str, int, bytes]]:
    """The recorded inputs with the crank and cam frames as the capture sees their edges: ("tooth",
    t, b"") and ("cam", t, b""), in time order among themselves (a bus may have delivered them out of
    order; the eTPU timestamps each edge where it happens), at the places the log had edges; other
    inputs where they were. ``teeth`` maps each recorded tooth time to the edge times captured."""
    import can

    items: list[tuple[str, int, bytes]] = []
    slots: list[int] = []
    edges: list[tuple[int, int, str]] = []  # (unwrapped time, order, kind)
    unwrap = _Unwrap()
    for kind, fid, data in log:
        if kind == "rx":
            try:
                d = codec.decode(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            except ValueError:
                continue  # refused by the CAN layer: never reaches the ECU
            if d.name in ("CrankTooth", "CamEdge"):
                t = int(d.signals["EdgeTime"])
                times = teeth(t) if (teeth is not None and d.name == "CrankTooth") else (t,)
                for x in times:
                    slots.append(len(items))
                    items.append(("", 0, b""))
                    edges.append((unwrap(x), len(edges), "tooth" if d.name == "CrankTooth" else "cam"))
                continue
        items.append((kind, fid, data))
    for slot, (t, _, k) in zip(slots, sorted(edges)):
        items[slot] = (k, t % 2**32, b"")
    return items
