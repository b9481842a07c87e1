"""The bus log as ASAM MDF4 bus logging: python-can's MF4 writer for the bench
(:class:`BusLogWriter`, what :class:`hil.canbus.FrameLog` and :func:`hil.canbus.write_log` use for
a ``*.mf4`` path), decoded with asammdf's ``extract_bus_logging`` and the DBC
(:func:`decode_bus_log`). Imported only where an MF4 log is written or read (asammdf is heavy).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from asammdf import MDF
from can.io.mf4 import MF4Writer

from candb import DBC_PATH
from hil.files import _temp_name
from hil.mdf import SIMULATED_START, Measured, check_target, measured

__all__ = ["BusLogWriter", "decode_bus_log"]


class _Batched:
    """An asammdf MDF whose ``extend`` copies single records into a buffer per channel group
    (``size`` records, allocated once) and passes each buffer on when it is full."""

    def __init__(self, mdf, size: int):
        if size < 1:
            raise ValueError(f"batch = {size}: at least 1 frame")
        self._mdf, self._size = mdf, size
        self._buffers: dict[int, list] = {}  # group -> [times, records, count]

    def extend(self, index: int, signals) -> None:
        (t, _), (record, _) = signals
        buf = self._buffers.get(index)
        if buf is None:
            buf = self._buffers[index] = [np.empty(self._size, np.float64), np.empty(self._size, record.dtype), 0]
        n = buf[2]
        buf[0][n], buf[1][n] = t[0], record[0]
        buf[2] = n + 1
        if n + 1 == self._size:
            self._flush(index)

    def _flush(self, index: int) -> None:
        times, records, n = self._buffers[index]
        if n:
            self._mdf.extend(index, [(times[:n], None), (records[:n], None)])
            self._buffers[index][2] = 0

    def flush(self) -> None:
        for index in sorted(self._buffers):
            self._flush(index)

    def __getattr__(self, name):
        return getattr(self._mdf, name)


class BusLogWriter(MF4Writer):
    """python-can's ``MF4Writer`` (ASAM MDF 4.10 bus logging: CAN_DataFrame, CAN_ErrorFrame and
    CAN_RemoteFrame groups, packed by python-can), with the DBC attached and three changes:

    * **simulated time**: python-can's writer stores every timestamp minus its creation time
      (a Unix time) and writes that time as the file's start. The bench's timestamps are
      simulation seconds from 0, so here the start is :data:`SIMULATED_START` and the times are
      stored as they are (asammdf, python-can's reader and :func:`decode_bus_log` give them back).
    * **batched**: python-can hands asammdf every frame on its own (``MDF.extend``, about 100 us
      a frame with asammdf 8.8, one data block each); here the records it packs are copied into
      a buffer of ``batch`` records and handed on when it is full (about 10 us a frame). Memory
      is bounded: the buffers while the frames come (about 1 MB), and when the file is saved
      asammdf's write fragment (4 MB of records; about 13 MB at most, however long the log).
    * **atomic**: written into a temporary file in the same folder, renamed into place by
      :meth:`stop`.

    The first two reach into python-can 4.6's writer (``_start_time``, ``_mdf``); a python-can
    without them is refused with this explanation rather than writing wrong times.

    Parameters
    ----------
    path : str or Path
        ``*.mf4``, in an existing folder.
    database : str or Path, optional
        Attached to the file; default ``candb/engine.dbc``.
    batch : int
        Frames per hand-over to asammdf.
    """

    def __init__(self, path: str | Path, *, database: str | Path | None = DBC_PATH, batch: int = 4096) -> None:
        self.path = Path(path)
        check_target(self.path)
        self._tmp = _temp_name(self.path, "tmp")
        self._done = False
        f = open(self._tmp, "x+b")  # noqa: SIM115 -- closed by stop() (python-can's writer owns it)
        try:
            super().__init__(f, database=database)
            if not (hasattr(self, "_start_time") and hasattr(self, "_mdf")):
                import can

                raise RuntimeError(f"python-can {can.__version__}'s MF4Writer has no _start_time / _mdf: the bench's "
                                   "bus log needs python-can 4.6's writer (see hil/canbus/mf4.py)")
            self._mdf.header.start_time = SIMULATED_START
            self._start_time = self.last_timestamp = 0.0
            self._mdf = _Batched(self._mdf, batch)
        except BaseException:
            f.close()
            os.unlink(self._tmp)
            raise

    def stop(self) -> None:
        """Save the file and rename it into place (once; later calls do nothing)."""
        if self._done:
            return
        self._done = True
        try:
            self._mdf.flush()
            super().stop()
            os.replace(self._tmp, self.path)
        finally:
            if not self.file.closed:
                self.file.close()
            if os.path.lexists(self._tmp):
                os.unlink(self._tmp)


def decode_bus_log(path: str | Path, dbc: str | Path = DBC_PATH) -> dict[str, Measured]:
    """Decode an MF4 bus log with asammdf's ``extract_bus_logging`` and the DBC.

    Parameters
    ----------
    path : str or Path
        An ASAM bus-logging MDF4 file (e.g. written by :class:`BusLogWriter`).
    dbc : str or Path
        The CAN database; default ``candb/engine.dbc`` (applied to every bus channel).

    Returns
    -------
    dict of str to Measured
        ``"Message.Signal"`` (e.g. ``"InjectorCommand.PulseWidth"``) -> one sample per frame of
        that message in the log, physical value with the DBC's unit (a signal with choices:
        its names, the raw value beside), comment and times (s). Messages not in the log are
        absent.
    """
    import cantools

    db = cantools.database.load_file(str(dbc))
    out: dict[str, Measured] = {}
    with MDF(path) as mdf:
        decoded = mdf.extract_bus_logging(database_files={"CAN": [(str(dbc), 0)]})
        try:
            for msg in db.messages:
                for sig in msg.signals:
                    name = f"{msg.name}.{sig.name}"
                    if name in decoded.channels_db:
                        out[name] = measured(decoded.get(name, raw=True))
        finally:
            decoded.close()
    return out
