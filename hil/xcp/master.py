"""pyxcp as the XCP master of the firmware, over a python-can bus, configured in code.

pyxcp 0.29's own configuration (its TOML, its command line) is not used: its legacy TOML swaps the
master and slave IDs, and its application object parses ``sys.argv``. :func:`open_master` builds
pyxcp's ``General`` and ``Transport`` objects from a traitlets ``Config`` directly, with the IDs of
``candb/engine.dbc`` (XcpCmd: master to slave, XcpRes: slave to master), frames padded to 8 bytes,
pyxcp's error handler off (a refusal raises at once, no retries) and, as a CANape user's master
would have it, the seed&key library (``seed_n_key_dll``, :mod:`hil.xcp.seedkey`: built from the
build's secret, which is in no file of the repository).

pyxcp quirks this module works around (found by reading pyxcp 0.29.20):

- ``Master.download`` does not split data longer than a frame, and ``push`` does not wait for the
  responses: :meth:`XcpClient.write` sends SET_MTA and one DOWNLOAD per 6 bytes, each answered;
- ``upload`` returns the padding of a padded response: reads go through ``fetch``;
- ``import pyxcp`` replaces ``sys.excepthook``: it is put back.
"""

from __future__ import annotations

import queue
import sys
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Callable

import can

_hook = sys.excepthook
import pyxcp  # noqa: E402,F401  (installs rich's excepthook; restored below)

sys.excepthook = _hook
from pyxcp.config import General, Transport  # noqa: E402
from pyxcp.master import Master  # noqa: E402
from pyxcp.transport.base import FrameAcquisitionPolicy, FrameCategory  # noqa: E402
from pyxcp.types import XcpResponseError, XcpTimeoutError  # noqa: E402
from traitlets.config import Config  # noqa: E402

from hil.canbus import frame_id  # noqa: E402
from hil.xcp.seedkey import library  # noqa: E402

DOWNLOAD_CHUNK = 6  # MAX_CTO - 2
ERROR_NAMES = {0x10: "ERR_CMD_BUSY", 0x11: "ERR_DAQ_ACTIVE", 0x20: "ERR_CMD_UNKNOWN", 0x21: "ERR_CMD_SYNTAX",
               0x22: "ERR_OUT_OF_RANGE", 0x23: "ERR_WRITE_PROTECTED", 0x24: "ERR_ACCESS_DENIED",
               0x25: "ERR_ACCESS_LOCKED", 0x29: "ERR_SEQUENCE", 0x2A: "ERR_DAQ_CONFIG", 0x30: "ERR_MEMORY_OVERFLOW",
               0x33: "ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE"}


class XcpError(RuntimeError):
    """The slave refused a command (``code``: its XCP error code) or did not answer (``code`` None).

    Parameters
    ----------
    what : str
        The command, for the message (e.g. ``"SET_MTA 0x40000000"``).
    code : int or None
        The slave's XCP error code (named in the message, e.g. ERR_OUT_OF_RANGE); None: no answer.
    """

    def __init__(self, what: str, code: int | None):
        name = ERROR_NAMES.get(code, f"0x{code:02X}") if code is not None else "no answer"
        super().__init__(f"{what}: {name}")
        self.code = code


def frame_ids() -> tuple[int, int]:
    """The CAN IDs of XCP on CAN: XcpCmd and XcpRes of the DBC.

    Returns
    -------
    tuple of (int, int)
        (master to slave, slave to master).
    """
    return frame_id("XcpCmd"), frame_id("XcpRes")


class DaqPolicy(FrameAcquisitionPolicy):
    """Every DAQ packet pyxcp receives, with its frame's timestamp (ns): ``(t_ns, PID + data)``."""

    def __init__(self):
        super().__init__()
        self.packets: queue.SimpleQueue = queue.SimpleQueue()

    def feed(self, frame_category, counter, timestamp, payload):  # noqa: D401 (pyxcp's hook)
        """pyxcp's hook for every frame it receives: a DAQ packet is kept, anything else dropped.

        Parameters
        ----------
        frame_category : pyxcp.types.FrameCategory
            What the frame is (only DAQ is kept).
        counter : int
            pyxcp's frame counter (unused).
        timestamp : int
            The frame's time stamp, ns.
        payload : bytes
            PID and data.
        """
        if frame_category == FrameCategory.DAQ:
            self.packets.put((int(timestamp), bytes(payload)))

    def finalize(self):
        """pyxcp's hook at the end of an acquisition: nothing to do (the packets stay queued)."""

    def drain(self) -> list[tuple[int, bytes]]:
        """The DAQ packets received since the last call, oldest first.

        Returns
        -------
        list of tuple of (int, bytes)
            ``(t_ns, PID + data)`` per packet.
        """
        out = []
        while not self.packets.empty():
            out.append(self.packets.get())
        return out


def open_master(bus: can.BusABC, *, timeout_s: float = 1.0, policy: FrameAcquisitionPolicy | None = None,
                key: Callable[[int, bytes], bytes] | None = None, listener: bool = True, pad: bool = True) -> Master:
    """A pyxcp ``Master`` on ``bus``, configured from the DBC's XCP frames.

    Parameters
    ----------
    bus : can.BusABC
        The bus; the master then owns it (it sets the bus's filters).
    timeout_s : float
        How long a command waits for its answer, s.
    policy : pyxcp.transport.FrameAcquisitionPolicy, optional
        Where received frames go (e.g. :class:`DaqPolicy`).
    key : callable of (int, bytes) to bytes, optional
        None: the seed&key library (pyxcp's ``seed_n_key_dll``, loaded in-process); a callable:
        pyxcp's ``seed_n_key_function`` instead (a test's wrong key).
    listener : bool
        False: no receive thread of pyxcp's; the caller feeds it (:func:`feed_from`).
    pad : bool
        False: commands go with their exact length rather than padded to the DBC's 8 bytes.

    Returns
    -------
    pyxcp.master.Master
        The master, not yet connected.
    """
    master_id, slave_id = frame_ids()
    c = Config()
    c.Transport.layer = "CAN"
    c.Transport.timeout = float(timeout_s)
    c.Transport.create_daq_timestamps = True
    c.Transport.Can.interface = "virtual"  # a known name; unused with a bus given
    c.Transport.Can.can_id_master = master_id
    c.Transport.Can.can_id_slave = slave_id
    c.Transport.Can.max_dlc_required = pad  # commands padded to the DBC's 8 bytes
    c.Transport.Can.padding_value = 0
    c.Transport.Can.use_default_listener = listener
    c.General.disable_error_handling = True  # a refusal raises XcpResponseError at once
    c.General.connect_retries = 0
    if key is None:
        c.General.seed_n_key_dll = str(library())
        c.General.seed_n_key_dll_same_bit_width = True  # the library is built for this process's ABI
    else:
        c.General.seed_n_key_function = key
    cfg = SimpleNamespace(general=General(config=c), transport=Transport(config=c))
    return Master("can", config=cfg, policy=policy, transport_layer_interface=bus)


def feed_from(master: Master) -> Callable[[can.Message], None]:
    """A bus listener handing the slave's frames to ``master`` (the threadless form, for the lockstep bus).

    Parameters
    ----------
    master : pyxcp.master.Master
        A master opened with ``listener=False`` (:func:`open_master`).

    Returns
    -------
    callable of (can.Message) to None
        The listener to attach to the bus.
    """
    slave_id = frame_ids()[1]

    def on_frame(msg: can.Message) -> None:
        if msg.arbitration_id == slave_id:
            master.transport.data_received(bytes(msg.data), int(msg.timestamp * 1e9))
    return on_frame


@dataclass
class XcpClient:
    """An open XCP session: what ``dieselgov xcp`` and the tests do with the slave.

    Parameters
    ----------
    master : pyxcp.master.Master
        The master (:func:`open_master`).
    policy : DaqPolicy, optional
        The master's acquisition policy, when DAQ is recorded.
    sent : int
        Command frames sent by this client so far.
    info : dict
        What CONNECT answered (``max_cto``, ``max_dto``, ``byte_order``).
    """

    master: Master
    policy: DaqPolicy | None = None
    sent: int = 0            # command frames sent by this client
    info: dict[str, Any] = field(default_factory=dict)

    def _do(self, what: str, fn, *args):
        self.sent += 1
        try:
            return fn(*args)
        except XcpResponseError as exc:
            raise XcpError(what, int(exc.get_error_code())) from None
        except XcpTimeoutError:
            raise XcpError(what, None) from None

    def connect(self, *, unlock: str | None = "CALPAG DAQ") -> None:
        """CONNECT and GET_COMM_MODE_INFO, then unlock the resources ``unlock`` names.

        Parameters
        ----------
        unlock : str or None
            pyxcp's resource names to unlock with seed and key (None: none).

        Raises
        ------
        XcpError
            The slave refused a command or did not answer.
        """
        self.master.transport.connect()
        r = self._do("CONNECT", self.master.connect)
        self.info = {"max_cto": r.maxCto, "max_dto": r.maxDto, "byte_order": str(r.commModeBasic.byteOrder)}
        self._do("GET_COMM_MODE_INFO", self.master.getCommModeInfo)
        if unlock:
            self._do("UNLOCK", self.master.cond_unlock, unlock)

    def close(self) -> None:
        """DISCONNECT, then close the master (also when the slave refuses or does not answer)."""
        try:
            self._do("DISCONNECT", self.master.disconnect)
        finally:
            self.master.close()

    @property
    def little_endian(self) -> bool:
        """Whether the slave is little-endian (CONNECT's byte order; Intel until connected)."""
        return "INTEL" in self.info.get("byte_order", "INTEL").upper()

    def read(self, address: int, n: int) -> bytes:
        """Read ``n`` bytes from ``address`` (SET_MTA, then UPLOADs).

        Parameters
        ----------
        address : int
            The slave's address.
        n : int
            How many bytes.

        Returns
        -------
        bytes
            What the slave holds there.

        Raises
        ------
        XcpError
            The slave refused (e.g. an address outside its segments) or did not answer.
        """
        self._do(f"SET_MTA 0x{address:08X}", self.master.setMta, address, 0)
        return bytes(self._do(f"UPLOAD {n} bytes at 0x{address:08X}", self.master.fetch, n))

    def write(self, address: int, data: bytes) -> None:
        """Write ``data`` to ``address``: SET_MTA, then one DOWNLOAD per 6 bytes, each answered.

        Parameters
        ----------
        address : int
            The slave's address.
        data : bytes
            What to write.

        Raises
        ------
        XcpError
            The slave refused (e.g. ERR_OUT_OF_RANGE, ERR_WRITE_PROTECTED) or did not answer.
        """
        self._do(f"SET_MTA 0x{address:08X}", self.master.setMta, address, 0)
        for i in range(0, len(data), DOWNLOAD_CHUNK):
            self._do(f"DOWNLOAD at 0x{address + i:08X}", self.master.download, bytes(data[i:i + DOWNLOAD_CHUNK]))

    def command(self, name: str, *args):
        """Call any pyxcp Master method by name, its errors as :class:`XcpError`.

        Parameters
        ----------
        name : str
            The method (e.g. ``"allocDaq"``).
        *args
            Its arguments.

        Returns
        -------
        object
            What the method returns (pyxcp's parsed answer).

        Raises
        ------
        XcpError
            The slave refused or did not answer.
        """
        return self._do(name, getattr(self.master, name), *args)
