"""Run in its own process by test_pid_window.py (a host build is one module per process): a firmware
generated from a design whose PID-W has PID-GS's schedule, built into its own folder; prints JSON with
the number of steps on a ramp over the speeds, the errors reaching far outside the window, at which
PID-W and PID-GS of this build differ (fuel or integral), and how many of them were outside the window.
``python pid_window_runner.py BUILD GENERATED DESIGN``."""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def ramp_differences(lib, window_rpm: float) -> dict:
    """On a ramp over the speeds with errors from -3 w to 3 w: the steps where PID-W and PID-GS of the
    loaded build ``lib`` differ (fuel or integral), the steps outside the window, and PID-W's formats."""
    from hil.host.ecu import CGovernor

    a, b = CGovernor("PID-GS"), CGovernor("PID-W")
    lib.dg_gov_init(a.g, lib.DG_GOV_PID_GS, 0, 1)
    lib.dg_gov_init(b.g, lib.DG_GOV_PID_W, 0, 1)
    differ = outside = 0
    for k in range(600):
        ref = 600.0 + 1.6 * k
        x = ref - 3.0 * window_rpm * ((k % 13) - 6) / 6.0
        outside += abs(ref - x) > window_rpm
        kw = dict(h_us=round(20e6 / x), ref_rpm=ref, target_rpm=ref, ramp_rpm_per_s=0.0, boost_pa=250_000)
        ua = a.step_raw(**kw).u_cmd
        ub = b.step_raw(**kw).u_cmd
        differ += (ub, b.g.integ) != (ua, a.g.integ)
    return {"differ": differ, "outside": outside, "f_ew": int(lib.DG_F_EW), "f_x": int(lib.DG_F_X),
            "gain_m1": int(lib.DG_PIDW_GAIN_M1)}


def main(build_dir: str, generated: str, design_path: str) -> None:
    import hil.host.build as hb

    hb.BUILD = Path(build_dir)  # not the session's build/ecu: that one is the default design's
    mod = hb.load("release", generated=Path(generated), design=Path(design_path))
    from controllers.design_file import load_design

    print(json.dumps(ramp_differences(mod.lib, load_design(Path(design_path)).window().window_rpm)))


if __name__ == "__main__":
    main(*sys.argv[1:4])
