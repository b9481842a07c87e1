"""Operating conditions of the paper's study (§IV-A): telegraph, load profiles, scenario catalog.

A :class:`Scenario` is data: a telegraph schedule (reference speed with a ramp-rate limit), a
load schedule (gearbox engagement, propeller factor, load steps, sea-state oscillation, load
noise), the initial condition and the duration. It builds its engine with
:meth:`Scenario.make_engine`; whoever closes the loop asks it for the reference speed.
Later code reuses the catalog by name: ``scenario("load_step", step_fraction=0.2)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from .engine import CylinderEngine
from .loads import LoadState
from .mvem import equilibrium_fuel_mg
from .params import EngineParams, load_engine_params
from .schedules import (MAX_ELECTRICAL_KW, TELEGRAPH_SPEEDS_RPM, BoundLoad, LoadSchedule,  # noqa: F401 (re-exported)
                        ScenarioError, Telegraph, _require)

@dataclass(frozen=True)
class Scenario:
    """One operating condition of the study.

    Attributes
    ----------
    name, description : str
    duration_s : float
    telegraph : Telegraph
    load : LoadSchedule
    start_from_rest : bool
        begin at the starter's initial speed with the starter engaged, fuelled open loop with
        ``cranking_fuel_mg`` until ``closed_loop_rpm``; otherwise begin in steady state at the
        telegraph's initial speed against the load at t = 0.
    cranking_fuel_mg, closed_loop_rpm : float
    noise : bool
        measurement noise and cycle-to-cycle variation of the engine.
    alternator : bool
        generator-set operation: the alternator on the shaft (its inertia in place of the
        propulsion train's) and the gearbox never engaged; only then may the load schedule
        carry an electrical load.
    """

    name: str
    description: str
    duration_s: float
    telegraph: Telegraph
    load: LoadSchedule = field(default_factory=LoadSchedule)
    start_from_rest: bool = False
    cranking_fuel_mg: float = 0.0
    closed_loop_rpm: float = 300.0
    noise: bool = True
    alternator: bool = False

    def __post_init__(self) -> None:
        _require(0.0 < self.duration_s <= 3600.0, f"{self.name}: duration_s = {self.duration_s}; allowed (0, 3600]")
        _require(self.alternator or not self.load.electrical,
                 f"{self.name}: an electrical load needs the alternator on the shaft (alternator=True)")
        _require(not self.alternator or self.load.engage_s is None,
                 f"{self.name}: with the alternator on the shaft the propeller is disengaged "
                 f"(load.engage_s must be None, got {self.load.engage_s!r})")
        _require(self.cranking_fuel_mg >= 0.0, f"{self.name}: cranking_fuel_mg must be >= 0")
        _require(self.closed_loop_rpm > 0.0, f"{self.name}: closed_loop_rpm must be > 0")

    def reference_rpm(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """The telegraph's ramp-limited reference speed (:meth:`Telegraph.reference_rpm`).

        Parameters
        ----------
        t_s : float or numpy.ndarray
            time, s.

        Returns
        -------
        float or numpy.ndarray
            the reference, r/min.
        """
        return self.telegraph.reference_rpm(t_s)

    @property
    def event_times_s(self) -> tuple[float, ...]:
        """When the operating condition changes in a step (ascending, without repeats): telegraph moves,
        load changes (torque and electrical steps, the gearbox engaging after t = 0) and the onset of a
        sea that starts after t = 0. A governor is allowed to leave its band for a while after each
        (the verdict's allowance, hil/loop/verdict.py)."""
        times = {float(t) for t, _ in self.telegraph.commands} | set(self.load.change_times_s)
        if self.load.periodic_fraction and self.load.periodic_start_s > 0:
            times.add(float(self.load.periodic_start_s))
        return tuple(sorted(t for t in times if t <= self.duration_s))

    def load_profile(self, params: EngineParams, seed: int) -> BoundLoad:
        """The load schedule bound to an engine and a seed (its noise).

        Parameters
        ----------
        params : EngineParams
            the engine (its rated torque).
        seed : int
            the load noise's seed.

        Returns
        -------
        BoundLoad
            ``load(t_s) -> LoadState`` over the scenario's duration.
        """
        return self.load.bind(params.rated_torque_nm, seed, self.duration_s)

    def initial_fuel_mg(self, params: EngineParams) -> float:
        """Fuel per injection of the initial steady state (0 when starting from rest).

        Parameters
        ----------
        params : EngineParams
            the engine.

        Returns
        -------
        float
            fuel per injection, mg.
        """
        if self.start_from_rest:
            return 0.0
        return equilibrium_fuel_mg(params, self.telegraph.initial_rpm, self._initial_load(params))[0]

    def _initial_load(self, params: EngineParams) -> LoadState:
        """The load at t = 0 without its noise."""
        bound = self.load_profile(params, 0)
        l0 = bound(0.0)
        return LoadState(l0.engaged, l0.factor, bound.extra_nm(0.0, noise=False), l0.electrical_w)

    def make_engine(
        self, params: EngineParams | None = None, *, seed: int, resolution_deg: float = 1.0, record: bool = True
    ) -> CylinderEngine:
        """The cylinder-by-cylinder engine at this scenario's initial condition.

        Parameters
        ----------
        params : EngineParams, optional
            the engine (default the packaged ``engine.toml``).
        seed : int
            its noise's and its load noise's seed.
        resolution_deg : float
            the crank-angle grid.
        record : bool
            keep the crank-angle trace.

        Returns
        -------
        CylinderEngine
            the engine, at the initial speed in steady state (or at rest with the starter engaged).
        """
        params = params if params is not None else load_engine_params()
        if self.start_from_rest:
            speed, fuel = params.starter.initial_speed_rpm, 0.0
        else:
            speed, fuel = self.telegraph.initial_rpm, self.initial_fuel_mg(params)
            if self.alternator:
                speed = _orbit_start_rpm(params, speed, fuel, self._initial_load(params), float(resolution_deg))
        return CylinderEngine(
            params, seed=seed, resolution_deg=resolution_deg, speed_rpm=speed, fuel_mg=fuel,
            load=self.load_profile(params, seed), starter=self.start_from_rest, noise=self.noise, record=record,
            alternator=self.alternator,
        )

    def with_(self, **changes: Any) -> "Scenario":
        """A copy with some fields changed (validated again).

        Parameters
        ----------
        **changes
            fields of :class:`Scenario` and their new values.

        Returns
        -------
        Scenario
            the copy.
        """
        return dataclasses.replace(self, **changes)


@lru_cache(maxsize=64)
def _orbit_start_rpm(params: EngineParams, speed_rpm: float, fuel_mg: float, load: LoadState,
                     resolution_deg: float) -> float:
    """The crank speed at the start angle on the periodic orbit whose mean speed over a firing is
    ``speed_rpm`` (generator-set operation).

    The engine starts with ``speed_rpm`` as its instantaneous speed at the start angle, where the
    crank runs some r/min faster than the firing's mean (cyclic irregularity, ~8 r/min at rated
    load). A propeller's torque rises with speed and pulls such an offset back; a constant-power
    electrical load does the opposite (P / omega grows as the set slows), so at constant fuel the
    set runs away from any offset. Two noise-free trial firings find the start speed whose first
    firing has the mean ``speed_rpm``, so the run starts on its steady state.
    """
    start = speed_rpm
    for _ in range(3):
        eng = CylinderEngine(params, seed=0, resolution_deg=resolution_deg, speed_rpm=start, fuel_mg=fuel_mg,
                             load=lambda t_s: load, noise=False, record=False, alternator=True)
        eng.inject(eng.next_cylinder, params.injector.soi_nominal_deg, fuel_mg=fuel_mg)
        start += speed_rpm - eng.step_firing().mean_speed_rpm
    return start


def _start(cranking_fuel_mg: float = 60.0, idle_rpm: float = 600.0, duration_s: float = 6.0) -> Scenario:
    return Scenario(
        "start", "cranking on the starter, open-loop fuel until 300 r/min, then idle (gearbox open)",
        duration_s, Telegraph(idle_rpm), LoadSchedule(engage_s=None), start_from_rest=True,
        cranking_fuel_mg=cranking_fuel_mg,
    )


def _first_loading(engage_s: float = 2.5, idle_rpm: float = 600.0, duration_s: float = 8.0) -> Scenario:
    return Scenario(
        "first_loading", f"idle at {idle_rpm:g} r/min, gearbox engages at t = {engage_s:g} s",
        duration_s, Telegraph(idle_rpm), LoadSchedule(engage_s=engage_s),
    )


def _accel_decel(
    hold_s: float = 6.0, ramp_rpm_per_s: float = 100.0, speeds: tuple[float, ...] = (900, 1200, 1500, 1200, 900, 600)
) -> Scenario:
    commands = tuple((2.0 + k * hold_s, float(s)) for k, s in enumerate(speeds))
    return Scenario(
        "accel_decel", "telegraph steps up and down through all four speeds, propeller engaged",
        2.0 + len(speeds) * hold_s, Telegraph(600.0, commands, ramp_rpm_per_s), LoadSchedule(),
    )


def _load_step(step_fraction: float = 0.3, speed_rpm: float = 1200.0, hold_s: float = 5.0,
               propeller_factor: float = 0.5) -> Scenario:
    steps = ((2.0, step_fraction), (2.0 + hold_s, 0.0), (2.0 + 2 * hold_s, -step_fraction), (2.0 + 3 * hold_s, 0.0))
    return Scenario(
        "load_step",
        f"sudden +/-{step_fraction:.0%} rated torque steps at {speed_rpm:g} r/min, propeller at {propeller_factor:.0%} of its curve",
        2.0 + 4 * hold_s, Telegraph(speed_rpm), LoadSchedule(factor=propeller_factor, steps=steps),
    )


def _periodic_load(amplitude_fraction: float = 0.2, period_s: float = 4.0, speed_rpm: float = 1200.0,
                   start_s: float = 2.0, duration_s: float = 22.0) -> Scenario:
    return Scenario(
        "periodic_load",
        f"sea-state load oscillation +/-{amplitude_fraction:.0%} rated torque, period {period_s:g} s, from t = {start_s:g} s",
        duration_s, Telegraph(speed_rpm),
        LoadSchedule(periodic_fraction=amplitude_fraction, periodic_period_s=period_s, periodic_start_s=start_s),
    )


def _steady(speed_rpm: float = 1500.0, noise_fraction: float = 0.01, duration_s: float = 10.0) -> Scenario:
    return Scenario(
        "steady", f"{speed_rpm:g} r/min on the propeller with load noise ({noise_fraction:.0%} rated torque, 1 sigma)",
        duration_s, Telegraph(speed_rpm), LoadSchedule(noise_fraction=noise_fraction),
    )


# The generator set of the packaged engine file: 400 kW x 0.95 = 380 kW electrical at 1500 r/min
# (a test checks these against plant/engine.toml).
GENSET_RATED_KW = 380.0
GENSET_SPEED_RPM = 1500.0


def _genset_load(steps_kw: tuple[tuple[float, float], ...] = ((2.0, 125.0),), initial_kw: float = 0.0,
                 duration_s: float = 10.0, noise_fraction: float = 0.0) -> Scenario:
    """Sudden electrical load application on the generator set, isochronous at rated speed.

    ``steps_kw``: (time_s, kW) switchings, + on, - off, added to ``initial_kw``. The default
    first step, 125 kW (a third of the 380 kW rating), is of the size a high-bmep (~23 bar)
    engine is allowed as its first step (the class type test's sequence is the typetest's)."""
    steps = tuple((float(t), float(kw)) for t, kw in steps_kw)
    desc = ", ".join(f"{kw:+g} kW at {t:g} s" for t, kw in steps) or "no steps"
    return Scenario(
        "genset_load", f"generator set at {GENSET_SPEED_RPM:g} r/min from {initial_kw:g} kW: {desc}",
        duration_s, Telegraph(GENSET_SPEED_RPM),
        LoadSchedule(engage_s=None, electrical_initial_kw=float(initial_kw), electrical_steps_kw=steps,
                     noise_fraction=noise_fraction),
        alternator=True,
    )


def _genset_rejection(load_kw: float = GENSET_RATED_KW, reject_s: float = 2.0, duration_s: float = 8.0,
                      noise_fraction: float = 0.0) -> Scenario:
    """Rejection of the electrical load: ``load_kw`` on from a warm steady state, all of it
    switched off at ``reject_s``, isochronous at rated speed."""
    return Scenario(
        "genset_rejection",
        f"generator set at {GENSET_SPEED_RPM:g} r/min: {load_kw:g} kW rejected at t = {reject_s:g} s",
        duration_s, Telegraph(GENSET_SPEED_RPM),
        LoadSchedule(engage_s=None, electrical_initial_kw=float(load_kw),
                     electrical_steps_kw=((float(reject_s), -float(load_kw)),), noise_fraction=noise_fraction),
        alternator=True,
    )


_FACTORIES = {
    "start": _start,
    "first_loading": _first_loading,
    "accel_decel": _accel_decel,
    "load_step": _load_step,
    "periodic_load": _periodic_load,
    "steady": _steady,
}
_GENSET_FACTORIES = {
    "genset_load": _genset_load,
    "genset_rejection": _genset_rejection,
}
# the paper's operating conditions (propulsion): the study, the SIL and the fault matrix run these
SCENARIO_NAMES = tuple(_FACTORIES)
# generator-set operation: alternator on the shaft, propeller disengaged, isochronous at rated speed
GENSET_SCENARIO_NAMES = tuple(_GENSET_FACTORIES)
ALL_SCENARIO_NAMES = SCENARIO_NAMES + GENSET_SCENARIO_NAMES
_FACTORIES.update(_GENSET_FACTORIES)


def scenario(name: str, **params: Any) -> Scenario:
    """The catalog scenario ``name``, with its parameters optionally changed.

    Parameters
    ----------
    name : str
        a name of :data:`ALL_SCENARIO_NAMES`.
    **params
        the scenario's parameters to change (its factory's keywords).

    Returns
    -------
    Scenario
        the scenario.

    Raises
    ------
    ScenarioError
        an unknown name or parameter, or a value out of its range.

    Examples
    --------
    >>> scenario("load_step", step_fraction=0.2).duration_s
    22.0
    """
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise ScenarioError(f"unknown scenario {name!r}; the catalog has: {', '.join(ALL_SCENARIO_NAMES)}") from None
    try:
        return factory(**params)
    except TypeError as exc:
        import inspect

        allowed = ", ".join(inspect.signature(factory).parameters)
        raise ScenarioError(f"scenario {name!r}: {exc}; its parameters are: {allowed}") from None


def catalog() -> dict[str, Scenario]:
    """Every scenario of the catalog (propulsion, then generator set) with its default parameters.

    Returns
    -------
    dict of str to Scenario
        by name.
    """
    return {name: scenario(name) for name in ALL_SCENARIO_NAMES}
