"""The type test's runs: one event through the one closed loop (:func:`run_event`), the judgement of
an event against a class (:func:`judge`), and the whole type test (:func:`run_typetest`): the load
steps for the engine's bmep, the rejection of rated load, and the largest single step per class by
bisection; and the overspeed cut forced (:func:`hil.typetest.overspeed.run_forced_overspeed`, re-exported)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from controllers.design import Design
from plant.params import EngineParams, load_engine_params

from hil.loop.metrics import cycle_mean
from hil.loop.record import Run
from hil.loop.verdict import Limits
from hil.sil.switch import close_loop

from hil.typetest import criteria as cr
from hil.typetest.events import Event, ForcedOverspeed, event_scenario, loop_request
from hil.typetest.limits import ClassLimits, StepSequence, TypeTestError, bmep_bar
from hil.typetest.overspeed import CutResult, run_forced_overspeed

STEADY_WINDOW_S = 3.0  # the final steady speed and the steady band: the last 3 s of each run
INITIAL_WINDOW_S = 1.0  # the initial speed: the second before the event


@dataclass
class EventResult:
    """One event's run and its trace as the criteria read it."""

    event: Event
    run: Run
    rated_rpm: float
    t_s: np.ndarray
    speed_rpm: np.ndarray  # cycle mean of the measured per-firing speed: what the criteria read
    firing_rpm: np.ndarray  # the measured per-firing speed
    true_rpm: np.ndarray  # the plant's true per-firing speed: what the overspeed reads

    @property
    def complete(self) -> bool:
        """The run lasted its duration (a run that stalled, or was cut, has no final steady speed:
        it fails its recovery and steady band)."""
        return float(self.t_s[-1]) >= self.event.duration_s - 0.2

    @property
    def outcome(self) -> str:
        return self.run.verdict.outcome

    def transient_pct(self) -> float:
        return cr.transient_pct(self.t_s, self.speed_rpm, self.event.t_event_s, self.rated_rpm,
                                kind=self.event.kind, window_s=INITIAL_WINDOW_S)

    def recovery_s(self, band_pct: float) -> float:
        if not self.complete:
            return math.inf
        return cr.recovery_s(self.t_s, self.speed_rpm, self.event.t_event_s, self.rated_rpm, band_pct=band_pct,
                             window_s=STEADY_WINDOW_S)

    def steady_band_pct(self) -> float:
        if not self.complete:
            return math.inf
        return cr.steady_band_pct(self.t_s, self.speed_rpm, self.rated_rpm, window_s=STEADY_WINDOW_S)

    def final_rpm(self) -> float:
        if not self.complete:
            return math.nan
        return cr.final_speed(self.t_s, self.speed_rpm, window_s=STEADY_WINDOW_S)

    def initial_rpm(self) -> float:
        return cr.initial_speed(self.t_s, self.speed_rpm, self.event.t_event_s, window_s=INITIAL_WINDOW_S)

    def peak_ratio(self) -> float:
        return cr.peak_ratio(self.t_s, self.true_rpm, self.event.t_event_s, self.rated_rpm)


def run_event(governor: str, event: Event, seed: int, *, transport: str = "float", design: Design | None = None,
              params: EngineParams | None = None) -> EventResult:
    """Run ``event`` with ``governor`` through the one closed loop over ``transport``.

    Parameters
    ----------
    governor : str
        A law of ``controllers/registry.py`` that ``transport`` runs (:mod:`hil.loop.transport`).
    event : Event
        The load step or rejection.
    seed : int
        The plant's noise seed.
    transport : str
        ``"float"`` (the float controller, needs ``design``), ``"direct"`` (the firmware called
        directly) or ``"sil"`` (the firmware over the lockstep SIL bus).
    design : Design, optional
        The float law's design.
    params : EngineParams, optional
        The engine (default ``plant/engine.toml``).

    Returns
    -------
    EventResult
        The judged run and its trace as the criteria read it.

    Raises
    ------
    TypeTestError
        If the transport cannot run the law, the float transport has no design, or the run ended
        before the event.
    """
    params = params if params is not None else load_engine_params()
    sc = event_scenario(event, params)
    # the verdict's band is the study's (10 % of the reference); a type-test step may leave it on purpose
    # (the bisection looks for where a class fails), so the run is judged with a wide band here and the
    # criteria decide
    limits = Limits(band_pct=50.0)
    run = close_loop(loop_request(transport, governor, sc, seed, design=design, params=params, limits=limits,
                              expect="degraded")).run
    t = np.asarray(run.t_s, float)
    if t.size == 0 or t[-1] <= event.t_event_s:
        raise TypeTestError(f"{governor} ({transport}) on {event.name}: the run ended at "
                            f"{t[-1] if t.size else 0.0:.2f} s, before the event ({run.verdict})")
    x = np.asarray(run.speed_rpm, float)
    return EventResult(event, run, float(params.rated.speed_rpm), t, cycle_mean(x), x,
                       np.asarray(run.true_speed_rpm, float))


# ------------------------------------------------------------------------------ judging --
@dataclass(frozen=True)
class Check:
    """One criterion of one event against one class: the measured value, the limit (None: no
    source for it, not judged) and the outcome (True pass, False fail, None not judged)."""

    criterion: str
    value: float
    limit: float | None
    unit: str

    @property
    def ok(self) -> bool | None:
        if self.limit is None:
            return None
        return bool(self.value < self.limit) if self.criterion == "overspeed" else bool(self.value <= self.limit)


CRITERIA = ("transient", "recovery", "steady", "overspeed")


def judge(res: EventResult, cls: ClassLimits, *, overspeed_factor: float) -> list[Check]:
    """The checks of one event against one class.

    The transient change, the recovery time (to the class's band around the final speed), the steady
    band, and on a rejection the overspeed.

    Parameters
    ----------
    res : EventResult
        The event's run.
    cls : ClassLimits
        The class.
    overspeed_factor : float
        The overspeed limit, x rated speed.

    Returns
    -------
    list of Check
        One per criterion (a limit without a source is not judged).
    """
    e = res.event
    tkey = "transient_application_pct" if e.kind == "application" else "transient_rejection_pct"
    band = cls.recovery_band_pct
    rec = res.recovery_s(band) if band is not None else math.nan
    checks = [
        Check("transient", res.transient_pct(), cls.limit(tkey), "% of rated"),
        Check("recovery", rec, cls.recovery_s if band is not None else None, "s"),
        Check("steady", res.steady_band_pct(), cls.steady_band_pct, "% p-p"),
    ]
    if e.kind == "rejection":
        checks.append(Check("overspeed", res.peak_ratio(), overspeed_factor, "x rated"))
    return checks


def passes(checks: list[Check]) -> bool:
    """No judged check fails (an unjudged one, without a limit, does not count)."""
    return all(c.ok is not False for c in checks)


# --------------------------------------------------------------------------- the type test --
@dataclass
class ClassOutcome:
    name: str
    verdict: str  # "pass", "fail", or "pass (incomplete)" when a limit had no source
    max_step_pct: float  # the largest single step from no load found to pass (0: none)
    first_fail_pct: float | None  # the smallest step found to fail (None: 100 % passed)
    runs: int  # closed loops of the bisection (shared runs counted once per class)


@dataclass
class TypeTestResult:
    governor: str
    transport: str
    seed: int
    rated_rpm: float
    bmep_bar: float
    sequence: StepSequence
    classes: dict[str, ClassLimits]
    overspeed_factor: float
    events: list[EventResult]  # the sequence's steps and the rejection, in order
    singles: dict[float, EventResult] = field(default_factory=dict)  # the bisection's runs, by step
    outcomes: dict[str, ClassOutcome] = field(default_factory=dict)
    forced: CutResult | None = None  # the overspeed cut forced (class-independent; None: not run)

    def checks(self, res: EventResult, cls: str) -> list[Check]:
        return judge(res, self.classes[cls], overspeed_factor=self.overspeed_factor)

    @property
    def rejection(self) -> EventResult:
        return next(r for r in self.events if r.event.kind == "rejection")


def sequence_events(seq: StepSequence) -> list[Event]:
    lv = seq.levels_pct
    return [Event(f"step{i + 1}", "application", a, min(b, 100.0)) for i, (a, b) in enumerate(zip(lv, lv[1:]))]


def bisect_max_step(passes_at: Callable[[float], bool], *, max_runs: int, resolution_pct: float = 0.5
                    ) -> tuple[float, float | None, int]:
    """The largest single step (% of rated power, from no load) for which ``passes_at`` holds, by
    bisection on (0, 100] with at most ``max_runs`` calls: (largest passing step, smallest failing
    step or None if 100 % passes, calls made). Assumes a larger step is never easier."""
    if max_runs < 1:
        raise TypeTestError(f"max_runs = {max_runs} must be at least 1")
    calls = 1
    if passes_at(100.0):
        return 100.0, None, calls
    lo, hi = 0.0, 100.0
    while calls < max_runs and hi - lo > resolution_pct:
        mid = round((lo + hi) / 2.0, 3)
        calls += 1
        if passes_at(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi, calls


def run_typetest(governor: str, *, transport: str, seed: int, classes: dict[str, ClassLimits], sequence: StepSequence,
                 design: Design | None = None, params: EngineParams | None = None, max_runs: int = 7,
                 overspeed_factor: float | None = None, progress: Callable[[str], None] | None = None,
                 forced: ForcedOverspeed | None = ForcedOverspeed()) -> TypeTestResult:
    """The type test of ``governor`` over ``transport``.

    Each load step of ``sequence`` (from its level before to its level after), the rejection of rated
    load (100 -> 0 %), and per class the largest single step from no load by bisection (at most
    ``max_runs`` closed loops per class; the runs are shared between the classes); and the overspeed
    cut forced, a criterion of every class: a class fails when the cut does not act.

    Parameters
    ----------
    governor : str
        A law ``transport`` runs (:mod:`hil.loop.transport`).
    transport : str
        ``"float"``, ``"direct"`` or ``"sil"``.
    seed : int
        The plant's noise seed.
    classes : dict of str -> ClassLimits
        The classes to judge against.
    sequence : StepSequence
        The load steps.
    design : Design, optional
        The float law's design (float: required).
    params : plant.params.EngineParams, optional
        The engine.
    max_runs : int
        Closed loops of the bisection per class.
    overspeed_factor : float, optional
        The overspeed limit, x rated (default the verdict's).
    progress : callable, optional
        Told each event's label as it starts.
    forced : ForcedOverspeed or None
        The forced overspeed (None: not run).

    Returns
    -------
    TypeTestResult
        Every event's run and each class's outcome.

    Raises
    ------
    TypeTestError
        If the transport cannot run the law, or a run ends before its event.
    """
    params = params if params is not None else load_engine_params()
    factor = overspeed_factor if overspeed_factor is not None else Limits().overspeed_factor
    say = progress or (lambda _msg: None)

    def run(ev: Event) -> EventResult:
        say(ev.label)
        return run_event(governor, ev, seed, transport=transport, design=design, params=params)

    events = [run(ev) for ev in sequence_events(sequence)]
    events.append(run(Event("rejection", "rejection", 100.0, 0.0)))
    result = TypeTestResult(governor, transport, seed, float(params.rated.speed_rpm), bmep_bar(params), sequence,
                            classes, factor, events)
    if forced is not None:
        say(forced.label)
        result.forced = run_forced_overspeed(governor, seed, transport=transport, design=design, params=params,
                                             forced=forced)
    for name, cls in classes.items():
        result.outcomes[name] = _class_outcome(result, name, cls, run, max_runs=max_runs)
    return result


def _class_outcome(result: TypeTestResult, name: str, cls: ClassLimits, run: Callable[[Event], EventResult], *,
                   max_runs: int) -> ClassOutcome:
    """One class's verdict on the runs of ``result`` and its largest single step by bisection (the
    bisection's runs shared with the other classes through ``result.singles``)."""
    factor = result.overspeed_factor
    used: set[float] = set()

    def passes_at(step: float) -> bool:
        used.add(step)
        if step not in result.singles:
            result.singles[step] = run(Event(f"single_{step:g}", "application", 0.0, step))
        return passes(judge(result.singles[step], cls, overspeed_factor=factor))

    lo, hi, _ = bisect_max_step(passes_at, max_runs=max_runs)
    checks = [c for r in result.events for c in judge(r, cls, overspeed_factor=factor)]
    if not passes(checks) or (result.forced is not None and not result.forced.ok):
        verdict = "fail"
    elif any(c.ok is None for c in checks):
        verdict = "pass (incomplete)"
    else:
        verdict = "pass"
    return ClassOutcome(name, verdict, lo, hi, len(used))
