"""The bench's CAN layer: the DBC (``candb/engine.dbc``) through cantools, with E2E protection.

* the DBC and the facts other stages need from it are the package :mod:`candb` (below both
  ``codegen`` and ``hil``): :func:`load_database`, :func:`frame_id`, :func:`signal_range`,
  :func:`clip_to_signal`, :func:`physical_to_raw`, :func:`choice_value`, :func:`cycle_times_s`
  (the DBC's ``GenMsgCycleTime``) are re-exported here for the bench's users;
* :mod:`hil.canbus.e2e`: the CRC-8 SAE J1850 and the reasons a frame is accepted or refused;
* :mod:`hil.canbus.codec` encodes and decodes frames, filling and checking the E2E header
  (:class:`FrameCodec`);
* :mod:`hil.canbus.receiver` checks a receiving node's stream the way AUTOSAR E2E profile 1
  does -- CRC, alive counter, lost frames -- and counts every refusal by its reason
  (:class:`E2EReceiver`, one :class:`FrameVerdict` per frame);
* :mod:`hil.canbus.busload` estimates bus load (:func:`frame_bits`, :func:`bus_load_percent`,
  incrementally :class:`BusLoad`);
* :mod:`hil.canbus.logs` writes BLF/ASC/MF4 logs as the frames come (:class:`FrameLog`, or
  :func:`write_log` for frames at hand) and reads them back (:func:`read_log`);
  :mod:`hil.canbus.mf4` (imported where needed: asammdf) is the MF4 writer and decodes an MF4
  log's signals with the DBC (:func:`~hil.canbus.mf4.decode_bus_log`).

The firmware's pack/unpack C is rendered from the same DBC by :mod:`codegen.can_c`.
"""

from hil.canbus.busload import BusLoad, bus_load_percent, frame_bits
from hil.canbus.codec import Decoded, FrameCodec, FrameEncodeError
from candb import (DBC_PATH, DbcError, choice_value, clip_to_signal, cycle_times_s, frame_id, load_database,
                   physical_to_raw, signal_range)
from hil.canbus.e2e import FrameError, Reason, crc8_sae_j1850, e2e_crc
from hil.canbus.logs import FrameLog, read_log, write_log
from hil.canbus.receiver import E2EReceiver, FrameVerdict

__all__ = [
    "LOCKSTEP_INTERFACE",
    "BusLoad",
    "DBC_PATH",
    "DbcError",
    "Decoded",
    "E2EReceiver",
    "FrameCodec",
    "FrameEncodeError",
    "FrameError",
    "FrameLog",
    "FrameVerdict",
    "Reason",
    "bus_load_percent",
    "choice_value",
    "clip_to_signal",
    "crc8_sae_j1850",
    "cycle_times_s",
    "e2e_crc",
    "frame_bits",
    "frame_id",
    "load_database",
    "physical_to_raw",
    "read_log",
    "signal_range",
    "write_log",
]


LOCKSTEP_INTERFACE = "dieselgov-lockstep"


def _register_lockstep() -> None:
    """Make ``can.Bus(interface="dieselgov-lockstep")`` work without the entry point installed: the
    name goes into python-can's interface table (``BACKENDS``, imported on first use) and its set of
    valid names (``VALID_INTERFACES``, a frozenset that ``can``, ``can.interfaces`` and ``can.util``
    each bound at import, so each is rebound). Idempotent."""
    import can
    import can.interfaces
    import can.util

    can.interfaces.BACKENDS.setdefault(LOCKSTEP_INTERFACE, ("hil.canbus.lockstep", "LockstepBus"))
    if LOCKSTEP_INTERFACE not in can.util.VALID_INTERFACES:
        valid = frozenset(sorted(can.interfaces.BACKENDS))
        for module in (can, can.interfaces, can.util):
            module.VALID_INTERFACES = valid


_register_lockstep()
