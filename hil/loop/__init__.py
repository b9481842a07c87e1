"""The one closed loop: the engine stepped firing by firing with a governor plugged in
(:func:`run_loop`), what the loop asks of a governor (:mod:`hil.loop.protocol`), the governors that
need no bus (:class:`FloatGovernor`, :class:`DirectFirmware`), the record (:class:`Recorder`,
:class:`Run`), its metrics (:mod:`hil.loop.metrics`) and verdict (:func:`judge`), and the transport
table (:mod:`hil.loop.transport`)."""

from hil.loop.cyclic import CyclicSchedule
from hil.loop.direct import DirectFirmware
from hil.loop.firing import LoopResult, Timing, run_loop
from hil.loop.governor import FloatGovernor
from hil.loop.protocol import Command, ControlPointGovernor, Decision, Governor, SensorViewGovernor, Status
from hil.loop.record import Recorder, Run
from hil.loop.transport import TRANSPORTS, LoopRequest, TransportError, check_governor, governors
from hil.loop.verdict import Expect, Limits, Verdict, judge

__all__ = ["CyclicSchedule", "DirectFirmware", "LoopResult", "Timing", "run_loop", "FloatGovernor", "Command",
           "ControlPointGovernor", "Decision", "Governor", "SensorViewGovernor", "Status", "Recorder", "Run",
           "TRANSPORTS", "LoopRequest", "TransportError", "check_governor", "governors", "Expect", "Limits",
           "Verdict", "judge"]
