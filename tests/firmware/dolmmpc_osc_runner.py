"""Run in its own process by test_dolmmpc_osc.py (a host build is one module per process): the firmware
generated from a design with DOLMMPC's wave oscillator on (mpc_options.disturbance_oscillator, with or
without the scheduled weights), built into its own folder, against the float DOLMMPC of the same design.
``python dolmmpc_osc_runner.py BUILD GENERATED DESIGN SCENARIOS [SIL_SCENARIOS]`` prints JSON, per scenario:

* ``step_max``: the largest |u_cmd| difference of the firmware's law stepped beside the float law's
  closed loop on every one of its measurements (the same inputs at every firing), with the number of
  steps and of those at which each side tracked a wave (``f_wave``, ``c_wave``) and at which the two
  disagreed on it or on the period bin (``wave_differ``);
* ``replay_max``: tests.support.replay's replay (the firmware fed the float run's inputs and applied
  fuel, the limiter's output compared);
* ``speed_rms``: the closed loops, the float law's and the firmware's (both on ECU inputs), their speed
  RMS over the firings they measure alike (the same whole-microsecond periods), and how many;
* on the scenarios of SIL_SCENARIOS (comma-separated): the same firmware over the bus (SIL, the lockstep
  virtual bus) against its direct calls.

A scenario name ``heavy_sea`` is periodic_load with hil.tuning.sets.HEAVY_SEA. SCENARIOS ``robust``: the
law on inputs no engine gives (:func:`robustness`), on the -fsanitize=address,undefined build with
SIL_SCENARIOS ``sanitize`` (libasan preloaded: hil.host.build.sanitizer_env)."""

import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # the shared test support (tests.support) from the repository
    sys.path.insert(0, str(ROOT))


def scenario_of(name: str):
    """A catalog scenario; ``heavy_sea``: periodic_load with HEAVY_SEA; ``sea_move``: the heavy sea over
    36 s with a telegraph move 1200 -> 900 r/min at 100 r/min/s at 16 s (the wave tracked, forgotten
    while the reference moves, tracked again)."""
    import dataclasses

    from hil.tuning.sets import HEAVY_SEA
    from plant.scenarios import Telegraph, scenario

    if name == "sea_move":
        sc = scenario("periodic_load", duration_s=36.0, **HEAVY_SEA)
        return dataclasses.replace(sc, name="sea_move", telegraph=Telegraph(1200.0, ((16.0, 900.0),), 100.0))
    return scenario("periodic_load", **HEAVY_SEA) if name == "heavy_sea" else scenario(name)


def stepped_beside(design, sc, params, lib) -> dict:
    """The float law's closed loop with the firmware's law stepped on each of its measurements."""
    from controllers.registry import make_controller
    from hil.host.ecu import CGovernor
    from hil.study.runs import simulate

    f, c = make_controller("DOLMMPC", design), CGovernor("DOLMMPC")
    f_start, f_step = f.start, f.step
    acc = {"step_max": 0.0, "steps": 0, "f_wave": 0, "c_wave": 0, "wave_differ": 0}
    waves, moving = [], []

    def start(x, u):
        f_start(x, u)
        c.start(x, u)

    def step(m):
        a = f_step(m)
        b = c.step(m)
        acc["step_max"] = max(acc["step_max"], abs(a - b))
        acc["steps"] += 1
        fw, cw = bool(f._predictor.period_valid), bool(c.g.osc.valid)
        acc["f_wave"] += fw
        acc["c_wave"] += cw
        acc["wave_differ"] += (fw != cw) or (fw and f._predictor.bin != c.g.osc.bin)
        waves.append(fw)
        moving.append(bool(m.x_ref_rpm[-1] != m.x_ref_rpm[0]))
        return a

    f.start, f.step = start, step
    simulate(f, sc, 1, design=design, params=params, ecu_inputs=True)
    acc["arith"] = int(c.status & lib.DG_FAULT_ARITH)
    # the reference's moves: steps at which it moved with a wave tracked the step before (the wave is
    # forgotten: no wave while it moves), and wave steps after its last move (tracked again)
    acc["moving"] = int(sum(moving))
    acc["held"] = int(sum(mv and prev for mv, prev in zip(moving[1:], waves[:-1])))
    acc["wave_moving"] = int(sum(w and mv for w, mv in zip(waves, moving)))
    last = max((i for i, mv in enumerate(moving) if mv), default=-1)
    acc["wave_after_moves"] = int(sum(waves[last + 1:])) if last >= 0 else 0
    return acc


def closed_loops(design, sc, params, lib) -> dict:
    """The float law's and the firmware's closed loops on ECU inputs: speed RMS while they measure alike."""
    from hil.host.ecu import CGovernor
    from hil.study.runs import simulate

    f = simulate("DOLMMPC", sc, 1, design=design, params=params, ecu_inputs=True)
    cg = CGovernor("DOLMMPC")
    c = simulate(cg, sc, 1, design=design, params=params, ecu_inputs=True)
    m = min(f.t_s.size, c.t_s.size)
    same = np.round(np.asarray(f.h_s[:m]) * 1e6) == np.round(np.asarray(c.h_s[:m]) * 1e6)
    n = int(np.argmin(same)) if not same.all() else m
    rms = float(np.sqrt(np.mean((f.speed_rpm[:n] - c.speed_rpm[:n]) ** 2))) if n else float("nan")
    whole = float(np.sqrt(np.mean((f.speed_rpm[:m] - c.speed_rpm[:m]) ** 2)))
    return {"alike": n, "firings": int(m), "speed_rms": rms, "speed_rms_run": whole,
            "loop_arith": int(cg.status & lib.DG_FAULT_ARITH),
            "verdicts": [f.verdict.outcome, c.verdict.outcome]}


def robustness(lib, variant: str = "release") -> dict:
    """The law on inputs no engine gives: seeded random periods across the whole accepted range, a speed
    jump (the one-step disturbance beyond its bound), a corrupted period bin. Every command within
    [0, u_lmt], the faults in the status word, and governing again on plausible inputs after."""
    from hil.host.ecu import CGovernor

    rng = np.random.default_rng(2024)
    g = CGovernor("DOLMMPC", variant=variant)
    g.start(900.0, 100.0)
    out = {"steps": 0, "outside": 0}

    def step(h_us, ref=900.0):
        o = g.step_raw(h_us=int(h_us), ref_rpm=ref, target_rpm=ref, ramp_rpm_per_s=0.0, boost_pa=250_000)
        out["steps"] += 1
        out["outside"] += not (0 <= o.u <= o.u_lmt)
        return o

    for _ in range(200):  # plausible running: no fault
        step(round(20e6 / 900.0) + int(rng.integers(-30, 31)))
    out["status_plausible"] = g.status
    step(round(20e6 / 900.0))
    step(round(20e6 / 1700.0))  # +800 r/min in one firing: d far beyond D's bound
    out["arith_after_jump"] = int(g.status & lib.DG_FAULT_ARITH)
    g.start(900.0, 100.0)
    for _ in range(3000):  # any period the governor accepts, any reference in range
        step(int(rng.integers(1, 200_000)), ref=float(rng.uniform(0.0, 1700.0)))
    g.start(900.0, 100.0)
    step(round(20e6 / 900.0))
    step(round(20e6 / 900.0))
    out["status_before_bin"] = g.status
    g.g.osc.bin = 200  # a corrupted state: repaired, flagged
    step(round(20e6 / 900.0))
    out["bin_repaired"] = int(g.g.osc.bin) < int(lib.DG_OSC_BINS)
    out["arith_after_bin"] = int(g.status & lib.DG_FAULT_ARITH)
    g.start(900.0, 100.0)
    us = []
    for k in range(400):  # governing again: a steady engine, the command settles
        us.append(step(round(20e6 / (900.0 + 0.5 * math.sin(k / 7.0)))).u / 2.0**lib.DG_F_U)
    out["settled_spread_mg"] = float(np.ptp(us[-100:]))  # the command follows the 0.5 r/min wobble, bounded
    out["status_after"] = g.status
    return out


def main(build_dir: str, generated: str, design_path: str, names: str, sil: str = "") -> None:
    sil_names = {x for x in sil.split(",") if x}
    import hil.host.build as hb

    hb.BUILD = Path(build_dir)  # not the session's build/ecu: that one is the default design's
    variant = "sanitize" if names == "robust" and sil == "sanitize" else "release"
    mod = hb.load(variant, generated=Path(generated), design=Path(design_path))
    from controllers.design_file import load_design
    from hil.sil.run import run_direct, run_sil
    from hil.study.runs import simulate
    from plant.params import load_engine_params
    from tests.support.replay import replay_errors

    assert hasattr(mod.lib, "DG_DOLMMPC_OSC"), "the build is not the design asked for"
    design, params = load_design(Path(design_path)), load_engine_params()
    out = {}
    if names == "robust":
        print(json.dumps({**robustness(mod.lib, variant), "variant": variant}))
        return
    for name in names.split(","):
        sc = scenario_of(name)
        r = stepped_beside(design, sc, params, mod.lib)
        r.update(closed_loops(design, sc, params, mod.lib))
        f = simulate("DOLMMPC", sc, 1, design=design, params=params, ecu_inputs=True)
        u0 = design.params.cranking_fuel_mg if sc.start_from_rest else sc.initial_fuel_mg(params)
        errs, g = replay_errors(f, sc, u0, "DOLMMPC")
        r.update({"replay_max": float(max(errs)), "replay_steps": len(errs),
                  "replay_arith": int(g.status & mod.lib.DG_FAULT_ARITH)})
        if name in sil_names:
            c = run_direct("DOLMMPC", sc, 1, params=params)
            b = run_sil("DOLMMPC", sc, 1, params=params).run
            m = min(b.t_s.size, c.t_s.size)
            r.update({"sil_dn": int(abs(b.t_s.size - c.t_s.size)),
                      "sil_speed_max": float(np.max(np.abs(b.speed_rpm[:m] - c.speed_rpm[:m]))),
                      "sil_fuel_max": float(np.max(np.abs(b.u_mg[:m] - c.u_mg[:m])))})
        out[name] = r
    print(json.dumps(out))


if __name__ == "__main__":
    main(*sys.argv[1:6])
