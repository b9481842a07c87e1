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
    cpu_s: float  # median process CPU time of the repeats (time stolen by the host excluded)
    firings: int

    @property
    def realtime_factor(self) -> float:
        return self.simulated_s / self.wall_s

    @property
    def best_realtime_factor(self) -> float:
        return self.simulated_s / self.best_wall_s

    @property
    def cpu_realtime_factor(self) -> float:
        return self.simulated_s / self.cpu_s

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
    walls, cpus, firings = [], [], 0
    for rep in range(repeats + 1):  # the first run warms the caches and is not counted
        eng = CylinderEngine(params, seed=rep, speed_rpm=speed, fuel_mg=fuel, resolution_deg=resolution_deg,
                             record=record)
        firings = 0
        c0 = time.process_time()
        t0 = time.perf_counter()
        while eng.time_s < simulated_s:
            eng.inject(eng.next_cylinder, soi, fuel_mg=fuel)
            eng.step_firing()
            firings += 1
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        if rep:
            walls.append(wall)
            cpus.append(cpu)
    return PlantBench(resolution_deg, record, eng.time_s, statistics.median(walls), min(walls),
                      statistics.median(cpus), firings)


@dataclass(frozen=True)
class ControllerBench:
    controller: str
    steps: int
    mean_us: float
    median_us: float
    p99_us: float
    max_us: float


def bench_controllers(design, params: EngineParams, *, scenario_name: str = "accel_decel", seed: int = 0,
                      controllers=("DONMPC", "DOLMPC", "DOLMMPC", "PID")) -> list[ControllerBench]:
    """Wall time of each controller's step (float, Python, this machine) over a closed-loop run."""
    import numpy as np

    from plant.scenarios import scenario

    from .study import simulate

    out = []
    for name in controllers:
        run = simulate(name, scenario(scenario_name), seed, design=design, params=params)
        ct = run.compute_s[run.closed_loop] * 1e6
        out.append(ControllerBench(name, int(ct.size), float(ct.mean()), float(np.median(ct)),
                                   float(np.percentile(ct, 99)), float(ct.max())))
    return out


def bench_sil(params: EngineParams, *, simulated_s: float = 10.0, seed: int = 0) -> dict:
    """Simulated seconds per wall second of the SIL bench at rated speed on the virtual bus."""
    from plant.scenarios import scenario

    from .sil import run_sil

    r = run_sil("DOLMMPC", scenario("steady", duration_s=simulated_s, noise_fraction=0.0), seed, params=params)
    sim = float(r.run.t_s[-1])
    return {"simulated_s": sim, "wall_s": r.wall_s, "realtime_factor": sim / r.wall_s,
            "frames_per_wall_s": r.sent_frames / r.wall_s, "frames_per_sim_s": r.sent_frames / sim,
            "bus_load_pct": r.bus_load_pct}
