"""A fast raw packer for one DBC frame, derived from the frame's cantools layout: the hot path of
the plant node (about 1 500 crank-tooth frames per simulated second at rated speed).

cantools packs a frame in about 10 µs (dicts, scaling, checks, bitstruct); a sender that keeps its
raw values in range by construction needs only the bit placement. :class:`RawPacker` learns each
signal's placement from cantools itself (one probe per bit of each signal, at construction), so the
DBC stays the one definition, and packs with shifts and masks on one 64-bit integer per byte order.
``tests/hil/canbus/test_packer.py`` holds it to cantools, bit for bit, over random values.
"""

from __future__ import annotations

from typing import Sequence

from cantools.database.can import Message


class PackerError(ValueError):
    """A signal whose bits are not contiguous in either byte order's view (never in a DBC)."""


class RawPacker:
    """Pack raw (unscaled) values of ``message``'s signals into its data bytes.

    ``pack(values)`` takes the raw values in the order of ``names`` (default: every signal in DBC
    order) and returns the frame's bytes; values are masked to their signal's length (two's
    complement for a signed signal), as cantools does for raw values in range."""

    def __init__(self, message: Message, names: Sequence[str] | None = None):
        self.message = message
        self.length = message.length
        self.names = tuple(names) if names is not None else tuple(s.name for s in message.signals)
        zero = {s.name: 0 for s in message.signals}
        self._le: list[tuple[int, int]] = []  # per name: (mask, shift) into the little-endian view
        self._be: list[tuple[int, int]] = []
        self._order: list[tuple[bool, int, int]] = []  # per name: (little-endian view, mask, shift)
        for name in self.names:
            sig = message.get_signal_by_name(name)
            positions_le, positions_be = [], []
            for bit in range(sig.length):
                raw = dict(zero)
                value = 1 << bit
                if sig.is_signed and bit == sig.length - 1:
                    value = -(1 << bit)
                raw[name] = value
                data = message.encode(raw, scaling=False, padding=False, strict=False)
                le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
                if le.bit_count() != 1:
                    raise PackerError(f"{message.name}.{name}: bit {bit} does not map to one data bit")
                positions_le.append(le.bit_length() - 1)
                positions_be.append(be.bit_length() - 1)
            mask = (1 << sig.length) - 1
            if positions_le == list(range(positions_le[0], positions_le[0] + sig.length)):
                self._order.append((True, mask, positions_le[0]))
            elif positions_be == list(range(positions_be[0], positions_be[0] + sig.length)):
                self._order.append((False, mask, positions_be[0]))
            else:
                raise PackerError(f"{message.name}.{name}: its bits are not contiguous in either byte order")

    def pack(self, values: Sequence[int]) -> bytes:
        le = be = 0
        for (little, mask, shift), v in zip(self._order, values):
            if little:
                le |= (v & mask) << shift
            else:
                be |= (v & mask) << shift
        n = self.length
        if be:
            le |= int.from_bytes(be.to_bytes(n, "big"), "little")
        return le.to_bytes(n, "little")


class FastEncoder:
    """Frames of one E2E-protected DBC frame from raw values, as ``FrameCodec.encode_raw`` makes
    them (the alive counter 0..14 in sequence, the CRC in byte 0), at a fraction of its cost: for a
    node that is the only sender of that frame and keeps the raw values in range by construction
    (the plant's crank teeth and cam edges)."""

    def __init__(self, message: Message, signals: Sequence[str]):
        from candb import COUNTER_MODULO, COUNTER_SIGNAL, CRC_SIGNAL
        from hil.canbus.e2e import _J1850_TABLE

        self.frame_id = message.frame_id
        self._packer = RawPacker(message, (CRC_SIGNAL, COUNTER_SIGNAL, *signals))
        self._modulo = COUNTER_MODULO
        self._table = _J1850_TABLE
        crc = 0xFF  # the CRC's state after the data ID (the frame ID, low byte then high byte)
        for byte in (self.frame_id & 0xFF, (self.frame_id >> 8) & 0xFF):
            crc = self._table[crc ^ byte]
        self._crc_after_id = crc
        self.counter = 0

    def encode(self, timestamp: float, *raw: int):
        import can

        counter = self.counter
        self.counter = (counter + 1) % self._modulo
        data = bytearray(self._packer.pack((0, counter, *raw)))
        crc, table = self._crc_after_id, self._table
        for byte in data[1:]:
            crc = table[crc ^ byte]
        data[0] = crc ^ 0xFF
        return can.Message(timestamp=timestamp, arbitration_id=self.frame_id, is_extended_id=False,
                           dlc=len(data), data=bytes(data))
