"""The paper's claims (§IV-A) as behaviour of seeded closed-loop runs on the engine model."""

from dataclasses import replace

import numpy as np
import pytest

from hil.loop.metrics import compute, cycle_mean
from controllers.identification import identify
from hil.loop.governor import fuel_limit
from hil.study.runs import simulate
from plant.params import load_engine_params
from plant.scenarios import scenario

SEED = 1
P = load_engine_params()


@pytest.fixture(scope="module")
def design():
    return identify(P, seed=0)


@pytest.fixture(scope="module")
def runs(design):
    cache = {}

    def get(controller, name, **params):
        key = (controller, name, tuple(sorted(params.items())))
        if key not in cache:
            cache[key] = simulate(controller, scenario(name, **params), SEED, design=design, params=P)
        return cache[key]

    return get


def test_identified_models_are_good_fits(design):
    for name, fit in design.fits.items():
        assert fit.r_squared > 0.85, name
    for m in design.linear:
        assert m.b < 0 < m.c


@pytest.mark.parametrize("controller", ["DONMPC", "DOLMMPC"])  # the nonlinear DO and the linear DO
def test_disturbance_estimate_settles_within_1s_after_a_load_step(runs, design, controller):
    from tests.controllers.test_controllers import settle_s as stated

    gains = design.params.observer_linear if controller == "DOLMMPC" else design.params.observer_nonlinear
    settle_s = stated(gains.k_h)  # 1 s at the paper's k_h = 12, 1.5 s at the tuned 27.8 (design.toml)
    r = runs(controller, "load_step")
    changes = [t for t, _ in r.scenario.load.steps] + [r.scenario.duration_s]
    for t0, t1 in zip(changes, changes[1:]):
        sel = (r.t_s >= t0) & (r.t_s < t1)
        z, tt = r.z2[sel], r.t_s[sel] - t0
        before = r.z2[(r.t_s < t0) & (r.t_s > t0 - 1.0)].mean()
        final = z[tt > t1 - t0 - 2.0].mean()
        step = final - before
        assert abs(step) > 300.0  # a real change of the disturbance (r/min/s)
        err = (z - final) / abs(step)
        band = 0.10
        assert np.all(np.abs(err[tt >= settle_s]) <= band), f"not settled {settle_s:.2f} s after the change at {t0} s"
        outside = np.sign(err[np.abs(err) > band])
        assert np.sum(outside[1:] != outside[:-1]) <= 1, f"oscillates after the change at {t0} s"


def test_donmpc_and_dolmmpc_speeds_agree_on_accel_decel(runs):
    a, b = runs("DONMPC", "accel_decel"), runs("DOLMMPC", "accel_decel")
    assert a.t_s.size == b.t_s.size
    rms = np.sqrt(np.mean((a.speed_rpm - b.speed_rpm) ** 2))
    assert rms < 5.0


@pytest.mark.parametrize("controller", ["DONMPC", "DOLMMPC"])
def test_mpc_overshoot_is_at_most_1pct_of_each_speed_step(runs, controller):
    m = compute(runs(controller, "accel_decel"))
    assert m.overshoot_pct <= 1.0


@pytest.mark.parametrize("controller", ["DONMPC", "DOLMMPC"])
@pytest.mark.parametrize("name", ["accel_decel", "first_loading", "load_step", "periodic_load"])
def test_mpc_has_lower_iae_than_pid(runs, controller, name):
    assert compute(runs(controller, name)).iae_rpm_s < compute(runs("PID", name)).iae_rpm_s


@pytest.mark.parametrize("controller", ["DONMPC", "DOLMMPC"])
def test_steady_fluctuation_is_like_pids(runs, controller):
    mpc, pid = compute(runs(controller, "steady")), compute(runs("PID", "steady"))
    assert 0.75 * pid.fluct_std_rpm <= mpc.fluct_std_rpm <= 1.25 * pid.fluct_std_rpm


@pytest.mark.parametrize("controller", ["DONMPC", "DOLMPC", "DOLMMPC"])
def test_no_steady_state_error_under_constant_load(runs, controller):
    """The incremental form holds the reference: with a constant load, the cycle-mean speed
    of the last seconds is on the reference (the DO carries the load, not a speed error)."""
    r = runs(controller, "load_step")
    for t_hold_end in (7.0, 12.0, 17.0, 22.0):  # end of each constant-load hold
        sel = (r.t_s > t_hold_end - 1.5) & (r.t_s < t_hold_end - 0.05)
        assert abs(r.speed_rpm[sel].mean() - 1200.0) < 0.5


def test_start_scenario_runs_open_loop_then_closed_loop(runs, design):
    r = runs("DOLMMPC", "start")
    first_closed = np.flatnonzero(r.closed_loop)[0]
    assert r.speed_rpm[first_closed] >= design.params.closed_loop_rpm
    assert np.all(r.u_mg[:first_closed] == design.params.cranking_fuel_mg)
    assert np.isnan(r.z2[first_closed - 1]) and r.z2[first_closed] == 0.0  # DO starts at 300 r/min, z2 = 0
    assert abs(cycle_mean(r.speed_rpm)[-1] - 600.0) < 2.0


def test_the_limiter_holds_fuel_between_zero_and_the_smoke_limit(runs, design):
    r = runs("DOLMMPC", "load_step")
    assert np.all(r.u_mg >= 0.0) and np.all(r.u_mg <= r.u_lmt_mg + 1e-12)
    assert np.all(r.u_lmt_mg <= design.params.u_max_mg)
    assert fuel_limit(design.params, 1.0e5) == pytest.approx(2350.0 / (1.25 * 14.5))
    assert (r.u_cmd_mg > r.u_lmt_mg).any()  # the +30 % step does reach the smoke limit


def test_same_seed_same_run(design):
    a = simulate("DOLMMPC", scenario("steady", duration_s=1.0), 5, design=design, params=P)
    b = simulate("DOLMMPC", scenario("steady", duration_s=1.0), 5, design=design, params=P)
    np.testing.assert_array_equal(a.speed_rpm, b.speed_rpm)
    np.testing.assert_array_equal(a.u_mg, b.u_mg)


@pytest.mark.parametrize("controller,name", [("PID", "load_step"), ("DOLMMPC", "load_step"), ("DONMPC", "accel_decel"),
                                             ("DOLMMPC", "start"), ("PID", "steady")])
def test_study_runs_have_a_verdict_and_are_governed(runs, controller, name):
    r = runs(controller, name)
    v = r.verdict
    assert (v.outcome, v.passed, v.misses, v.due) == ("governed", True, 0, r.t_s.size)  # every firing due
    assert v.max_dev_pct < 10.0 and v.max_speed_rpm < 1.15 * P.rated.speed_rpm


def test_a_float_run_that_stalls_is_lost(design):
    from controllers.base import Controller

    class NoFuel(Controller):
        name = "no fuel"

        def start(self, x_rpm, u_mg):
            pass

        def step(self, m):
            return 0.0

    r = simulate(NoFuel(), scenario("steady", duration_s=8.0), 1, design=design, params=P)
    v = r.verdict
    assert v.outcome == "lost" and "stalled" in v.kinds and v.stalled_at_s < 8.0 and not v.passed
    assert simulate(NoFuel(), scenario("steady", duration_s=8.0), 1, design=design, params=P,
                    expect="lost:stalled").verdict.passed


# ------------------------------------------------------------ the report against the tuned PIDs --
def _tuned(design):
    """A small synthetic tuned design: what `dieselgov tune` adds, with made-up gains."""
    from dataclasses import replace

    from controllers.design import PidGains, PidTuning

    schedule = tuple(PidGains(1.2 + 0.2 * i, 0.1, 0.0, 0.02) for i in range(len(design.linear)))
    return replace(design, pid_tuned=PidGains(1.8, 0.09, 0.0, 0.02), pid_schedule=schedule,
                   pid_tuning=PidTuning(20.0, 0, ("load_step",), 600.0, 300.0, 260.0))


def test_the_study_runs_the_tuned_pids_a_design_has(pipeline):
    from controllers.design_file import load_design
    from controllers.registry import CONTROLLER_NAMES
    from hil.study.runs import study_controllers, tuned_pids

    d = load_design(pipeline["design"])  # identified with the packaged tuned gains
    assert study_controllers(d) == (*CONTROLLER_NAMES, "PID-T", "PID-GS", "PID-W")
    bare = replace(d, pid_tuned=None, pid_schedule=None, pid_tuning=None, pid_window_schedule=None, pid_window=None)
    assert study_controllers(bare) == CONTROLLER_NAMES and tuned_pids(bare) == ()
    assert study_controllers(replace(bare, pid_tuned=d.pid_tuned)) == (*CONTROLLER_NAMES, "PID-T")


def test_the_report_of_a_tuned_design_compares_with_the_best_tuned_pid(pipeline, tmp_path, capsys):
    import csv

    from controllers.design_file import load_design
    from controllers.registry import CONTROLLER_NAMES
    from hil.cli.app import main
    from hil.study.report import COLUMNS, VERDICT_COLUMNS, metrics_table

    design = tmp_path / "tuned.json"
    design.write_text(_tuned(load_design(pipeline["design"])).to_json(), encoding="utf-8")
    out = tmp_path / "r"
    assert main(["report", "--design", str(design), "--scenarios", "first_loading", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    # PID-W from the packaged gains the pipeline's design carries
    assert [r["controller"] for r in rows] == ["PID", "DONMPC", "DOLMPC", "DOLMMPC", "PID-T", "PID-GS", "PID-W"]
    from hil.mdf import read_trace_mdf  # every run's trace as MDF4, with the record's units

    assert f"wrote 7 traces: {out}/<controller>_<scenario>_trace.mf4\n" in capsys.readouterr().out
    for r in rows:
        tr = read_trace_mdf(out / f"{r['controller']}_first_loading_trace.mf4")
        assert tr["speed_rpm"].unit == "r/min" and tr["u_mg"].values.size > 100
    head = [k for k, _, _ in COLUMNS]
    head[2:2] = [k for k, _ in VERDICT_COLUMNS]
    assert list(rows[0]) == head + ["iae_vs_best_tuned"]  # the new column at the end
    iae = {r["controller"]: float(r["iae_rpm_s"]) for r in rows}
    best = min(iae["PID-T"], iae["PID-GS"], iae["PID-W"])
    ratio = {r["controller"]: float(r["iae_vs_best_tuned"]) for r in rows}
    assert ratio["DOLMMPC"] == pytest.approx(iae["DOLMMPC"] / best, rel=1e-4)
    assert min(ratio["PID-T"], ratio["PID-GS"], ratio["PID-W"]) == pytest.approx(1.0)
    md = (out / "metrics.md").read_text()
    assert "| PID (SIMC, textbook reference) | first_loading |" in md and "| PID-GS | first_loading |" in md
    assert "## DOLMMPC against the best tuned PID" in md
    name = min(("PID-T", "PID-GS", "PID-W"), key=lambda n: iae[n])  # the first of equal ones
    assert f"| first_loading | {name} | {best:.1f} | {iae['DOLMMPC']:.1f} | {iae['DOLMMPC'] / best:.2f} |" in md
    # the same runs without a tuned PID: the table as before, no new column, the SIMC PID named "PID"
    from hil.loop.metrics import Metrics

    plain = [Metrics(**{k: (float(v) if k not in ("controller", "scenario") else v) for k, v in r.items()
                        if k in Metrics.__dataclass_fields__}) for r in rows if r["controller"] in CONTROLLER_NAMES]
    md0, csv0 = metrics_table(plain)
    assert csv0.splitlines()[0] == ",".join(k for k, _, _ in COLUMNS) and "| PID | first_loading |" in md0
    assert "SIMC" not in md0


def test_the_typetest_runs_a_tuned_pid_from_the_design(pipeline, tmp_path, capsys):
    from controllers.design_file import load_design
    from hil.cli.app import main
    from hil.typetest import Event, load_classes, run_event
    from hil.typetest.runner import judge, passes

    tuned = _tuned(load_design(pipeline["design"]))
    res = run_event("PID-T", Event("s", "application", 0.0, 30.0, duration_s=6.0), 0, transport="float",
                    design=tuned)
    assert res.run.controller == "PID-T" and res.outcome == "governed" and res.complete
    assert abs(res.final_rpm() - 1500.0) < 5.0
    assert passes(judge(res, load_classes()["URM3"], overspeed_factor=1.15))
    # the CLI: from a tuned design file; refused on an untuned one, naming dieselgov tune, before any run
    design = tmp_path / "tuned.json"
    design.write_text(tuned.to_json(), encoding="utf-8")
    out = tmp_path / "tt"
    rc = main(["typetest", "--governor", "PID-T", "--design", str(design), "--out", str(out), "--max-runs", "1",
               "--steps", "50,50"])
    assert rc in (0, 1)
    md = (out / "typetest.md").read_text()
    assert md.startswith("# Type test: PID-T (float)") and "| overspeed cut |" in md
    assert (out / "typetest_forced_overspeed.png").stat().st_size > 10_000
    untuned = tmp_path / "untuned.json"
    untuned.write_text(replace(tuned, pid_tuned=None, pid_schedule=None, pid_tuning=None).to_json(), encoding="utf-8")
    assert main(["typetest", "--governor", "PID-GS", "--design", str(untuned), "--out", str(tmp_path / "x")]) == 2
    assert "dieselgov tune" in capsys.readouterr().err and not (tmp_path / "x").exists()
