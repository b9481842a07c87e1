"""Software in the loop over CAN: the engine model as a plant node, the generated firmware as
an ECU node, only frames of ``hil/engine.dbc`` between them (paper §IV-B, in software).

Co-simulation in lockstep on simulated time: per firing the plant sends its frames (crank
teeth, cam edge, boost, truth) stamped with their simulated instants, then waits (bounded, on
the wall clock) for the ECU's command for the cylinder whose injection comes next. A command
that is missing, refused (E2E), for another cycle, or that arrives (in simulated time, with the
configured latency and jitter) after that cylinder's start of injection is a deadline miss: the
cylinder gets no fuel that cycle, as on a real engine.

Interfaces: ``virtual`` (default; both nodes in this process, the ECU node on its own thread
behind a ``can.Notifier``), ``socketcan`` (``vcan0``; the nodes as two processes,
``dieselgov ecu`` and ``dieselgov plant``), or any other python-can interface for a real ECU.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from plant.engine import CylinderEngine
from plant.params import EngineParams, load_engine_params
from plant.scenarios import Scenario

from .ecu import Ecu
from .frames import E2EReceiver, FrameCodec
from .study import Run

TIMER_WRAP = 2**32
CONTROL_TO_SOI_DEG = 60.0  # the control point is 60 deg before TDC; SOI is soi_deg after TDC


class SilError(RuntimeError):
    """The bench cannot run as configured (e.g. the CAN interface is not available)."""


@dataclass(frozen=True)
class Effects:
    """Semi-physical effects of the bench (all default off).

    latency_s, jitter_s : transport delay of an ECU frame and its 1-sigma jitter (simulated time)
    timer_quantum_us : resolution of the edge timestamps (the ECU's capture timer)
    tooth_noise_us : extra 1-sigma noise on the edge times
    """

    latency_s: float = 0.0
    jitter_s: float = 0.0
    timer_quantum_us: int = 1
    tooth_noise_us: float = 0.0


@dataclass(frozen=True)
class Faults:
    """Fault injection (all default off).

    frame_loss : probability that any frame is lost on the bus
    corrupt : probability that a frame is delivered with one bit flipped
    command_delay_s : extra delay of every injector command (simulated time)
    missing_tooth_every, extra_tooth_every : drop / add a tooth edge every N teeth (0: never)
    cam_loss : the cam edge frames are never sent
    silence : (start_s, end_s) during which the plant's frames do not reach the bus
    """

    frame_loss: float = 0.0
    corrupt: float = 0.0
    command_delay_s: float = 0.0
    missing_tooth_every: int = 0
    extra_tooth_every: int = 0
    cam_loss: bool = False
    silence: tuple[float, float] | None = None


def open_bus(interface: str = "virtual", channel: str | None = None, **kwargs: Any) -> can.BusABC:
    """A python-can bus; a clear error where the interface is not there."""
    channel = channel if channel is not None else ("dieselgov" if interface == "virtual" else "vcan0")
    if interface == "virtual":
        kwargs.setdefault("preserve_timestamps", True)  # lockstep: frames carry their simulated instants
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (OSError, can.CanError, ImportError, ValueError, AttributeError, NotImplementedError) as exc:
        hint = ""
        if interface == "socketcan":
            hint = (
                "\n  SocketCAN needs a Linux kernel with CAN support (AF_CAN) and the interface up. To create a virtual"
                " one:\n    sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0\n"
                "  Without kernel CAN support (as in many containers), run the bench on the in-process bus:"
                " --interface virtual"
            )
        raise SilError(f"cannot open CAN interface {interface!r} channel {channel!r}: {exc}{hint}") from None


class EcuNode(can.Listener):
    """The firmware (``dg_comm_rx`` → ``dg_ecu_*``) as a CAN node."""

    def __init__(self, bus: can.BusABC, *, select: str = "DOLMMPC", effects: Effects = Effects(),
                 faults: Faults = Faults(), seed: int = 0, variant: str = "release"):
        self.bus = bus
        self.ecu = Ecu(select, variant=variant)
        self.ffi, self.lib = self.ecu.ffi, self.ecu.lib
        self.comm = self.ffi.new("dg_comm_t *")
        self.lib.dg_comm_init(self.comm)
        self.comm.governor = 1 if select == "PID" else 0
        self._out = self.ffi.new("dg_frame_t[]", self.lib.DG_COMM_TX_FRAMES)
        self.effects, self.faults = effects, faults
        self.rng = np.random.default_rng([seed, 0xECC])
        self.processed = 0
        self.lost_tx = 0
        self.sent: list[can.Message] = []
        self.cond = threading.Condition()

    def on_message_received(self, msg: can.Message) -> None:
        data = bytes(msg.data)
        n = self.lib.dg_comm_rx(self.comm, self.ecu.e, msg.arbitration_id, data, len(data), self._out)
        for i in range(n):
            f = self._out[i]
            delay = self.effects.latency_s + (self.rng.normal(0.0, self.effects.jitter_s) if self.effects.jitter_s else 0.0)
            if f.id == 0x90:
                delay += self.faults.command_delay_s
            out = can.Message(arbitration_id=f.id, data=bytes(self.ffi.buffer(f.data, f.len)), is_extended_id=False,
                              timestamp=msg.timestamp + max(0.0, delay))
            if self.faults.frame_loss and self.rng.random() < self.faults.frame_loss:
                self.lost_tx += 1  # lost on the bus
                continue
            self.sent.append(out)
            self.bus.send(out)
        with self.cond:
            self.processed += 1
            self.cond.notify_all()

    def tick(self, now_s: float) -> None:
        """The ECU's timer reaches ``now_s`` (stall detection runs)."""
        self.ecu.check(int(round(now_s * 1e6)) % TIMER_WRAP)

    def wait_processed(self, count: int, timeout_s: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: self.processed >= count, timeout=timeout_s)

    @property
    def counters(self) -> dict[str, int]:
        c = self.comm
        return {k: int(getattr(c, k)) for k in ("accepted", "lost", "bad_id", "bad_length", "bad_crc", "bad_counter",
                                                "bad_value")}


@dataclass
class SilResult:
    run: Run
    frames: list[can.Message]
    deadline_misses: int
    ecu_counters: dict[str, int]
    plant_counters: dict[str, Any]
    plant_refused: dict[str, int]
    sent_frames: int
    wall_s: float
    bus_load_pct: float = 0.0
    overspeed: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def realtime_factor(self) -> float:
        return float(self.run.t_s[-1]) / self.wall_s if self.wall_s > 0 else math.inf


class PlantNode:
    """The engine model as a CAN node: edges out, injector commands in."""

    def __init__(self, bus: can.BusABC, engine: CylinderEngine, *, effects: Effects = Effects(),
                 faults: Faults = Faults(), seed: int = 0):
        self.bus, self.eng = bus, engine
        self.codec = FrameCodec()
        self.rx = E2EReceiver(self.codec, frames=["InjectorCommand", "EcuStatus", "EcuMode"])
        self.effects, self.faults = effects, faults
        self.rng = np.random.default_rng([seed, 0xB05])
        self.tooth_count = 0
        self.teeth_seen = 0
        self.sent: list[can.Message] = []
        self.sent_count = 0
        self.corrupted: dict[int, int] = {}  # frames sent with a flipped bit, by ID
        self.lost = 0

    def _edge_us(self, t_s: float) -> int:
        e = self.effects
        t_us = t_s * 1e6 + (self.rng.normal(0.0, e.tooth_noise_us) if e.tooth_noise_us else 0.0)
        q = max(1, int(e.timer_quantum_us))
        return (int(t_us // q) * q) % TIMER_WRAP

    def frames_of(self, rec, *, sensors: bool = True) -> list[can.Message]:
        """The frames of one step (teeth and cam edges in time order; the boost reading at its end
        if ``sensors``); faults applied."""
        f, c = self.faults, self.codec
        out: list[can.Message] = []
        teeth = list(zip(rec.tooth_time_s, rec.tooth_id))
        if f.extra_tooth_every and len(teeth) > 1:
            teeth2 = []
            for k, (t, i) in enumerate(teeth):
                teeth2.append((t, i))
                if (self.teeth_seen + k) % f.extra_tooth_every == f.extra_tooth_every - 1 and k + 1 < len(teeth):
                    teeth2.append((0.5 * (t + teeth[k + 1][0]), -1))
            teeth = teeth2
        for t, i in teeth:
            self.teeth_seen += 1
            if f.missing_tooth_every and self.teeth_seen % f.missing_tooth_every == 0:
                continue
            self.tooth_count = (self.tooth_count + 1) % 256
            out.append(c.encode_raw("CrankTooth", timestamp=float(t), ToothCount=self.tooth_count,
                                    GapFlag=int(i == 0), EdgeTime=self._edge_us(float(t))))
        if not f.cam_loss:
            for t in rec.cam_time_s:
                out.append(c.encode_raw("CamEdge", timestamp=float(t), EdgeTime=self._edge_us(float(t))))
        out.sort(key=lambda m: m.timestamp)
        if sensors:
            out.append(c.encode("EngineSensors", timestamp=rec.time_s, BoostPressure=min(600.0, rec.p_im_pa / 1e3),
                                SampleTime=self._edge_us(rec.time_s)))
        return out

    def deliver(self, msgs: list[can.Message], t_s: float) -> int:
        """Put frames on the bus (faults: silence, loss, corruption); returns how many went."""
        f = self.faults
        if f.silence is not None and f.silence[0] <= t_s < f.silence[1]:
            return 0
        n = 0
        for m in msgs:
            if f.frame_loss and self.rng.random() < f.frame_loss:
                self.lost += 1
                continue
            if f.corrupt and self.rng.random() < f.corrupt:
                self.corrupted[m.arbitration_id] = self.corrupted.get(m.arbitration_id, 0) + 1
                data = bytearray(m.data)
                bit = int(self.rng.integers(0, 64))
                data[bit // 8] ^= 1 << (bit % 8)
                m = can.Message(arbitration_id=m.arbitration_id, data=bytes(data), is_extended_id=False,
                                timestamp=m.timestamp)
            self.bus.send(m)
            self.sent.append(m)
            n += 1
        self.sent_count += n
        return n


def _run_from_log(name: str, scenario: Scenario, seed: int, log: dict[str, list], eng: CylinderEngine) -> Run:
    """The per-firing log of a bench run (keys t, x, r, u, cl, z2, ld, h, pb) as a study Run."""
    arr = {k: np.asarray(v, dtype=float) for k, v in log.items()}
    nan = np.full_like(arr["t"], np.nan)
    return Run(name, scenario, seed, arr["t"], arr["x"], arr["x"], arr["r"], arr["u"], arr["u"], nan,
               arr["cl"].astype(bool), arr["z2"], nan, np.zeros_like(arr["t"]), arr["ld"], arr["h"], arr["pb"],
               {"fired": eng.counters.fired, "missed": eng.counters.missed})


def _mode_number(value) -> int:
    """EcuMode.Mode as a number (cantools may give the value-table name)."""
    if isinstance(value, (int, float)):
        return int(value)
    names = {"cranking": 0, "closed": 1, "overspeed": 2, "stopped": 3}
    return names.get(str(value).split("_")[0].lower(), names.get(str(value).lower(), 0))


def run_sil(controller: str, scenario: Scenario, seed: int, *, params: EngineParams | None = None,
            interface: str = "virtual", channel: str | None = None, effects: Effects = Effects(),
            faults: Faults = Faults(), wait_s: float = 0.5, keep_frames: bool = False) -> SilResult:
    """Both nodes in this process over a python-can bus; returns the run and the bench counters."""
    params = params if params is not None else load_engine_params()
    chan = channel if channel is not None else (f"dieselgov-{id(scenario)}-{seed}-{time.monotonic_ns()}"
                                                 if interface == "virtual" else None)
    plant_bus = open_bus(interface, chan)
    ecu_bus = open_bus(interface, chan)
    ecu = EcuNode(ecu_bus, select=controller, effects=effects, faults=faults, seed=seed)
    notifier = can.Notifier(ecu_bus, [ecu], timeout=0.05)
    eng = scenario.make_engine(params, seed=seed, record=False)
    plant = PlantNode(plant_bus, eng, effects=effects, faults=faults, seed=seed)
    if not scenario.start_from_rest:  # a warm start: the ECU takes over an engine already running
        ecu.ecu.warm_start(scenario.initial_fuel_mg(params))
    log: dict[str, list] = {k: [] for k in ("t", "x", "r", "u", "cl", "z2", "ld", "h", "pb")}
    inj_fuel = 0.0
    misses = 0
    startup_firings = 0
    in_business = False
    overspeed = False
    last_target = None
    tg = scenario.telegraph
    t_wall = time.perf_counter()
    pitch = 360.0 / params.sensors.teeth

    def send(rec, sensors: bool) -> None:
        nonlocal last_target
        target = tg.target_rpm(rec.time_s)
        if target != last_target:  # the telegraph speaks when it moves (and at the start)
            plant.deliver([plant.codec.encode("SpeedReference", timestamp=rec.time_s, TargetSpeed=target,
                                              RampRate=tg.ramp_rpm_per_s, Governor=controller)], -1.0)
            last_target = target
        expected = ecu.processed + plant.deliver(plant.frames_of(rec, sensors=sensors), rec.time_s)
        if expected > ecu.processed:
            ecu.wait_processed(expected, wait_s)
        ecu.tick(rec.time_s)

    try:
        rec = eng.step_firing()  # up to the first control point
        send(rec, True)
        while rec.time_s < scenario.duration_s and not rec.stalled:
            t_ctrl, n_ctrl = rec.time_s, rec.mean_speed_rpm
            # one tooth past the control point, still well before the next start of injection: a
            # command triggered by this tooth (its control tooth was lost) is still in time
            rec_a = eng.advance(pitch)
            if rec_a.stalled:
                break
            send(rec_a, False)
            cyl = rec_a.next_cylinder
            tdc = eng.tdc_deg(cyl)
            t_soi = t_ctrl + (CONTROL_TO_SOI_DEG + params.injector.soi_nominal_deg) / (6.0 * max(n_ctrl, 1.0))
            applied = False
            z2, mode = math.nan, 0
            while True:
                m = plant_bus.recv(timeout=0.0)
                if m is None:
                    break
                v = plant.rx.check(m)
                if v.decoded is None:
                    continue
                s = v.decoded.signals
                if v.decoded.name == "EcuStatus":
                    z2 = float(s["ObservedDisturbance"])
                elif v.decoded.name == "EcuMode":
                    mode = _mode_number(s["Mode"])
                elif v.decoded.name == "InjectorCommand" and not applied:
                    on_time = m.timestamp <= t_soi
                    same_cycle = int(s["Cylinder"]) == cyl and abs(float(s["TdcAngle"]) - tdc % 720.0) < 0.05
                    if on_time and same_cycle:
                        st = eng.inject(cyl, float(s["SOI"]), pulse_us=float(s["PulseWidth"]), tdc_deg=tdc)
                        applied = st.accepted
                        if applied:
                            inj_fuel = params.injector.fuel_mg_from_pulse(float(s["PulseWidth"]))
            if applied:
                in_business = True
            elif in_business:  # before its first command the ECU is still finding sync and phase
                misses += 1
            else:
                startup_firings += 1
            if not applied:
                inj_fuel = 0.0
            rec = eng.advance(120.0 - pitch)  # to the next control point
            if rec.stalled:
                break
            h = rec_a.h_s + rec.h_s
            x = 20.0 / (rec_a.measured_h_s + rec.measured_h_s)
            overspeed |= 20.0 / h > 1.15 * params.rated.speed_rpm
            for key, val in (("t", rec.time_s), ("x", x), ("r", float(tg.reference_rpm(rec.time_s))),
                             ("u", inj_fuel), ("cl", mode == 1), ("z2", z2), ("ld", rec.load_nm), ("h", h),
                             ("pb", rec.p_im_pa)):
                log[key].append(val)
            send(rec, True)
    finally:
        notifier.stop()
        plant_bus.shutdown()
        ecu_bus.shutdown()
    wall = time.perf_counter() - t_wall
    run = _run_from_log(f"{controller}-SIL", scenario, seed, log, eng)
    arr = {"t": run.t_s}
    frames = sorted(plant.sent + ecu.sent, key=lambda m: m.timestamp) if keep_frames else []
    from .frames import bus_load_percent

    all_frames = plant.sent + ecu.sent
    load = bus_load_percent(all_frames, float(arr["t"][-1] - arr["t"][0])) if len(arr["t"]) > 1 else 0.0
    c = eng.counters
    return SilResult(run, frames, misses, ecu.counters,
                     {"fired": c.fired, "missed": c.missed, "late": c.late, "rejected": dict(c.rejected)},
                     dict(plant.rx.refused), len(all_frames), wall, load, overspeed,
                     {"ecu_status": int(ecu.ecu.status), "ecu_mode": int(ecu.ecu.e.last.mode),
                      "startup_firings": startup_firings, "corrupted": dict(plant.corrupted),
                      "lost_plant_frames": plant.lost, "lost_ecu_frames": ecu.lost_tx,
                      "crank": {k: int(getattr(ecu.ecu.e.crank, k)) for k in ("sync_losses", "rejected", "status")}})


def run_direct(controller: str, scenario: Scenario, seed: int, *, params: EngineParams | None = None) -> Run:
    """The same firmware on the same engine, its functions called directly (no frames, no bus):
    the reference the bus run is compared with."""
    params = params if params is not None else load_engine_params()
    eng = scenario.make_engine(params, seed=seed, record=False)
    ecu = Ecu(controller)
    if not scenario.start_from_rest:
        ecu.warm_start(scenario.initial_fuel_mg(params))
    tg = scenario.telegraph
    log: dict[str, list] = {k: [] for k in ("t", "x", "r", "u", "cl", "z2", "ld", "h", "pb")}
    last_target = None
    inj_fuel = 0.0
    pitch = 360.0 / params.sensors.teeth
    pending = None

    def feed(rec) -> None:
        nonlocal last_target, pending
        target = tg.target_rpm(rec.time_s)
        if target != last_target:
            ecu.set_reference(target, tg.ramp_rpm_per_s)
            last_target = target
        edges = sorted([(float(t), 0) for t in rec.tooth_time_s] + [(float(t), 1) for t in rec.cam_time_s])
        for t, kind in edges:
            t_us = int(t * 1e6) % TIMER_WRAP  # the same 1 us capture timer as the bus run
            if kind:
                ecu.cam(t_us)
            else:
                pending = ecu.tooth(t_us) or pending
        ecu.check(int(round(rec.time_s * 1e6)) % TIMER_WRAP)

    rec = eng.step_firing()
    feed(rec)
    ecu.set_boost(round(min(600.0, rec.p_im_pa / 1e3) * 100.0) * 10.0)  # the bus's 0.01 kPa resolution
    while rec.time_s < scenario.duration_s and not rec.stalled:
        rec_a = eng.advance(pitch)
        if rec_a.stalled:
            break
        feed(rec_a)
        inj, pending = pending, None
        inj_fuel = 0.0
        if inj is not None and inj.cylinder == rec_a.next_cylinder:
            st = eng.inject(inj.cylinder, inj.soi_deg, pulse_us=inj.pulse_us, tdc_deg=eng.tdc_deg(inj.cylinder))
            if st.accepted:
                inj_fuel = params.injector.fuel_mg_from_pulse(inj.pulse_us)
        rec = eng.advance(120.0 - pitch)
        if rec.stalled:
            break
        h = rec_a.h_s + rec.h_s
        x = 20.0 / (rec_a.measured_h_s + rec.measured_h_s)
        for key, val in (("t", rec.time_s), ("x", x), ("r", float(tg.reference_rpm(rec.time_s))),
                         ("u", inj_fuel), ("cl", ecu.mode == 1), ("z2", ecu.e.last.z2 / 2**ecu.lib.DG_F_D),
                         ("ld", rec.load_nm), ("h", h), ("pb", rec.p_im_pa)):
            log[key].append(val)
        feed(rec)
        ecu.set_boost(round(min(600.0, rec.p_im_pa / 1e3) * 100.0) * 10.0)
    return _run_from_log(f"{controller}-direct", scenario, seed, log, eng)


def write_trace_csv(path, result: SilResult) -> None:
    """The per-firing trace of a bench run as CSV (the frames themselves go to a BLF/ASC log)."""
    import csv
    import io

    from .files import write_text

    r = result.run
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["time_s", "speed_rpm", "reference_rpm", "fuel_mg", "observed_disturbance_rpm_s", "closed_loop",
                "load_nm", "h_s", "boost_pa"])
    for row in zip(r.t_s, r.speed_rpm, r.ref_rpm, r.u_mg, r.z2, r.closed_loop, r.load_nm, r.h_s, r.boost_pa):
        w.writerow([f"{row[0]:.6f}", f"{row[1]:.3f}", f"{row[2]:.3f}", f"{row[3]:.3f}", f"{row[4]:.1f}", int(row[5]),
                    f"{row[6]:.1f}", f"{row[7]:.7f}", f"{row[8]:.0f}"])
    write_text(path, buf.getvalue())


def serve_ecu(interface: str, channel: str | None, *, select: str = "DOLMMPC",
              duration_s: float | None = None) -> EcuNode:
    """The ECU node alone (``dieselgov ecu``): the firmware on a bus until stopped. Its timer is
    the wall clock (for the stall check)."""
    bus = open_bus(interface, channel)
    node = EcuNode(bus, select=select)
    notifier = can.Notifier(bus, [node], timeout=0.05)
    t0 = time.monotonic()
    try:
        while duration_s is None or time.monotonic() - t0 < duration_s:
            time.sleep(0.01)
            node.tick(time.monotonic() - t0)
    except KeyboardInterrupt:
        pass
    finally:
        notifier.stop()
        bus.shutdown()
    return node


def run_plant(controller: str, scenario: Scenario, seed: int, *, params: EngineParams | None = None,
              interface: str = "socketcan", channel: str | None = "vcan0", wait_s: float = 0.2,
              effects: Effects = Effects(), faults: Faults = Faults()) -> SilResult:
    """The plant node alone (``dieselgov plant``), for an ECU on the other end of a real bus:
    another process (``dieselgov ecu``) or a real ECU that speaks ``engine.dbc``. Lockstep by
    the bus: after each step's frames the plant waits (bounded, wall clock) for the ECU's answer
    to the control tooth, which ends with its EcuMode frame. The ECU starts cold: it finds sync
    and phase on its own, and governs from its start mode."""
    params = params if params is not None else load_engine_params()
    bus = open_bus(interface, channel)
    eng = scenario.make_engine(params, seed=seed, record=False)
    plant = PlantNode(bus, eng, effects=effects, faults=faults, seed=seed)
    tg = scenario.telegraph
    pitch = 360.0 / params.sensors.teeth
    log: dict[str, list] = {k: [] for k in ("t", "x", "r", "u", "cl", "z2", "ld", "h", "pb")}
    replies: list[can.Message] = []
    received: list[can.Message] = []
    misses = startup = 0
    in_business = False
    last_target = None
    t_wall = time.perf_counter()

    def send(rec, sensors: bool, control: bool) -> None:
        nonlocal last_target
        target = tg.target_rpm(rec.time_s)
        if target != last_target:
            plant.deliver([plant.codec.encode("SpeedReference", timestamp=rec.time_s, TargetSpeed=target,
                                              RampRate=tg.ramp_rpm_per_s, Governor=controller)], -1.0)
            last_target = target
        plant.deliver(plant.frames_of(rec, sensors=sensors), rec.time_s)
        deadline = time.perf_counter() + (wait_s if control else 0.0)
        while True:
            m = bus.recv(timeout=max(0.0, deadline - time.perf_counter()))
            if m is None:
                return
            received.append(m)
            v = plant.rx.check(m)
            if v.decoded is not None:
                replies.append(m)
                if v.decoded.name == "EcuMode":
                    return

    try:
        rec = eng.step_firing()
        send(rec, True, True)
        while rec.time_s < scenario.duration_s and not rec.stalled:
            rec_a = eng.advance(pitch)
            send(rec_a, False, False)
            cyl, tdc = rec_a.next_cylinder, eng.tdc_deg(rec_a.next_cylinder)
            applied, fuel, z2, mode = False, 0.0, math.nan, 0
            for m in replies:
                d = plant.codec.decode(m)
                s = d.signals
                if d.name == "InjectorCommand" and not applied and int(s["Cylinder"]) == cyl \
                        and abs(float(s["TdcAngle"]) - tdc % 720.0) < 0.05:
                    applied = eng.inject(cyl, float(s["SOI"]), pulse_us=float(s["PulseWidth"]), tdc_deg=tdc).accepted
                    fuel = params.injector.fuel_mg_from_pulse(float(s["PulseWidth"])) if applied else 0.0
                elif d.name == "EcuStatus":
                    z2 = float(s["ObservedDisturbance"])
                elif d.name == "EcuMode":
                    mode = _mode_number(s["Mode"])
            replies.clear()
            in_business |= applied
            if not applied:
                if in_business:
                    misses += 1
                else:
                    startup += 1
            rec = eng.advance(120.0 - pitch)
            if rec.stalled:
                break
            h = rec_a.h_s + rec.h_s
            for key, val in (("t", rec.time_s), ("x", 20.0 / (rec_a.measured_h_s + rec.measured_h_s)),
                             ("r", float(tg.reference_rpm(rec.time_s))), ("u", fuel), ("cl", mode == 1), ("z2", z2),
                             ("ld", rec.load_nm), ("h", h), ("pb", rec.p_im_pa)):
                log[key].append(val)
            send(rec, True, True)
    finally:
        bus.shutdown()
    wall = time.perf_counter() - t_wall
    run = _run_from_log(f"{controller}-bus", scenario, seed, log, eng)
    arr = {"t": run.t_s}
    from .frames import bus_load_percent

    frames = plant.sent + received
    c = eng.counters
    return SilResult(run, frames, misses, {}, {"fired": c.fired, "missed": c.missed, "late": c.late},
                     dict(plant.rx.refused), len(frames), wall,
                     bus_load_percent(frames, float(arr["t"][-1] - arr["t"][0])) if arr["t"].size > 1 else 0.0,
                     False, {"startup_firings": startup})
