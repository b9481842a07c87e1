"""The MPC tuner (hil/tuning/tune_mpc.py) and its trade-off (hil/tuning/pareto.py): it improves a detuned
DOLMMPC, is deterministic, keeps to its bounds, averages over plant variants, and `dieselgov tune
--mpc` writes the tuned design and the Pareto plot and nothing else."""

import csv
import io

import numpy as np
import pytest

from controllers.design import gain_matrix, gain_table, prediction_matrices
from controllers.design_file import design_from_json, load_design

from hil.tuning import pareto, tune, tune_mpc
from plant.params import load_engine_params
from plant.scenarios import scenario


@pytest.fixture(scope="module")
def design():
    from hil.host.build import DESIGN

    return load_design(DESIGN)


SHORT = {"load_step_short": scenario("load_step", hold_s=1.5)}  # one load step up and down, 8 s


def test_only_the_weight_ratio_reaches_the_gain_row():
    _, s_u, _, _ = prediction_matrices(-2.0, 6.0, 0.0167, 15, 3, 1)
    np.testing.assert_allclose(gain_matrix(s_u, 1.0, 0.4), gain_matrix(s_u, 2.5, 1.0), rtol=1e-9, atol=1e-12)


def test_params_apply_to_the_design_and_rederive_its_tables(design):
    mp = tune_mpc.MpcParams(gamma_u=1.5, k_h=8.0, c=2.0, prediction_horizon=12)
    d = mp.apply(design)
    assert tune_mpc.MpcParams.of(d) == mp and d.params.gamma_y == design.params.gamma_y
    assert d.params.observer_linear.r0 == design.params.observer_linear.r0  # untouched
    assert all(t.k.shape == (12,) for t in d.gain_tables())
    np.testing.assert_allclose(d.gain_tables()[0].k, gain_table(design.linear[0], d.params).k)
    back = design_from_json(d.to_json())
    assert tune_mpc.MpcParams.of(back) == mp


def test_the_mpc_tuner_improves_a_detuned_start_within_its_bounds(design):
    detuned = tune_mpc.MpcParams(gamma_u=0.08, k_h=40.0, c=0.3, prediction_horizon=15)
    r = tune_mpc.tune_mpc(design, SHORT, start=detuned, max_evals=14, progress=False)
    assert r.best.objective < r.start_eval.objective and r.improved  # strictly lower
    assert r.best.objective < 0.7 * r.start_eval.objective
    assert r.evaluations <= 14 and len(r.points) == r.evaluations
    for p in r.points:
        for k, (lo, hi) in tune_mpc.MPC_BOUNDS.items():
            assert lo <= getattr(p.params, k) <= hi
    assert min(p.objective for p in r.points) == r.best.objective


def test_the_mpc_tuner_is_deterministic(design):
    start = tune_mpc.MpcParams(gamma_u=0.2, k_h=12.0, c=1.0, prediction_horizon=15)
    a, b = (tune_mpc.tune_mpc(design, SHORT, start=start, seed=2, max_evals=6, progress=False) for _ in range(2))
    assert a.params == b.params and a.best == b.best and a.points == b.points


def test_the_bounds_hold_where_the_objective_pulls_past_them(design, monkeypatch):
    monkeypatch.setitem(tune_mpc.MPC_BOUNDS, "gamma_u", (0.05, 0.3))  # the optimum lies far above 0.3
    r = tune_mpc.tune_mpc(design, SHORT, start=tune_mpc.MpcParams(0.1, 12.0, 1.0, 15), max_evals=10, progress=False)
    assert all(p.params.gamma_u <= 0.3 for p in r.points) and r.params.gamma_u > 0.2
    with pytest.raises(tune.TuningError, match="outside the search bounds"):
        tune_mpc.tune_mpc(design, SHORT, start=tune_mpc.MpcParams(1.0, 12.0, 1.0, 15), max_evals=2, progress=False)
    with pytest.raises(tune.TuningError, match="prediction horizon"):
        tune_mpc.tune_mpc(design, SHORT, start=tune_mpc.MpcParams(0.2, 12.0, 1.0, 15), horizons=(1,), progress=False)


def test_a_horizon_grid_shares_the_budget(design):
    r = tune_mpc.tune_mpc(design, SHORT, horizons=(10, 15), max_evals=6, progress=False)
    assert r.evaluations <= 6 and {p.params.prediction_horizon for p in r.points} == {10, 15}


def test_the_objective_is_the_mean_over_plant_variants(design, tmp_path):
    base = load_engine_params()
    f = tmp_path / "variants.toml"
    f.write_text('[[variant]]\nname = "nominal"\n\n[[variant]]\nname = "heavy"\n'
                 f'inertia = {{ engine_kg_m2 = {base.inertia.engine_kg_m2 * 1.5} }}\n', encoding="utf-8")
    variants = tune_mpc.load_variants(f, base)
    assert list(variants) == ["nominal", "heavy"] and variants["heavy"].inertia.engine_kg_m2 > base.inertia.engine_kg_m2
    from controllers.mpc import DOLMMPC

    make = lambda: DOLMMPC(design)  # noqa: E731
    each = [tune.evaluate(make, SHORT, design=design, params=p, seed=0) for p in variants.values()]
    mean = tune_mpc.evaluate_variants(make, SHORT, design=design, variants=variants, seed=0)
    assert mean.objective == pytest.approx(sum(e.objective for e in each) / 2)
    assert each[0].objective != each[1].objective
    f.write_text('[[variant]]\nname = "x"\ninertia = { no_such_key = 1.0 }\n', encoding="utf-8")
    with pytest.raises(tune.TuningError, match="variant 'x'"):
        tune_mpc.load_variants(f, base)


def test_the_pareto_front_of_known_points():
    xy = [(1, 5), (2, 3), (3, 4), (4, 1), (2, 3), (5, 5), (1, 6), (0.5, 9)]
    # (3,4) is dominated by (2,3); (5,5) by all; (1,6) by (1,5); duplicates of a front point both stay
    assert pareto.pareto_mask(xy).tolist() == [True, True, False, True, True, False, False, True]
    assert pareto.pareto_mask([(1, 1)]).tolist() == [True]


def test_pareto_files(tmp_path):
    pts = [tune_mpc.Point("a", 10.0, 1.0, 30.0, tune_mpc.MpcParams(0.4, 12.0, 1.0, 15)),
           tune_mpc.Point("b", 8.0, 2.0, 48.0, tune_mpc.MpcParams(0.2, 12.0, 1.0, 15)),
           tune_mpc.Point("c", 12.0, 2.5, 62.0, tune_mpc.MpcParams(0.3, 12.0, 1.0, 15))]
    refs = [tune_mpc.Point("PID-T", 20.0, 0.5, 30.0)]
    written = pareto.write_pareto(tmp_path, pts, refs, pts[0], title="t")
    assert [p.name for p in written] == ["pareto.png", "pareto.csv"]
    assert (tmp_path / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader(io.StringIO((tmp_path / "pareto.csv").read_text(encoding="utf-8"))))
    assert [r["pareto"] for r in rows] == ["1", "1", "0", "1"]
    assert [r["chosen"] for r in rows] == ["1", "0", "0", "0"] and rows[3]["kind"] == "reference"


def test_dieselgov_tune_mpc_writes_the_design_and_the_plot(design, tmp_path, capsys):
    from hil.cli.app import main
    from hil.host.build import DESIGN

    before = DESIGN.read_text(encoding="utf-8")
    out = tmp_path / "tuned.json"
    # an existing tuned file with PID gains from the same models: they are kept beside the MPC params
    from dataclasses import replace

    out.write_text(replace(design, pid_tuned=replace(design.pid, kp=2.0)).to_json(), encoding="utf-8")
    rc = main(["tune", "--mpc", "--design", str(DESIGN), "--out", str(out), "--scenarios", "load_step",
               "--budget", "3", "--plots", str(tmp_path / "tune")])
    assert rc == 0
    assert DESIGN.read_text(encoding="utf-8") == before  # the identified file is never written
    tuned = design_from_json(out.read_text(encoding="utf-8"))
    assert tuned.pid_tuned is not None and tuned.pid_tuned.kp == 2.0
    text = capsys.readouterr().out
    assert "DOLMMPC tuned" in text and "J" in text and "PID-T" in text and "kept PID-T" in text
    assert (tmp_path / "tune" / "pareto.png").exists() and (tmp_path / "tune" / "pareto.csv").exists()
    # the search starts from the paper's params whatever the design carries; they are the file's unless J improves
    if "the design gets the paper's MPC params" in text:
        assert tune_mpc.MpcParams.of(tuned) == tune_mpc.paper_mpc_params()
    else:
        assert "the tuned params are the design's MPC params" in text
        assert tune_mpc.MpcParams.of(tuned) != tune_mpc.paper_mpc_params()
    assert "DOLMMPC start   gamma_u = 0.400, k_h = 12.00, c = 1.000, p = 15" in text


def test_tuned_mpc_of_another_file(design):
    mp = tune_mpc.MpcParams(gamma_u=2.0, k_h=20.0, c=3.0, prediction_horizon=10)
    assert tune_mpc.tuned_mpc_of(mp.apply(design), design) == mp
    assert tune_mpc.tuned_mpc_of(design, design) is None  # nothing tuned
    other = design.params.replace(limits={"u_max_mg": design.params.u_max_mg - 10.0})
    from dataclasses import replace

    assert tune_mpc.tuned_mpc_of(mp.apply(replace(design, params=other)), design) is None  # another design


def test_the_pid_tuner_keeps_the_tuned_mpc_params_of_its_out(design, tmp_path, capsys):
    from hil.cli.app import main
    from hil.host.build import DESIGN

    mp = tune_mpc.MpcParams(gamma_u=2.0, k_h=20.0, c=3.0, prediction_horizon=10)
    out = tmp_path / "tuned.json"
    out.write_text(mp.apply(design).to_json(), encoding="utf-8")
    rc = main(["tune", "--design", str(DESIGN), "--out", str(out), "--scenarios", "load_step", "--max-evals", "2",
               "--schedule-evals", "1"])
    assert rc == 0 and "kept the tuned DOLMMPC params" in capsys.readouterr().out
    tuned = design_from_json(out.read_text(encoding="utf-8"))
    assert tune_mpc.MpcParams.of(tuned) == mp and tuned.pid_tuned is not None
