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
"""

from __future__ import annotations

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

    def __init__(self, inner: Controller, events: list[tuple[float | None, int]]):
        self.inner, self.pending = inner, list(events)
        self.open: tuple[float, int] | None = None
        self.entered = False
        self.windows: list[tuple[float, float, int]] = []

    def start(self, x_rpm: float, u_mg: float) -> None:
        self.inner.start(x_rpm, u_mg)

    def step(self, m: Measurement) -> float:
        u = self.inner.step(m)
        while self.pending and (self.pending[0][0] is None or m.t_s >= self.pending[0][0]):
            t0, d = self.pending.pop(0)
            if self.open is not None:  # the next event before the crossing: the window ends at it
                self.windows.append((self.open[0], m.t_s, self.open[1]))
            self.open, self.entered = (m.t_s if t0 is None else t0, d), False
        if self.open is None:
            return u
        t0, d = self.open
        behind = d * (m.ref_rpm - m.x_rpm)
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
    dt = np.diff(np.concatenate(([t[0]], t)))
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


def limiter_bound(sc: Scenario, seed: int, *, design: Design, params: EngineParams | None = None) -> LimiterBound | None:
    """The limiter's bound on ``sc`` (None for a scenario without discrete events)."""
    events = disturbance_events(sc)
    if not events:
        return None
    ctrl = LimitController(make_controller("DOLMMPC", design), events)
    run = simulate(ctrl, sc, seed, design=design, params=params)
    windows = tuple(ctrl.close(sc.duration_s))
    return LimiterBound(sc.name, windows, iae_rpm_s(run, windows, deficit=True), run)
