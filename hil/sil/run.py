"""Software in the loop over CAN (paper §IV-B, in software): the runners of the bench, each one
governor plugged into the one closed loop (:func:`hil.loop.firing.run_loop`).

- :func:`run_sil`: both nodes in this process over a python-can bus (``virtual`` by default, the
  lockstep bus ``dieselgov-lockstep``, ``socketcan``, any interface);
- :func:`run_direct`: the same firmware, its functions called directly (no frames);
- :func:`run_plant`: the plant node alone, for an ECU on the other end of a real bus
  (``dieselgov ecu`` in another process, or a real ECU that speaks ``engine.dbc``);
- :func:`serve_ecu`: the ECU node alone.

Co-simulation in lockstep on simulated time: per step the plant sends its frames stamped with
their simulated instants and waits (bounded, on the wall clock) for the ECU's answer. A due
command that is missing, refused (E2E), for another cycle, or that arrives (with the configured
latency and jitter) after that cylinder's start of injection is a deadline miss: the cylinder
gets no fuel that cycle, as on a real engine.

Every run ends with a verdict (:mod:`hil.loop.verdict`): ``SilResult.verdict``, ``Run.verdict``.
An exception in the ECU node is caught, recorded (``EcuNode.error``) and ends the run: verdict
lost, cause ``node died``. Memory is bounded: frames are not kept; a frame log streams to disk as
the run goes (``log=path``, or several: a BLF and its MF4 twin); bus load and counters are counted
as the frames go.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import can

from plant.params import EngineParams, load_engine_params
from plant.scenarios import Scenario

from hil.canbus import LOCKSTEP_INTERFACE, FrameLog
from hil.loop.direct import DirectFirmware
from hil.loop.firing import run_loop
from hil.loop.record import Recorder, Run, write_csv, write_mdf
from hil.loop.verdict import Expect, Limits, Verdict
from hil.sil.effects import Effects, Faults, SilError, expectation
from hil.sil.nodes import EcuNode, open_bus
from hil.sil.transport import BusGovernor

LOCKSTEP = LOCKSTEP_INTERFACE  # the in-process lockstep bus (hil.canbus.lockstep)


@dataclass
class SilResult:
    """A bench run: the per-firing record (with its verdict) and the bench counters.

    Attributes
    ----------
    run : Run
        The per-firing record, judged (``run.verdict``).
    deadline_misses : int
        Due injections without a command in time (``Verdict.misses``).
    ecu_counters : dict of str -> int
        The ECU node's frame counts (:attr:`hil.sil.nodes.EcuNode.counters`); empty when the ECU
        is not in this process.
    plant_counters : dict of str -> Any
        The plant's injection counts: ``fired``, ``missed``, ``late`` and ``rejected`` (by reason).
    plant_refused : dict of Reason -> int
        The frames the plant node's E2E receiver refused, by reason (:class:`hil.canbus.e2e.Reason`).
    sent_frames : int
        Frames on the bus from t = 0 on (the pre-roll's not counted), both nodes'.
    wall_s : float
        The loop's wall-clock time, s.
    bus_load_pct : float
        The bus load of those frames over the record's span, % of the bit rate (0: one row or none).
    overspeed : bool
        The verdict has an ``overspeed`` cause.
    extra : dict of str -> Any
        What else the runner reports (``startup_firings``; ``run_sil``: the ECU's status and mode,
        the faults reported, frames corrupted and lost, the node's traceback, the decoder's counts).
    log : Path or None
        The frame log written, if any (the first of ``logs``).
    logs : tuple of Path
        Every frame log written (e.g. the BLF and the MF4).
    """

    run: Run
    deadline_misses: int  # due injections without a command in time (Verdict.misses)
    ecu_counters: dict[str, int]
    plant_counters: dict[str, Any]
    plant_refused: dict[str, int]
    sent_frames: int
    wall_s: float
    bus_load_pct: float = 0.0
    overspeed: bool = False
    extra: dict[str, Any] = field(default_factory=dict)
    log: Path | None = None  # the frame log written, if any (the first of ``logs``)
    logs: tuple[Path, ...] = ()  # every frame log written (e.g. the BLF and the MF4)

    @property
    def verdict(self) -> Verdict:
        """The run's verdict (``run.verdict``): governed, degraded or lost, and why."""
        return self.run.verdict

    @property
    def realtime_factor(self) -> float:
        """The record's last instant, simulated s, per wall-clock s of the loop (above 1: faster than real time)."""
        sim = float(self.run.t_s[-1]) if self.run.t_s.size else 0.0
        return sim / self.wall_s if self.wall_s > 0 else math.inf


LogPaths = str | os.PathLike | Sequence[str | os.PathLike] | None


def _log_paths(log: LogPaths) -> tuple[Path, ...]:
    if log is None:
        return ()
    return (Path(log),) if isinstance(log, (str, os.PathLike)) else tuple(Path(p) for p in log)


def _bus_result(res, gov: BusGovernor, log: LogPaths, extra: dict[str, Any]) -> SilResult:
    run = res.run
    load = gov.load
    span = float(run.t_s[-1] - run.t_s[0]) if run.t_s.size > 1 else 0.0
    c = run.counters
    logs = _log_paths(log)
    return SilResult(run, run.verdict.misses, gov.ecu.counters if gov.ecu is not None else {},
                     {"fired": c["fired"], "missed": c["missed"], "late": c["late"], "rejected": c["rejected_by"]},
                     dict(gov.plant.rx.refused), load.frames, res.wall_s, load.percent(span) if span > 0 else 0.0,
                     "overspeed" in run.verdict.kinds, {"startup_firings": res.startup_firings, **extra},
                     logs[0] if logs else None, logs)


class _Buses:
    """The run's buses (the plant's, the ECU node's), the ECU node's notifier and the frame log,
    closed once: the loop closes the governor, an interrupt before the loop began closes here."""

    def __init__(self, interface: str, channel: str | None, plant: can.BusABC) -> None:
        self.interface, self.channel, self.plant = interface, channel, plant
        self.buses: list[can.BusABC] = [plant]
        self.notifier: can.Notifier | None = None
        self.frame_log: FrameLog | None = None
        self._closed = False

    @classmethod
    def open(cls, interface: str, channel: str | None) -> "_Buses":
        return cls(interface, channel, open_bus(interface, channel))

    def open_ecu_bus(self) -> can.BusABC:
        bus = open_bus(self.interface, self.channel)
        self.buses.append(bus)
        return bus

    def attach(self, node: EcuNode, *, synchronous: bool) -> None:
        """The ECU node on its bus: inside ``send`` on the lockstep bus, else behind a notifier."""
        ecu_bus = self.buses[-1]
        if synchronous:
            node.synchronous = True
            ecu_bus.attach(node.on_message_received)
        else:
            self.notifier = can.Notifier(ecu_bus, [node], timeout=0.05)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self.notifier is not None:
                self.notifier.stop()
        finally:
            for b in self.buses:
                b.shutdown()
            if self.frame_log is not None:
                self.frame_log.close()


def run_sil(controller: str, scenario: Scenario, seed: int, *, params: EngineParams | None = None,
            interface: str = LOCKSTEP_INTERFACE, channel: str | None = None, effects: Effects = Effects(),
            faults: Faults = Faults(), wait_s: float = 0.5, log: LogPaths = None,
            expect: str | Expect | None = None, limits: Limits | None = None, preroll: bool = True,
            ecu_input: Callable[[str, int, bytes], None] | None = None,
            recorder: Recorder | None = None, profile: dict[str, float] | None = None,
            attach: Callable[[str, str], list[tuple[float, Callable[[], None]]]] | None = None) -> SilResult:
    """Both nodes in this process over a python-can bus: the judged run and the bench's counters.

    Parameters
    ----------
    controller : a law the ECU runs over the bus (``controllers/registry.py`` ``on_ecu``)
    scenario : the operating condition (:class:`plant.scenarios.Scenario`)
    seed : the plant's noise seed (and the faults' draws)
    params : the engine (default ``plant/engine.toml``)
    interface : ``dieselgov-lockstep`` (default: the ECU node takes each frame inside ``send``),
        ``virtual`` (python-can's; the node behind a ``can.Notifier``), or any other interface
    channel : the bus's channel (default: one of its own per run in process)
    effects, faults : the bench's effects and faults (:mod:`hil.sil.effects`)
    wait_s : the longest wait for the ECU node's answer per frame batch (``virtual``), wall-clock s
    log : path of a ``.blf``, ``.asc`` or ``.mf4`` frame log to stream every frame on the bus to, or
        several paths (each gets every frame: :class:`hil.canbus.FrameLog`); None: no log
    expect : the documented outcome (overrides ``faults.expect``; see :mod:`hil.loop.verdict`)
    limits : the band and overspeed limit of the verdict (default :class:`hil.loop.verdict.Limits`)
    preroll : on a warm start, bring the ECU to the running engine before t = 0 (see
        :mod:`hil.loop.firing`); False: it finds sync and phase after t = 0 on its own
    ecu_input : sees every input of the ECU node in order (:class:`hil.sil.nodes.EcuNode` ``on_input``)
    recorder : where the rows go (e.g. one streaming to disk); default in memory
    profile : a dict the run's wall time is added to by part (:func:`hil.loop.firing.run_loop`), the
        governor's inputs split into the plant node's frame encoding and the rest (bus and ECU)
    attach : called with (interface, channel) once the bus is up, before the run: a third node joins
        the bus (an XCP master, :class:`hil.xcp.session.XcpSession`); it returns its actions,
        (simulated time s, callable), run between frames when the plant's time reaches them

    Returns
    -------
    SilResult
        The judged run (``.run``, ``.verdict``) and the bench's counters.
    """
    params = params if params is not None else load_engine_params()
    exp = expectation(expect, faults, effects)
    local = interface in ("virtual", LOCKSTEP)
    chan = channel if channel is not None else (f"dieselgov-{id(scenario)}-{seed}-{time.monotonic_ns()}"
                                                 if local else None)
    synchronous = interface == LOCKSTEP
    buses = _Buses.open(interface, chan)
    try:
        node = EcuNode(buses.open_ecu_bus(), select=controller, effects=effects, faults=faults, seed=seed,
                       on_input=ecu_input)
        buses.attach(node, synchronous=synchronous)
        logs = _log_paths(log)
        buses.frame_log = FrameLog(*logs) if logs else None
    except BaseException:
        buses.close()
        raise
    plant_bus, frame_log, close = buses.plant, buses.frame_log, buses.close
    gov = BusGovernor(controller, plant_bus, ecu=node, synchronous=synchronous, effects=effects, faults=faults,
                      seed=seed, wait_s=wait_s, frame_log=frame_log, label="SIL", close=close)
    if attach is not None:
        try:
            gov.actions = sorted(attach(interface, chan), key=lambda a: a[0])
        except BaseException:
            close()
            raise
    if profile is not None:
        gov.profile = profile
    try:  # an interrupt (Ctrl-C, SIGTERM) before the loop's own clean-up began: the buses shut down all the same
        res = run_loop(gov, controller, scenario, seed, params=params, expect=exp, limits=limits, preroll=preroll,
                       recorder=recorder, profile=profile)
    except BaseException:
        close()
        raise
    if profile is not None:  # the frames' encoding is inside the governor's inputs
        profile["governor: sensor view in"] -= profile.get("plant node: frames encoded", 0.0)
    e = node.ecu
    return _bus_result(res, gov, log, {
        "ecu_status": int(e.status), "ecu_mode": int(e.e.last.mode), "faults_reported": gov.reported,
        "corrupted": dict(gov.plant.corrupted), "lost_plant_frames": gov.plant.lost, "lost_ecu_frames": node.lost_tx,
        "never_arrived": node.never_arrived, "node_traceback": node.traceback,
        "crank": {k: int(getattr(e.e.crank, k)) for k in ("sync_losses", "rejected", "status")}})


def run_direct(controller: str, scenario: Scenario, seed: int, *, params: EngineParams | None = None,
               expect: str | Expect | None = None, limits: Limits | None = None, preroll: bool = True) -> Run:
    """The same firmware on the same engine, its functions called directly (no frames, no bus).

    The reference the bus run is compared with.

    Parameters
    ----------
    controller : str
        A law the firmware has.
    scenario : plant.scenarios.Scenario
        The operating condition.
    seed : int
        The plant's noise seed.
    params : plant.params.EngineParams, optional
        The engine (default ``plant/engine.toml``).
    expect : str or Expect, optional
        The documented outcome (default governed).
    limits : Limits, optional
        The verdict's band and overspeed limit.
    preroll : bool
        Bring the ECU to the running engine before t = 0 on a warm start.

    Returns
    -------
    Run
        The judged run.
    """
    params = params if params is not None else load_engine_params()
    exp = expectation(expect, Faults(), Effects())
    return run_loop(DirectFirmware(controller), controller, scenario, seed, params=params, expect=exp, limits=limits,
                    preroll=preroll).run


def run_plant(controller: str, scenario: Scenario, seed: int, *, params: EngineParams | None = None,
              interface: str = "socketcan", channel: str | None = "vcan0", wait_s: float = 0.2,
              effects: Effects = Effects(), faults: Faults = Faults(), log: LogPaths = None,
              expect: str | Expect | None = None, limits: Limits | None = None) -> SilResult:
    """The plant node alone (``dieselgov plant``), for an ECU on the other end of a real bus.

    Another process (``dieselgov ecu``) or a real ECU that speaks ``engine.dbc``. Lockstep by the bus:
    after each step's frames the plant waits (bounded, wall clock) for the ECU's answer to the control
    tooth, which ends with its EcuStatus frame. The ECU starts cold (nothing can warm-start it over the
    bus): it finds sync and phase on its own, and governs from its start mode.

    Parameters
    ----------
    controller : str
        The law asked for in SpeedReference.
    scenario : plant.scenarios.Scenario
        The operating condition.
    seed : int
        The plant's noise seed.
    params : plant.params.EngineParams, optional
        The engine.
    interface, channel : str
        The bus (default SocketCAN ``vcan0``).
    wait_s : float
        The longest wait for the ECU's answer per control point, wall-clock s.
    effects, faults : Effects, Faults
        The bench's effects and faults.
    log : path or sequence of paths, optional
        Frame logs of every frame the plant sends and receives, streamed.
    expect : str or Expect, optional
        The documented outcome.
    limits : Limits, optional
        The verdict's band and overspeed limit.

    Returns
    -------
    SilResult
        The judged run and the bench's counters.
    """
    params = params if params is not None else load_engine_params()
    exp = expectation(expect, faults, effects)
    bus = open_bus(interface, channel)
    frame_log = None

    def close() -> None:
        bus.shutdown()
        if frame_log is not None:
            frame_log.close()

    try:
        logs = _log_paths(log)
        frame_log = FrameLog(*logs) if logs else None
    except BaseException:
        close()
        raise
    gov = BusGovernor(controller, bus, ecu=None, effects=effects, faults=faults, seed=seed, wait_s=wait_s,
                      frame_log=frame_log, label="bus", close=close)
    res = run_loop(gov, controller, scenario, seed, params=params, expect=exp, limits=limits, preroll=False)
    return _bus_result(res, gov, log, {})


def serve_ecu(interface: str, channel: str | None, *, select: str = "DOLMMPC",
              duration_s: float | None = None) -> EcuNode:
    """The ECU node alone (``dieselgov ecu``): the firmware on a bus until stopped or until it dies.

    Its timer is the wall clock (for the stall check).

    Parameters
    ----------
    interface, channel : str
        The bus.
    select : str
        The law it runs until SpeedReference selects another.
    duration_s : float, optional
        Stop after this long, wall-clock s (default: until interrupted).

    Returns
    -------
    EcuNode
        The node (``node.error`` says why it died, if it did).
    """
    bus = open_bus(interface, channel)
    node = EcuNode(bus, select=select)
    notifier = can.Notifier(bus, [node], timeout=0.05)
    t0 = time.monotonic()
    try:
        while (duration_s is None or time.monotonic() - t0 < duration_s) and node.error is None:
            with node.cond:
                node.cond.wait_for(lambda: node.error is not None, timeout=0.01)
            node.tick(time.monotonic() - t0)
    except KeyboardInterrupt:
        pass
    finally:
        notifier.stop()
        bus.shutdown()
    return node


def write_trace_csv(path, result: SilResult) -> None:
    """The per-firing trace of a bench run as CSV, every field of the record with its unit.

    The frames themselves go to a BLF/ASC/MF4 log.

    Parameters
    ----------
    path : str or Path
        The CSV file (written whole or not at all).
    result : SilResult
        The bench run.
    """
    write_csv(path, result.run)


def write_trace_mf4(path, result: SilResult) -> Path:
    """The same trace as an MDF4 file, to sit beside the CSV.

    :func:`hil.loop.record.write_mdf`: units, what each channel is, the flags' value-to-text
    conversions.

    Parameters
    ----------
    path : str or Path
        The ``.mf4`` file.
    result : SilResult
        The bench run.

    Returns
    -------
    Path
        The file written.
    """
    return write_mdf(path, result.run)


# what `dieselgov sil` writes into its folder (hil.files.output_folder: other entries, e.g. the
# `dieselgov plant` results beside them, are kept when a run replaces its results)
SIL_FILES = ("metrics.md", "metrics.csv", "fig13_*", "fig14_*", "DOLMMPC_*", "PID_*")
