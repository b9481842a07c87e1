"""An XCP master (pyxcp) attached to a SIL run: it joins the run's bus as a third node, connects and
unlocks at the start, reads and writes calibration values by name at simulated instants, and
records DAQ at the control-step event.

On the lockstep bus (the SIL's default) the master runs in the bench's thread between frames: its
command goes out, the firmware answers inside ``send``, and pyxcp has the answer before ``send``
returns (no receive thread, a deterministic order). On python-can's ``virtual`` bus pyxcp's own
receive thread takes the answers.

DAQ: one list on event channel 0 (the control step), its entries packed into ODTs of at most 7
bytes; ``meas.steps`` is always sampled first, so that a lost sample shows as a gap in it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hil.canbus import LOCKSTEP_INTERFACE
from hil.sil.nodes import open_bus
from hil.xcp.master import DaqPolicy, XcpClient, XcpError, feed_from, open_master
from hil.xcp.names import CalMap

ODT_PAYLOAD = 7  # MAX_DTO - 1 PID byte
STEPS = "meas.steps"


@dataclass
class Write:
    """At ``t_s`` write ``values`` (physical) to the calibration object ``name``.

    Parameters
    ----------
    t_s : float
        When, s of simulated time.
    name : str
        The calibration object (its A2L name).
    values : list of float
        Its physical values, one per element.
    """

    t_s: float
    name: str
    values: list[float]


@dataclass
class Read:
    """At ``t_s`` read the object ``name``; the values land in :attr:`XcpSession.reads`.

    Parameters
    ----------
    t_s : float
        When, s of simulated time.
    name : str
        The calibration object or measurement (its A2L name).
    """

    t_s: float
    name: str


@dataclass
class DaqLayout:
    """How the DAQ list is laid out on the slave.

    Parameters
    ----------
    entries : list of str
        The recorded names, in the order of the record.
    odts : list of list of str
        The names of each ODT (:func:`pack_odts`).
    first_pid : int
        The PID of the first ODT (START_STOP_DAQ_LIST's answer).
    """

    entries: list[str]
    odts: list[list[str]]
    first_pid: int = 0


def pack_odts(names: list[str], calmap: CalMap) -> list[list[str]]:
    """The entries in ODTs of at most 7 bytes, each into the first ODT with room for it.

    First fit: a small entry fills a gap a 4-byte one left. On CAN a DTO carries one 4-byte value
    and up to 3 bytes beside it.

    Parameters
    ----------
    names : list of str
        The measurements to record.
    calmap : CalMap
        Their sizes.

    Returns
    -------
    list of list of str
        The names of each ODT.

    Raises
    ------
    ValueError
        An entry is larger than an ODT holds.
    """
    odts: list[list[str]] = []
    room: list[int] = []
    for n in names:
        size = calmap[n].size * calmap[n].count
        if size > ODT_PAYLOAD:
            raise ValueError(f"{n} is {size} bytes: a DAQ entry holds at most {ODT_PAYLOAD}")
        i = next((k for k, r in enumerate(room) if r >= size), None)
        if i is None:
            odts.append([])
            room.append(ODT_PAYLOAD)
            i = len(odts) - 1
        odts[i].append(n)
        room[i] -= size
    return odts


@dataclass
class XcpSession:
    """pyxcp on a SIL run's bus: timed reads and writes, DAQ at every control step.

    Parameters
    ----------
    calmap : CalMap
        The names (addresses, formats, ranges).
    actions : list of Write or Read
        What to do when.
    daq : list of str
        Measurement names to record at every control step.
    unlock : str or None
        The resources to unlock at CONNECT (None: none).
    start_s : float
        When to connect, s of simulated time.
    client : XcpClient, optional
        Set by :meth:`attach`.
    reads, writes : list of tuple of (float, str, list of float)
        The reads and writes done: (t_s, name, values).
    errors : list of str
        What the slave refused.
    layout : DaqLayout, optional
        Set when DAQ starts.
    stop_s : float, optional
        When to stop DAQ and disconnect (the run's end).
    """

    calmap: CalMap
    actions: list[Write | Read] = field(default_factory=list)
    daq: list[str] = field(default_factory=list)
    unlock: str | None = "CALPAG DAQ"
    start_s: float = 0.0
    client: XcpClient | None = None
    reads: list[tuple[float, str, list[float]]] = field(default_factory=list)
    writes: list[tuple[float, str, list[float]]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    layout: DaqLayout | None = None
    stop_s: float | None = None  # stop DAQ and disconnect then (the run's end)
    _bus = None
    _stopped = False
    _packets: list = field(default_factory=list)

    def attach(self, interface: str, channel: str) -> list[tuple[float, Callable[[], None]]]:
        """run_sil's ``attach``: open a bus on the run's channel and a master on it.

        Parameters
        ----------
        interface : str
            The run's python-can interface.
        channel : str
            The run's channel.

        Returns
        -------
        list of tuple of (float, callable)
            The actions to run at their simulated times: connect (and start DAQ), every read and
            write, and the stop.
        """
        self._bus = open_bus(interface, channel)
        threadless = interface == LOCKSTEP_INTERFACE
        policy = DaqPolicy()
        master = open_master(self._bus, policy=policy, listener=not threadless)
        if threadless:
            self._bus.attach(feed_from(master))
        self.client = XcpClient(master, policy)
        out: list[tuple[float, Callable[[], None]]] = [(self.start_s, self._start)]
        for a in self.actions:
            out.append((a.t_s, (lambda a=a: self._act(a))))
        if self.stop_s is not None:
            out.append((self.stop_s, self.stop))
        return out

    def _start(self) -> None:
        self.client.connect(unlock=self.unlock)
        if self.daq:
            self._start_daq()

    def _act(self, a: Write | Read) -> None:
        e = self.calmap[a.name]
        little = self.client.little_endian
        if isinstance(a, Write):
            self.client.write(e.address, e.pack(a.values, little=little))
            self.writes.append((a.t_s, a.name, list(a.values)))
        else:
            self.reads.append((a.t_s, a.name, e.unpack(self.client.read(e.address, e.size * e.count), little=little)))

    def _start_daq(self) -> None:
        names = [STEPS] + [n for n in self.daq if n != STEPS]
        odts = pack_odts(names, self.calmap)
        c = self.client
        c.command("freeDaq")
        c.command("allocDaq", 1)
        c.command("allocOdt", 0, len(odts))
        for i, odt in enumerate(odts):
            c.command("allocOdtEntry", 0, i, len(odt))
        for i, odt in enumerate(odts):
            c.command("setDaqPtr", 0, i, 0)
            for n in odt:
                e = self.calmap[n]
                c.command("writeDaq", 0xFF, e.size * e.count, 0, e.address)
        c.command("setDaqListMode", 0x00, 0, 0, 1, 0)  # mode, list, event 0 (control step), prescaler 1
        first = c.command("startStopDaqList", 0x02, 0).firstPid
        c.command("startStopSynch", 0x01)
        self.layout = DaqLayout(names, odts, int(first))

    def stop(self) -> None:
        """Stop DAQ and disconnect (an action at the run's end, while the ECU still answers)."""
        if self.client is None or self._stopped:
            return
        self._stopped = True
        try:
            if self.layout is not None:
                self.client.command("startStopSynch", 0x00)
            self.client.close()
        except XcpError as exc:
            self.errors.append(str(exc))

    def write_daq_mdf(self, path) -> None:
        """Write the DAQ record as MDF4 (hil.mdf): one channel per entry with its unit and comment.

        Parameters
        ----------
        path : str or Path
            The ``*.mf4`` file.

        Raises
        ------
        ValueError, OSError
            As :func:`hil.mdf.write_trace_mdf`.
        """
        from hil.mdf import write_trace_mdf

        s = self.samples()
        cols = {n: s[n] for n in self.layout.entries}
        write_trace_mdf(path, cols, time_s=s["t_s"], units={n: self.calmap[n].unit for n in cols},
                        comments={n: self.calmap[n].comment for n in cols},
                        comment="XCP DAQ at the control-step event (event channel 0), pyxcp over the SIL bus")

    def close(self) -> None:
        """Stop DAQ, disconnect, release the bus (after the run)."""
        try:
            if self.client is not None and not self._stopped:
                self.client.master.close()
        finally:
            if self._bus is not None:
                self._bus.shutdown()

    # ---------------------------------------------------------------------- DAQ --
    def samples(self) -> dict[str, np.ndarray]:
        """The DAQ record, one row per control step whose ODTs all arrived.

        Returns
        -------
        dict of str to numpy.ndarray
            ``t_s`` (the packets' bus time) and one physical array per entry; ``lost`` counts the
            steps missing between them. Empty when no DAQ ran.
        """
        if self.layout is None:
            return {}
        little = self.client.little_endian
        lay = self.layout
        n_odt = len(lay.odts)
        rows: dict[int, dict] = {}
        order: list[int] = []
        key = 0
        self._packets.extend(self.client.policy.drain())  # kept: samples() may be asked again
        for t_ns, pkt in self._packets:
            odt = pkt[0] - lay.first_pid
            if not 0 <= odt < n_odt:
                continue
            if odt == 0:
                key += 1
                rows[key] = {"t_s": t_ns * 1e-9}
                order.append(key)
            row = rows.get(key)
            if row is None:
                continue
            off = 1
            for n in lay.odts[odt]:
                e = self.calmap[n]
                size = e.size * e.count
                row[n] = e.unpack(pkt[off:off + size], little=little)[0]
                off += size
        full = [rows[k] for k in order if len(rows[k]) == 1 + len(lay.entries)]
        out = {"t_s": np.array([r["t_s"] for r in full])}
        for n in lay.entries:
            out[n] = np.array([r[n] for r in full])
        steps = out[STEPS].astype(np.int64) if full else np.zeros(0, dtype=np.int64)
        gaps = np.diff(steps) - 1 if steps.size > 1 else np.zeros(0)
        out["lost"] = np.array([int(np.clip(gaps, 0, None).sum()) + (len(order) - len(full))])
        return out

