"""Frame logs: Vector BLF or ASC, or ASAM MDF4 bus logging (``.mf4``), written with python-can as
the frames come, read back and decoded with the DBC (frames logged as frames, decoded later).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import can

from hil.canbus.codec import Decoded, FrameCodec
from hil.canbus.e2e import FrameError

__all__ = ["FrameLog", "read_log", "write_log"]

_LOG_SUFFIXES = (".blf", ".asc", ".mf4")
_TIME_ORIGIN_EVENT = "dieselgov bench log: time origin 0 s"


def _log_suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in _LOG_SUFFIXES:
        raise ValueError(f"log {path}: suffix {suffix!r} is not one of {', '.join(_LOG_SUFFIXES)}")
    return suffix


class FrameLog:
    """A Vector BLF or ASC log, or an ASAM MDF4 bus log, written frame by frame as a run goes.

    python-can's ``BLFWriter``/``ASCWriter``, or its ``MF4Writer`` as
    :class:`hil.canbus.mf4.BusLogWriter`, chosen by suffix: memory stays bounded however long the run.
    More than one path: every frame goes into each (e.g. a BLF and its MF4 twin).

    The BLF and ASC writers store times relative to the first event and python-can's readers only
    restore an absolute start that is a Unix time (BLF) or not at all (ASC). To keep the
    bench's timestamps (simulation seconds from 0) exactly, the log starts with a marker
    event at t = 0; frame timestamps are then stored as times since 0 and read back
    unchanged (ASC to 1 us, BLF to 1 ns). Unix-time timestamps survive the same way. An MF4
    log needs no marker: it starts at the Unix epoch and stores the timestamps as they are
    (float64 seconds; the DBC is attached; it is renamed into place when closed).

    Use as a context manager (or call :meth:`close`); ``log(msg)`` writes one frame.

    Parameters
    ----------
    path : str or Path
        ``*.blf``, ``*.asc`` or ``*.mf4`` (``path``: the first).
    *more : str or Path
        Further logs of the same frames.

    Raises
    ------
    ValueError
        For another suffix; from ``log(msg)``, for a negative or non-finite timestamp.
    """

    def __init__(self, path: str | Path, *more: str | Path) -> None:
        self.paths = tuple(Path(p) for p in (path, *more))
        self.path = self.paths[0]
        suffixes = [_log_suffix(p) for p in self.paths]
        self._writers: list[can.io.generic.MessageWriter] = []
        try:
            for p, suffix in zip(self.paths, suffixes):
                if suffix == ".mf4":
                    from hil.canbus.mf4 import BusLogWriter  # asammdf is imported only for an MF4 log

                    self._writers.append(BusLogWriter(p))
                    continue
                w = can.BLFWriter(p) if suffix == ".blf" else can.ASCWriter(p)
                self._writers.append(w)
                w.log_event(_TIME_ORIGIN_EVENT, 0.0)
        except BaseException:  # none of the logs is left behind
            made = self.paths[:len(self._writers)]
            self.close()
            for p in made:
                p.unlink(missing_ok=True)
            raise
        self.count = 0

    def __call__(self, msg: can.Message) -> None:
        if not (math.isfinite(msg.timestamp) and msg.timestamp >= 0.0):
            raise ValueError(f"log {self.path}: frame {self.count} has timestamp {msg.timestamp}; logs need t >= 0 s")
        if msg.channel is not None:  # the bench's log is of one bus: a received frame's channel name (a virtual
            # bus's "dieselgov-..." would become a number out of BLF's range) is not kept
            msg = can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, data=msg.data,
                              is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                              is_error_frame=msg.is_error_frame, dlc=msg.dlc, is_fd=msg.is_fd,
                              bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator)
        for w in self._writers:
            w.on_message_received(msg)
        self.count += 1

    def close(self) -> None:
        """Close every log (each one, even when one fails; the first failure is raised)."""
        writers, self._writers = self._writers, []
        errors = []
        for w in writers:  # every log closed, the first failure raised
            try:
                w.stop()
            except Exception as exc:
                errors.append(exc)
        if errors:
            raise errors[0]

    def __enter__(self) -> "FrameLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_log(path: str | Path, frames: Iterable[can.Message]) -> int:
    """Write frames to a Vector BLF or ASC log or an MDF4 bus log.

    See :class:`FrameLog`, which this uses.

    Parameters
    ----------
    path : str or Path
        ``*.blf``, ``*.asc`` or ``*.mf4``.
    frames : iterable of can.Message
        Frames in time order, timestamps >= 0 s.

    Returns
    -------
    int
        Number of frames written.

    Raises
    ------
    ValueError
        For another suffix or a negative or non-finite timestamp.
    """
    with FrameLog(path) as log:
        for msg in frames:
            log(msg)
        return log.count


def read_log(path: str | Path, *, codec: FrameCodec | None = None, strict: bool = True) -> list[Decoded]:
    """Read a BLF, ASC or MF4 log with ``can.LogReader`` and decode every frame with cantools.

    For an MF4 log's signals with units and conversions, see :func:`hil.canbus.mf4.decode_bus_log`.

    Each frame goes through :meth:`FrameCodec.decode` (structure, CRC, counter value,
    ranges; not the counter sequence -- feed the frames to an :class:`E2EReceiver` for
    that).

    Parameters
    ----------
    path : str or Path
        ``*.blf``, ``*.asc`` or ``*.mf4``.
    codec : FrameCodec, optional
        Default one on the bench's DBC.
    strict : bool, default True
        Raise on a frame the codec refuses; False skips it.

    Returns
    -------
    list of Decoded
        In log order, with the log's timestamps.

    Raises
    ------
    FrameError
        When ``strict`` and a frame is refused (the message gives its index in the log).
    """
    path = Path(path)
    _log_suffix(path)
    codec = FrameCodec() if codec is None else codec
    out: list[Decoded] = []
    with can.LogReader(path) as reader:
        for index, msg in enumerate(reader):
            try:
                out.append(codec.decode(msg))
            except FrameError as exc:
                if strict:
                    raise FrameError(exc.reason, f"log {path}, frame {index}: {exc.detail}") from exc
    return out
