"""The two nodes of the bench on a python-can bus: the generated firmware as the ECU node
(``dg_comm_rx`` and ``dg_comm_background`` behind the firmware's CAN layer) and the engine model
as the plant node (crank teeth, cam edges, boost and the telegraph's SpeedReference out, the ECU's
frames in, E2E-checked), with the bench's effects and faults applied on the wire.
"""

from __future__ import annotations

import math
import threading
import traceback
from typing import Any, Callable, Sequence

import can
import numpy as np

from plant.engine import CylinderEngine

from hil.canbus import LOCKSTEP_INTERFACE, BusLoad, E2EReceiver, FrameCodec, signal_range
from hil.canbus.packer import FastEncoder
from hil.host.ecu import Ecu
from hil.loop.direct import BoostSignal
from hil.sil.effects import Effects, Faults, SilError

TIMER_WRAP = 2**32
COMMAND_MAX_DELTA = 6  # counter jump the plant accepts on InjectorCommand: three steps' commands lost


def open_bus(interface: str = "virtual", channel: str | None = None, **kwargs: Any) -> can.BusABC:
    """A python-can bus; a clear error where the interface is not there.

    Parameters
    ----------
    interface : str
        A python-can interface (``virtual``, ``dieselgov-lockstep``, ``socketcan``, ...).
    channel : str, optional
        Its channel (default ``dieselgov`` in process, ``vcan0`` otherwise).
    **kwargs
        Passed to ``can.Bus``.

    Returns
    -------
    can.BusABC
        The open bus.

    Raises
    ------
    SilError
        If the interface cannot be opened (for SocketCAN, how to make ``vcan0``).
    """
    channel = channel if channel is not None else ("dieselgov" if interface in ("virtual", LOCKSTEP_INTERFACE)
                                                   else "vcan0")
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
    """The firmware (``dg_comm_rx`` → ``dg_ecu_*``) as a CAN node.

    An exception while handling a frame (or in the notifier's receive thread) kills the node: it
    is recorded in ``error`` (type and message; ``traceback`` has the full text), the node
    ignores the bus from then on, and whoever waits on it (:meth:`wait_processed`) is woken.

    ``on_input(kind, ident, data)`` sees every input the node takes, in order: ("rx", frame ID,
    data) for a received frame, ("tick", timer µs, b"") for a background tick and ("warm", 0, b"")
    for the bench's takeover of a running engine (the cycle budget replays them into the emulated
    firmware).

    Parameters
    ----------
    bus : can.BusABC
        The ECU's bus: it sends its answers there.
    select : str
        The law the firmware runs (e.g. ``"DOLMMPC"``).
    effects : Effects
        The bench's effects on the ECU's frames (latency and jitter, :mod:`hil.sil.effects`).
    faults : Faults
        The bench's faults on them (frame loss, the injector command's extra delay).
    seed : int
        Seed of the draws of the ECU's frames' jitter and loss.
    variant : str
        The host build (:data:`hil.host.build.VARIANTS`).
    on_input : callable, optional
        ``on_input(kind, ident, data)``: sees every input the node takes, as above.
    """

    def __init__(self, bus: can.BusABC, *, select: str = "DOLMMPC", effects: Effects = Effects(),
                 faults: Faults = Faults(), seed: int = 0, variant: str = "release",
                 on_input: Callable[[str, int, bytes], None] | None = None):
        self.bus = bus
        self.on_input = on_input
        self.synchronous = False  # set when attached to a lockstep bus (frames taken inside send)
        self.ecu = Ecu(select, variant=variant)
        self.ffi, self.lib = self.ecu.ffi, self.ecu.lib
        self.comm, self._out = self.ecu.comm, self.ecu._out  # the firmware's CAN layer and its answers
        self._command_id = FrameCodec().message("InjectorCommand").frame_id
        self.effects, self.faults = effects, faults
        self.rng = np.random.default_rng([seed, 0xECC])
        self.processed = 0
        self.lost_tx = 0  # lost on the bus (fault)
        self.never_arrived = 0  # infinite latency: the frame never reaches the bus
        self.load = BusLoad()  # what this node put on the bus
        self.error: str | None = None
        self.traceback: str | None = None
        self.cond = threading.Condition()
        # the firmware is one task set on one core: the receive handler (notifier thread) and the
        # background task (the caller's thread) never run at once, nor share _out while sending
        self._firmware = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        """Take one frame off the bus (python-can's ``Listener`` calls this).

        Parameters
        ----------
        msg : can.Message
            The delivered frame.
        """
        if self.error is not None:
            return  # a dead node answers nothing
        try:
            self._receive(msg)
        except Exception as exc:  # noqa: BLE001 -- any failure of the node is recorded and ends the run
            self._die(exc)
            return
        if self.synchronous:  # taken inside the sender's send: nobody waits on the count
            self.processed += 1
            return
        with self.cond:
            self.processed += 1
            self.cond.notify_all()

    def on_error(self, exc: Exception) -> None:
        """The notifier's receive thread failed (python-can calls this): the node dies with the error.

        Parameters
        ----------
        exc : Exception
            What the thread raised.
        """
        self._die(exc)

    def _die(self, exc: BaseException) -> None:
        with self.cond:
            if self.error is None:
                self.error = f"{type(exc).__name__}: {exc}"
                self.traceback = "".join(traceback.format_exception(exc))
            self.cond.notify_all()

    def _receive(self, msg: can.Message) -> None:
        data = bytes(msg.data)
        if self.on_input is not None:
            self.on_input("rx", msg.arbitration_id, data)
        with self._firmware:
            n = self.lib.dg_comm_rx(self.comm, self.ecu.e, msg.arbitration_id, data, len(data), self._out)
            self._transmit(n, msg.timestamp)

    def _transmit(self, n: int, t_s: float) -> None:
        """Put the firmware's n answers (in ``_out``), made at t_s, on the bus (effects and faults)."""
        for i in range(n):
            f = self._out[i]
            delay = self.effects.latency_s + (self.rng.normal(0.0, self.effects.jitter_s) if self.effects.jitter_s else 0.0)
            if f.id == self._command_id:
                delay += self.faults.command_delay_s
            if not math.isfinite(delay):
                self.never_arrived += 1
                continue
            out = can.Message(arbitration_id=f.id, data=bytes(self.ffi.buffer(f.data, f.len)), is_extended_id=False,
                              timestamp=t_s + max(0.0, delay))
            if self.faults.frame_loss and self.rng.random() < self.faults.frame_loss:
                self.lost_tx += 1  # lost on the bus
                continue
            self.bus.send(out)
            self.load.add(out)

    def tick(self, now_s: float) -> None:
        """The ECU's timer reaches ``now_s``: its background task runs.

        ``dg_comm_background``: the stall and reference checks, and EcuMode at its DBC cycle time and
        after a change of mode, model or fault word (the firmware's background task; the port's PIT).

        Parameters
        ----------
        now_s : float
            The time, s (simulated in process; the wall clock for ``dieselgov ecu``).
        """
        if self.error is None:
            try:
                t_us = int(round(now_s * 1e6)) % TIMER_WRAP
                if self.on_input is not None:
                    self.on_input("tick", t_us, b"")
                with self._firmware:
                    n = self.lib.dg_comm_background(self.comm, self.ecu.e, t_us, self._out)
                    self._transmit(n, now_s)
            except Exception as exc:  # noqa: BLE001 -- as in on_message_received
                self._die(exc)

    def warm_start(self, fuel_mg: float) -> None:
        """Take over an engine running on ``fuel_mg`` (between frames: the firmware is one task set).

        Parameters
        ----------
        fuel_mg : float
            The fuel the engine runs on, mg per injection.
        """
        with self._firmware:
            if self.on_input is not None:
                self.on_input("warm", 0, b"")
            self.ecu.warm_start(fuel_mg)

    def wait_processed(self, count: int, timeout_s: float) -> bool:
        """Wait until ``count`` frames are processed, the node died or the time is up.

        Parameters
        ----------
        count : int
            Frames received so far that must be processed.
        timeout_s : float
            The longest wait, wall-clock s.

        Returns
        -------
        bool
            True if they were processed, False if the node died or the time ran out.
        """
        with self.cond:
            self.cond.wait_for(lambda: self.processed >= count or self.error is not None, timeout=timeout_s)
            return self.processed >= count

    @property
    def counters(self) -> dict[str, int]:
        """The firmware CAN layer's frame counts: ``accepted``, ``lost`` (per the alive counters), ``bad_*``."""
        c = self.comm
        return {k: int(getattr(c, k)) for k in ("accepted", "lost", "bad_id", "bad_length", "bad_crc", "bad_counter",
                                                "bad_value")}


class PlantNode:
    """The plant's node: the engine's crank and cam edges and sensors as frames, the ECU's answers read.

    Parameters
    ----------
    bus : can.BusABC
        The plant's bus.
    engine : plant.engine.CylinderEngine
        The engine the loop steps.
    effects, faults : Effects, Faults
        The bench's effects and faults (:mod:`hil.sil.effects`).
    seed : int
        Seed of the faults' draws (the telegraph's frames draw from a stream of their own).
    log : callable, optional
        Sees every frame the node sends.
    """

    def __init__(self, bus: can.BusABC, engine: CylinderEngine, *, effects: Effects = Effects(),
                 faults: Faults = Faults(), seed: int = 0, log: Callable[[can.Message], None] | None = None):
        self.bus, self.eng = bus, engine
        self.codec = FrameCodec()
        # the injector driver takes a command after lost ones as the firmware takes a tooth after lost
        # ones (DG_COMM_MAX_DELTA_TOOTH): each step sends its command twice, and a command names its
        # cylinder and TDC, so a stale one is recognised by its content, not only by its counter
        self.rx = E2EReceiver(self.codec, frames=["InjectorCommand", "EcuStatus", "EcuMode"],
                              max_delta_by_frame={"InjectorCommand": COMMAND_MAX_DELTA})
        self.effects, self.faults = effects, faults
        self.rng = np.random.default_rng([seed, 0xB05])
        # the telegraph is a node of its own: its frames draw their faults from their own stream, so
        # the plant's fault realisation does not depend on the telegraph's traffic (its cycle time)
        telegraph = np.random.default_rng([seed, 0x7E1])
        self._rng_by_id = {m.frame_id: telegraph for m in self.codec.db.messages if "Telegraph" in m.senders}
        self.tooth_count = 0
        self.teeth_seen = 0
        self.load = BusLoad()  # what this node put on the bus
        self.corrupted: dict[int, int] = {}  # frames sent with a flipped bit, by ID
        self.lost = 0
        self.log = log
        db = self.codec.db
        self._silenced = frozenset(m.frame_id for m in db.messages if "Plant" in m.senders)
        self._reference_id = db.get_message_by_name("SpeedReference").frame_id
        self._boost = BoostSignal()
        self._count_modulo = int(signal_range("CrankTooth", "ToothCount", db)[1]) + 1  # ToothCount wraps
        self._exact_timer = not effects.tooth_noise_us and int(effects.timer_quantum_us) == 1
        # the hot path: the node is the only sender of its teeth and cam edges
        self._tooth = FastEncoder(db.get_message_by_name("CrankTooth"), ("ToothCount", "GapFlag", "EdgeTime"))
        self._cam = FastEncoder(db.get_message_by_name("CamEdge"), ("EdgeTime",))

    @property
    def sent_count(self) -> int:
        """The frames this node has put on the bus (since its bus load was last reset), a count."""
        return self.load.frames

    def _edge_us(self, t_s: float) -> int:
        """The edge's instant on the ECU's capture timer (its resolution, the edge noise), wrapped."""
        e = self.effects
        if self._exact_timer:
            return math.floor(t_s * 1e6) % TIMER_WRAP
        t_us = t_s * 1e6 + (self.rng.normal(0.0, e.tooth_noise_us) if e.tooth_noise_us else 0.0)
        q = max(1, int(e.timer_quantum_us))
        return (int(t_us // q) * q) % TIMER_WRAP

    def frames_of(self, rec, *, sensors: bool = True, cyclic: Sequence[tuple[float, str, dict]] = ()) -> list[can.Message]:
        """The frames of one step, faults applied.

        Teeth, cam edges and the ``cyclic`` frames due in it (from :meth:`CyclicSchedule.due`) in time
        order (a cyclic frame first at the same instant), then the boost reading at its end if ``sensors``.

        Parameters
        ----------
        rec : plant segment
            The step's edges and boost.
        sensors : bool
            Send the boost reading at its end.
        cyclic : sequence of (float, str, dict)
            The cyclic frames due in the step.

        Returns
        -------
        list of can.Message
            The frames, in time order.
        """
        f, c = self.faults, self.codec
        out: list[can.Message] = [c.encode(name, timestamp=t, **sig) for t, name, sig in cyclic]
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
            self.tooth_count = (self.tooth_count + 1) % self._count_modulo
            out.append(self._tooth.encode(float(t), self.tooth_count, int(i == 0), self._edge_us(float(t))))
        if not f.cam_loss:
            for t in rec.cam_time_s:
                if f.cam_fails_at_s is None or t < f.cam_fails_at_s:
                    out.append(self._cam.encode(float(t), self._edge_us(float(t))))
        out.sort(key=lambda m: m.timestamp)
        if sensors:
            out.append(c.encode("EngineSensors", timestamp=rec.time_s, BoostPressure=self._boost.kpa(rec.p_im_pa),
                                SampleTime=self._edge_us(rec.time_s)))
        return out

    def _silenced_at(self, m: can.Message, *, power_up: bool = False) -> bool:
        """Is the frame kept off the bus by a silence or a reference loss at its instant? With
        ``power_up`` (a pre-roll frame, t < 0) a window from 0 holds from power-up."""
        f = self.faults
        for span, hit in ((f.silence, m.arbitration_id in self._silenced),
                          (f.reference_loss, m.arbitration_id == self._reference_id)):
            if span is not None and hit:
                if power_up and span[0] <= 0.0:
                    return True
                if span[0] <= m.timestamp < span[1]:
                    return True
        return False

    def deliver(self, msgs: list[can.Message], *, faults: bool = True) -> int:
        """Put frames on the bus, the faults applied (silence of the plant's frames, loss, corruption).

        ``faults=False`` (the pre-roll before t = 0): not counted in the node's bus load and not logged,
        and no random loss or corruption; only a silence or a lost reference that starts at 0 (from
        power-up) holds for it too.

        Parameters
        ----------
        msgs : list of can.Message
            The frames.
        faults : bool
            Apply the faults.

        Returns
        -------
        int
            How many frames went on the bus.
        """
        f = self.faults
        n = 0
        if not faults:
            for m in msgs:
                if not self._silenced_at(m, power_up=True):
                    self.bus.send(m)
                    n += 1
            return n
        if not f.active:
            for m in msgs:
                self.bus.send(m)
                self.load.add(m)
                if self.log is not None:
                    self.log(m)
            return len(msgs)
        for m in msgs:
            if self._silenced_at(m):
                if m.arbitration_id == self._reference_id and f.reference_loss is not None:
                    self.lost += 1
                continue
            rng = self._rng_by_id.get(m.arbitration_id, self.rng)
            if f.frame_loss and rng.random() < f.frame_loss:
                self.lost += 1
                continue
            if f.corrupt and rng.random() < f.corrupt:
                self.corrupted[m.arbitration_id] = self.corrupted.get(m.arbitration_id, 0) + 1
                data = bytearray(m.data)
                bit = int(rng.integers(0, 64))
                data[bit // 8] ^= 1 << (bit % 8)
                m = can.Message(arbitration_id=m.arbitration_id, data=bytes(data), is_extended_id=False,
                                timestamp=m.timestamp)
            self.bus.send(m)
            self.load.add(m)
            if self.log is not None:
                self.log(m)
            n += 1
        return n
