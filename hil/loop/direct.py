"""The firmware called directly as a governor of the one loop: no frames, no bus. Its crank and
cam edges go to ``dg_ecu_teeth`` (the teeth between two other events in one call, each as
``dg_ecu_tooth``) / ``dg_ecu_cam`` on the same 1 µs capture timer as a bus run's
EdgeTime, the reference to ``dg_ecu_set_reference`` at the instants the bus runs send
SpeedReference (:class:`hil.loop.cyclic.CyclicSchedule`), the boost as the bus carries it. The
reference the bus runs are compared with (0.0 r/min apart on the same seed)."""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right

from plant.params import EngineParams
from plant.scenarios import Scenario

from hil.canbus import load_database, signal_range
from hil.host.ecu import Ecu, Injection
from hil.loop.cyclic import CyclicSchedule, TelegraphSource
from hil.loop.firing import Timing, segments_in_order
from hil.loop.protocol import Command, SensorViewGovernor, Status
from hil.loop.verdict import ecu_report

TIMER_WRAP = 2**32
floor = math.floor


def _ascending(times: list[float]) -> bool:
    """Non-decreasing: a stable sort leaves the list as it is (timsort sees one run)."""
    return times == sorted(times)


class BoostSignal:
    """The boost reading as EngineSensors.BoostPressure carries it: clipped to the signal's range
    and rounded to its resolution as cantools encodes it (both from the DBC), in pascals."""

    FRAME, SIGNAL = "EngineSensors", "BoostPressure"

    def __init__(self) -> None:
        sig = load_database().get_message_by_name(self.FRAME).get_signal_by_name(self.SIGNAL)
        self.scale, self.offset = float(sig.scale), float(sig.offset)
        # what clip_to_signal and physical_to_raw look up at every call, looked up once
        self._lo, self._hi = signal_range(self.FRAME, self.SIGNAL)
        self._to_raw = sig.conversion.numeric_scaled_to_raw

    def kpa(self, p_pa: float) -> float:
        """The physical value the plant sends (the sensor saturates at the signal's range)."""
        return min(self._hi, max(self._lo, p_pa / 1e3))  # clip_to_signal

    def on_bus_pa(self, p_pa: float) -> float:
        """What the ECU gets after the bus's resolution, in pascals."""
        raw = self._to_raw(self.kpa(p_pa))  # physical_to_raw
        return (raw * self.scale + self.offset) * 1e3


class DirectFirmware(SensorViewGovernor):
    """The firmware (``dg_ecu_*``) fed the sensor view directly.

    Parameters
    ----------
    controller : str
        The law the firmware runs (the host build's selection, e.g. ``"DOLMMPC"``); it is also
        the Governor signal of the SpeedReference frames the schedule makes.
    variant : str
        The host build (:data:`hil.host.build.VARIANTS`: ``"release"``, ``"reference"``,
        ``"sanitize"``).
    """

    label = "direct"

    def __init__(self, controller: str, *, variant: str = "release"):
        self.controller = controller
        self.ecu = Ecu(controller, variant=variant)
        self.boost = BoostSignal()
        self.error: str | None = None
        self._pending: Injection | None = None
        self.schedule: CyclicSchedule | None = None
        self.timing = Timing.of_firmware(self.ecu.lib)
        self._last = self.ecu.e.last  # the firmware's last step (its struct, read in place)
        self._closed_mode, self._z2_one = self.ecu.lib.DG_MODE_CLOSED, 2**self.ecu.lib.DG_F_D

    def begin(self, eng, scenario: Scenario, params: EngineParams, t0_s: float) -> None:
        """Before the first step: take over a warm start now if it has no pre-roll, schedule SpeedReference.

        The SpeedReference frames (the scenario's telegraph) are scheduled from ``t0_s`` on.

        Parameters
        ----------
        eng : plant.engine.CylinderEngine
            The engine the loop steps (not read here).
        scenario : plant.scenarios.Scenario
            The run's scenario: its start (from rest or warm), initial fuel and telegraph.
        params : plant.params.EngineParams
            The engine's parameters (the initial fuel of a warm start).
        t0_s : float
            The first instant the firmware sees, s: the pre-roll's start (negative), or 0 (no
            pre-roll: a warm start is taken over here).
        """
        if not scenario.start_from_rest and t0_s == 0.0:  # a warm start without pre-roll: take over now
            self.takeover(scenario, params)
        self.schedule = CyclicSchedule({"SpeedReference": TelegraphSource(scenario.telegraph, self.controller)},
                                       start_s=t0_s)

    def _takeover(self, scenario: Scenario, params: EngineParams) -> None:
        """Take over the engine running on the scenario's initial fuel: closed loop from the next step."""
        self.ecu.warm_start(scenario.initial_fuel_mg(params))

    def _feed(self, seg, *, sensors: bool, control: bool) -> None:
        ecu = self.ecu
        cyclic = self.schedule.due(seg.time_s)
        teeth = seg.tooth_time_s.tolist()
        if not _ascending(teeth):  # (jitter larger than a tooth's pitch) every event sorted
            self._feed_in_order(seg, cyclic)
        else:
            # the order of segments_in_order: by time, a reference frame before a tooth at the same
            # instant, a cam edge after it; the teeth between two such events in one call
            cams = seg.cam_time_s.tolist()
            if cyclic or cams:
                others = sorted([(t, 0, sig) for t, _, sig in cyclic] + [(t, 2, None) for t in cams],
                                key=lambda e: (e[0], e[1]))
                k = 0
                for t, kind, sig in others:
                    j = bisect_left(teeth, t) if kind == 0 else bisect_right(teeth, t)
                    if j > k:
                        self._teeth(teeth[k:j])
                        k = j
                    if kind == 0:
                        ecu.set_reference(sig["TargetSpeed"], sig["RampRate"])
                    else:
                        ecu.cam(floor(t * 1e6) % TIMER_WRAP)
                teeth = teeth[k:]
            if teeth:
                self._teeth(teeth)
        ecu.check(round(seg.time_s * 1e6) % TIMER_WRAP)
        if sensors:
            ecu.set_boost(self.boost.on_bus_pa(seg.p_im_pa))

    def _teeth(self, times_s: list[float]) -> None:
        """Crank edges in time order, on the 1 us capture timer (as a bus run's EdgeTime)."""
        inj = self.ecu.teeth([floor(t * 1e6) % TIMER_WRAP for t in times_s])
        if inj is not None:
            self._pending = inj

    def _feed_in_order(self, seg, cyclic) -> None:
        """Every event of the step in time order: reference frames, teeth and cam edges."""
        ecu = self.ecu
        for t, kind, payload in segments_in_order(seg, cyclic):
            if kind == 0:
                ecu.set_reference(payload["TargetSpeed"], payload["RampRate"])
                continue
            t_us = int(math.floor(t * 1e6)) % TIMER_WRAP  # the same 1 us capture timer as the bus run
            if kind == 2:
                ecu.cam(t_us)
            else:
                self._pending = ecu.tooth(t_us) or self._pending

    def _command(self, cylinder: int, tdc_deg: float, t_soi_s: float) -> Command | None:
        inj, self._pending = self._pending, None
        if inj is None or inj.cylinder != cylinder:
            return None
        return Command(inj.cylinder, inj.soi_deg, pulse_us=inj.pulse_us, tdc_deg=tdc_deg)

    def _status(self) -> Status:
        last = self._last
        return Status(int(last.mode) == self._closed_mode, last.z2 / self._z2_one)

    def ecu_report(self) -> str | None:
        """The firmware's last mode and status word, for the verdict.

        Returns
        -------
        str
            e.g. ``"ECU mode STOPPED, faults 0x0104"`` (:func:`hil.loop.verdict.ecu_report`).
        """
        return ecu_report(self.ecu.mode, self.ecu.status)
