"""One type-test event (a sudden load application or rejection at rated speed) and the seam that
makes its scenario for the plant."""

from __future__ import annotations

from dataclasses import dataclass

from plant.params import EngineParams, load_engine_params
from plant.scenarios import TELEGRAPH_SPEEDS_RPM, LoadSchedule, Scenario, Telegraph

from hil.loop.transport import LoopRequest, TransportError

from hil.typetest.limits import TypeTestError

KINDS = ("application", "rejection")


@dataclass(frozen=True)
class Event:
    """A sudden load change at rated speed.

    Attributes
    ----------
    name : str
        names the event in the report and its figure (``step1``, ``rejection``, ``single_45``).
    kind : str
        ``"application"`` (the load rises) or ``"rejection"`` (it falls).
    initial_pct, final_pct : float
        the load before and after the event, % of rated power, in [0, 100].
    t_event_s : float
        when the load changes; the engine runs warm at the initial load before it.
    duration_s : float
        length of the run; the final steady speed and the steady band are read over its last 3 s.
    """

    name: str
    kind: str
    initial_pct: float
    final_pct: float
    t_event_s: float = 1.0
    duration_s: float = 14.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise TypeTestError(f"event {self.name}: kind = {self.kind!r}; allowed: {', '.join(KINDS)}")
        for k in ("initial_pct", "final_pct"):
            v = getattr(self, k)
            if not 0.0 <= v <= 100.0:
                raise TypeTestError(f"event {self.name}: {k} = {v:g}; allowed [0, 100] % of rated power")
        up = self.final_pct > self.initial_pct
        if up != (self.kind == "application") or self.final_pct == self.initial_pct:
            raise TypeTestError(f"event {self.name}: a {self.kind} from {self.initial_pct:g} % to "
                                f"{self.final_pct:g} % of rated power goes the wrong way")
        if not 0.5 <= self.t_event_s < self.duration_s - 4.0:
            raise TypeTestError(f"event {self.name}: t_event_s = {self.t_event_s:g} must be >= 0.5 s and leave "
                                f"at least 4 s before the end ({self.duration_s:g} s)")

    @property
    def step_pct(self) -> float:
        """The size of the load change, % of rated power (positive for an application and a rejection alike)."""
        return abs(self.final_pct - self.initial_pct)

    @property
    def label(self) -> str:
        """The event in words, e.g. ``"rejection: rejection 100 -> 0 % of rated power"`` (its scenario's description)."""
        return f"{self.name}: {self.kind} {self.initial_pct:g} -> {self.final_pct:g} % of rated power"


def event_scenario(event: Event, params: EngineParams | None = None, *, noise: bool = True) -> Scenario:
    """The scenario of one type-test event.

    The generator set (the alternator on the shaft, the propeller disengaged) isochronous at rated
    speed, its electrical load switched at ``event.t_event_s`` from ``event.initial_pct`` to
    ``event.final_pct`` % of the rated electrical power (the engine's rated power times the
    alternator's efficiency: torque P / (eta omega) at the present speed), from a warm start (steady
    state) at the initial load.

    Parameters
    ----------
    event : Event
        The load step or rejection.
    params : plant.params.EngineParams, optional
        The engine (default ``plant/engine.toml``).
    noise : bool
        The plant's sensor and load noise on.

    Returns
    -------
    plant.scenarios.Scenario
        The scenario.
    """
    params = params if params is not None else load_engine_params()
    rated = float(params.rated.speed_rpm)
    positions = TELEGRAPH_SPEEDS_RPM if rated in TELEGRAPH_SPEEDS_RPM else (rated,)
    kw = params.rated_electrical_w / 1e3
    initial_kw = event.initial_pct / 100.0 * kw
    step_kw = (event.final_pct - event.initial_pct) / 100.0 * kw
    load = LoadSchedule(engage_s=None, electrical_initial_kw=initial_kw,
                        electrical_steps_kw=((event.t_event_s, step_kw),) if step_kw else ())
    return Scenario(f"typetest_{event.name}", event.label, event.duration_s, Telegraph(rated, positions=positions),
                    load, noise=noise, alternator=True)


@dataclass(frozen=True)
class ForcedOverspeed:
    """A rejection that the governor cannot hold: the check of the overspeed cut itself.

    The rated electrical load is switched off at ``t_event_s`` and, at the same moment, an external
    driving torque of ``drive_pct`` % of the rated torque (a negative load torque: the alternator
    motored by the bus, a shaft driven from the other end) acts for ``hold_s``, so that the shaft
    passes the overspeed cut with no fuel at all; after it the engine coasts back down through the
    resume speed. What is checked is the cut (:func:`hil.typetest.overspeed.run_forced_overspeed`), not
    the governor's control.

    Attributes
    ----------
    name : str
        Names the event in the report, its figure and its scenario (``typetest_<name>``).
    drive_pct : float
        The external driving torque, % of the rated torque, in (0, 100].
    t_event_s : float
        When the rated load is switched off and the drive starts, s (>= 0.5).
    hold_s : float
        How long the drive acts, s (> 0).
    duration_s : float
        Length of the run, s; at least 1 s of it must be left after the drive ends.

    Raises
    ------
    TypeTestError
        If a value is out of its range.
    """

    name: str = "forced_overspeed"
    drive_pct: float = 20.0
    t_event_s: float = 1.0
    hold_s: float = 0.8
    duration_s: float = 8.0

    def __post_init__(self) -> None:
        if not 0.0 < self.drive_pct <= 100.0:
            raise TypeTestError(f"{self.name}: drive_pct = {self.drive_pct:g}; allowed (0, 100] % of rated torque")
        if not (self.t_event_s >= 0.5 and self.hold_s > 0.0 and self.t_event_s + self.hold_s < self.duration_s - 1.0):
            raise TypeTestError(f"{self.name}: t_event_s = {self.t_event_s:g} s, hold_s = {self.hold_s:g} s must leave "
                                f"at least 1 s of the {self.duration_s:g} s run after the drive ends")

    @property
    def label(self) -> str:
        """The event in words: the drive's torque, % of rated torque, and how long, s (its scenario's description)."""
        return (f"{self.name}: rated load rejected and a driving torque of {self.drive_pct:g} % of rated torque "
                f"for {self.hold_s:g} s")


def forced_overspeed_scenario(forced: ForcedOverspeed, params: EngineParams | None = None, *,
                              noise: bool = True) -> Scenario:
    """The scenario of :class:`ForcedOverspeed`.

    The generator set at rated speed and rated electrical load, the load switched off at
    ``t_event_s`` and the driving torque (a load step of ``-drive_pct`` % of rated torque,
    :class:`plant.scenarios.LoadSchedule` ``steps``) from then for ``hold_s``.

    Parameters
    ----------
    forced : ForcedOverspeed
        The event.
    params : plant.params.EngineParams, optional
        The engine (default ``plant/engine.toml``).
    noise : bool
        The plant's sensor and load noise on.

    Returns
    -------
    plant.scenarios.Scenario
        The scenario.
    """
    params = params if params is not None else load_engine_params()
    rated = float(params.rated.speed_rpm)
    positions = TELEGRAPH_SPEEDS_RPM if rated in TELEGRAPH_SPEEDS_RPM else (rated,)
    kw = params.rated_electrical_w / 1e3
    t0 = forced.t_event_s
    load = LoadSchedule(engage_s=None, electrical_initial_kw=kw, electrical_steps_kw=((t0, -kw),),
                        steps=((t0, -forced.drive_pct / 100.0), (t0 + forced.hold_s, 0.0)))
    return Scenario(f"typetest_{forced.name}", forced.label, forced.duration_s,
                    Telegraph(rated, positions=positions), load, noise=noise, alternator=True)


def loop_request(transport: str, governor: str, sc: Scenario, seed: int, **kw) -> LoopRequest:
    """The closed loop of one type-test run.

    Parameters
    ----------
    transport, governor : str
        A transport of :data:`hil.loop.transport.TRANSPORTS` and a law it runs.
    sc : plant.scenarios.Scenario
        The event's scenario.
    seed : int
        The plant's noise seed.
    **kw
        The rest of :class:`hil.loop.transport.LoopRequest`.

    Returns
    -------
    LoopRequest
        The checked request.

    Raises
    ------
    TypeTestError
        If the transport cannot run the law (the transport table's refusal).
    """
    try:
        return LoopRequest(transport, governor, sc, seed, **kw)
    except TransportError as exc:
        raise TypeTestError(str(exc)) from None
