"""The schedules a scenario is made of: the bridge telegraph (the reference speed) and the load on
the shaft (:class:`LoadSchedule`, bound to one engine and seed as :class:`BoundLoad`).

Both are data, validated on construction (a :class:`ScenarioError` names the field and its
allowed range); :mod:`plant.scenarios` puts them together with an initial condition and a
duration.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from .loads import LoadState

__all__ = ["BoundLoad", "LoadSchedule", "MAX_ELECTRICAL_KW", "ScenarioError", "TELEGRAPH_SPEEDS_RPM", "Telegraph"]

TELEGRAPH_SPEEDS_RPM = (600.0, 900.0, 1200.0, 1500.0)
MAX_ELECTRICAL_KW = 10e3  # the schema's bound on an electrical load (the engine file's is 10 MW)


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


class ScenarioError(ValueError):
    """A scenario or one of its parameters is malformed."""


def _require(cond: bool, msg: str) -> None:
    if not cond:
        raise ScenarioError(msg)


@dataclass(frozen=True)
class Telegraph:
    """The bridge telegraph: fixed reference speeds, changed in steps and followed at a ramp rate.

    Attributes
    ----------
    initial_rpm : float
        position at t = 0.
    commands : tuple of (time_s, speed_rpm)
        telegraph moves; each speed must be one of ``positions``.
    ramp_rpm_per_s : float
        largest rate of change of the reference speed.
    positions : tuple of float
        the telegraph's reference speeds, ascending.
    """

    initial_rpm: float
    commands: tuple[tuple[float, float], ...] = ()
    ramp_rpm_per_s: float = 100.0
    positions: tuple[float, ...] = TELEGRAPH_SPEEDS_RPM

    def __post_init__(self) -> None:
        pos = self.positions
        _require(len(pos) >= 1 and all(b > a for a, b in zip(pos, pos[1:])) and pos[0] > 0,
                 f"telegraph positions {pos} must be positive and strictly ascending (no duplicates)")
        _require(self.initial_rpm in pos, f"telegraph initial_rpm {self.initial_rpm} is not a position of {pos}")
        _require(math.isfinite(self.ramp_rpm_per_s) and self.ramp_rpm_per_s > 0,
                 f"telegraph ramp_rpm_per_s = {self.ramp_rpm_per_s} must be > 0")
        last = 0.0
        for t, s in self.commands:
            _require(t >= last, f"telegraph command times must be ascending and >= 0, got {t} after {last}")
            _require(s in pos, f"telegraph command speed {s} r/min is not a position of {pos}")
            last = t

    @cached_property
    def breakpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """(time_s, reference_rpm) corners of the ramp-limited reference."""
        ramp = self.ramp_rpm_per_s
        ts, rs = [0.0], [self.initial_rpm]
        t, r, target = 0.0, self.initial_rpm, self.initial_rpm
        for t_cmd, new_target in self.commands:
            t_reach = t + abs(target - r) / ramp
            if t_reach <= t_cmd:  # the previous ramp has ended: corner at its end
                if t_reach > t:
                    ts.append(t_reach)
                    rs.append(target)
                r = target
            else:  # a new command while ramping: the ramp is cut at the command
                r += math.copysign(ramp * (t_cmd - t), target - r)
            t = t_cmd
            ts.append(t)
            rs.append(r)
            target = new_target
        ts.append(t + abs(target - r) / ramp)
        rs.append(target)
        return np.asarray(ts), np.asarray(rs)

    @cached_property
    def _constant_rpm(self) -> np.float64 | None:
        """The reference when it never moves (np.interp of constant values gives that value
        exactly, at any finite time), else None."""
        rs = self.breakpoints[1]
        return rs[0] if bool(np.all(rs == rs[0])) else None

    def reference_rpm(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """The ramp-limited reference speed at ``t_s``.

        Parameters
        ----------
        t_s : float or numpy.ndarray
            time, s.

        Returns
        -------
        float or numpy.ndarray
            the reference, r/min (np.interp of :attr:`breakpoints`).
        """
        const = self._constant_rpm
        if const is not None and type(t_s) is float and math.isfinite(t_s):  # the loop asks every firing
            return const
        ts, rs = self.breakpoints
        return np.interp(t_s, ts, rs)

    def target_rpm(self, t_s: float) -> float:
        """The telegraph position in force at ``t_s`` (where the ramp is heading).

        Parameters
        ----------
        t_s : float
            time, s.

        Returns
        -------
        float
            the position, r/min.
        """
        target = self.initial_rpm
        for t_cmd, speed in self.commands:
            if t_cmd > t_s:
                break
            target = speed
        return target

    def projected_rpm(self, t_s: float, ahead_s: np.ndarray) -> np.ndarray:
        """The reference ``ahead_s`` seconds on as an ECU can know it at ``t_s``.

        The ramp from the present reference toward the present target, no future telegraph moves.

        Parameters
        ----------
        t_s : float
            the present, s.
        ahead_s : numpy.ndarray
            how far ahead, s.

        Returns
        -------
        numpy.ndarray
            the projected reference, r/min, the shape of ``ahead_s``.
        """
        r, target = float(self.reference_rpm(t_s)), self.target_rpm(t_s)
        step = np.minimum(self.ramp_rpm_per_s * np.asarray(ahead_s), abs(target - r))
        return r + math.copysign(1.0, target - r) * step


@dataclass(frozen=True)
class LoadSchedule:
    """Load on the shaft line over time, in fractions of the rated torque.

    Attributes
    ----------
    engage_s : float or None
        gearbox engagement time (0: engaged from the start; None: never).
    factor : float
        propeller-curve multiplier while engaged.
    steps : tuple of (time_s, fraction)
        from ``time_s`` on, an extra load of ``fraction`` × rated torque (the last one holds).
    periodic_fraction, periodic_period_s, periodic_start_s : float
        sea-state oscillation from ``periodic_start_s`` on:
        ``periodic_fraction`` × rated torque × sin(2π (t − start) / period).
    noise_fraction : float
        1-sigma white load noise (fraction of rated torque), held for 10 ms, seeded.
    electrical_initial_kw : float
        electrical load on the alternator at t = 0 (kW, generator-set operation).
    electrical_steps_kw : tuple of (time_s, kW)
        electrical load switched on (+) or off (-) at ``time_s``, added to what is on; the load
        on never goes below 0. The shaft sees P / (eta omega) at the present speed.
    """

    engage_s: float | None = 0.0
    factor: float = 1.0
    steps: tuple[tuple[float, float], ...] = ()
    periodic_fraction: float = 0.0
    periodic_period_s: float = 5.0
    periodic_start_s: float = 0.0
    noise_fraction: float = 0.0
    electrical_initial_kw: float = 0.0
    electrical_steps_kw: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        _require(self.engage_s is None or self.engage_s >= 0, f"engage_s = {self.engage_s} must be >= 0 or None")
        _require(0.0 <= self.factor <= 2.0, f"load factor = {self.factor} out of range; allowed [0, 2]")
        last = 0.0
        for t, frac in self.steps:
            _require(t >= last, f"load step times must be ascending and >= 0, got {t} after {last}")
            _require(-1.0 <= frac <= 1.0, f"load step fraction {frac} out of range; allowed [-1, 1]")
            last = t
        _require(0.0 <= self.periodic_fraction <= 1.0, f"periodic_fraction = {self.periodic_fraction}; allowed [0, 1]")
        _require(self.periodic_period_s > 0, f"periodic_period_s = {self.periodic_period_s} must be > 0")
        _require(self.periodic_start_s >= 0, f"periodic_start_s = {self.periodic_start_s} must be >= 0")
        _require(0.0 <= self.noise_fraction <= 0.2, f"noise_fraction = {self.noise_fraction}; allowed [0, 0.2]")
        kw0 = self.electrical_initial_kw
        _require(_finite(kw0) and 0.0 <= kw0 <= MAX_ELECTRICAL_KW,
                 f"electrical_initial_kw = {kw0!r} out of range; allowed [0, {MAX_ELECTRICAL_KW:g}]")
        last, on = 0.0, self.electrical_initial_kw
        for step in self.electrical_steps_kw:
            _require(isinstance(step, tuple) and len(step) == 2,
                     f"electrical_steps_kw: each step is a (time_s, kW) pair, got {step!r}")
            t, kw = step
            _require(_finite(t) and t >= last,
                     f"electrical_steps_kw: times must be ascending and >= 0, got {t!r} after {last:g}")
            _require(_finite(kw) and abs(kw) <= MAX_ELECTRICAL_KW,
                     f"electrical_steps_kw: step {kw!r} kW at t = {t:g} s out of range; "
                     f"allowed [-{MAX_ELECTRICAL_KW:g}, {MAX_ELECTRICAL_KW:g}]")
            on += kw
            _require(-1e-9 <= on <= MAX_ELECTRICAL_KW,
                     f"electrical_steps_kw: the load on after the step at t = {t:g} s is {on:g} kW; "
                     f"allowed [0, {MAX_ELECTRICAL_KW:g}]")
            last = t

    @property
    def electrical(self) -> bool:
        """An electrical load at some time (generator-set operation)."""
        return bool(self.electrical_initial_kw or any(kw for _, kw in self.electrical_steps_kw))

    @property
    def change_times_s(self) -> tuple[float, ...]:
        """The times the load changes in steps: torque steps, engagement after t = 0, electrical
        steps (ascending, without repeats)."""
        times = {t for t, _ in self.steps} | {t for t, _ in self.electrical_steps_kw}
        if self.engage_s is not None and self.engage_s > 0:
            times.add(self.engage_s)
        return tuple(sorted(times))

    def electrical_kw(self, t_s: float) -> float:
        """The electrical load on at ``t_s``.

        Parameters
        ----------
        t_s : float
            time, s.

        Returns
        -------
        float
            the load, kW (never below 0).
        """
        on = self.electrical_initial_kw
        for t, kw in self.electrical_steps_kw:
            if t > t_s:
                break
            on += kw
        return max(0.0, on)

    def bind(self, rated_torque_nm: float, seed: int, duration_s: float) -> "BoundLoad":
        """The schedule for one engine and one seed.

        Parameters
        ----------
        rated_torque_nm : float
            the engine's rated torque (the fractions' unit), N m.
        seed : int
            the load noise's seed.
        duration_s : float
            how long the noise sequence runs, s.

        Returns
        -------
        BoundLoad
            ``load(t_s) -> LoadState``.
        """
        return BoundLoad(self, rated_torque_nm, seed, duration_s)


class BoundLoad:
    """A :class:`LoadSchedule` for one engine and one seed: ``load(t_s) -> LoadState``.

    The noise is a deterministic function of time (a seeded sequence on a 10 ms grid), so the
    same seed gives the same load however often it is sampled. The engine samples it at every
    step: the schedule is held as Python lists (``bisect`` in place of ``np.searchsorted``, the
    same indices and values).
    """

    NOISE_STEP_S = 0.01

    def __init__(self, schedule: LoadSchedule, rated_torque_nm: float, seed: int, duration_s: float):
        self.schedule = schedule
        self.rated = rated_torque_nm
        n = int(math.ceil(duration_s / self.NOISE_STEP_S)) + 2
        rng = np.random.default_rng([seed, 0x10AD])
        self._noise = (rng.standard_normal(n) * schedule.noise_fraction * rated_torque_nm).tolist()
        self._step_t = [float(t) for t, _ in schedule.steps]
        self._step_v = (np.array([f for _, f in schedule.steps]) * rated_torque_nm).tolist()
        # the electrical load in W after each switching (cumulative, never below 0)
        self._el_t = [float(t) for t, _ in schedule.electrical_steps_kw]
        self._el_v = (np.maximum(0.0, schedule.electrical_initial_kw
                                 + np.cumsum([kw for _, kw in schedule.electrical_steps_kw])) * 1e3).tolist()
        self._el_0 = schedule.electrical_initial_kw * 1e3
        self._engage_s = schedule.engage_s
        self._periodic_start_s = schedule.periodic_start_s
        self._periodic_period_s = schedule.periodic_period_s

    def extra_nm(self, t_s: float, *, noise: bool = True) -> float:
        """Extra load torque (N m) at ``t_s``: steps, oscillation and (unless ``noise=False``) noise."""
        s = self.schedule
        extra = 0.0
        if self._step_t:
            k = bisect_right(self._step_t, t_s)
            if k:
                extra = self._step_v[k - 1]
        if s.periodic_fraction and t_s >= self._periodic_start_s:
            phase = 2.0 * math.pi * (t_s - self._periodic_start_s) / self._periodic_period_s
            extra += s.periodic_fraction * self.rated * math.sin(phase)
        if noise and s.noise_fraction:
            noise_nm = self._noise
            extra += noise_nm[min(int(t_s / self.NOISE_STEP_S), len(noise_nm) - 1)]
        return extra

    def electrical_w(self, t_s: float) -> float:
        """The electrical load on the alternator at ``t_s`` (W)."""
        if self._el_t:
            k = bisect_right(self._el_t, t_s)
            if k:
                return self._el_v[k - 1]
        return self._el_0

    def __call__(self, t_s: float) -> LoadState:
        engage = self._engage_s
        return _new_load_state(LoadState, (engage is not None and t_s >= engage, self.schedule.factor,
                                           self.extra_nm(t_s), self.electrical_w(t_s)))


_new_load_state = tuple.__new__  # LoadState's fields in order, without the NamedTuple's keyword handling
