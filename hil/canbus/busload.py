"""Bus load of the bench's frames: bits per classic CAN frame (worst-case or no stuffing), the
load of a set of frames, and a running count as frames are sent.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Literal

import can

from candb import load_database

__all__ = ["BusLoad", "bus_load_percent", "frame_bits"]

_BITS: dict = {}  # frame_bits by (dlc, extended, remote, error, fd) and stuffing: what it depends on
_ERROR_FRAME_BITS = {"worst": 6 + 6 + 8 + 3, "none": 6 + 8 + 3}  # flag (+ superposed flags), delimiter, IFS


def frame_bits(msg: can.Message, *, stuffing: Literal["worst", "none"] = "worst") -> int:
    """Bits a classic CAN frame occupies on the bus, interframe space included.

    A data or remote frame with ``n`` data bytes (remote: 0) has ``g + 8n`` bits that
    are subject to bit stuffing (SOF up to the CRC; ``g = 34`` for a standard ID, 54 for
    an extended one) and 13 that are not (CRC delimiter, ACK slot and delimiter, 7-bit
    EOF, 3-bit interframe space). ``stuffing="none"`` counts ``g + 8n + 13``: 111 bits
    for an 8-byte standard frame (108 for the frame + 3 interframe). ``stuffing="worst"``
    adds the worst-case ``floor((g + 8n - 1) / 4)`` stuff bits (Davis, Burns, Bril and
    Lukkien, "Controller Area Network (CAN) schedulability analysis: refuted, revisited
    and revised", 2007): 135 bits for an 8-byte standard frame. An error frame counts as
    its flag, delimiter and interframe space (17 bits, 23 with superposed flags).

    Parameters
    ----------
    msg : can.Message
        A classic CAN frame.
    stuffing : {"worst", "none"}
        Stuff-bit assumption.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        For a CAN FD frame or an unknown ``stuffing``.
    """
    if stuffing not in ("worst", "none"):
        raise ValueError(f"stuffing = {stuffing!r} must be 'worst' or 'none'")
    if msg.is_fd:
        raise ValueError("frame_bits counts classic CAN frames only, not CAN FD")
    if msg.is_error_frame:
        return _ERROR_FRAME_BITS[stuffing]
    n = 0 if msg.is_remote_frame else min(msg.dlc, 8)
    stuffed = (54 if msg.is_extended_id else 34) + 8 * n
    return stuffed + 13 + ((stuffed - 1) // 4 if stuffing == "worst" else 0)


def bus_load_percent(frames: Iterable[can.Message], span_s: float, *, bitrate_bps: int | None = None,
                     stuffing: Literal["worst", "none"] = "worst") -> float:
    """Bus load of a set of frames sent within a time span, in % of the bit rate.

    Parameters
    ----------
    frames : iterable of can.Message
        The frames sent in the span.
    span_s : float
        The span, s (> 0).
    bitrate_bps : int, optional
        Bit rate, bit/s; default the DBC's ``Baudrate`` (500 kbit/s).
    stuffing : {"worst", "none"}
        Stuff-bit assumption, see :func:`frame_bits`.

    Returns
    -------
    float
        Load in % (may exceed 100 when the frames could not fit).
    """
    if not (span_s > 0 and math.isfinite(span_s)):
        raise ValueError(f"span_s = {span_s} must be a positive finite number of seconds")
    rate = load_database().buses[0].baudrate if bitrate_bps is None else bitrate_bps
    if not rate or rate <= 0:
        raise ValueError(f"bitrate_bps = {rate} must be positive")
    bits = sum(frame_bits(m, stuffing=stuffing) for m in frames)
    return _load_percent(bits, span_s, rate)


def _load_percent(bits: int, span_s: float, rate: int | None) -> float:
    if not (span_s > 0 and math.isfinite(span_s)):
        raise ValueError(f"span_s = {span_s} must be a positive finite number of seconds")
    if not rate or rate <= 0:
        raise ValueError(f"bitrate_bps = {rate} must be positive")
    return 100.0 * bits / (rate * span_s)


class BusLoad:
    """Frames and bits put on the bus, counted as they go (no list of frames is kept).

    ``add(msg)`` per frame; :meth:`percent` gives what :func:`bus_load_percent` gives for the
    same frames. Not thread-safe: one counter per sending thread, summed with ``+``.

    Parameters
    ----------
    stuffing : {"worst", "none"}
        Bit stuffing counted at its worst case (default) or not at all (:func:`frame_bits`).
    """

    def __init__(self, *, stuffing: Literal["worst", "none"] = "worst") -> None:
        self.stuffing = stuffing
        self.frames = 0
        self.bits = 0

    def add(self, msg: can.Message) -> None:
        """Count one frame's bits on the wire.

        Parameters
        ----------
        msg : can.Message
            The frame (its DLC, ID kind, remote/error/FD flags set its length).
        """
        self.frames += 1
        key = (msg.dlc, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.is_fd)
        bits = _BITS.get((key, self.stuffing))
        if bits is None:
            bits = _BITS[(key, self.stuffing)] = frame_bits(msg, stuffing=self.stuffing)
        self.bits += bits

    def __add__(self, other: "BusLoad") -> "BusLoad":
        out = BusLoad(stuffing=self.stuffing)
        out.frames, out.bits = self.frames + other.frames, self.bits + other.bits
        return out

    def percent(self, span_s: float, *, bitrate_bps: int | None = None) -> float:
        """Load in % of the bit rate over ``span_s``.

        Parameters
        ----------
        span_s : float
            The time the counted frames took, s.
        bitrate_bps : int, optional
            Default the DBC's ``Baudrate``.

        Returns
        -------
        float
        """
        return _load_percent(self.bits, span_s, load_database().buses[0].baudrate if bitrate_bps is None
                             else bitrate_bps)
