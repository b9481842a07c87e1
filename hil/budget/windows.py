"""The honest budget's interrupts and windows (:mod:`hil.budget.isr` replays them): each interrupt an
event with its cycles, 120 deg windows of crank angle over them, the worst window's breakdown and the
summary the report prints."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hil.budget.elf import CLOCK_HZ, BudgetError

# the INTC sources (firmware/port/dg_port_hw.h): eTPU A channel 2, FlexCAN A buffer 0, PIT channel 0
VEC_CRANK, VEC_CAN, VEC_PIT = 70, 155, 301
KINDS = {VEC_CRANK: "control point", VEC_CAN: "CAN receive", VEC_PIT: "timer"}


@dataclass
class Event:
    t_us: int  # unwrapped
    kind: int
    cycles: int  # with the memory system
    own: int  # the instructions' own cycles
    misses: int
    stack: int  # bytes of stack the interrupt used
    parts: dict[str, int] = field(default_factory=dict)
    step: bool = False
    functions: dict[str, int] = field(default_factory=dict)  # own cycles by function


@dataclass
class IsrBudget:
    """The events of one replay and its 120 deg windows."""

    scenario: str
    events: list[Event]
    windows: np.ndarray  # cycles per window (memory system included), one per event that starts one
    windows_own: np.ndarray  # the same windows without the memory system
    h_s: np.ndarray  # the window's 120 deg time
    starts: np.ndarray  # index of the event each window starts at
    ends: np.ndarray  # one past its last event
    steps: int
    warm: bool
    boot_cycles: int = 0  # from reset to the idle loop (the start-up, before the replay's first input)

    @property
    def share(self) -> np.ndarray:
        return self.windows / (CLOCK_HZ * self.h_s)

    def worst(self) -> tuple[int, list[Event]]:
        """The worst window: its first event's index and its events."""
        i = int(np.argmax(self.windows))
        s = int(self.starts[i])
        return s, self.events[s:int(self.ends[i])]

    def stack_by_kind(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for e in self.events:
            k = KINDS[e.kind]
            out[k] = max(out.get(k, 0), e.stack)
        return out


def _windows(name: str, events: list[Event], hs: list[float], steps: int, warm: bool, edges: np.ndarray,
             per_interval: int) -> IsrBudget:
    if not events:
        raise BudgetError(f"{name}: the replay raised no interrupt")
    order = sorted(range(len(events)), key=lambda i: events[i].t_us)  # a tick logged after the tooth it precedes
    events, hs = [events[i] for i in order], [hs[i] for i in order]
    h = np.array(hs, dtype=float)
    finite = np.isfinite(h)
    h[~finite] = np.nanmax(h) if finite.any() else 0.1  # before the first step: the longest h seen (conservative)
    t = np.array([e.t_us for e in events], dtype=float)
    c = np.array([e.cycles for e in events], dtype=float)
    o = np.array([e.own for e in events], dtype=float)
    # crank angle in wheel positions, from the captured edges: an interval between two edges is one
    # position; the gap (1.8 to 4.5 times the interval before it, as the decoder tells it) its three;
    # a longer silence of the sensor the positions the crank turned at the running tooth period (the
    # median of the last eight intervals). The events between edges in proportion to time.
    if edges.size >= 3:
        d = np.diff(edges)
        med = np.array([np.median(d[max(0, i - 8):i]) if i else d[0] for i in range(d.size)])
        prev = np.concatenate(([d[0]], d[:-1]))
        r, q = d / np.maximum(prev, 1.0), d / np.maximum(med, 1.0)
        npos = np.where(q > 4.5, np.round(q), np.where((r > 1.8) & (r < 4.5), 3.0, 1.0))
        pos = np.concatenate(([0.0], np.cumsum(npos)))
        angle = np.interp(t, edges, pos)
        rate_lo, rate_hi = pos[1] / max(d[0], 1.0), 1.0 / max(med[-1], 1.0)
        lo, hi = t < edges[0], t > edges[-1]
        angle[lo] = (t[lo] - edges[0]) * rate_lo
        angle[hi] = pos[-1] + (t[hi] - edges[-1]) * rate_hi
    else:  # (almost) no edges: time at the longest h
        angle = t / (np.max(h) * 1e6) * per_interval
    span = float(per_interval)
    cc, co = np.concatenate(([0.0], np.cumsum(c))), np.concatenate(([0.0], np.cumsum(o)))
    order = np.argsort(angle, kind="stable")
    if not np.all(order == np.arange(angle.size)):  # interp is monotone; kept sorted for searchsorted
        angle = np.maximum.accumulate(angle)
    ends = np.searchsorted(angle, angle + span - 1e-9, side="left")  # [a, a + 120 deg)
    idx = np.arange(len(events))
    win, win_o = cc[ends] - cc[idx], co[ends] - co[idx]
    return IsrBudget(name, events, win, win_o, h, idx, ends, steps, warm)


def worst_breakdown(b: IsrBudget) -> dict[str, int]:
    """The worst window's cycles by part (the replay must have run with ``breakdown=True``)."""
    _, evs = b.worst()
    out: dict[str, int] = {}
    for e in evs:
        for k, v in e.parts.items():
            out[k] = out.get(k, 0) + v
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def worst_functions(b: IsrBudget, n: int = 8) -> list[tuple[str, int]]:
    """The worst window's path: the functions it ran, by their own cycles (inlined code in its
    caller; the replay must have run with ``breakdown=True``), the n largest."""
    _, evs = b.worst()
    out: dict[str, int] = {}
    for e in evs:
        for k, v in e.functions.items():
            out[k] = out.get(k, 0) + v
    return sorted(out.items(), key=lambda kv: -kv[1])[:n]


def describe(evs: list[Event]) -> str:
    """A window's events by source, in order."""
    return ", ".join("edges drained, no step" if e.kind == VEC_CRANK and not e.step else KINDS[e.kind] for e in evs)


def summary(b: IsrBudget, goal_cycles: float) -> dict:
    s, evs = b.worst()
    return {"scenario": b.scenario, "windows": int(b.windows.size), "steps": b.steps,
            "worst": float(b.windows.max()), "p99": float(np.percentile(b.windows, 99)), "mean": float(b.windows.mean()),
            "worst_own": float(b.windows_own.max()), "p99_own": float(np.percentile(b.windows_own, 99)),
            "mean_own": float(b.windows_own.mean()),
            "worst_share_pct": float(b.share.max() * 100),
            "within_goal": bool(b.windows.max() <= goal_cycles),
            "worst_at_s": b.events[s].t_us * 1e-6,
            "worst_events": describe(evs),
            "worst_misses": int(sum(e.misses for e in evs)),
            "control_worst": max((e.cycles for e in b.events if e.kind == VEC_CRANK), default=0),
            "boot_cycles": int(b.boot_cycles),
            "first_step_cycles": next((int(e.cycles) for e in b.events if e.kind == VEC_CRANK and e.step), 0)}
