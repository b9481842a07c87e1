"""What the limiter leaves to any governor: a lower bound on the IAE of the transient scenarios.

After a disturbance (the closed loop entered on a start, a load applied or thrown off, a telegraph
move) no governor can bring the speed back faster than one that gives the most fuel the limiter
allows (``u_lmt``: the smoke limit on the boost, and u_max) while the speed is below the reference,
or no fuel while it is above: on this plant more fuel never lowers a later speed (more fuel, more
torque and more exhaust energy, so more boost and a higher smoke limit), so the speed of that
*limit governor* bounds every governor's speed from the reference's side until it first reaches
the reference. Over each such window (from the event to that first crossing) the limit governor's
deficit (its error on the window's side, ∫ max(d (reference - speed), 0) dt) is a lower bound on
any governor's IAE over the same window, from the same state; a scenario's bound is the sum over
its windows, and no governor's IAE over the scenario is below it.

So ``bound / IAE of the best tuned PID`` is the lowest IAE ratio any governor can reach against
that PID: where it exceeds the goal's 0.7, the limiter (and the plant's boost lag behind it) makes
the goal unreachable, whatever the controller. The bound is not tight: it ignores what happens
after the first crossing (the overshoot, the settling, the firing-to-firing ripple) and what
happens between events.

The limit governor (:class:`LimitController`) is DOLMMPC outside the windows (it steps DOLMMPC
at every firing, so its observer follows the applied fuel, and hands over to it at each crossing),
and the direction of each window is the event's (a load put on or a move up: full fuel), not the
measured error's, which is noise at the event's instant. Scenarios with no discrete event
(``steady``, the sea state of ``periodic_load``) have no bound here.

That limit governor knows when a load comes: it acts at the event's first control point, before the
speed has moved. The **causal** bound (``limiter_bound(..., causal=True)``) lets it act on a load
event only once the measured error on the event's side leaves the noise it had before the event
(:data:`DETECT_SIGMAS` standard deviations of the error over the :data:`NOISE_S` before it, at least
:data:`DETECT_MIN_RPM`); a telegraph move and the closed-loop entry are commanded, so known at once.
It bounds every governor that cannot tell a load from its speed noise sooner (an assumption, not a
theorem: a governor may guess), and over the same windows from the event on.

Where there are no events (the seas, steady running) :func:`limited_share` says how much of a run's
IAE accrued while the governor had no authority left in the direction it needed: the speed behind
the reference with the fuel at the limiter's bound, or ahead of it with no fuel. A governor that
lowers the IAE by more than the rest of the share must reach the limiter sooner or from a better
state; in a heavy sea most of the best PID's IAE is of that kind.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from controllers.base import Controller, Measurement
from controllers.design import Design
from plant.params import EngineParams
from plant.scenarios import Scenario

from hil.loop import metrics
from hil.loop.record import Run

from hil.study.runs import make_controller, simulate

# a window that the limit governor's speed never enters (the full fuel outran the load) closes
# after this long past its event: the bound of such a window is what accrued until then
_OPEN_S = 0.05
_FULL, _NONE = 1e9, -1e9  # the loop's limiter clamps these to u_lmt and to 0
DETECT_SIGMAS = 3.0  # the causal bound: a load is seen once the error leaves 3 sigma of the noise before it ..
DETECT_MIN_RPM = 0.5  # .. and at least this far, r/min
NOISE_S = 0.5  # .. the noise measured over this long before the event
AT_LIMIT_MG = 0.5  # limited_share: the fuel within this of the limiter's bound (or of 0) is at the limit


def disturbance_events(sc: Scenario) -> list[tuple[float | None, int]]:
    """The scenario's discrete events as (time in s, direction): +1 where the speed falls behind
    the reference (closed-loop entry of a start, a load applied, a move up), -1 where it runs ahead
    (a load thrown off, a move down). The start's time is None: the closed-loop entry."""
    ev: list[tuple[float | None, int]] = [(None, +1)] if sc.start_from_rest else []
    prev = sc.telegraph.initial_rpm
    for t, target in sc.telegraph.commands:
        if target != prev:
            ev.append((float(t), 1 if target > prev else -1))
        prev = target
    ld = sc.load
    if ld.engage_s is not None and ld.engage_s > 0:
        ev.append((float(ld.engage_s), +1))
    prev_frac = 0.0
    for t, frac in ld.steps:
        if frac != prev_frac:
            ev.append((float(t), 1 if frac > prev_frac else -1))
        prev_frac = frac
    on = ld.electrical_initial_kw
    for t, kw in ld.electrical_steps_kw:
        if kw:
            ev.append((float(t), 1 if kw > 0 else -1))
        on += kw
    return sorted(ev, key=lambda e: -1.0 if e[0] is None else e[0])


class LimitController(Controller):
    """Full fuel (or none) from each event until the speed first reaches the reference, ``inner``
    (a float controller, stepped every firing) otherwise; the windows it closed in ``windows``."""

    name = "LIMIT"

    def __init__(self, inner: Controller, events: list[tuple[float | None, int]], *,
                 detect: frozenset[float] = frozenset()):
        self.inner, self.pending = inner, list(events)
        self.detect = detect  # the events (times) acted on only once seen in the error (the causal bound)
        self.open: tuple[float, int] | None = None
        self.entered = False
        self.seen = True
        self.threshold_rpm = 0.0
        self.errors: deque[tuple[float, float]] = deque()  # (t, error) over the last NOISE_S (causal bound only)
        self.windows: list[tuple[float, float, int]] = []

    def start(self, x_rpm: float, u_mg: float) -> None:
        self.inner.start(x_rpm, u_mg)

    def step(self, m: Measurement) -> float:
        u = self.inner.step(m)
        err = m.ref_rpm - m.x_rpm
        while self.pending and (self.pending[0][0] is None or m.t_s >= self.pending[0][0]):
            t0, d = self.pending.pop(0)
            if self.open is not None:  # the next event before the crossing: the window ends at it
                self.windows.append((self.open[0], m.t_s, self.open[1]))
            self.open, self.entered = (m.t_s if t0 is None else t0, d), False
            self.seen = t0 not in self.detect
            if not self.seen:
                noise = [e for _, e in self.errors]
                self.threshold_rpm = max(DETECT_SIGMAS * float(np.std(noise)) if len(noise) > 1 else 0.0,
                                         DETECT_MIN_RPM)
        if self.detect:
            while self.errors and m.t_s - self.errors[0][0] > NOISE_S:
                self.errors.popleft()
            self.errors.append((m.t_s, err))
        if self.open is None:
            return u
        t0, d = self.open
        behind = d * err
        if not self.seen:  # the causal bound: the load not told from the noise yet, the inner governor's fuel
            if behind <= self.threshold_rpm:
                if behind < 0 and m.t_s - t0 > _OPEN_S:  # never seen: the window closes as one never entered
                    self.windows.append((t0, m.t_s, d))
                    self.open = None
                return u
            self.seen = True
        self.entered = self.entered or behind > 0
        if behind < 0 and (self.entered or m.t_s - t0 > _OPEN_S):
            self.windows.append((t0, m.t_s, d))
            self.open = None
            return u
        return _FULL if d > 0 else _NONE

    def telemetry(self) -> dict[str, float]:
        return self.inner.telemetry()

    def close(self, end_s: float) -> list[tuple[float, float, int]]:
        """The windows, one still open at the end closed there."""
        if self.open is not None:
            self.windows.append((self.open[0], end_s, self.open[1]))
            self.open = None
        return self.windows


def iae_rpm_s(run: Run, windows=None, *, deficit: bool = False) -> float:
    """The study's IAE (|reference - speed| over the closed-loop firings), over ``windows`` only
    ((t0, t1, direction) each, inclusive) or the whole run. ``deficit``: only the error on the
    window's side (the speed behind the reference in its direction), what the bound bounds: the
    limit governor's speed is the furthest in that direction, so its deficit is the least, and any
    governor's |error| is at least its own deficit."""
    if windows is None:
        return metrics.iae_rpm_s(run)
    t, cl = run.t_s, run.closed_loop
    if t.size == 0:
        return float("nan")
    dt = metrics.firing_dt_s(t)
    e = run.ref_rpm - run.speed_rpm
    total = 0.0
    for t0, t1, d in windows:
        sel = (t >= t0) & (t <= t1) & cl
        part = np.maximum(d * e[sel], 0.0) if deficit else np.abs(e[sel])
        total += float(np.sum(part * dt[sel]))
    return total


@dataclass(frozen=True)
class LimiterBound:
    """The limit governor's run over one scenario and the IAE it bounds."""

    scenario: str
    windows: tuple[tuple[float, float, int], ...]  # (from s, to s, direction)
    bound_iae_rpm_s: float  # the limit governor's deficit over the windows (:func:`iae_rpm_s`)
    run: Run

    def in_windows(self, run: Run) -> float:
        """``run``'s IAE over these windows (>= the bound, within the plant's non-monotonicity)."""
        return iae_rpm_s(run, self.windows)


def load_event_times(sc: Scenario) -> frozenset[float]:
    """The times of ``sc``'s events that are loads (a governor learns of them from the speed), not
    commands (the telegraph's moves, the closed-loop entry: known when they come)."""
    moves = {float(t) for t, _ in sc.telegraph.commands}
    return frozenset(t for t, _ in disturbance_events(sc) if t is not None and t not in moves)


def limiter_bound(sc: Scenario, seed: int, *, design: Design, params: EngineParams | None = None,
                  causal: bool = False) -> LimiterBound | None:
    """The limiter's bound on ``sc`` (None for a scenario without discrete events); ``causal``: the
    limit governor acts on a load only once it is seen in the error (module docstring)."""
    events = disturbance_events(sc)
    if not events:
        return None
    ctrl = LimitController(make_controller("DOLMMPC", design), events,
                           detect=load_event_times(sc) if causal else frozenset())
    run = simulate(ctrl, sc, seed, design=design, params=params)
    windows = tuple(ctrl.close(sc.duration_s))
    return LimiterBound(sc.name, windows, iae_rpm_s(run, windows, deficit=True), run)


def limited_share(run: Run) -> float:
    """The share of ``run``'s IAE (:func:`iae_rpm_s`) accrued at the limit: behind the reference with
    the fuel within :data:`AT_LIMIT_MG` of the limiter's bound, or ahead of it with the fuel within
    that of 0 (NaN for a run without IAE or without the limiter's bound recorded)."""
    t, cl = run.t_s, run.closed_loop
    if t.size == 0:
        return float("nan")
    dt = metrics.firing_dt_s(t)
    e = run.ref_rpm - run.speed_rpm
    w = np.where(cl, np.abs(e) * dt, 0.0)
    total = float(np.sum(w))
    if total <= 0.0 or not np.all(np.isfinite(run.u_lmt_mg[cl])):
        return float("nan")
    top = (run.u_mg >= run.u_lmt_mg - AT_LIMIT_MG) & (e > 0)
    bottom = (run.u_mg <= AT_LIMIT_MG) & (e < 0)
    return float(np.sum(w[top | bottom])) / total
