"""Benchmarks: figures printed, never asserted (see DESIGN.md, "Benchmarks, not timed tests")."""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

from plant.engine import CylinderEngine
from plant.loads import LoadState
from plant.mvem import equilibrium_fuel_mg
from plant.params import EngineParams


@dataclass(frozen=True)
class PlantBench:
    resolution_deg: float
    record: bool
    simulated_s: float
    wall_s: float  # median of the repeats
    best_wall_s: float  # fastest repeat: the machine's capability without interference
    firings: int

    @property
    def realtime_factor(self) -> float:
        return self.simulated_s / self.wall_s

    @property
    def best_realtime_factor(self) -> float:
        return self.simulated_s / self.best_wall_s

    @property
    def us_per_firing(self) -> float:
        return self.wall_s / self.firings * 1e6


def bench_plant(
    params: EngineParams, *, simulated_s: float = 20.0, resolution_deg: float = 1.0, record: bool = True,
    repeats: int = 3, speed_rpm: float | None = None,
) -> PlantBench:
    """Simulated seconds per wall second of the cylinder-by-cylinder model, open loop at the
    rated point (one injection command per firing, as a governor gives it)."""
    speed = params.rated.speed_rpm if speed_rpm is None else speed_rpm
    fuel, _ = equilibrium_fuel_mg(params, speed, LoadState())
    soi = params.injector.soi_nominal_deg
    walls, firings = [], 0
    for rep in range(repeats + 1):  # the first run warms the caches and is not counted
        eng = CylinderEngine(params, seed=rep, speed_rpm=speed, fuel_mg=fuel, resolution_deg=resolution_deg,
                             record=record)
        firings = 0
        t0 = time.perf_counter()
        while eng.time_s < simulated_s:
            eng.inject(eng.next_cylinder, soi, fuel_mg=fuel)
            eng.step_firing()
            firings += 1
        wall = time.perf_counter() - t0
        if rep:
            walls.append(wall)
    return PlantBench(resolution_deg, record, eng.time_s, statistics.median(walls), min(walls), firings)
