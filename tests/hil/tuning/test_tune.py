"""The PID tuner (hil/tuning/tune.py): it improves a detuned start, is deterministic for a seed,
keeps to its bounds, and ``dieselgov tune`` writes a new design file and nothing else."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from controllers.design_file import design_from_json, load_design
from hil.tuning import tune
from plant.params import load_engine_params
from plant.scenarios import scenario


@pytest.fixture(scope="module")
def design():
    from hil.host.build import DESIGN

    return load_design(DESIGN)


# a short tuning set so that the tests are fast: one load step up and down at 1200 r/min, 8 s
SHORT = {"load_step_short": scenario("load_step", hold_s=1.5)}


def test_fuel_activity_is_the_mean_move_over_the_closed_loop_firings():
    run = SimpleNamespace(u_mg=np.array([50.0, 10.0, 12.0, 9.0, 9.0, 13.0]),
                          closed_loop=np.array([False, True, True, True, True, True]))
    assert tune.fuel_activity_mg(run) == pytest.approx((2 + 3 + 0 + 4) / 4)  # the open-loop jump not counted
    assert tune.fuel_activity_mg(SimpleNamespace(u_mg=np.array([5.0]), closed_loop=np.array([True]))) == 0.0


def test_the_tuner_improves_a_detuned_start_within_its_bounds(design):
    detuned = replace(design.pid, kp=0.3, ti_s=2.0)
    r = tune.tune_gains(design, SHORT, start=detuned, seed=0, max_evals=16, progress=False)
    assert r.start_eval.objective > r.best.objective  # strictly lower
    assert r.best.objective < 0.8 * r.start_eval.objective
    assert r.evaluations <= 16
    assert tune.KP_BOUNDS[0] <= r.gains.kp <= tune.KP_BOUNDS[1]
    assert tune.TI_BOUNDS[0] <= r.gains.ti_s <= tune.TI_BOUNDS[1]
    assert r.gains.td_s == 0.0 and r.gains.tf_s == detuned.tf_s  # PI unless asked


def test_the_tuner_is_deterministic_for_a_seed(design):
    start = replace(design.pid, kp=0.5, ti_s=1.0)
    a, b = (tune.tune_gains(design, SHORT, start=start, seed=3, max_evals=6, progress=False) for _ in range(2))
    assert a.gains == b.gains and a.best == b.best and a.evaluations == b.evaluations


def test_the_bounds_hold_where_the_objective_pulls_past_them(design, monkeypatch):
    monkeypatch.setattr(tune, "KP_BOUNDS", (0.05, 0.6))  # the optimum lies far above 0.6
    r = tune.tune_gains(design, SHORT, start=replace(design.pid, kp=0.3, ti_s=2.0), max_evals=16, progress=False)
    assert r.gains.kp <= 0.6 + 1e-12
    with pytest.raises(tune.TuningError, match="outside the search bounds"):
        tune.tune_gains(design, SHORT, start=replace(design.pid, kp=5.0), max_evals=2, progress=False)


def test_a_failed_run_is_penalised(design):
    sc = {"idle_unload": scenario("load_step", speed_rpm=600.0, step_fraction=0.2, hold_s=3.0)}
    e = tune.evaluate(lambda: tune.PidController(design.pid), sc, design=design, params=load_engine_params(), seed=0)
    assert e.failed == ("idle_unload",) and e.objective > tune.FAILED_PENALTY


def test_dieselgov_tune_writes_a_new_design_file(design, tmp_path, capsys):
    from hil.cli.app import main
    from hil.host.build import DESIGN

    before = DESIGN.read_text(encoding="utf-8")
    out = tmp_path / "tuned.json"
    rc = main(["tune", "--design", str(DESIGN), "--out", str(out), "--scenarios", "load_step", "--max-evals", "2",
               "--schedule-evals", "1"])
    assert rc == 0
    assert DESIGN.read_text(encoding="utf-8") == before  # the identified file is never written
    tuned = design_from_json(out.read_text(encoding="utf-8"))
    assert tuned.pid_tuned is not None and len(tuned.pid_schedule) == len(design.linear)
    assert tuned.pid_tuning.scenarios == ("load_step",) and tuned.pid == design.pid
    text = capsys.readouterr().out
    assert "PID-T" in text and "PID-GS at" in text and "evaluations" in text


def test_the_study_asks_for_a_tuned_design_by_name(tmp_path, capsys):
    from hil.cli.app import main
    from hil.host.build import DESIGN

    from dataclasses import replace

    from controllers.design_file import load_design

    untuned = tmp_path / "untuned.json"
    untuned.write_text(replace(load_design(DESIGN), pid_tuned=None, pid_schedule=None, pid_tuning=None).to_json(),
                       encoding="utf-8")
    rc = main(["report", "--design", str(untuned), "--controllers", "PID-T", "--scenarios", "steady",
               "--out", str(tmp_path / "r")])
    assert rc == 2 and "dieselgov tune" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_a_rejection_rise_past_the_goal_costs_and_fails(design):
    # the SIMC PID rises about 11.8 % on the rejection of rated load, DOLMMPC well under the 6.5 % the
    # tuner allows: the same evaluation, the first penalised per % past the goal and failed
    params = load_engine_params()
    rej = {"genset_rejection": scenario("genset_rejection")}
    from controllers.pid import PidController
    from controllers.mpc import DOLMMPC
    from hil.study.runs import simulate

    pid_run = simulate("PID", rej["genset_rejection"], 0, design=design, params=params)
    rise = tune.rejection_rise_pct(pid_run, params)
    assert rise > tune.MAX_REJECTION_RISE_PCT + 3.0
    e = tune.evaluate(lambda: PidController(design.pid), rej, design=design, params=params, seed=0)
    assert "genset_rejection" in e.failed
    base = e.iae_rpm_s["genset_rejection"] + tune.FUEL_WEIGHT * e.fuel_activity_mg["genset_rejection"]
    extra = e.objective - base
    assert extra >= tune.RISE_PENALTY * (rise - tune.MAX_REJECTION_RISE_PCT) - 1e-6
    m = tune.evaluate(lambda: DOLMMPC(design), rej, design=design, params=params, seed=0)
    assert m.failed == () and m.objective == pytest.approx(
        m.iae_rpm_s["genset_rejection"] + tune.FUEL_WEIGHT * m.fuel_activity_mg["genset_rejection"])
    assert tune.rejection_rise_pct(simulate("PID", scenario("load_step"), 0, design=design), params) == 0.0
