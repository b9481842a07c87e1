"""The firmware over a python-can bus as a governor of the one loop (:mod:`hil.loop.firing`).

:class:`BusGovernor` plays the plant's side of the bus: per step it puts the plant node's frames
on the bus (the telegraph's SpeedReference at the instants of :class:`hil.loop.cyclic.CyclicSchedule`),
and reads the ECU's answers: its status (EcuStatus at every control step; EcuMode from its background
task, at the DBC cycle time and after a change) and the injector command of the cylinder whose
injection comes next. A command counts if it passes the E2E check, names that
cylinder and TDC, and arrives (in simulated time, with the bench's latency and jitter) before that
cylinder's start of injection.

Where the ECU is:

- in this process (``ecu`` given, :func:`hil.sil.run.run_sil`): an :class:`hil.sil.nodes.EcuNode`
  on its own bus object; over ``virtual`` (or any interface whose frames come on a receive
  thread) behind a ``can.Notifier``, the plant waiting (bounded, wall clock) until the node has
  taken every frame; over the in-process lockstep bus (``dieselgov-lockstep``) each frame is taken
  by the node inside ``send``, nothing waits;
- on the other end of a real bus (``ecu=None``, :func:`hil.sil.run.run_plant`): another process
  or a real ECU; after each control step's frames the plant waits (bounded) for the ECU's answer,
  which ends with its EcuStatus frame (EcuMode comes when the ECU's background sends it, taken with
  the next answer); its frames' timestamps are its own clock's, so the deadline
  is the lockstep itself.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import can

from plant.params import EngineParams
from plant.scenarios import Scenario

from hil.canbus import BusLoad, FrameLog, choice_value, frame_id
from hil.loop.cyclic import CyclicSchedule, TelegraphSource
from hil.loop.firing import Timing, time_calls
from hil.loop.protocol import Command, SensorViewGovernor, Status
from hil.loop.verdict import ecu_report
from hil.sil.effects import Effects, Faults
from hil.sil.nodes import EcuNode, PlantNode

def mode_number(value) -> int:
    """EcuMode.Mode as a number (cantools may give the value-table name, resolved by the DBC's table)."""
    if isinstance(value, (int, float)):
        return int(value)
    return choice_value("EcuMode", "Mode", str(value))


class BusGovernor(SensorViewGovernor):
    """The firmware behind a bus: see the module docstring.

    Parameters
    ----------
    plant_bus : the plant node's bus
    ecu : the ECU node in this process (on its own bus), or None for an ECU elsewhere
    synchronous : the ECU node takes each frame inside ``send`` (the lockstep bus): no waiting
    wait_s : how long (wall clock) to wait for the ECU at most, per step
    frame_log : where every frame on the bus goes (None: no log)
    """


    def __init__(self, controller: str, plant_bus: can.BusABC, *, ecu: EcuNode | None, synchronous: bool = False,
                 effects: Effects = Effects(), faults: Faults = Faults(), seed: int = 0, wait_s: float = 0.5,
                 frame_log: FrameLog | None = None, label: str = "SIL",
                 close: Callable[[], None] | None = None):
        self.controller, self.bus, self.ecu = controller, plant_bus, ecu
        self.synchronous = synchronous
        self.effects, self.faults, self.seed, self.wait_s = effects, faults, seed, wait_s
        self.frame_log, self.label = frame_log, label
        self._close = close
        self.plant: PlantNode | None = None
        self.schedule: CyclicSchedule | None = None
        self.received = BusLoad()  # what the plant took off the bus from an ECU elsewhere
        self.reported = 0  # every FaultWord bit the ECU's EcuMode frames carried (bit 8 is live)
        self.last_mode: list[int] = []  # the ECU's last EcuMode (mode, fault word), from its frames
        self._z2, self._mode = math.nan, 0
        self._closed = choice_value("EcuMode", "Mode", "CLOSED")
        self._replies: list[tuple[can.Message, Any]] = []  # (frame, decoded) taken off the bus, not yet read
        self._preroll = False
        self.profile: dict[str, float] | None = None  # see run_sil(profile=)
        # (simulated time s, action): run between frames once the plant's time reaches it (an XCP
        # master's commands during the run: hil.xcp.session)
        self.actions: list[tuple[float, Callable[[], None]]] = []
        self._xcp_ids = frozenset(frame_id(n) for n in ("XcpCmd", "XcpRes"))
        # the firmware's own timing when it runs here; an ECU elsewhere: design.toml's
        self.timing = Timing.of_firmware(ecu.lib) if ecu is not None else None

    # ------------------------------------------------------------------- the protocol --
    @property
    def error(self) -> str | None:
        return self.ecu.error if self.ecu is not None else None

    def begin(self, eng, scenario: Scenario, params: EngineParams, t0_s: float) -> None:
        self.plant = PlantNode(self.bus, eng, effects=self.effects, faults=self.faults, seed=self.seed,
                               log=self.frame_log)
        self.schedule = CyclicSchedule({"SpeedReference": TelegraphSource(scenario.telegraph, self.controller)},
                                       start_s=t0_s)
        if self.profile is not None:
            time_calls(self.plant, "frames_of", self.profile, "plant node: frames encoded")
        self._preroll = t0_s < 0.0
        if not scenario.start_from_rest and not self._preroll:  # a warm start without pre-roll: take over now
            self.takeover(scenario, params)
        if self._preroll:
            self.plant.log = None  # the pre-roll's frames are not logged (a log starts at 0 s)

    def _takeover(self, scenario: Scenario, params: EngineParams) -> None:
        """The ECU in this process takes over the engine running on the scenario's initial fuel (a
        bench convenience, as a real ECU would have been running; an ECU elsewhere starts cold)."""
        if self.ecu is not None:
            self.ecu.warm_start(scenario.initial_fuel_mg(params))

    def _feed(self, seg, *, sensors: bool, control: bool) -> None:
        msgs = self.plant.frames_of(seg, sensors=sensors, cyclic=self.schedule.due(seg.time_s))
        if self._preroll:  # before t = 0 the frames go as they are (no faults), unlogged and uncounted
            early = [m for m in msgs if m.timestamp < 0.0]
            msgs = [m for m in msgs if m.timestamp >= 0.0]
            self._send(early, faults=False)
            if msgs or seg.time_s >= 0.0:
                self._end_preroll()
        if not self._preroll:
            self._send(msgs, faults=True)
        if self.ecu is not None:
            self.ecu.tick(seg.time_s)
        elif not self._preroll:
            self._await_answer(self.wait_s if control else 0.0)
        while self.actions and self.actions[0][0] <= seg.time_s and not self._preroll:
            self.actions.pop(0)[1]()

    def _send(self, msgs: list[can.Message], *, faults: bool) -> None:
        ecu = self.ecu
        if ecu is None:
            self.plant.deliver(msgs, faults=faults)
            return
        expected = ecu.processed + self.plant.deliver(msgs, faults=faults)
        if not self.synchronous and expected > ecu.processed:
            ecu.wait_processed(expected, self.wait_s)

    def _command(self, cylinder: int, tdc_deg: float, t_soi_s: float) -> Command | None:
        """The ECU's frames so far: its status, and the first command for this firing in time."""
        found = None
        for m, d in self._answers():
            s = d.signals
            if d.name == "EcuStatus":
                self._z2 = float(s["ObservedDisturbance"])
            elif d.name == "EcuMode":
                self._mode = mode_number(s["Mode"])
                self.reported |= int(s["FaultWord"])
                self.last_mode = [self._mode, int(s["FaultWord"])]
            elif d.name == "InjectorCommand" and found is None:
                # an ECU elsewhere stamps its frames with its own clock: the lockstep is its deadline
                on_time = self.ecu is None or m.timestamp <= t_soi_s
                same_cycle = int(s["Cylinder"]) == cylinder and abs(float(s["TdcAngle"]) - tdc_deg % 720.0) < 0.05
                if on_time and same_cycle:
                    found = Command(cylinder, float(s["SOI"]), pulse_us=float(s["PulseWidth"]), tdc_deg=tdc_deg)
        return found

    def _status(self) -> Status:
        return Status(self._mode == self._closed, self._z2)

    def ecu_report(self) -> str | None:
        if self.ecu is not None:
            return ecu_report(int(self.ecu.ecu.e.last.mode), self.ecu.ecu.status)
        return ecu_report(*self.last_mode) if self.last_mode else "no EcuMode frame"

    def close(self) -> None:
        try:
            if self.frame_log is not None:  # what is still on the bus (the last answers) goes into the log too
                while (m := self.bus.recv(timeout=0.0)) is not None:
                    self.frame_log(m)
        finally:
            if self._close is not None:
                self._close()

    # ---------------------------------------------------------------------- the wire --
    def _answers(self):
        """The ECU's frames taken off the bus since the last call, E2E-checked: (frame, decoded)."""
        pending, self._replies = self._replies, []
        yield from pending
        while (m := self.bus.recv(timeout=0.0)) is not None:
            self._took(m)
            if m.arbitration_id in self._xcp_ids:
                continue  # XCP: between the ECU and a master; logged and counted, not the plant's
            v = self.plant.rx.check(m)
            if v.decoded is not None:
                yield m, v.decoded

    def _took(self, m: can.Message) -> None:
        if self.ecu is None:
            self.received.add(m)
        if self.frame_log is not None and m.timestamp >= 0.0:  # the pre-roll's answers are not logged
            self.frame_log(m)

    def _await_answer(self, wait_s: float) -> None:
        """An ECU elsewhere: take its frames until its EcuStatus (the end of a step's answer) or ``wait_s``."""
        deadline = time.perf_counter() + wait_s
        while True:
            m = self.bus.recv(timeout=max(0.0, deadline - time.perf_counter()))
            if m is None:
                return
            self._took(m)
            if m.arbitration_id in self._xcp_ids:
                continue
            v = self.plant.rx.check(m)
            if v.decoded is not None:
                self._replies.append((m, v.decoded))
                if v.decoded.name == "EcuStatus":
                    return

    def _end_preroll(self) -> None:
        """The pre-roll is over (t = 0): its answers are taken off the bus unlogged (a log starts at
        0 s) and the bus load and counters start from here; answers made from t = 0 on stay. The
        mode the ECU last reported in the pre-roll stays the plant's view of it (EcuMode comes at its
        cycle time and after a change, not at every step)."""
        self._preroll = False
        self.plant.log = self.frame_log
        self._replies = []
        for m, d in self._answers():
            if m.timestamp >= 0.0:
                self._replies.append((m, d))
            elif d.name == "EcuMode":
                self._mode = mode_number(d.signals["Mode"])
                self.last_mode = [self._mode, int(d.signals["FaultWord"])]
        self.plant.load = BusLoad()
        self.received = BusLoad()
        self.reported = 0
        if self.ecu is not None:
            self.ecu.load = BusLoad()

    @property
    def load(self) -> BusLoad:
        return self.plant.load + (self.ecu.load if self.ecu is not None else self.received)

    def counters(self) -> dict[str, Any]:
        return {"refused": dict(self.plant.rx.refused)}
