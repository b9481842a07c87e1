"""Encoding and decoding the bench's frames with cantools: physical or raw values in, a
``can.Message`` with its E2E header filled out; a received frame checked (structure, CRC, counter
value, the DBC's ranges) and decoded to physical values.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import can
import cantools
import numpy as np
from cantools.database.can import Database, Message, Signal

from candb import COUNTER_MODULO, COUNTER_SIGNAL, CRC_SIGNAL, E2E_SIGNALS, FRAME_LENGTH, load_database, raw_limits
from candb import is_protected as _is_protected
from hil.canbus.e2e import FrameError, Reason, e2e_crc

__all__ = ["Decoded", "FrameCodec", "FrameEncodeError"]


class FrameEncodeError(ValueError):
    """A frame cannot be encoded: unknown frame, missing or unknown signal, value out of range."""


@dataclass(frozen=True)
class Decoded:
    """A decoded frame.

    Attributes
    ----------
    name : str
        Frame name in the DBC.
    frame_id : int
        CAN ID.
    timestamp : float
        The frame's timestamp, s (python-can convention).
    signals : dict
        Physical values of the frame's signals, by DBC name and in the DBC's units, E2E
        signals excluded. Enumerations are numbers (``Governor`` 0 = DOLMMPC ...).
    counter : int or None
        The E2E alive counter, None for an unprotected frame.
    """

    name: str
    frame_id: int
    timestamp: float
    signals: dict[str, int | float]
    counter: int | None = None


@dataclass(frozen=True)
class _Frame:
    """The fields of a received frame that the checks need, taken defensively."""

    frame_id: int
    data: bytes
    timestamp: float


class FrameCodec:
    """Encode and decode the bench's frames with the DBC; one codec per sending node.

    The codec keeps one E2E alive counter per frame for the frames it sends. Decoding
    is stateless: it checks a single frame (structure, CRC, counter value, ranges);
    the sequence of counters is the business of :class:`E2EReceiver`.

    Parameters
    ----------
    db : cantools.database.can.Database, optional
        The database; default the bench's ``candb/engine.dbc`` (:func:`load_database`).
    """

    def __init__(self, db: Database | None = None) -> None:
        self.db = load_database() if db is None else db
        self._by_id: dict[int, Message] = {m.frame_id: m for m in self.db.messages if not m.is_extended_frame}
        self._by_name: dict[str, Message] = {m.name: m for m in self.db.messages}
        self._limits: dict[int, dict[str, tuple[int, int]]] = {
            m.frame_id: {s.name: raw_limits(s) for s in m.signals} for m in self._by_id.values()}
        self._counters: dict[str, int] = {}

    @property
    def names(self) -> tuple[str, ...]:
        """The frame names, in DBC order.

        Returns
        -------
        tuple of str
        """
        return tuple(self._by_name)

    def message(self, name: str) -> Message:
        """The cantools message of a frame name.

        Parameters
        ----------
        name : str
            Frame name in the DBC.

        Returns
        -------
        cantools.database.can.Message

        Raises
        ------
        FrameEncodeError
            For an unknown frame (the message lists the frames).
        """
        try:
            return self._by_name[name]
        except KeyError:
            raise FrameEncodeError(f"no frame {name!r} in the CAN database; frames: {', '.join(self._by_name)}") \
                from None

    def is_protected(self, name: str) -> bool:
        """Whether a frame carries the E2E header.

        Parameters
        ----------
        name : str
            Frame name in the DBC.

        Returns
        -------
        bool
        """
        return _is_protected(self.message(name))

    def encode(self, name: str, /, *, timestamp: float = 0.0, counter: int | None = None,
               **signals: float | int | str) -> can.Message:
        """Encode a frame from physical signal values.

        For an E2E frame the alive counter and the CRC are filled in: the counter is the
        next of this codec's counter for that frame (0, 1, ... 14, 0, ...) unless
        ``counter`` is given, after which the sequence continues from it.

        Parameters
        ----------
        name : str
            Frame name in the DBC (``"CrankTooth"`` ...).
        timestamp : float, keyword-only
            The message timestamp, s.
        counter : int, optional, keyword-only
            Force the alive counter (0..14), e.g. to inject a repeated or skipped counter.
        **signals
            Every signal of the frame but the E2E ones, by DBC name, in the DBC's units,
            rounded by cantools to the signal's resolution; enumerations also take their
            names (``Governor="PID"``).

        Returns
        -------
        can.Message
            A classic, standard-ID, 8-byte data frame.

        Raises
        ------
        FrameEncodeError
            Unknown frame, a signal missing or unknown, a value that is not a number, or a
            value outside the signal's [min, max] (the message names the signal and range).
        """
        msg = self.message(name)
        protected = _is_protected(msg)
        expected = [s.name for s in msg.signals if not (protected and s.name in E2E_SIGNALS)]
        unknown = sorted(set(signals) - set(expected))
        missing = [n for n in expected if n not in signals]
        if unknown or missing:
            parts = ([f"unknown {', '.join(unknown)}"] if unknown else []) + \
                    ([f"missing {', '.join(missing)}"] if missing else [])
            raise FrameEncodeError(f"{name}: {'; '.join(parts)} (signals: {', '.join(expected)})")
        values: dict[str, float | int] = {n: _physical_for_encode(msg, msg.get_signal_by_name(n), v)
                                          for n, v in signals.items()}
        if protected:
            if counter is None:
                counter = self._counters.get(name, 0)
            elif isinstance(counter, bool) or not isinstance(counter, numbers.Integral) \
                    or not 0 <= counter < COUNTER_MODULO:
                raise FrameEncodeError(f"{name}: counter = {counter!r} is outside its range [0, 14]")
            counter = int(counter)
            self._counters[name] = (counter + 1) % COUNTER_MODULO
            values[CRC_SIGNAL] = 0
            values[COUNTER_SIGNAL] = counter
        try:
            data = bytearray(msg.encode(values, scaling=True, padding=False, strict=True))
        except (cantools.database.EncodeError, KeyError, TypeError, ValueError) as exc:  # caught above; kept as a net
            raise FrameEncodeError(f"{name}: {exc}") from exc
        if protected:
            data[0] = e2e_crc(msg.frame_id, data)
        return can.Message(timestamp=timestamp, arbitration_id=msg.frame_id, is_extended_id=False,
                           dlc=FRAME_LENGTH, data=bytes(data))

    def encode_raw(self, name: str, /, *, timestamp: float = 0.0, **raw: int) -> can.Message:
        """Encode a frame from raw (unscaled integer) signal values with cantools.

        Without the per-signal range checks of :meth:`encode`: the fast path for a sender that
        keeps its values in range by construction (the plant's tooth edges, a 32-bit timer
        value). The E2E counter and CRC are filled in as by :meth:`encode`.

        Parameters
        ----------
        name : str
            Frame name in the DBC.
        timestamp : float
            The message's timestamp, s.
        **raw : int
            Every application signal's raw value, by signal name.

        Returns
        -------
        can.Message
        """
        msg = self.message(name)
        values: dict[str, int] = dict(raw)
        protected = _is_protected(msg)
        if protected:
            counter = self._counters.get(name, 0)
            self._counters[name] = (counter + 1) % COUNTER_MODULO
            values[CRC_SIGNAL] = 0
            values[COUNTER_SIGNAL] = counter
        data = bytearray(msg.encode(values, scaling=False, padding=False, strict=False))
        if protected:
            data[0] = e2e_crc(msg.frame_id, data)
        return can.Message(timestamp=timestamp, arbitration_id=msg.frame_id, is_extended_id=False,
                           dlc=FRAME_LENGTH, data=bytes(data))

    def decode(self, msg: can.Message) -> Decoded:
        """Decode one frame, checking everything a single frame can show.

        Parameters
        ----------
        msg : can.Message
            The received frame.

        Returns
        -------
        Decoded

        Raises
        ------
        FrameError
            With ``reason`` NOT_DATA_FRAME, UNKNOWN_ID, WRONG_LENGTH, BAD_CRC, BAD_COUNTER or
            OUT_OF_RANGE. Sequence reasons (REPEATED, WRONG_SEQUENCE) need state: see
            :class:`E2EReceiver`.
        """
        reason, detail, frame, message = self._inspect(msg)
        if reason is not Reason.OK:
            raise FrameError(reason, detail)
        assert frame is not None and message is not None
        reason, detail, decoded = self._decode_checked(frame, message)
        if decoded is None:
            raise FrameError(reason, detail)
        return decoded

    # -- shared by decode() and E2EReceiver.check(); never raise on any input

    def _inspect(self, msg: object) -> tuple[Reason, str, _Frame | None, Message | None]:
        """Structure and CRC of one frame: (reason, detail, frame, message)."""
        if not isinstance(msg, can.Message):
            return Reason.MALFORMED, f"{type(msg).__name__} is not a can.Message", None, None
        frame_id = getattr(msg, "arbitration_id", None)
        if isinstance(frame_id, bool) or not isinstance(frame_id, int):
            return Reason.UNKNOWN_ID, f"arbitration ID {frame_id!r} is not an integer", None, None
        if getattr(msg, "is_error_frame", False) or getattr(msg, "is_remote_frame", False) \
                or getattr(msg, "is_fd", False):
            return Reason.NOT_DATA_FRAME, f"0x{frame_id:X}: remote, error or FD frame", None, None
        message = None if getattr(msg, "is_extended_id", False) else self._by_id.get(frame_id)
        if message is None:
            return Reason.UNKNOWN_ID, f"0x{frame_id:X}{'x' if getattr(msg, 'is_extended_id', False) else ''} " \
                                      "is not a frame of the CAN database", None, None
        raw = getattr(msg, "data", None)
        try:
            data = bytes(raw) if raw is not None else b""
        except (TypeError, ValueError):
            return Reason.WRONG_LENGTH, f"{message.name}: data {raw!r} is not bytes", None, message
        dlc = getattr(msg, "dlc", None)
        if len(data) != FRAME_LENGTH or dlc != FRAME_LENGTH:
            return Reason.WRONG_LENGTH, f"{message.name}: DLC {dlc!r}, {len(data)} data bytes; expected 8", \
                None, message
        ts = getattr(msg, "timestamp", 0.0)
        timestamp = float(ts) if isinstance(ts, (int, float)) and not isinstance(ts, bool) else 0.0
        frame = _Frame(frame_id, data, timestamp)
        if _is_protected(message):
            crc = e2e_crc(frame_id, data)
            if data[0] != crc:
                return Reason.BAD_CRC, f"{message.name}: CRC 0x{data[0]:02X}, expected 0x{crc:02X}", frame, message
            if data[1] & 0x0F >= COUNTER_MODULO:
                return Reason.BAD_COUNTER, f"{message.name}: counter {data[1] & 0x0F} is never sent", frame, message
        return Reason.OK, "", frame, message

    def _decode_checked(self, frame: _Frame, message: Message) -> tuple[Reason, str, Decoded | None]:
        """Decode with cantools and check every raw value against the DBC's [min, max]."""
        raw = message.decode(frame.data, decode_choices=False, scaling=False)
        limits = self._limits[message.frame_id]
        for name, value in raw.items():
            lo, hi = limits[name]
            if not lo <= value <= hi:
                sig = message.get_signal_by_name(name)
                phys = _raw_to_physical(sig, value)
                return Reason.OUT_OF_RANGE, (f"{message.name}.{name} = {phys} {sig.unit or ''} is outside "
                                             f"[{sig.minimum}, {sig.maximum}]"), None
        protected = _is_protected(message)
        signals = {name: _raw_to_physical(message.get_signal_by_name(name), value)
                   for name, value in raw.items() if not (protected and name in E2E_SIGNALS)}
        counter = int(raw[COUNTER_SIGNAL]) if protected else None
        return Reason.OK, "", Decoded(message.name, message.frame_id, frame.timestamp, signals, counter)


def _raw_to_physical(sig: Signal, raw: int | float) -> int | float:
    """raw * scale + offset; for a scale 1/k (0.1, 0.125, 0.01) as raw / k, which is
    correctly rounded (7199 / 10 == 719.9, where 7199 * 0.1 == 719.9000000000001)."""
    if sig.scale < 1:
        k = round(1 / sig.scale)
        if math.isclose(k * sig.scale, 1.0, rel_tol=1e-12, abs_tol=0.0):
            return raw / k + sig.offset
    return sig.conversion.raw_to_scaled(raw, decode_choices=False)


def _physical_for_encode(message: Message, sig: Signal, value: object) -> float | int:
    """Check one physical value for encoding; the error names the signal and its range."""
    where = f"{message.name}.{sig.name}"
    if isinstance(value, str):
        choices = {str(v): k for k, v in (sig.choices or {}).items()}
        if value not in choices:
            allowed = ", ".join(choices) if choices else "none: the signal is not an enumeration"
            raise FrameEncodeError(f"{where} = {value!r} is not one of its choices ({allowed})")
        return choices[value]
    if isinstance(value, (numbers.Integral, np.bool_)):  # also bool, numpy integers and booleans
        value = int(value)
    elif isinstance(value, numbers.Real):  # also numpy floats
        value = float(value)
    else:
        raise FrameEncodeError(f"{where} = {value!r} is not a number")
    unit = f" {sig.unit}" if sig.unit else ""
    if not (sig.minimum <= value <= sig.maximum):  # also refuses NaN
        raise FrameEncodeError(f"{where} = {value}{unit} is outside its range [{sig.minimum}, {sig.maximum}]{unit}")
    return value
