"""Benchmarks: figures printed, never asserted (see DESIGN.md, "Benchmarks, not timed tests")."""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

from controllers.registry import CONTROLLER_NAMES, ECU_GOVERNORS
from plant.engine import CylinderEngine
from plant.loads import LoadState
from plant.mvem import equilibrium_fuel_mg
from plant.params import EngineParams
from plant.scenarios import scenario

from hil.sil import LOCKSTEP, run_sil
from hil.sil.run import run_direct

from hil.study.runs import simulate

# the compared laws: the registry's study set, the PID (the labelled reference) last (the budget's
# comparison table's rows too)
COMPARED = tuple(sorted(CONTROLLER_NAMES, key=lambda n: n == "PID"))


class _RealTime:
    """x real time of a timed run: median wall, fastest wall, median CPU (``simulated_s``,
    ``wall_s``, ``best_wall_s``, ``cpu_s`` of the dataclass it is mixed into)."""

    @property
    def realtime_factor(self) -> float:
        return self.simulated_s / self.wall_s

    @property
    def best_realtime_factor(self) -> float:
        return self.simulated_s / self.best_wall_s

    @property
    def cpu_realtime_factor(self) -> float:
        return self.simulated_s / self.cpu_s


@dataclass(frozen=True)
class PlantBench(_RealTime):
    resolution_deg: float
    record: bool
    simulated_s: float
    wall_s: float  # median of the repeats
    best_wall_s: float  # fastest repeat: the machine's capability without interference
    cpu_s: float  # median process CPU time of the repeats (time stolen by the host excluded)
    firings: int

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
                      controllers=None) -> list[ControllerBench]:
    """Wall time of each controller's step (float, Python, this machine) over a closed-loop run;
    ``controllers`` default :data:`COMPARED`."""
    import numpy as np

    out = []
    for name in controllers if controllers is not None else COMPARED:
        run = simulate(name, scenario(scenario_name), seed, design=design, params=params)
        ct = run.compute_s[run.closed_loop] * 1e6
        out.append(ControllerBench(name, int(ct.size), float(ct.mean()), float(np.median(ct)),
                                   float(np.percentile(ct, 99)), float(ct.max())))
    return out


def bench_sil(params: EngineParams, *, simulated_s: float = 10.0, seed: int = 0,
              interface: str | None = None) -> dict:
    """Simulated seconds per wall second of the SIL bench at rated speed (DOLMMPC firmware), frames
    per wall second, and where the wall time goes (``parts``: seconds by part of the run, see
    :func:`hil.sil.run_sil` ``profile``). ``interface``: default the SIL's (the lockstep bus)."""
    import time

    interface = interface if interface is not None else LOCKSTEP
    sc = scenario("steady", speed_rpm=params.rated.speed_rpm, duration_s=simulated_s, noise_fraction=0.0)
    run_sil("DOLMMPC", scenario("steady", speed_rpm=params.rated.speed_rpm, duration_s=0.2), seed, params=params,
            interface=interface)  # the firmware module loaded, the caches warm
    parts: dict[str, float] = {}
    cpu0 = time.process_time()
    r = run_sil("DOLMMPC", sc, seed, params=params, interface=interface, profile=parts)
    cpu = time.process_time() - cpu0
    sim = float(r.run.t_s[-1])
    return {"interface": interface, "simulated_s": sim, "wall_s": r.wall_s, "realtime_factor": sim / r.wall_s,
            "cpu_realtime_factor": sim / cpu if cpu > 0 else float("inf"),
            "frames_per_wall_s": r.sent_frames / r.wall_s, "frames_per_sim_s": r.sent_frames / sim,
            "bus_load_pct": r.bus_load_pct, "parts": parts}


@dataclass(frozen=True)
class DirectBench(_RealTime):
    """The closed loop with the firmware called directly (:func:`hil.sil.run_direct`): the unit of
    a robustness campaign, one run on one core."""

    controller: str
    scenario: str
    simulated_s: float
    wall_s: float  # median of the repeats
    best_wall_s: float  # fastest repeat: the machine's capability without interference
    cpu_s: float  # median process CPU time of the repeats
    firings: int

    @property
    def us_per_firing(self) -> float:
        return self.cpu_s / self.firings * 1e6

    def campaign_runs(self, *, cores: int, budget_s: float) -> float:
        """Runs of this length that ``cores`` processes finish in ``budget_s`` at the CPU figure."""
        return budget_s * cores / self.cpu_s


def bench_direct(params: EngineParams, *, controllers=ECU_GOVERNORS, scenarios=("periodic_load", "load_step"),
                 simulated_s: float = 20.0, repeats: int = 3, seed: int = 0) -> list[DirectBench]:
    """Simulated seconds per wall (and per CPU) second of the closed loop a campaign runs: the
    firmware called directly on the cylinder-by-cylinder engine, ``simulated_s`` per run, one
    process, the firmware loaded and the caches warm (a campaign's worker runs many). Each
    repeat has its own seed (the runs of a campaign do)."""
    out = []
    for ctrl in controllers:
        for name in scenarios:
            sc = scenario(name).with_(duration_s=simulated_s)
            run_direct(ctrl, sc.with_(duration_s=min(1.0, simulated_s)), seed, params=params)  # warm
            walls, cpus, firings = [], [], 0
            for rep in range(repeats):
                c0 = time.process_time()
                t0 = time.perf_counter()
                run = run_direct(ctrl, sc, seed + rep, params=params)
                walls.append(time.perf_counter() - t0)
                cpus.append(time.process_time() - c0)
                firings = int(run.t_s.size)
            out.append(DirectBench(ctrl, name, simulated_s, statistics.median(walls), min(walls),
                                   statistics.median(cpus), firings))
    return out


SOAK_GOAL_MB = 300.0


def bench_soak(*, simulated_s: float = 3600.0, seed: int = 0, log: str = "none", out=None) -> dict:
    """One long SIL run on the SIL's default bus, the lockstep one (DOLMMPC firmware, steady
    1500 r/min with load noise): peak resident memory of the process (``resource.getrusage``: the imports and the firmware build
    included, measured before the run too) and wall time. ``log``: ``none``, ``blf`` or ``asc``
    (streamed to ``out``, default a temporary folder)."""
    import resource
    import tempfile
    from pathlib import Path

    run_sil("DOLMMPC", scenario("steady", duration_s=0.2), seed)  # build and load the firmware first
    before_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    with tempfile.TemporaryDirectory() as tmp:
        path = None if log == "none" else Path(out if out is not None else tmp) / f"soak.{log}"
        t0 = time.perf_counter()
        r = run_sil("DOLMMPC", scenario("steady", duration_s=simulated_s), seed, log=path)
        wall = time.perf_counter() - t0
        log_mb = path.stat().st_size / 1e6 if path is not None else 0.0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    sim = float(r.run.t_s[-1]) if r.run.t_s.size else 0.0
    return {"simulated_s": sim, "wall_s": wall, "peak_rss_mb": peak_mb, "rss_before_mb": before_mb,
            "frames": r.sent_frames, "firings": int(r.run.t_s.size), "log_mb": log_mb, "verdict": r.verdict}


def _main(argv=None) -> int:
    """``python -m hil.study.bench soak [--seconds S] [--log none|blf|asc] [--out DIR]``"""
    import argparse

    p = argparse.ArgumentParser(prog="python -m hil.study.bench", description="bench benchmarks (figures printed)")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("soak", help=f"a long SIL run: peak memory (goal < {SOAK_GOAL_MB:.0f} MB) and wall time")
    s.add_argument("--seconds", type=float, default=3600.0, help="simulated seconds (default 3600, at most 3600)")
    s.add_argument("--log", choices=("none", "blf", "asc"), default="none", help="stream a frame log (default none)")
    s.add_argument("--out", default=None, help="folder for the log (default: a temporary one, removed)")
    s.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    r = bench_soak(simulated_s=args.seconds, seed=args.seed, log=args.log, out=args.out)
    verdict = "meets" if r["peak_rss_mb"] < SOAK_GOAL_MB else "MISSES"
    print(f"soak: {r['simulated_s']:.0f} s simulated on the lockstep bus (DOLMMPC, steady 1500 r/min), log {args.log}"
          + (f" ({r['log_mb']:.0f} MB)" if args.log != "none" else "") + f": wall {r['wall_s']:.0f} s "
          f"({r['simulated_s'] / r['wall_s']:.1f} x real time), {r['frames']} frames, {r['firings']} firings; "
          f"peak RSS {r['peak_rss_mb']:.0f} MB ({r['rss_before_mb']:.0f} MB before the run)  {verdict} the "
          f"{SOAK_GOAL_MB:.0f} MB goal")
    print(f"verdict: {r['verdict']}")
    return 0 if r["verdict"].passed else 1


if __name__ == "__main__":
    import sys

    sys.exit(_main())
