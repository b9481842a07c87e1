"""The type test's runs: one event through the one closed loop (:func:`run_event`), the judgement of
an event against a class (:func:`judge`), and the whole type test (:func:`run_typetest`): the load
steps for the engine's bmep, the rejection of rated load, and the largest single step per class by
bisection; and the overspeed cut forced (:func:`run_forced_overspeed`)."""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from controllers.config import load_design_params
from controllers.design import Design
from plant.params import EngineParams, load_engine_params

from hil.canbus import choice_value
from hil.canbus.logs import read_log
from hil.host.ecu import FAULT_NAMES
from hil.loop.metrics import cycle_mean
from hil.loop.record import Run
from hil.loop.transport import LoopRequest, TransportError
from hil.loop.verdict import Limits, parse_expect
from hil.sil.switch import close_loop
from hil.sil.transport import mode_number

from hil.typetest import criteria as cr
from hil.typetest.events import Event, ForcedOverspeed, event_scenario, forced_overspeed_scenario
from hil.typetest.limits import ClassLimits, StepSequence, TypeTestError, bmep_bar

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


def _request(transport: str, governor: str, sc, seed: int, **kw) -> LoopRequest:
    """The closed loop of one type-test run; a transport that cannot run it is a :class:`TypeTestError`."""
    try:
        return LoopRequest(transport, governor, sc, seed, **kw)
    except TransportError as exc:
        raise TypeTestError(str(exc)) from None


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
    run = close_loop(_request(transport, governor, sc, seed, design=design, params=params, limits=limits,
                              expect="degraded")).run
    t = np.asarray(run.t_s, float)
    if t.size == 0 or t[-1] <= event.t_event_s:
        raise TypeTestError(f"{governor} ({transport}) on {event.name}: the run ended at "
                            f"{t[-1] if t.size else 0.0:.2f} s, before the event ({run.verdict})")
    x = np.asarray(run.speed_rpm, float)
    return EventResult(event, run, float(params.rated.speed_rpm), t, cycle_mean(x), x,
                       np.asarray(run.true_speed_rpm, float))


# ------------------------------------------------------------------- the forced overspeed --
@dataclass
class CutResult:
    """The forced overspeed of one governor over one transport, and the check of its cut.

    Its trace, where the governor said its cut was on (:class:`~hil.typetest.events.ForcedOverspeed`).
    ``cut_on`` is per row of the record: the float governor's cut state after its step
    (:class:`hil.loop.governor.FloatGovernor` ``cut``), the firmware's mode after its step (called
    directly: ``DG_MODE_OVERSPEED``), or the Mode of the last EcuMode frame on the bus at the row's
    control point (SIL: read back from the frame log). ``faults`` the fault bits the firmware reported
    (direct: its status word; SIL: every FaultWord of its EcuMode frames), () for float.
    """

    forced: ForcedOverspeed
    governor: str
    transport: str
    run: Run
    rated_rpm: float
    cut_rpm: float
    resume_rpm: float
    t_s: np.ndarray
    speed_rpm: np.ndarray  # the measured per-firing speed: what the cut reads (dg_gov.c's x)
    true_rpm: np.ndarray
    u_mg: np.ndarray  # the fuel applied to each firing
    cut_on: np.ndarray  # bool per row
    faults: tuple[str, ...] = ()

    @property
    def peak_ratio(self) -> float:
        return float(self.true_rpm.max()) / self.rated_rpm

    @property
    def forced_past_cut(self) -> bool:
        """The measured speed went above the cut (else the test did not force anything)."""
        return bool((self.speed_rpm > self.cut_rpm).any())

    def _first_above(self) -> int:
        return int(np.flatnonzero(self.speed_rpm > self.cut_rpm)[0])

    def _first_below_resume(self) -> int | None:
        """The first row after the cut first engaged with the speed below the resume speed."""
        k0 = self._first_above()
        below = np.flatnonzero(self.speed_rpm[k0:] < self.resume_rpm)
        return k0 + int(below[0]) if below.size else None

    @property
    def fuel_above_cut_mg(self) -> float:
        """The most fuel given to any firing decided above the cut speed (0: the cut held)."""
        sel = self.speed_rpm > self.cut_rpm
        return float(self.u_mg[sel].max()) if sel.any() else math.nan

    @property
    def fuel_in_hysteresis_mg(self) -> float:
        """The most fuel from the cut's first engagement until the speed first falls below the
        resume speed (0: the cut held through the hysteresis band)."""
        if not self.forced_past_cut:
            return math.nan
        k0, k1 = self._first_above(), self._first_below_resume()
        return float(self.u_mg[k0:k1].max())

    @property
    def resume(self) -> tuple[float, float] | None:
        """(time s, measured speed r/min) of the first firing fuelled again after the cut, or None."""
        k1 = self._first_below_resume() if self.forced_past_cut else None
        if k1 is None:
            return None
        fuelled = np.flatnonzero(self.u_mg[k1:] > 0.0)
        if not fuelled.size:
            return None
        k = k1 + int(fuelled[0])
        return float(self.t_s[k]), float(self.speed_rpm[k])

    @property
    def cut_reported(self) -> bool:
        """The governor said its cut was on above the cut speed (float: its state; firmware: Mode
        OVERSPEED, and the DG_FAULT_OVERSPEED bit in its fault word)."""
        said = bool(self.cut_on[self.speed_rpm > self.cut_rpm].any()) if self.forced_past_cut else False
        return said and (self.transport == "float" or "OVERSPEED" in self.faults)

    @property
    def cut_released(self) -> bool:
        """The cut was off again at the end of the run (the governor left OVERSPEED below resume)."""
        return not bool(self.cut_on[-5:].any())

    @property
    def final_rpm(self) -> float:
        return cr.final_speed(self.t_s, self.speed_rpm, window_s=2.0)

    @property
    def governed_back(self) -> bool:
        """The speed over the last 2 s is within 1 % of rated of the rated speed."""
        return abs(self.final_rpm - self.rated_rpm) <= 0.01 * self.rated_rpm

    def failures(self) -> list[str]:
        """Why the check fails.

        Returns
        -------
        list of str
            One line per failed part of the check ([] when the cut acts).
        """
        out = []
        if not self.forced_past_cut:
            return [f"not forced: the measured speed never passed the cut ({self.speed_rpm.max():.0f} r/min, "
                    f"cut {self.cut_rpm:.0f})"]
        if self.fuel_above_cut_mg > 0.0:
            out.append(f"fuel {self.fuel_above_cut_mg:.2f} mg above the cut")
        if self.fuel_in_hysteresis_mg > 0.0:
            out.append(f"fuel {self.fuel_in_hysteresis_mg:.2f} mg before the speed fell below the resume speed")
        if not self.cut_reported:
            out.append("the cut was not reported" + ("" if self.transport == "float" else
                                                     f" (faults {', '.join(self.faults) or 'none'})"))
        if self.resume is None:
            out.append("no fuel again below the resume speed")
        if not self.cut_released:
            out.append("the cut still on at the end")
        if not self.governed_back:
            out.append(f"final speed {self.final_rpm:.0f} r/min, not back within 1 % of rated")
        return out

    @property
    def ok(self) -> bool:
        return not self.failures()


def _sil_modes(log_path, t_s: np.ndarray) -> np.ndarray:
    """Per row, whether the last EcuMode frame sent at or before the row's time said OVERSPEED."""
    over = choice_value("EcuMode", "Mode", "OVERSPEED")
    frames = [(d.timestamp, mode_number(d.signals["Mode"]) == over) for d in read_log(log_path) if d.name == "EcuMode"]
    if not frames:
        return np.zeros(t_s.shape, bool)
    ft = np.array([f[0] for f in frames])
    fm = np.array([f[1] for f in frames])
    k = np.searchsorted(ft, t_s, side="right") - 1
    return np.where(k >= 0, fm[np.clip(k, 0, None)], False)


def run_forced_overspeed(governor: str, seed: int, *, transport: str = "float", design: Design | None = None,
                         params: EngineParams | None = None, forced: ForcedOverspeed | None = None) -> CutResult:
    """Force ``governor`` past its overspeed cut and record where it cut.

    The cut speeds are the design's (``limits.overspeed_factor`` and ``overspeed_resume_factor`` x
    rated speed; for the firmware the generated calibration of the same values).

    Parameters
    ----------
    governor : str
        A law ``transport`` runs.
    seed : int
        The plant's noise seed.
    transport : str
        As :func:`run_event`.
    design : Design, optional
        The float law's design (float: required).
    params : plant.params.EngineParams, optional
        The engine.
    forced : ForcedOverspeed, optional
        The event (default :class:`~hil.typetest.events.ForcedOverspeed`).

    Returns
    -------
    CutResult
        The trace and the check of the cut.

    Raises
    ------
    TypeTestError
        If the transport cannot run the law, or the float transport has no design.
    """
    params = params if params is not None else load_engine_params()
    forced = forced if forced is not None else ForcedOverspeed()
    sc = forced_overspeed_scenario(forced, params)
    limits = Limits(band_pct=50.0)
    expect = parse_expect("lost:overspeed")
    cut_on: list[bool] = []

    def watch(gov):  # per row: the float governor's cut state, the firmware's mode after its step
        if transport == "float":
            return lambda _row: cut_on.append(gov.cut)
        over = int(gov.ecu.lib.DG_MODE_OVERSPEED)
        return lambda _row: cut_on.append(gov.ecu.mode == over)

    faults: tuple[str, ...] = ()
    with tempfile.TemporaryDirectory(prefix="dieselgov-forced-") as tmp:
        log = Path(tmp) / "forced.asc" if transport == "sil" else None
        req = _request(transport, governor, sc, seed, design=design, params=params, limits=limits, expect=expect,
                       log=log, on_row=None if transport == "sil" else watch)
        out = close_loop(req)
        run = out.run
        if transport == "sil":  # the Mode of the EcuMode frames on the bus, read back from the frame log
            cut_on = list(_sil_modes(log, np.asarray(run.t_s, float)))
    if transport == "direct":
        faults = tuple(out.governor.ecu.faults)
    elif transport == "sil":
        word = int(out.sil.extra["faults_reported"])
        faults = tuple(n for bit, n in enumerate(FAULT_NAMES) if word >> bit & 1)
    dp = design.params if design is not None else load_design_params(None)
    rated = float(params.rated.speed_rpm)
    t = np.asarray(run.t_s, float)
    return CutResult(forced, governor, transport, run, rated, dp.overspeed_factor * rated,
                     dp.overspeed_resume_factor * rated, t, np.asarray(run.speed_rpm, float),
                     np.asarray(run.true_speed_rpm, float), np.asarray(run.u_mg, float),
                     np.asarray(cut_on[:t.size], bool), faults)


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
        used: set[float] = set()

        def passes_at(step: float) -> bool:
            used.add(step)
            if step not in result.singles:
                result.singles[step] = run(Event(f"single_{step:g}", "application", 0.0, step))
            return passes(judge(result.singles[step], cls, overspeed_factor=factor))

        lo, hi, _ = bisect_max_step(passes_at, max_runs=max_runs)
        checks = [c for r in events for c in judge(r, cls, overspeed_factor=factor)]
        if not passes(checks) or (result.forced is not None and not result.forced.ok):
            verdict = "fail"
        elif any(c.ok is None for c in checks):
            verdict = "pass (incomplete)"
        else:
            verdict = "pass"
        result.outcomes[name] = ClassOutcome(name, verdict, lo, hi, len(used))
    return result
