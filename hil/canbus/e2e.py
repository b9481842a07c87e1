"""E2E protection of the bench's frames, in the manner of AUTOSAR E2E profile 1 (data ID mode
"both"): the CRC, the alive counter's rules and the reasons a frame is accepted or refused.

Byte 0 of every protected frame is a CRC-8 SAE J1850 (polynomial 0x1D, start value 0xFF, final
XOR 0xFF, not reflected) computed over the 16-bit data ID -- the frame's CAN ID, low byte then
high byte -- followed by frame bytes 1..7. The low nibble of byte 1 is an alive counter that
counts 0..14 and wraps to 0; 15 is never sent. This is the bench's own protocol, not a claim of
byte compatibility with a particular AUTOSAR stack. The receiving side's sequence check is
:class:`hil.canbus.receiver.E2EReceiver`.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable

from candb import FRAME_LENGTH

__all__ = ["FrameError", "Reason", "crc8_sae_j1850", "e2e_crc"]


class Reason(enum.Enum):
    """Why a frame was accepted or refused (the receiver counts refusals by these)."""

    OK = "ok"
    INITIAL = "initial"  # accepted: first frame of its ID since start/reset, any counter
    OK_SOME_LOST = "ok, some lost"  # accepted: counter jumped by 2..max_delta_counter
    NOT_DATA_FRAME = "not a classic data frame"  # remote, error or CAN FD frame
    UNKNOWN_ID = "unknown ID"  # not in the DBC, extended ID, or not for this node
    WRONG_LENGTH = "wrong length"  # DLC or data length other than 8
    BAD_CRC = "bad CRC"
    BAD_COUNTER = "invalid counter"  # counter 15, never sent
    REPEATED = "repeated counter"
    WRONG_SEQUENCE = "counter jump too large"
    OUT_OF_RANGE = "signal out of range"  # passes E2E, but a value is outside the DBC's [min, max]
    MALFORMED = "malformed frame"  # not a can.Message, or one whose attributes cannot be read

    @property
    def accepted(self) -> bool:
        """Whether a frame with this reason is accepted.

        Returns
        -------
        bool
        """
        return self in _ACCEPTED


_ACCEPTED = frozenset({Reason.OK, Reason.INITIAL, Reason.OK_SOME_LOST})


class FrameError(ValueError):
    """A frame was refused by :meth:`FrameCodec.decode`; ``reason`` says why.

    Parameters
    ----------
    reason : Reason
        The refusal reason.
    detail : str
        A human-readable explanation (frame, ID, values).
    """

    def __init__(self, reason: Reason, detail: str) -> None:
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason
        self.detail = detail


def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_J1850_TABLE = _crc8_table(0x1D)


def crc8_sae_j1850(data: bytes | bytearray | Iterable[int]) -> int:
    """CRC-8 SAE J1850: polynomial 0x1D, start value 0xFF, final XOR 0xFF, not reflected.

    The AUTOSAR "Specification of CRC Routines" check values hold, e.g.
    ``crc8_sae_j1850(b"\\x00\\x00\\x00\\x00") == 0x59`` and ``crc8_sae_j1850(b"123456789") == 0x4B``.

    Parameters
    ----------
    data : bytes-like or iterable of int
        The bytes, each 0..255.

    Returns
    -------
    int
        The CRC, 0..255.
    """
    crc = 0xFF
    for byte in bytes(data):
        crc = _J1850_TABLE[crc ^ byte]
    return crc ^ 0xFF


def e2e_crc(frame_id: int, data: bytes | bytearray) -> int:
    """The E2E CRC of a frame.

    CRC-8 SAE J1850 over the data ID (the 11-bit CAN ID, low byte then high byte) followed by
    ``data[1:8]`` (every byte but the CRC byte 0).

    Parameters
    ----------
    frame_id : int
        The standard CAN ID, 0..0x7FF, used as the 16-bit data ID.
    data : bytes-like
        The 8 frame bytes; byte 0 (the CRC itself) is ignored.

    Returns
    -------
    int
        The CRC for byte 0, 0..255.
    """
    return crc8_sae_j1850(bytes((frame_id & 0xFF, (frame_id >> 8) & 0xFF)) + bytes(data[1:FRAME_LENGTH]))
