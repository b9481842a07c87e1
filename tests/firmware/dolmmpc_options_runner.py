"""Run in its own process by test_dolmmpc_options.py (a host build is one module per process): the
firmware generated from a design with DOLMMPC's scheduled weights on (mpc_options.scheduled_weights),
built into its own folder, against the float DOLMMPC of the same design.
``python dolmmpc_options_runner.py BUILD GENERATED DESIGN SCENARIOS`` prints JSON: per scenario the
RMS of speed between the firmware called directly (run_direct) and the float law on ECU inputs, and
the largest per-step fuel difference of the replay (the firmware fed the float run's inputs), and the
largest speed and fuel differences between the firmware over the bus (SIL) and called directly."""

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # the shared test support (tests.support) from the repository
    sys.path.insert(0, str(ROOT))


def main(build_dir: str, generated: str, design_path: str, names: str) -> None:
    import hil.host.build as hb

    hb.BUILD = Path(build_dir)  # not the session's build/ecu: that one is the default design's
    mod = hb.load("release", generated=Path(generated), design=Path(design_path))
    from controllers.design_file import load_design
    from hil.sil.run import run_direct, run_sil
    from hil.study.runs import simulate
    from plant.params import load_engine_params
    from plant.scenarios import scenario
    from tests.support.replay import replay_errors

    want = sys.argv[5] == "sched" if len(sys.argv) > 5 else True
    assert hasattr(mod.lib, "DG_DOLMMPC_SCHED") == want, "the build is not the design asked for"
    design, params = load_design(Path(design_path)), load_engine_params()
    out = {}
    for name in names.split(","):
        sc = scenario(name)
        f = simulate("DOLMMPC", sc, 1, design=design, params=params, ecu_inputs=True)
        c = run_direct("DOLMMPC", sc, 1, params=params)
        n = min(f.t_s.size, c.t_s.size)
        # the rows of the same control points (the direct run has a row at t = 0 before the float's first)
        ci = np.clip(np.searchsorted(c.t_s, f.t_s), 1, c.t_s.size - 1)
        ci = np.where(np.abs(c.t_s[ci - 1] - f.t_s) < np.abs(c.t_s[ci] - f.t_s), ci - 1, ci)
        same = (np.abs(c.t_s[ci] - f.t_s) < 1e-3) & f.closed_loop & c.closed_loop[ci]
        u0 = design.params.cranking_fuel_mg if sc.start_from_rest else sc.initial_fuel_mg(params)
        errs, g = replay_errors(f, sc, u0, "DOLMMPC")
        out[name] = {"n": int(n), "dn": int(abs(f.t_s.size - c.t_s.size)),
                     "rows": int(same.sum()),
                     "speed_rms": float(np.sqrt(np.mean((f.speed_rpm[same] - c.speed_rpm[ci[same]]) ** 2))),
                     "fuel_rms": float(np.sqrt(np.mean((f.u_mg[same] - c.u_mg[ci[same]]) ** 2))),
                     "replay_max": float(max(errs)), "replay_steps": len(errs),
                     "arith": int(g.status & mod.lib.DG_FAULT_ARITH)}
        # the same firmware over the bus (SIL, the lockstep virtual bus) against its direct calls
        b = run_sil("DOLMMPC", sc, 1, params=params).run
        m = min(b.t_s.size, c.t_s.size)
        out[name].update({"sil_dn": int(abs(b.t_s.size - c.t_s.size)),
                          "sil_speed_max": float(np.max(np.abs(b.speed_rpm[:m] - c.speed_rpm[:m]))),
                          "sil_fuel_max": float(np.max(np.abs(b.u_mg[:m] - c.u_mg[:m])))})
    print(json.dumps(out))


if __name__ == "__main__":
    main(*sys.argv[1:5])
