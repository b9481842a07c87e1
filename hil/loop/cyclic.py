"""The bench's cyclic frames: when the telegraph's SpeedReference (and any frame the DBC gives a
cycle time and a node the bench plays sends) goes out, in simulated time. Every governor of the
one loop gets the reference at the same instants: the bus runs as frames, the direct call as
``set_reference``.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, Sequence

from plant.scenarios import Telegraph

from hil.canbus import cycle_times_s, load_database

BENCH_NODES = ("Plant", "Telegraph")  # the DBC nodes whose frames the bench sends


class ScheduleError(ValueError):
    """A cyclic frame of the bench's nodes has no source for its content."""


class CyclicSource(Protocol):
    """What a cyclic frame carries at a time, and the instants its content changes."""

    changes: Sequence[float]

    def signals(self, t_s: float) -> dict[str, Any]: ...


class TelegraphSource:
    """The bridge telegraph's SpeedReference: its target and ramp, and the governor asked for;
    it changes at each telegraph move."""

    def __init__(self, telegraph: Telegraph, governor: str = "DOLMMPC"):
        self.tg, self.governor = telegraph, governor
        moves, prev = [], telegraph.initial_rpm
        for t, target in telegraph.commands:
            if target != prev:
                moves.append(float(t))
            prev = target
        self.changes = tuple(moves)

    def signals(self, t_s: float) -> dict[str, Any]:
        return {"TargetSpeed": self.tg.target_rpm(t_s), "RampRate": self.tg.ramp_rpm_per_s, "Governor": self.governor}


class CyclicSchedule:
    """When the bench sends its cyclic frames.

    Every frame the DBC gives a cycle time (cantools' ``Message.cycle_time``) and that a node the bench plays sends, at every multiple of its cycle
    time in simulated time from ``start_s`` (default t = 0), and at each change of its content (one frame where the two
    coincide). The periodic grid is not moved by a change.

    Parameters
    ----------
    sources : dict of frame name -> CyclicSource
        What each cyclic frame carries. A cyclic frame of the bench's nodes without a source is
        refused (:class:`ScheduleError`): a cycle time in the DBC is never ignored silently.
    db : cantools Database, optional
    nodes : the DBC nodes the bench plays
    start_s : the first instant (a pre-roll before t = 0 gets its reference frames too)
    """

    def __init__(self, sources: dict[str, CyclicSource], *, db=None, nodes: Sequence[str] = BENCH_NODES,
                 start_s: float = 0.0):
        db = load_database() if db is None else db
        self._frames: list[list] = []  # [name, period_s, source, next periodic index, next change index]
        for name, period in cycle_times_s(db).items():
            if not set(db.get_message_by_name(name).senders) & set(nodes):
                continue
            if name not in sources:
                raise ScheduleError(f"the CAN database gives {name} a cycle time of {period * 1e3:g} ms, but the bench "
                               "has no source for its content")
            # the grid of multiples of the period from start_s on (a pre-roll starts before t = 0)
            self._frames.append([name, period, sources[name], math.ceil(start_s / period - 1e-9), 0])
        self._next_s = self._earliest()

    def _earliest(self) -> float:
        """The instant of the next frame due (the first ``t`` that :meth:`due` would give)."""
        out = math.inf
        for f in self._frames:
            src = f[2]
            tc = src.changes[f[4]] if f[4] < len(src.changes) else math.inf
            out = min(out, f[3] * f[1], tc)
        return out

    @property
    def periods_s(self) -> dict[str, float]:
        """The cycle time of each frame the schedule sends (the DBC's, of the bench's nodes), by frame name, s."""
        return {f[0]: f[1] for f in self._frames}

    def due(self, t_end_s: float) -> list[tuple[float, str, dict[str, Any]]]:
        """The cyclic frames due at or before ``t_end_s`` not yet given.

        Parameters
        ----------
        t_end_s : float
            The end of the step, simulated s.

        Returns
        -------
        list of (float, str, dict)
            (time s, frame name, signals) of each, in time order.
        """
        if t_end_s < self._next_s:  # the loop asks at every step; a frame is due every few
            return []
        out = []
        for f in self._frames:
            name, period, src = f[0], f[1], f[2]
            while True:
                tp = f[3] * period
                tc = src.changes[f[4]] if f[4] < len(src.changes) else math.inf
                t = min(tp, tc)
                if t > t_end_s:
                    break
                if tp <= tc + 1e-9:
                    f[3] += 1
                if tc <= tp + 1e-9:
                    f[4] += 1
                out.append((t, name, src.signals(t)))
        out.sort(key=lambda e: e[0])
        self._next_s = self._earliest()
        return out
