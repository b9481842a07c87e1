"""The bench's CAN database: ``candb/engine.dbc`` loaded with cantools and checked against the
bench's rules, and the facts other stages read from it (frame IDs, signal ranges, choices,
cycle times) so that none of them is written twice.

Every frame is defined once, in ``candb/engine.dbc`` (DESIGN.md: "CAN frames in the DBC only").
"""

from __future__ import annotations

import functools
from pathlib import Path

import cantools
from cantools.database.can import Database, Message, Signal

__all__ = [
    "COUNTER_MODULO",
    "COUNTER_SIGNAL",
    "CRC_SIGNAL",
    "DBC_PATH",
    "DbcError",
    "E2E_SIGNALS",
    "FRAME_LENGTH",
    "choice_value",
    "cycle_times_s",
    "frame_id",
    "is_protected",
    "load_database",
    "physical_to_raw",
    "raw_limits",
    "clip_to_signal",
    "signal_range",
]

DBC_PATH = Path(__file__).resolve().with_name("engine.dbc")

FRAME_LENGTH = 8  # classic CAN, every bench frame carries 8 bytes
CRC_SIGNAL = "E2E_CRC"
COUNTER_SIGNAL = "E2E_Counter"
COUNTER_MODULO = 15  # the alive counter counts 0..14
E2E_SIGNALS = (CRC_SIGNAL, COUNTER_SIGNAL)


class DbcError(ValueError):
    """The CAN database is not a valid bench DBC (the message names the file)."""


@functools.cache
def load_database(path: str | Path = DBC_PATH) -> Database:
    """Load the bench's DBC with cantools (strict) and check the bench's rules.

    Cached per path.

    Besides cantools' strict checks (no overlapping signals, all inside the frame) every
    frame must be an 8-byte classic frame with a standard ID and a comment, every signal
    must be little-endian and carry a comment, and an E2E frame (one with an ``E2E_CRC``
    signal) must carry ``E2E_CRC`` in byte 0 and ``E2E_Counter`` (0..14) in the low nibble
    of byte 1. The bus must have a ``Baudrate`` attribute.

    Parameters
    ----------
    path : str or Path
        The DBC file; default ``candb/engine.dbc``.

    Returns
    -------
    cantools.database.can.Database

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    DbcError
        If cantools cannot load it or it breaks a bench rule; the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"CAN database {path} not found")
    try:
        db = cantools.database.load_file(path, database_format="dbc", strict=True)
    except (cantools.database.Error, ValueError, KeyError, IndexError, UnicodeDecodeError) as exc:
        raise DbcError(f"CAN database {path} is not valid: {exc}") from exc
    problems = _bench_rule_problems(db)
    if problems:
        raise DbcError(f"CAN database {path} breaks the bench's frame rules: " + "; ".join(problems))
    return db


def _bench_rule_problems(db: Database) -> list[str]:
    problems: list[str] = []
    if not db.buses or not db.buses[0].baudrate:
        problems.append('no "Baudrate" attribute')
    if not db.messages:
        problems.append("no frames")
    for m in db.messages:
        where = f"{m.name} (0x{m.frame_id:03X})"
        if m.is_extended_frame or m.frame_id > 0x7FF:
            problems.append(f"{where}: not a standard 11-bit ID")
        if m.is_fd or m.length != FRAME_LENGTH:
            problems.append(f"{where}: not an 8-byte classic frame")
        if not m.comment:
            problems.append(f"{where}: no comment")
        for s in m.signals:
            if s.byte_order != "little_endian":
                problems.append(f"{where}.{s.name}: not little-endian")
            if not s.comment:
                problems.append(f"{where}.{s.name}: no comment")
            if s.minimum is None or s.maximum is None:
                problems.append(f"{where}.{s.name}: no [min|max]")
        names = {s.name for s in m.signals}
        if CRC_SIGNAL in names or COUNTER_SIGNAL in names:
            crc, ctr = (m.get_signal_by_name(n) if n in names else None for n in E2E_SIGNALS)
            if crc is None or (crc.start, crc.length, crc.is_signed, crc.scale, crc.offset) != (0, 8, False, 1, 0):
                problems.append(f"{where}: {CRC_SIGNAL} must be the unsigned byte 0")
            if ctr is None or (ctr.start, ctr.length, ctr.is_signed, ctr.scale, ctr.offset) != (8, 4, False, 1, 0) \
                    or (ctr.minimum, ctr.maximum) != (0, COUNTER_MODULO - 1):
                problems.append(f"{where}: {COUNTER_SIGNAL} must be the low nibble of byte 1, range 0..14")
    return problems


def raw_limits(sig: Signal) -> tuple[int, int]:
    """The DBC's [min, max] of a signal as raw integers.

    Exact where float scaling is not (7199 * 0.1 > 719.9).

    Parameters
    ----------
    sig : cantools.database.can.Signal
        A signal of a loaded database (its [min|max] checked on load).

    Returns
    -------
    (int, int)
        The raw low and high limit, low first.
    """
    assert sig.minimum is not None and sig.maximum is not None  # checked on load
    lo = round((sig.minimum - sig.offset) / sig.scale)
    hi = round((sig.maximum - sig.offset) / sig.scale)
    return (lo, hi) if lo <= hi else (hi, lo)


def is_protected(message: Message) -> bool:
    """Whether a frame carries the E2E header.

    Parameters
    ----------
    message : cantools.database.can.Message
        A frame of a loaded database.

    Returns
    -------
    bool
        True if it has an ``E2E_CRC`` signal.
    """
    return any(s.name == CRC_SIGNAL for s in message.signals)


def cycle_times_s(db: Database | None = None) -> dict[str, float]:
    """The cycle time of every frame the DBC gives one, in seconds.

    ``GenMsgCycleTime`` > 0, read by cantools as ``Message.cycle_time`` in ms.

    Parameters
    ----------
    db : cantools.database.can.Database, optional
        Default the bench's DBC.

    Returns
    -------
    dict of str to float
        Seconds by frame name.
    """
    db = load_database() if db is None else db
    return {m.name: m.cycle_time / 1000.0 for m in db.messages if m.cycle_time}


def choice_value(frame: str, signal: str, label: str, db: Database | None = None) -> int:
    """The raw value of a signal's named choice in the DBC (e.g. SpeedReference.Governor "PID").

    Parameters
    ----------
    frame, signal, label : str
        Frame and signal names and the choice's name in the DBC.
    db : cantools.database.can.Database, optional
        Default the bench's DBC.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        If the signal has no such choice.
    KeyError
        For an unknown frame or signal.
    """
    db = load_database() if db is None else db
    sig = db.get_message_by_name(frame).get_signal_by_name(signal)
    for value, name in (sig.choices or {}).items():
        if str(name) == label:
            return int(value)
    raise ValueError(f"{frame}.{signal} has no choice {label!r} in the CAN database")


def frame_id(frame: str, db: Database | None = None) -> int:
    """The CAN ID of a frame in the DBC (e.g. ``frame_id("InjectorCommand") == 0x90``).

    Parameters
    ----------
    frame : str
        Frame name in the DBC.
    db : cantools.database.can.Database, optional
        Default the bench's DBC.

    Returns
    -------
    int

    Raises
    ------
    KeyError
        For an unknown frame (the message names it).
    """
    return _message(frame, db).frame_id


def signal_range(frame: str, signal: str, db: Database | None = None) -> tuple[float, float]:
    """A signal's physical [min, max] in the DBC, in the DBC's unit.

    E.g. ``signal_range("EngineSensors", "BoostPressure") == (0.0, 600.0)`` kPa.

    Parameters
    ----------
    frame, signal : str
        Frame and signal names in the DBC.
    db : cantools.database.can.Database, optional
        Default the bench's DBC (the answer is then cached).

    Returns
    -------
    (float, float)

    Raises
    ------
    KeyError
        For an unknown frame or signal (the message names them).
    """
    if db is None:
        return _default_signal_range(frame, signal)
    return _signal_range(_message(frame, db), signal)


def clip_to_signal(frame: str, signal: str, value: float, db: Database | None = None) -> float:
    """``value`` clipped into the signal's DBC range.

    What a sender puts on the bus for a measurement beyond what the frame can carry (e.g. a
    boost pressure above 600 kPa).

    Parameters
    ----------
    frame, signal : str
        Frame and signal names in the DBC.
    value : float
        Physical value, in the DBC's unit.
    db : cantools.database.can.Database, optional
        Default the bench's DBC.

    Returns
    -------
    float
    """
    lo, hi = signal_range(frame, signal, db)
    return min(hi, max(lo, value))


def physical_to_raw(frame: str, signal: str, value: float, db: Database | None = None) -> int | float:
    """The raw value cantools puts on the bus for a physical ``value`` of a signal.

    cantools' own rounding, ``round((value - offset) / scale)``, with no range check: for a
    sender that bypasses the codec, e.g. the direct-firmware loop handing the ECU what the bus
    would carry. Combine with :func:`clip_to_signal` for a value that may lie outside the
    DBC's range.

    Parameters
    ----------
    frame, signal : str
        Frame and signal names in the DBC.
    value : float
        Physical value, in the DBC's unit.
    db : cantools.database.can.Database, optional
        Default the bench's DBC.

    Returns
    -------
    int or float
    """
    return _message(frame, db).get_signal_by_name(signal).conversion.numeric_scaled_to_raw(value)


@functools.cache
def _default_signal_range(frame: str, signal: str) -> tuple[float, float]:
    return _signal_range(_message(frame, None), signal)


def _signal_range(message: Message, signal: str) -> tuple[float, float]:
    try:
        sig = message.get_signal_by_name(signal)
    except KeyError:
        raise KeyError(f"frame {message.name} has no signal {signal!r} in the CAN database") from None
    assert sig.minimum is not None and sig.maximum is not None  # checked on load
    return float(sig.minimum), float(sig.maximum)


def _message(frame: str, db: Database | None) -> Message:
    db = load_database() if db is None else db
    try:
        return db.get_message_by_name(frame)
    except KeyError:
        raise KeyError(f"no frame {frame!r} in the CAN database") from None
